"""Regularized T-PPO: main/MHA structure, the KL and L1 terms, training and save/load."""

import numpy as np
import pytest
import torch as th
from gymnasium import spaces

from seqmarl import JointPolicy, SequentialEnv, distill
from seqmarl.algos import RegularizedAttentionPolicy, RegularizedPPO
from seqmarl.envs import make
from tests.toy_envs import ToyEnv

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
    # PPO adds -ent_coef * mean(entropy): the folded entropy adds mean(0.5 KL + 0.25 |V_mha|).
    expected = -0.01 * entropy + 0.5 * kl + 0.25 * l1
    assert th.allclose(-0.01 * folded, expected, atol=1e-6)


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
    with pytest.raises(ValueError, match="ent_coef must be > 0"):
        RegularizedPPO("AttentionPolicy", SequentialEnv(ToyEnv()), ent_coef=0.0)
    with pytest.raises(TypeError, match="not a SequentialEnv"):
        RegularizedPPO("AttentionPolicy", ToyEnv())
