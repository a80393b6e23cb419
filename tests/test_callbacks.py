import itertools

import pytest
from stable_baselines3 import DQN, PPO

from seqmarl import make_sequential_vec_env
from seqmarl.envs import make
from seqmarl.zoo.callbacks import EntropyScheduleCallback, MatrixScoreCallback


def ppo(n_envs=2, game="matrix-table1"):
    env = make_sequential_vec_env(lambda: make(game), n_envs=n_envs, seed=0)
    return PPO("MlpPolicy", env, n_steps=16, batch_size=32, n_epochs=1, seed=0, device="cpu")


def test_entropy_is_annealed_linearly_then_held():
    model = ppo()
    seen = []

    class Spy(EntropyScheduleCallback):
        def _on_step(self):
            result = super()._on_step()
            seen.append((self.num_timesteps, self.model.ent_coef))
            return result

    model.learn(320, callback=Spy(start=0.2, end=0.02, end_fraction=0.5))
    for steps, coef in seen:
        expected = 0.2 + (0.02 - 0.2) * min(1.0, steps / 160)
        assert coef == pytest.approx(expected)
    assert model.ent_coef == pytest.approx(0.02)


def test_entropy_schedule_refuses_bad_arguments_and_models():
    with pytest.raises(ValueError, match="end_fraction"):
        EntropyScheduleCallback(0.1, end_fraction=0.0)
    with pytest.raises(ValueError, match=">= 0"):
        EntropyScheduleCallback(-0.1)
    model = DQN("MlpPolicy", make_sequential_vec_env(lambda: make("matrix-table1")), device="cpu")
    with pytest.raises(TypeError, match="no numeric ent_coef"):
        model.learn(10, callback=EntropyScheduleCallback(0.1))


def test_matrix_score_callback_records_exact_scores_in_real_steps():
    model = ppo(n_envs=2)
    scorer = MatrixScoreCallback(make("matrix-table1"), eval_freq=50)
    model.learn(384, callback=scorer)  # 12 rollouts of 2 x 16 sub-steps: 192 real steps of the 2-agent game
    steps = [s for s, _ in scorer.history]
    assert steps[0] == 0 and steps[-1] == 192
    # every evaluation but the one at the end of training is at least eval_freq after the previous one
    assert all(b - a >= 50 for a, b in itertools.pairwise(steps[:-1]))
    payoffs = set(make("matrix-table1").payoffs.ravel().tolist())
    assert all(score in payoffs for _, score in scorer.history)  # a greedy joint action's exact payoff
    assert scorer.optimum == 10.0
    assert scorer.score() == scorer.history[-1][1]


def test_matrix_score_callback_can_stop_at_the_optimum():
    model = ppo(n_envs=2, game="matrix-table3")
    scorer = MatrixScoreCallback(make("matrix-table3"), eval_freq=10, stop_at_optimum=True)
    model.learn(20_000, callback=scorer)
    assert scorer.first_optimal_step is not None
    assert model.num_timesteps < 20_000
    with pytest.raises(ValueError, match="eval_freq"):
        MatrixScoreCallback(make("matrix-table3"), eval_freq=0)


def test_final_score_is_taken_after_the_last_update():
    """PPO updates after its last rollout step: the recorded final score must be the final model's."""
    model = ppo(n_envs=2)
    scorer = MatrixScoreCallback(make("matrix-table1"), eval_freq=16)  # evaluates at the last step too
    model.learn(64, callback=scorer)
    assert scorer.history[-1] == (32, scorer.score())
    assert [s for s, _ in scorer.history].count(32) == 1


def test_team_eval_callback_writes_sb3_style_evaluations_and_the_best_model(tmp_path):
    import numpy as np

    from seqmarl.evaluation import evaluate_joint
    from seqmarl.zoo.callbacks import TeamEvalCallback, matrix_score

    model = ppo(game="matrix-climbing")
    callback = TeamEvalCallback(lambda: make("matrix-climbing"), eval_freq=32, n_eval_episodes=3, seed=5,
                                log_path=tmp_path, best_model_save_path=tmp_path)  # fmt: skip
    model.learn(256, callback=callback)
    saved = np.load(tmp_path / "evaluations.npz")
    assert list(saved["real_steps"]) == [0, 32, 64, 96, 128]  # 2 envs x 16 steps = 16 real steps per rollout
    assert saved["timesteps"][-1] == model.num_timesteps == 256
    assert saved["results"].shape == saved["ep_lengths"].shape == (5, 3)
    # the last entry is the final model, scored exactly as evaluate_joint / matrix_score do
    returns, _ = evaluate_joint(model, make("matrix-climbing"), n_eval_episodes=3, seed=5, return_episode_rewards=True)
    assert list(saved["results"][-1]) == returns
    assert saved["matrix_scores"][-1] == matrix_score(model, make("matrix-climbing"))
    assert callback.best_score == max(saved["matrix_scores"])
    best = PPO.load(tmp_path / "best_model.zip")
    assert matrix_score(best, make("matrix-climbing")) == callback.best_score


def test_eval_schedule_is_due_every_eval_freq_real_steps_from_the_start():
    from seqmarl.zoo.callbacks import EvalSchedule

    schedule = EvalSchedule(eval_freq=10)
    schedule.start(5)
    assert [steps for steps in range(5, 40) if schedule.due(steps)] == [5, 15, 25, 35]
    never = EvalSchedule(eval_freq=0)
    never.start(0)
    assert not any(never.due(steps) for steps in range(100))
