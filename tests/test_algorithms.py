"""Unmodified SB3 / sb3-contrib algorithms train on SequentialEnv (T-PPO, T-DQN, ...)."""

import numpy as np
import pytest
from gymnasium import spaces
from sb3_contrib import QRDQN, MaskablePPO
from stable_baselines3 import A2C, DQN, PPO

from seqmarl import JointPolicy, SequentialEnv, make_sequential_vec_env, transformed_gamma
from seqmarl.envs import make
from tests.toy_envs import ToyEnv

SMALL = {
    PPO: dict(n_steps=32, batch_size=32, n_epochs=2),
    A2C: dict(n_steps=8),
    DQN: dict(learning_starts=20, buffer_size=500, train_freq=4),
    QRDQN: dict(learning_starts=20, buffer_size=500, train_freq=4, policy_kwargs=dict(n_quantiles=5)),
    MaskablePPO: dict(n_steps=32, batch_size=32, n_epochs=2),
}


@pytest.mark.parametrize("algo", list(SMALL), ids=lambda a: a.__name__)
def test_algorithms_run_unmodified(algo):
    env = SequentialEnv(
        ToyEnv(action_spaces={"a0": spaces.Discrete(2), "a1": spaces.Discrete(3), "a2": spaces.Discrete(3)})
    )
    model = algo("MlpPolicy", env, gamma=transformed_gamma(0.99, env.n_agents), seed=0, device="cpu", **SMALL[algo])
    model.learn(200)
    assert model.num_timesteps >= 200
    actions = JointPolicy(model, env).predict(ToyEnv().reset(seed=0)[0])
    assert sorted(actions) == ["a0", "a1", "a2"]


@pytest.mark.parametrize("algo", [PPO, A2C], ids=lambda a: a.__name__)
def test_box_actions_train(algo):
    box = {f"a{i}": spaces.Box(-2, 2, (i + 1,), np.float32) for i in range(3)}
    env = SequentialEnv(ToyEnv(action_spaces=box))
    model = algo("MlpPolicy", env, seed=0, device="cpu", **SMALL[algo])
    model.learn(100)
    actions = JointPolicy(model, env).predict(ToyEnv(action_spaces=box).reset(seed=0)[0])
    assert [a.shape for a in actions.values()] == [(1,), (2,), (3,)]


def test_maskable_ppo_never_picks_invalid_actions():
    def mask_fn(agent, t):
        return [0, 1, 1] if agent == "a1" else [1, 1, 1]

    env = make_sequential_vec_env(lambda: ToyEnv(mask_fn=mask_fn, episode_length=3), n_envs=2, seed=0)
    model = MaskablePPO("MlpPolicy", env, seed=0, device="cpu", **SMALL[MaskablePPO])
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
    env = make_sequential_vec_env(
        lambda: make("matrix-table1"), n_envs=8, seed=0, wrapper_kwargs={"share_actions": False}
    )
    model = PPO("MlpPolicy", env, n_steps=32, batch_size=64, learning_rate=1e-3, seed=0, device="cpu")
    model.learn(2 * 2500)
    game = make("matrix-table1")
    policy = JointPolicy(model, game, share_actions=False)
    score = float(game.score_deterministic(lambda obs: policy.predict(obs)).sum())
    print(f"shared-policy baseline on Table 1 (seed 0): {score}")
    assert score in {10.0, 5.0, 1.0, 0.0, -20.0}  # some joint action's payoff
