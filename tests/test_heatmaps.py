"""Matrix-game heatmaps (:mod:`seqmarl.zoo.heatmaps`): payoffs next to the learned joint policy."""

from __future__ import annotations

import numpy as np
import pytest

matplotlib = pytest.importorskip("matplotlib")

from stable_baselines3 import PPO  # noqa: E402

import seqmarl  # noqa: E402
from seqmarl.envs import make  # noqa: E402
from seqmarl.zoo.heatmaps import (  # noqa: E402
    matrix_game_joint_probabilities,
    plot_matrix_game_policy,
    plot_matrix_policy,
)
from tests.helpers import is_png  # noqa: E402


def tiny_ppo(env_id: str) -> PPO:
    vec_env = seqmarl.make_sequential_vec_env(lambda: make(env_id), n_envs=1, seed=0)
    return PPO("MlpPolicy", vec_env, n_steps=16, batch_size=16, seed=0)


def test_matrix_game_policy_of_an_untrained_model(tmp_path):
    game = make("matrix-climbing")
    model = tiny_ppo("matrix-climbing")
    probs = matrix_game_joint_probabilities(model, game)
    assert probs.shape == (1, 3, 3)
    np.testing.assert_allclose(probs.sum(axis=(1, 2)), 1.0, atol=1e-6)
    assert np.all(probs > 0)  # an untrained stochastic policy gives every joint action some mass
    # Same numbers as JointPolicy on the PettingZoo observations of a reset.
    observations, infos = game.reset(seed=0)
    np.testing.assert_allclose(
        probs[0], seqmarl.JointPolicy(model, game).joint_action_probabilities(observations, infos=infos)
    )
    out = plot_matrix_game_policy(model, game, tmp_path / "climbing.png")
    assert is_png(out)


def test_multitask_game_rows_per_task(tmp_path):
    game = make("matrix-multitask")
    model = tiny_ppo("matrix-multitask")
    policy = seqmarl.JointPolicy(model, game)
    probs = matrix_game_joint_probabilities(policy, game)
    assert probs.shape == (10, 5, 5)
    np.testing.assert_allclose(probs.sum(axis=(1, 2)), 1.0, atol=1e-6)
    np.testing.assert_allclose(matrix_game_joint_probabilities(policy, game, task=[3, 7]), probs[[3, 7]])
    assert is_png(plot_matrix_game_policy(policy, game, tmp_path / "two.png", task=[3, 7]))
    with pytest.raises(ValueError, match=r"task must be an integer in \[0, 10\)"):
        matrix_game_joint_probabilities(policy, game, task=10)
    with pytest.raises(ValueError, match="A JointPolicy knows its options"):
        matrix_game_joint_probabilities(policy, game, options={"order": "random"})


def test_more_than_two_players_are_refused(tmp_path):
    game = make("matrix-risky3")
    with pytest.raises(ValueError, match=r"draws 2-player games; .* has 3 players"):
        plot_matrix_game_policy(tiny_ppo("matrix-risky3"), game, tmp_path / "risky.png")
    assert not (tmp_path / "risky.png").exists()


def test_plot_matrix_policy_by_hand(tmp_path):
    payoff = np.array([[10.0, -20.0], [-20.0, 5.0]])
    probs = np.array([[0.7, 0.1], [0.1, 0.1]])
    out = plot_matrix_policy(payoff, probs, tmp_path / "hand.png", titles=("Table 1", "T-PPO"))
    assert is_png(out)
    with pytest.raises(ValueError, match="sum to 1 per task"):
        plot_matrix_policy(payoff, probs * 2, tmp_path / "bad.png")
    with pytest.raises(ValueError, match="must match"):
        plot_matrix_policy(payoff, probs[:1], tmp_path / "bad.png")
    with pytest.raises(ValueError, match="draws 2-player games"):
        plot_matrix_policy(np.zeros((1, 2, 2, 2)), np.full((1, 2, 2, 2), 1 / 8), tmp_path / "bad.png")
