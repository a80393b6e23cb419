import pytest
import torch as th
from stable_baselines3 import DQN, PPO
from stable_baselines3.common.callbacks import CheckpointCallback
from stable_baselines3.common.utils import LinearSchedule

from seqmarl import SequentialOptions, make_sequential_vec_env
from seqmarl.envs import make
from seqmarl.sequential.serialization import import_object
from seqmarl.zoo import get_hyperparams, load_config
from seqmarl.zoo.hyperparams import MissingEntryError, load_entry_or_default


def write(tmp_path, name, text):
    (tmp_path / name).write_text(text)
    return tmp_path


def test_shipped_configs_build_models():
    for algo in ("ppo", "dqn", "qrdqn", "a2c", "ppo_mask", "ppo_reg"):
        config = load_config(algo, "default", n_agents=2)
        vec_env = make_sequential_vec_env(lambda: make("matrix-table1"), n_envs=config.n_envs)
        config.algo_class(env=vec_env, device="cpu", **config.model_kwargs)


def test_multitask_entries_exist_for_the_q_learners():
    kwargs = get_hyperparams("dqn", "matrix-multitask", n_agents=2)
    assert kwargs["gamma"] == pytest.approx(0.99**0.5)
    assert kwargs["policy"] == "MlpPolicy"
    assert load_config("qrdqn", "matrix-multitask", n_agents=2).model_kwargs["policy_kwargs"]["n_quantiles"] == 25


def test_default_is_merged_under_entries_and_keys_are_resolved(tmp_path):
    write(
        tmp_path,
        "ppo.yml",
        """
default:
  n_envs: 4
  learning_rate: lin_3e-4
game:
  n_timesteps: 1e3
  order: random
  env_kwargs: {episode_length: 2}
  policy_kwargs:
    net_arch: [16]
    activation_fn: torch.nn.ReLU
  callbacks:
    - stable_baselines3.common.callbacks.CheckpointCallback: {save_freq: 10, save_path: /tmp/x}
""",
    )
    config = load_config("ppo", "game", n_agents=2, config_dir=tmp_path)
    assert config.algo_class is PPO
    assert config.n_envs == 4 and config.n_timesteps == 1000
    assert config.options == SequentialOptions(order="random")
    assert config.env_kwargs == {"episode_length": 2}
    assert isinstance(config.model_kwargs["learning_rate"], LinearSchedule)
    assert config.model_kwargs["learning_rate"](0.5) == pytest.approx(1.5e-4)
    assert config.model_kwargs["policy_kwargs"] == {"net_arch": [16], "activation_fn": th.nn.ReLU}
    assert isinstance(config.callbacks[0], CheckpointCallback)


def test_overrides_replace_file_values(tmp_path):
    write(tmp_path, "dqn.yml", "game: {learning_rate: 0.1, marl_gamma: 0.9}\n")
    config = load_config("dqn", "game", n_agents=3, overrides={"learning_rate": 0.5}, config_dir=tmp_path)
    assert config.algo_class is DQN
    assert config.model_kwargs["learning_rate"] == 0.5
    assert config.model_kwargs["gamma"] == pytest.approx(0.9 ** (1 / 3))


@pytest.mark.parametrize(
    "text, match",
    [
        ("game: {not_a_param: 1}\n", r"does not accept \['not_a_param'\]"),
        ("game: {marl_gamma: 0.9, gamma: 0.9}\n", "not both"),
        ("game: {marl_gae_lambda: 0.9, gae_lambda: 0.9}\n", "not both"),
        ("game: {learning_rate: lin_abc}\n", "Bad schedule"),
        ("game: {policy_kwargs: {activation_fn: torch.nn.NoSuchThing}}\n", "has no attribute"),
        ("game: {callbacks: [[1, 2]]}\n", "dotted path"),
        ("other: {}\n", "no entry for env 'game'"),
    ],
)
def test_bad_entries_give_clear_errors(tmp_path, text, match):
    write(tmp_path, "ppo.yml", text)
    with pytest.raises(ValueError, match=match):
        load_config("ppo", "game", n_agents=2, config_dir=tmp_path)


def test_an_env_without_entry_reads_the_default_entry(tmp_path):
    write(tmp_path, "ppo.yml", "default: {n_steps: 64, ent_coef: 0.0}\ngame: {ent_coef: 0.1}\n")
    assert load_entry_or_default("ppo", "game", tmp_path) == ("game", {"n_steps": 64, "ent_coef": 0.1})
    assert load_entry_or_default("ppo", "other", tmp_path) == ("default", {"n_steps": 64, "ent_coef": 0.0})
    write(tmp_path, "ppo.yml", "game: {ent_coef: 0.1}\n")
    with pytest.raises(MissingEntryError, match="no entry for env 'default'"):
        load_entry_or_default("ppo", "other", tmp_path)


def test_unknown_algo_and_missing_file(tmp_path):
    with pytest.raises(ValueError, match="Unknown algorithm"):
        load_config("sac_x", "game")
    with pytest.raises(ValueError, match="No hyperparameter file"):
        load_config("ppo", "game", config_dir=tmp_path)


def test_marl_gae_lambda_is_per_real_step(tmp_path):
    # SB3's gae_lambda decays once per sub-step: n sub-steps per real step
    write(tmp_path, "ppo.yml", "game: {marl_gae_lambda: 0.9, marl_gamma: 0.99}\n")
    config = load_config("ppo", "game", n_agents=3, config_dir=tmp_path)
    assert config.model_kwargs["gae_lambda"] == pytest.approx(0.9 ** (1 / 3))
    assert config.model_kwargs["gae_lambda"] ** 3 == pytest.approx(0.9)
    with pytest.raises(ValueError, match="needs n_agents"):
        load_config("ppo", "game", config_dir=tmp_path)


def test_an_override_replaces_either_form_of_gamma_and_lambda(tmp_path):
    # an optuna trial samples SB3's per-sub-step gae_lambda over entries written per real step
    write(tmp_path, "ppo.yml", "game: {marl_gae_lambda: 0.9, marl_gamma: 0.99}\n")
    config = load_config("ppo", "game", n_agents=3, overrides={"gae_lambda": 0.8, "gamma": 0.95}, config_dir=tmp_path)
    assert (config.model_kwargs["gae_lambda"], config.model_kwargs["gamma"]) == (0.8, 0.95)
    write(tmp_path, "ppo.yml", "game: {gae_lambda: 0.9, gamma: 0.99}\n")
    config = load_config("ppo", "game", n_agents=2, overrides={"marl_gae_lambda": 0.81}, config_dir=tmp_path)
    assert config.model_kwargs["gae_lambda"] == pytest.approx(0.9)
    assert config.model_kwargs["gamma"] == 0.99
    with pytest.raises(ValueError, match="not both"):  # both forms in the overrides: still a conflict
        load_config("ppo", "game", n_agents=2, overrides={"gamma": 0.9, "marl_gamma": 0.9}, config_dir=tmp_path)


def test_marl_gamma_needs_n_agents(tmp_path):
    write(tmp_path, "ppo.yml", "game: {marl_gamma: 0.9}\n")
    with pytest.raises(ValueError, match="needs n_agents"):
        load_config("ppo", "game", config_dir=tmp_path)


def test_import_object_never_evaluates():
    assert import_object("torch.nn.ReLU") is th.nn.ReLU
    assert import_object("seqmarl.envs:make") is make
    with pytest.raises(ValueError, match="Cannot import"):
        import_object("__import__('os').system('true').x")


def test_top_level_classes_are_imported_and_the_layout_is_injected(tmp_path):
    write(
        tmp_path,
        "ppo.yml",
        """
game:
  rollout_buffer_class: seqmarl.algos.optimistic.ExpectileRolloutBuffer
  rollout_buffer_kwargs: {tau: 0.9}
  policy_kwargs:
    features_extractor_class: seqmarl.torch_layers.ActionConditionedExtractor
""",
    )
    from seqmarl.algos.optimistic import ExpectileRolloutBuffer
    from seqmarl.torch_layers import ActionConditionedExtractor
    from seqmarl.zoo import inject_layout

    config = load_config("ppo", "game", n_agents=2, config_dir=tmp_path)
    assert config.model_kwargs["rollout_buffer_class"] is ExpectileRolloutBuffer
    vec_env = make_sequential_vec_env(lambda: make("matrix-table1"), n_envs=2)
    encoder = vec_env.get_attr("encoder")[0]
    kwargs = inject_layout(config.model_kwargs, encoder)
    # the layout, not the encoder: a model stores a small value instead of a pickled encoder
    assert kwargs["policy_kwargs"]["features_extractor_kwargs"] == {"layout": encoder.observation_layout.to_dict()}
    assert "features_extractor_kwargs" not in config.model_kwargs["policy_kwargs"]  # the config is not mutated
    model = PPO(env=vec_env, device="cpu", **kwargs)
    assert isinstance(model.policy.features_extractor, ActionConditionedExtractor)
    assert model.rollout_buffer.tau == 0.9


def test_an_individual_credit_entry_gets_its_callback_once(tmp_path):
    from seqmarl.algos.individual_credit import IndividualCreditCallback

    buffer = "rollout_buffer_class: seqmarl.algos.individual_credit.IndividualCreditRolloutBuffer"
    folder = write(
        tmp_path,
        "ppo.yml",
        f"""
bare: {{{buffer}}}
listed:
  {buffer}
  callbacks: [seqmarl.algos.individual_credit.IndividualCreditCallback]
plain: {{n_steps: 8}}
""",
    )
    for entry in ("bare", "listed"):
        callbacks = load_config("ppo", entry, config_dir=folder).callbacks
        assert [type(c) for c in callbacks] == [IndividualCreditCallback]
    # a trial's sampled callbacks replace the entry's: the buffer's callback comes back
    schedule = {"seqmarl.zoo.callbacks.EntropyScheduleCallback": {"start": 0.1}}
    trial = load_config("ppo", "listed", config_dir=folder, overrides={"callbacks": [schedule]})
    assert sum(isinstance(c, IndividualCreditCallback) for c in trial.callbacks) == 1
    assert load_config("ppo", "plain", config_dir=folder).callbacks == []
