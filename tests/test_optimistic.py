"""The optimistic (expectile) critic targets of seqmarl.algos.optimistic."""

import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3 import PPO
from stable_baselines3.common.buffers import RolloutBuffer

from seqmarl import make_sequential_vec_env
from seqmarl.algos.optimistic import ExpectileRolloutBuffer
from seqmarl.envs import make


def filled(buffer_class, **kwargs):
    rng = np.random.default_rng(0)
    buffer = buffer_class(8, spaces.Box(-1, 1, (2,)), spaces.Discrete(3), gamma=0.9, gae_lambda=0.5, n_envs=2, **kwargs)
    for _ in range(8):
        buffer.add(
            rng.normal(size=(2, 2)).astype(np.float32),
            rng.integers(0, 3, (2, 1)),
            rng.normal(size=2).astype(np.float32),
            np.array([False, rng.random() < 0.3]),
            th.as_tensor(rng.normal(size=(2, 1)).astype(np.float32)),
            th.zeros(2),
        )
    buffer.compute_returns_and_advantage(
        th.as_tensor(rng.normal(size=(2, 1)).astype(np.float32)), np.array([False, True])
    )
    return buffer


def test_tau_one_half_is_plain_ppo():
    plain, half = filled(RolloutBuffer), filled(ExpectileRolloutBuffer, tau=0.5)
    np.testing.assert_allclose(half.advantages, plain.advantages)
    np.testing.assert_allclose(half.returns, plain.returns, rtol=1e-6)


def test_targets_are_expectile_weighted():
    plain, optimistic = filled(RolloutBuffer), filled(ExpectileRolloutBuffer, tau=0.9)
    np.testing.assert_allclose(optimistic.advantages, plain.advantages)
    moved = optimistic.returns - optimistic.values
    positive = plain.advantages > 0
    np.testing.assert_allclose(moved[positive], 1.8 * plain.advantages[positive], rtol=1e-5)
    np.testing.assert_allclose(moved[~positive], 0.2 * plain.advantages[~positive], rtol=1e-5)


def test_optimistic_critic_values_the_best_continuation():
    """One state, one-step episodes, returns {10 w.p. 0.2, -10 w.p. 0.8}: regressing on the buffer's
    targets rollout after rollout (as PPO's critic does) converges to the 0.97-expectile (~7.8), not
    to the mean (-6)."""
    rng = np.random.default_rng(1)
    value = 0.0
    for _ in range(200):
        buffer = ExpectileRolloutBuffer(256, spaces.Box(0, 1, (1,)), spaces.Discrete(2), n_envs=1, tau=0.97)
        for _ in range(256):
            reward = 10.0 if rng.random() < 0.2 else -10.0
            buffer.add(
                np.zeros((1, 1)),
                np.zeros((1, 1)),
                np.array([reward]),
                np.array([True]),
                th.tensor([value]),
                th.zeros(1),
            )
        buffer.compute_returns_and_advantage(th.tensor([value]), np.array([True]))
        value += 0.2 * (float(buffer.returns.mean()) - value)
    assert value == pytest.approx(7.8, abs=0.5)


def test_ppo_trains_with_it_and_tau_is_checked():
    env = make_sequential_vec_env(lambda: make("matrix-table1"), n_envs=2, seed=0)
    model = PPO(
        "MlpPolicy",
        env,
        n_steps=16,
        batch_size=32,
        gae_lambda=0.0,
        seed=0,
        device="cpu",
        rollout_buffer_class=ExpectileRolloutBuffer,
        rollout_buffer_kwargs={"tau": 0.97},
    )
    model.learn(64)
    assert isinstance(model.rollout_buffer, ExpectileRolloutBuffer) and model.rollout_buffer.tau == 0.97
    with pytest.raises(ValueError, match="tau must be in"):
        ExpectileRolloutBuffer(4, spaces.Box(-1, 1, (1,)), spaces.Discrete(2), tau=1.0)


@pytest.mark.parametrize(
    "algo, mode, actions",
    [
        ("ppo_mask", "flat", "discrete"),
        ("ppo_mask", "dict", "discrete"),
        ("ppo", "dict", "discrete"),
        ("ppo", "dict", "box"),
        ("a2c", "flat", "box"),
    ],
)
def test_the_expectile_critic_works_with_masks_dict_observations_and_box_actions(algo, mode, actions):
    from sb3_contrib import MaskablePPO
    from stable_baselines3 import A2C, PPO

    from seqmarl import SequentialEnv
    from tests.helpers import TOYS

    cls = {"ppo_mask": MaskablePPO, "ppo": PPO, "a2c": A2C}[algo]
    env = SequentialEnv(TOYS["box" if actions == "box" else "masks_in_infos"](), observation_mode=mode)
    policy = "MultiInputPolicy" if mode == "dict" else "MlpPolicy"
    kwargs = {"n_steps": 16} if algo == "a2c" else {"n_steps": 16, "batch_size": 16, "n_epochs": 1}
    model = cls(
        policy,
        env,
        rollout_buffer_class=ExpectileRolloutBuffer,
        rollout_buffer_kwargs={"tau": 0.9},
        seed=0,
        device="cpu",
        **kwargs,
    )
    model.learn(32)
    buffer = model.rollout_buffer
    assert isinstance(buffer, ExpectileRolloutBuffer) and buffer.tau == 0.9
    # the optimistic targets: returns = values + w * advantages, w = 2 tau above the value, 2 (1 - tau) below
    weights = np.where(buffer.advantages > 0, 1.8, 0.2).astype(np.float32)
    np.testing.assert_allclose(buffer.returns, buffer.values + weights * buffer.advantages, rtol=1e-5)
