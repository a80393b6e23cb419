"""The optuna search: storages, pruning, divergence, reports (in-process; the CLI path is in test_cli)."""

import math

import optuna
import pytest
import yaml
from optuna.storages import JournalStorage, RDBStorage
from optuna.trial import TrialState

from seqmarl.algos.individual_credit import IndividualCreditRolloutBuffer
from seqmarl.zoo.experiment import Experiment, UsageError
from seqmarl.zoo.optimize import SearchSettings, TrialEvalCallback, optimize, resolve_storage
from tests.helpers import RecordBufferCallback


def settings(tmp_path, **kwargs):
    base = dict(
        algo="ppo",
        env_id="matrix-climbing",
        log_folder=tmp_path,
        n_trials=2,
        n_timesteps=256,
        n_evaluations=2,
        eval_episodes=1,
        sampler="random",
        pruner="none",
        verbose=0,
    )
    return SearchSettings(**{**base, **kwargs})


def test_storage_kinds(tmp_path):
    default = resolve_storage(None, tmp_path / "study")
    assert isinstance(default, RDBStorage) and (tmp_path / "study" / "study.db").is_file()
    assert isinstance(resolve_storage(str(tmp_path / "j" / "study.log"), tmp_path), JournalStorage)
    assert isinstance(resolve_storage(f"sqlite:///{tmp_path / 'other.db'}", tmp_path), RDBStorage)
    with pytest.raises(UsageError, match="neither a journal file"):
        resolve_storage("study.sqlite", tmp_path)
    with pytest.raises(UsageError, match=r"Cannot open the optuna storage postgresql://u:\*\*\*@127.0.0.1:9/x"):
        resolve_storage("postgresql://u:secret@127.0.0.1:9/x", tmp_path)  # the password is not printed


def test_bad_settings_are_refused(tmp_path):
    with pytest.raises(UsageError, match="n-trials"):
        settings(tmp_path, n_trials=0)
    with pytest.raises(UsageError, match="No search space"):
        settings(tmp_path, algo="sac")
    with pytest.raises(UsageError, match="Unknown --sampler"):
        optimize(settings(tmp_path, sampler="grid"))


def test_study_runs_resumes_and_reports(tmp_path):
    study = optimize(settings(tmp_path))
    assert [t.state for t in study.trials] == [TrialState.COMPLETE] * 2
    for trial in study.trials:
        assert -30.0 <= trial.value <= 11.0  # exact greedy score of the climbing game
        assert trial.user_attrs["hyperparams"]["n_steps"] == trial.params["n_steps"]
    again = optimize(settings(tmp_path))  # same name, same default storage: joins the study
    assert len(again.trials) == 4
    best = yaml.safe_load((settings(tmp_path).study_dir / "best_hyperparams.yml").read_text())
    assert best["matrix-climbing"]["n_steps"] == again.best_trial.params["n_steps"]
    capped = optimize(settings(tmp_path, max_total_trials=5, n_trials=10))
    assert len(capped.trials) == 5


def test_trials_sample_over_entries_written_per_real_step(tmp_path):
    # the trials' gae_lambda replaces the entry's marl_gae_lambda (it used to prune every trial as a
    # conflict), and the best entry is one that -conf loads
    conf = tmp_path / "ppo.yml"
    conf.write_text("matrix-climbing: {n_envs: 2, marl_gamma: 0.99, marl_gae_lambda: 0.95}\n")
    study = optimize(settings(tmp_path, config_dir=conf))
    assert [t.state for t in study.trials] == [TrialState.COMPLETE] * 2
    best_file = settings(tmp_path).study_dir / "best_hyperparams.yml"
    config = Experiment.resolve("ppo", "matrix-climbing", config_dir=best_file).config
    assert config.model_kwargs["gae_lambda"] == study.best_trial.params["gae_lambda"]
    assert config.model_kwargs["gamma"] == pytest.approx(0.99**0.5)


def test_diverging_trials_are_pruned_not_crashes(tmp_path):
    poison = {"callbacks": [{"tests.helpers.PoisonWeightsCallback": {"after": 64}}]}
    study = optimize(settings(tmp_path, overrides=poison, n_trials=1))
    (trial,) = study.trials
    assert trial.state == TrialState.PRUNED
    assert trial.user_attrs["pruned_because"].startswith("diverged")


def test_trial_callback_prunes_and_stops_training():
    class AlwaysPrune(optuna.pruners.BasePruner):
        def prune(self, study, trial):
            return True

    study = optuna.create_study(direction="maximize", pruner=AlwaysPrune())
    trial = study.ask()
    from seqmarl.envs import make

    callback = TrialEvalCallback(lambda: make("matrix-climbing"), eval_freq=10, n_eval_episodes=1, trial=trial)
    callback.scores.append(3.0)
    assert callback._continue_training() is False and callback.is_pruned
    assert study.trials[0].intermediate_values == {0: 3.0}
    callback.scores.append(math.nan)
    assert callback._continue_training() is False and callback.diverged


def test_a_search_keeps_the_entrys_buffer_and_its_callbacks(tmp_path):
    # an entry with individual credit: PPO's space searches the critic only over SB3's own or the
    # expectile buffer, so every trial trains the entry's buffer, with the callback it requires
    # (without it the buffer raises and the trial crashes), and the best entry keeps the buffer
    conf = tmp_path / "ppo.yml"
    conf.write_text(
        "matrix-climbing: {n_envs: 2, marl_gamma: 0.99, rollout_buffer_class: "
        "seqmarl.algos.individual_credit.IndividualCreditRolloutBuffer}\n"
    )
    RecordBufferCallback.seen.clear()
    record = {"callbacks": [{"tests.helpers.RecordBufferCallback": {}}]}
    study = optimize(settings(tmp_path, config_dir=conf, overrides=record))
    assert [t.state for t in study.trials] == [TrialState.COMPLETE] * 2
    assert len(RecordBufferCallback.seen) == 2  # the maskable variant: matrix games have Discrete actions
    assert all(issubclass(buffer, IndividualCreditRolloutBuffer) for buffer in RecordBufferCallback.seen)
    assert all("critic_tau" not in t.params for t in study.trials)
    best = yaml.safe_load((settings(tmp_path).study_dir / "best_hyperparams.yml").read_text())["matrix-climbing"]
    assert best["rollout_buffer_class"] == "seqmarl.algos.individual_credit.IndividualCreditRolloutBuffer"
    assert "rollout_buffer_kwargs" not in best
