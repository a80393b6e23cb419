"""Evaluation in the original env: exact scores through the ExactlyScorable protocol, team returns."""

import pytest
from stable_baselines3 import PPO

from seqmarl import JointPolicy, SequentialEnv, evaluate_joint
from seqmarl.envs import make
from seqmarl.evaluation import ExactlyScorable, exact_score
from tests.toy_envs import ToyEnv


class FirstActionScore(ToyEnv):
    """Not a matrix game: scores a joint policy as the number of agents that choose action 0 at reset."""

    def exact_score(self, act_fn):
        observations, _ = self.reset(seed=0)
        return float(sum(int(action) == 0 for action in act_fn(observations).values()))

    def exact_optimum(self):
        return float(len(self.possible_agents))


def test_any_env_with_the_two_methods_is_scored_exactly():
    assert isinstance(make("matrix-climbing"), ExactlyScorable)
    assert not isinstance(ToyEnv(), ExactlyScorable)
    env = SequentialEnv(FirstActionScore())
    policy = JointPolicy(PPO("MlpPolicy", env, seed=0, device="cpu"), env)
    observations, _ = FirstActionScore().reset(seed=0)
    expected = sum(int(a) == 0 for a in policy.predict(observations).values())
    assert exact_score(policy, FirstActionScore()) == expected
    assert exact_score(policy, ToyEnv()) is None


def test_a_matrix_games_exact_score_is_its_summed_task_returns():
    game = make("matrix-multitask")
    env = SequentialEnv(game)
    policy = JointPolicy(PPO("MlpPolicy", env, seed=0, device="cpu"), env)
    per_task = game.score_deterministic(lambda obs: policy.predict(obs, deterministic=True))
    assert exact_score(policy, game) == pytest.approx(per_task.sum())
    assert game.exact_optimum() == pytest.approx(game.optimal_task_values().sum()) == 100.0


def test_evaluate_joint_takes_the_options_once():
    env = SequentialEnv(ToyEnv(), order="random")
    model = PPO("MlpPolicy", env, seed=0, device="cpu")
    policy = JointPolicy(model, env)
    assert evaluate_joint(policy, ToyEnv(episode_length=4), n_eval_episodes=2, seed=0) == (10.0, 0.0)
    assert evaluate_joint(model, ToyEnv(episode_length=4), n_eval_episodes=2, seed=0, order="random") == (10.0, 0.0)
    with pytest.raises(ValueError, match="A JointPolicy knows its options"):
        evaluate_joint(policy, ToyEnv(), order="random")
