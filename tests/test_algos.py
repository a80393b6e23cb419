"""Algorithms on the sequential env: unmodified SB3 / sb3-contrib ones (T-PPO, T-DQN, ...) and
seqmarl.algos' regularized T-PPO (main/MHA structure, the KL and L1 terms, training and save/load)."""

import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from sb3_contrib import QRDQN, MaskablePPO
from stable_baselines3 import A2C, DQN, PPO

from seqmarl import JointPolicy, SequentialEnv, distill, make_sequential_vec_env, transformed_gamma
from seqmarl.algos import RegularizedAttentionPolicy, RegularizedPPO
from seqmarl.envs import make
from tests.helpers import ToyEnv

SB3_SMALL = {
    PPO: dict(n_steps=32, batch_size=32, n_epochs=2),
    A2C: dict(n_steps=8),
    DQN: dict(learning_starts=20, buffer_size=500, train_freq=4),
    QRDQN: dict(learning_starts=20, buffer_size=500, train_freq=4, policy_kwargs=dict(n_quantiles=5)),
    MaskablePPO: dict(n_steps=32, batch_size=32, n_epochs=2),
}


@pytest.mark.parametrize("algo", list(SB3_SMALL), ids=lambda a: a.__name__)
def test_algorithms_run_unmodified(algo):
    env = SequentialEnv(
        ToyEnv(action_spaces={"a0": spaces.Discrete(2), "a1": spaces.Discrete(3), "a2": spaces.Discrete(3)})
    )
    model = algo("MlpPolicy", env, gamma=transformed_gamma(0.99, env.n_agents), seed=0, device="cpu", **SB3_SMALL[algo])
    model.learn(200)
    assert model.num_timesteps >= 200
    actions = JointPolicy(model, env).predict(ToyEnv().reset(seed=0)[0])
    assert sorted(actions) == ["a0", "a1", "a2"]


@pytest.mark.parametrize("algo", [PPO, A2C], ids=lambda a: a.__name__)
def test_box_actions_train(algo):
    box = {f"a{i}": spaces.Box(-2, 2, (i + 1,), np.float32) for i in range(3)}
    env = SequentialEnv(ToyEnv(action_spaces=box))
    model = algo("MlpPolicy", env, seed=0, device="cpu", **SB3_SMALL[algo])
    model.learn(100)
    actions = JointPolicy(model, env).predict(ToyEnv(action_spaces=box).reset(seed=0)[0])
    assert [a.shape for a in actions.values()] == [(1,), (2,), (3,)]


def test_maskable_ppo_never_picks_invalid_actions():
    def mask_fn(agent, t):
        return [0, 1, 1] if agent == "a1" else [1, 1, 1]

    env = make_sequential_vec_env(lambda: ToyEnv(mask_fn=mask_fn, episode_length=3), n_envs=2, seed=0)
    model = MaskablePPO("MlpPolicy", env, seed=0, device="cpu", **SB3_SMALL[MaskablePPO])
    model.learn(128)
    seq = SequentialEnv(ToyEnv(mask_fn=mask_fn))
    policy = JointPolicy(model, seq)
    observations, infos = ToyEnv(mask_fn=mask_fn).reset(seed=0)
    for _ in range(50):
        assert policy.predict(observations, deterministic=False, infos=infos)["a1"] != 0


def greedy_score(model, game_id):
    game = make(game_id)
    policy = JointPolicy(model, game)
    return float(game.score_deterministic(lambda obs: policy.predict(obs)).sum())


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_t_ppo_solves_table1(seed):
    """Table 1: (0, 0) = 10 is optimal; (1, 1) = 5 and (2, 2) = 1 are Nash traps for CTDE methods."""
    env = make_sequential_vec_env(lambda: make("matrix-table1"), n_envs=8, seed=seed)
    model = PPO("MlpPolicy", env, n_steps=32, batch_size=64, learning_rate=1e-3, seed=seed, device="cpu")
    model.learn(2 * 2500)
    assert greedy_score(model, "matrix-table1") == 10.0


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_t_dqn_solves_table1(seed):
    env = make_sequential_vec_env(lambda: make("matrix-table1"), n_envs=1, seed=seed)
    model = DQN(
        "MlpPolicy",
        env,
        learning_starts=200,
        buffer_size=5000,
        target_update_interval=200,
        exploration_fraction=0.5,
        learning_rate=1e-3,
        seed=seed,
        device="cpu",
    )
    model.learn(2 * 2000)
    assert greedy_score(model, "matrix-table1") == 10.0


@pytest.mark.slow
def test_shared_policy_baseline_is_reported(capsys):
    """The independent-learners baseline is reported, not asserted: it may or may not find 10."""
    env = make_sequential_vec_env(lambda: make("matrix-table1"), n_envs=8, seed=0, options={"share_actions": False})
    model = PPO("MlpPolicy", env, n_steps=32, batch_size=64, learning_rate=1e-3, seed=0, device="cpu")
    model.learn(2 * 2500)
    game = make("matrix-table1")
    policy = JointPolicy(model, game, share_actions=False)
    score = float(game.score_deterministic(lambda obs: policy.predict(obs)).sum())
    print(f"shared-policy baseline on Table 1 (seed 0): {score}")
    assert score in {10.0, 5.0, 1.0, 0.0, -20.0}  # some joint action's payoff


# ---------------------------------------------------------------------- regularized T-PPO
SMALL = dict(n_steps=32, batch_size=32, n_epochs=2, seed=0, device="cpu")


def observations(env, n_acted, n=4):
    obs, _ = env.reset(seed=0)
    for _ in range(n_acted):
        obs, *_ = env.step(env.action_space.sample())
    return th.as_tensor(obs)[None].repeat(n, 1)


def test_defaults_are_the_papers():
    model = RegularizedPPO("AttentionPolicy", SequentialEnv(ToyEnv()), **SMALL)
    policy = model.policy
    assert isinstance(policy, RegularizedAttentionPolicy)
    assert (policy.kl_coef, policy.l1_coef, model.ent_coef) == (1e-3, 1e-3, 0.01)
    extractor = policy.features_extractor
    assert (extractor.n_heads, extractor.latent_dim) == (3, 4)


def test_main_policy_ignores_previous_actions_and_kl_is_the_gap():
    env = SequentialEnv(ToyEnv(n_agents=3))
    policy = RegularizedPPO("AttentionPolicy", env, **SMALL).policy
    obs = observations(env, 2)
    perturbed = obs.clone()
    slots = env.encoder.layout["slots"]
    perturbed[:, slots.start + 1 : slots.start + env.encoder.slot_dim] = th.tensor([0.0, 0.0, 1.0])
    _, main, _, _ = policy._parts(obs)
    _, main_perturbed, _, _ = policy._parts(perturbed)
    assert th.allclose(main.distribution.logits, main_perturbed.distribution.logits)
    kl, l1 = policy.regularizers(obs)
    assert th.all(kl > 0) and th.all(l1 > 0)
    with th.no_grad():  # without the MHA parts of the heads, combined == main
        policy.action_net.weight[:, policy.mlp_extractor.main_dim_pi :] = 0.0
        policy.value_net.weight[:, policy.mlp_extractor.main_dim_vf :] = 0.0
    kl, l1 = policy.regularizers(obs)
    assert th.allclose(kl, th.zeros_like(kl), atol=1e-7) and th.all(l1 == 0)


def test_regularizers_enter_the_loss_with_their_weights():
    env = SequentialEnv(ToyEnv())
    policy = RegularizedPPO("AttentionPolicy", env, policy_kwargs=dict(kl_coef=0.5, l1_coef=0.25), **SMALL).policy
    obs = observations(env, 1)
    actions = th.zeros(4, dtype=th.long)
    _, _, entropy = policy.evaluate_actions(obs, actions)
    policy.regularizer_scale = 0.01
    _, _, folded = policy.evaluate_actions(obs, actions)
    kl, l1 = policy.regularizers(obs)
    # train() runs PPO's loss with ent_coef = 1: -1 * folded = -0.01 entropy + 0.5 KL + 0.25 |V_mha|.
    expected = -0.01 * entropy + 0.5 * kl + 0.25 * l1
    assert th.allclose(-1.0 * folded, expected, atol=1e-6)
    policy.regularizer_scale = 0.0  # no entropy bonus: the penalties alone, never divided by 0
    _, _, folded = policy.evaluate_actions(obs, actions)
    assert th.allclose(-1.0 * folded, 0.5 * kl + 0.25 * l1, atol=1e-6)


def test_an_entropy_schedule_down_to_zero_trains_without_nan():
    from seqmarl.zoo.callbacks import EntropyScheduleCallback

    env = SequentialEnv(make("matrix-climbing"))
    model = RegularizedPPO("AttentionPolicy", env, **SMALL)
    model.learn(128, callback=EntropyScheduleCallback(start=0.01, end=0.0, end_fraction=0.3))
    assert model.ent_coef == 0.0  # restored after each update: the schedule's value
    assert all(th.isfinite(p).all() for p in model.policy.parameters())
    assert np.isfinite(model.logger.name_to_value["train/kl_main"])


def test_trains_logs_and_round_trips(tmp_path):
    env = SequentialEnv(make("matrix-multitask"))
    model = RegularizedPPO("AttentionPolicy", env, **SMALL)
    model.learn(96)
    assert "train/kl_main" in model.logger.name_to_value and "train/l1_value_mha" in model.logger.name_to_value
    assert model.policy.regularizer_scale is None  # folding is switched off outside train()
    model.save(tmp_path / "t_ppo.zip")
    loaded = RegularizedPPO.load(tmp_path / "t_ppo.zip", device="cpu")
    assert isinstance(loaded.policy, RegularizedAttentionPolicy) and loaded.policy.kl_coef == 1e-3
    before, after = model.policy.state_dict(), loaded.policy.state_dict()
    assert all(th.equal(before[k], after[k]) for k in before)
    game = make("matrix-multitask")
    joint = JointPolicy(loaded, game)
    decentralized = distill(loaded, lambda: make("matrix-multitask"), n_samples=1000, progress_bar=False, n_envs=2)
    for task in range(game.n_tasks):
        assert decentralized.predict(game.observation_for(task)) == joint.predict(game.observation_for(task))


def test_box_and_multidiscrete_actions():
    for action_space in (spaces.Box(-1, 1, (2,), np.float32), spaces.MultiDiscrete([2, 3])):
        env = SequentialEnv(ToyEnv(action_spaces={f"a{i}": action_space for i in range(3)}))
        model = RegularizedPPO("AttentionPolicy", env, **SMALL)
        model.learn(64)
        kl, _ = model.policy.regularizers(observations(env, 1))
        assert kl.shape == (4,) and th.all(kl >= 0)


def test_errors():
    with pytest.raises(ValueError, match="ent_coef must be >= 0"):
        RegularizedPPO("AttentionPolicy", SequentialEnv(ToyEnv()), ent_coef=-0.01)
    with pytest.raises(TypeError, match="not a SequentialEnv"):
        RegularizedPPO("AttentionPolicy", ToyEnv())
