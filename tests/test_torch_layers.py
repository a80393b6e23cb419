"""AgentAttentionExtractor: shapes, masking, algorithms, save/load, errors."""

import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from sb3_contrib import QRDQN, MaskablePPO
from stable_baselines3 import A2C, DQN, PPO

from seqmarl import AgentAttentionExtractor, JointPolicy, SequentialEnv, make_sequential_vec_env
from seqmarl.envs import make
from tests.helpers import ToyEnv

SMALL = {
    PPO: dict(n_steps=32, batch_size=32, n_epochs=1),
    A2C: dict(n_steps=8),
    DQN: dict(learning_starts=16, buffer_size=200, train_freq=4),
    QRDQN: dict(learning_starts=16, buffer_size=200, train_freq=4, policy_kwargs=dict(n_quantiles=5)),
    MaskablePPO: dict(n_steps=32, batch_size=32, n_epochs=1),
}


def extractor_for(env, **kwargs):
    th.manual_seed(0)
    kw = AgentAttentionExtractor.policy_kwargs(env, **kwargs)["features_extractor_kwargs"]
    return AgentAttentionExtractor(env.observation_space, **kw)


def mid_round_observation(env, n_acted):
    obs, _ = env.reset(seed=0)
    for _ in range(n_acted):
        obs, *_ = env.step(env.action_space.sample())
    return obs


@pytest.mark.parametrize("mode", ["flat", "dict"])
def test_output_shape_and_branches(mode):
    env = SequentialEnv(ToyEnv(n_agents=4), observation_mode=mode)
    extractor = extractor_for(env, n_heads=3, latent_dim=4, features_dim=32)
    obs = mid_round_observation(env, 2)
    batch = (
        {k: th.as_tensor(v)[None].repeat(5, 1) for k, v in obs.items()}
        if mode == "dict"
        else th.as_tensor(obs)[None].repeat(5, 1)
    )
    features = extractor(batch)
    assert features.shape == (5, 32) and extractor.features_dim == 32
    own, attention, weights = extractor.branches(batch)
    assert own.shape == (5, 32 - 12) and attention.shape == (5, 12) and weights.shape == (5, 3, 1 + 4)
    # Two agents acted: only the "nobody" token and their two tokens get weight.
    np.testing.assert_allclose(weights.sum(-1).detach().numpy(), 1.0, rtol=1e-6)
    assert th.all(weights[:, :, 3:] == 0) and th.all(weights[:, :, 1:3] > 0)


def test_tokens_of_agents_that_did_not_act_cannot_change_the_output():
    env = SequentialEnv(ToyEnv(n_agents=5))
    extractor = extractor_for(env)
    encoder = env.encoder
    obs = th.as_tensor(mid_round_observation(env, 2))[None]  # a0, a1 acted; a2 acts; a3, a4 to come
    base = extractor(obs)
    slots = encoder.layout["slots"]
    generator = th.Generator().manual_seed(0)
    for agent in (2, 3, 4):  # the acting agent and those yet to act (a departed agent's slot looks the same)
        perturbed = obs.clone()
        block = slice(slots.start + agent * encoder.slot_dim + 1, slots.start + (agent + 1) * encoder.slot_dim)
        perturbed[0, block] = th.randn(encoder.slot_dim - 1, generator=generator) * 100
        assert th.equal(extractor(perturbed), base), agent
        perturbed[0, block] = float("nan")
        assert th.equal(extractor(perturbed), base), agent
    for agent in (0, 1):  # an agent that acted does change it
        perturbed = obs.clone()
        start = slots.start + agent * encoder.slot_dim + 1
        perturbed[0, start : start + 3] = th.tensor([0.0, 0.0, 1.0]) - perturbed[0, start : start + 3]
        assert not th.allclose(extractor(perturbed), base), agent


def test_first_agent_of_a_round_gets_finite_features():
    env = SequentialEnv(ToyEnv())
    extractor = extractor_for(env)
    features = extractor(th.as_tensor(mid_round_observation(env, 0))[None])
    assert th.isfinite(features).all()


def test_parameter_count_does_not_grow_with_agents():
    counts = []
    for n in (3, 12):
        env = SequentialEnv(ToyEnv(n_agents=n))
        counts.append(sum(p.numel() for p in extractor_for(env).parameters()))
    assert counts[0] == counts[1]


@pytest.mark.parametrize("algo", list(SMALL), ids=lambda a: a.__name__)
def test_algorithms_train_with_the_extractor(algo):
    env = SequentialEnv(
        ToyEnv(action_spaces={"a0": spaces.Discrete(2), "a1": spaces.Discrete(3), "a2": spaces.Discrete(3)})
    )
    kwargs = dict(SMALL[algo])
    policy_kwargs = {**kwargs.pop("policy_kwargs", {}), **AgentAttentionExtractor.policy_kwargs(env, features_dim=32)}
    model = algo("MlpPolicy", env, policy_kwargs=policy_kwargs, seed=0, device="cpu", **kwargs)
    model.learn(64)
    assert any(isinstance(module, AgentAttentionExtractor) for module in model.policy.modules())
    actions = JointPolicy(model, env).predict(ToyEnv().reset(seed=0)[0])
    assert sorted(actions) == ["a0", "a1", "a2"]


def test_policy_kwargs_accepts_a_vec_env():
    vec_env = make_sequential_vec_env(lambda: make("matrix-table1"), n_envs=2, seed=0)
    model = PPO(
        "MlpPolicy",
        vec_env,
        policy_kwargs=AgentAttentionExtractor.policy_kwargs(vec_env),
        n_steps=16,
        batch_size=32,
        device="cpu",
    )
    model.learn(32)


@pytest.mark.parametrize("algo", [PPO, DQN], ids=lambda a: a.__name__)
def test_save_load_keeps_parameters_and_actions(tmp_path, algo):
    env = SequentialEnv(make("matrix-multitask"))
    kwargs = SMALL[algo]
    model = algo(
        "MlpPolicy", env, policy_kwargs=AgentAttentionExtractor.policy_kwargs(env), seed=0, device="cpu", **kwargs
    )
    model.learn(64)
    model.save(tmp_path / "model.zip")
    loaded = algo.load(tmp_path / "model.zip", device="cpu")
    before, after = model.policy.state_dict(), loaded.policy.state_dict()
    assert before.keys() == after.keys() and all(th.equal(before[k], after[k]) for k in before)
    game = make("matrix-multitask")
    original, restored = JointPolicy(model, game), JointPolicy(loaded, game)
    for task in range(10):
        assert original.predict(game.observation_for(task)) == restored.predict(game.observation_for(task))


def test_clear_errors():
    env = SequentialEnv(ToyEnv())
    with pytest.raises(TypeError, match="needs the env's encoder"):
        AgentAttentionExtractor(env.observation_space)
    with pytest.raises(TypeError, match="not a SequentialEnv"):
        AgentAttentionExtractor.policy_kwargs(ToyEnv())
    hidden = SequentialEnv(ToyEnv(), share_actions=False)
    with pytest.raises(ValueError, match="share_actions=False"):
        AgentAttentionExtractor(hidden.observation_space, layout=hidden.encoder.observation_layout)
    anonymous = SequentialEnv(ToyEnv(), agent_id=False)
    with pytest.raises(ValueError, match="agent_id=False"):
        AgentAttentionExtractor(anonymous.observation_space, layout=anonymous.encoder.observation_layout)
    other = SequentialEnv(ToyEnv(n_agents=4))
    with pytest.raises(ValueError, match="not this SequentialEnv"):
        AgentAttentionExtractor(other.observation_space, layout=env.encoder.observation_layout)
    layout = env.encoder.observation_layout
    with pytest.raises(ValueError, match="features_dim"):
        AgentAttentionExtractor(env.observation_space, layout=layout, n_heads=4, latent_dim=8, features_dim=32)
    with pytest.raises(TypeError, match="layout must be"):  # the layout, not the encoder
        AgentAttentionExtractor(env.observation_space, layout=env.encoder)


# --- ActionConditionedExtractor -------------------------------------------------------------


def _conditioned_setup(mode="flat"):
    from seqmarl.torch_layers import ActionConditionedExtractor

    env = SequentialEnv(make("matrix-multitask"), observation_mode=mode)
    return env, ActionConditionedExtractor(env.observation_space, layout=env.encoder.observation_layout)


def test_action_conditioned_features_are_the_outer_product():
    env, extractor = _conditioned_setup()
    enc = env.encoder
    obs, _ = env.reset(seed=0)
    obs, *_ = env.step(3)  # player_1's turn, player_0 chose 3
    features = extractor(th.as_tensor(obs[None]))[0].numpy()
    context = 1 + enc.n_agents + enc.n_agents * enc.slot_dim
    assert features.shape == (enc.obs_dim + enc.own_obs_dim * context,) == (extractor.features_dim,)
    np.testing.assert_array_equal(features[: enc.obs_dim], obs)
    parts = enc.split(obs)
    ctx = np.concatenate([[1.0], parts["agent_id"], parts["slots"].ravel()])
    np.testing.assert_allclose(features[enc.obs_dim :], np.outer(parts["observation"], ctx).ravel())


def test_action_conditioned_features_without_the_agent_id():
    from seqmarl.torch_layers import ActionConditionedExtractor

    env = SequentialEnv(make("matrix-multitask"), agent_id=False)
    extractor = ActionConditionedExtractor(env.observation_space, layout=env.encoder.observation_layout)
    obs, _ = env.reset(seed=0)
    parts = env.encoder.split(obs)
    features = extractor(th.as_tensor(obs[None]))[0].numpy()
    ctx = np.concatenate([[1.0], parts["slots"].ravel()])
    np.testing.assert_allclose(features[env.encoder.obs_dim :], np.outer(parts["observation"], ctx).ravel())


def test_action_conditioned_dict_mode_equals_flat_mode():
    flat_env, flat = _conditioned_setup("flat")
    dict_env, as_dict = _conditioned_setup("dict")
    flat_obs, _ = flat_env.reset(seed=1)
    dict_obs, _ = dict_env.reset(seed=1)
    batch = {k: th.as_tensor(v[None]) for k, v in dict_obs.items()}
    th.testing.assert_close(as_dict(batch), flat(th.as_tensor(flat_obs[None])))


def test_action_conditioned_needs_the_encoder_and_trains():
    from seqmarl.torch_layers import ActionConditionedExtractor

    env = SequentialEnv(make("matrix-table1"))
    with pytest.raises(TypeError, match="needs the env's encoder"):
        ActionConditionedExtractor(env.observation_space)
    kwargs = dict(
        features_extractor_class=ActionConditionedExtractor,
        features_extractor_kwargs=dict(layout=env.encoder.observation_layout),
    )
    for algo in (PPO, DQN):
        model = algo("MlpPolicy", env, policy_kwargs=kwargs, device="cpu", seed=0)
        model.learn(64)
