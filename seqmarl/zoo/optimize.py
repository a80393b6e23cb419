"""Optuna hyperparameter search for sequential learners, from one laptop to many machines.

.. code-block:: bash

    seqmarl train --algo ppo --env matrix-climbing -optimize --n-trials 20 --sampler tpe --pruner median
    # many workers, many machines: the same command with one shared storage joins the study
    seqmarl train --algo ppo --env matrix-climbing -optimize --storage postgresql://user:pw@host/db

Every trial is a :func:`~seqmarl.zoo.experiment.run_training` run with the trial's settings
(:mod:`seqmarl.zoo.samplers`) over the YAML entry. An evaluation callback reports the score
(exact greedy score on matrix games, else the mean team return in the original env) ``n_evaluations``
times; the pruner stops unpromising trials, and trials that diverge (NaN) are pruned, not crashes.

Storage: ``None`` → an SQLite file under the log folder (no server); a path ending in ``.log``
→ optuna's ``JournalStorage`` file backend; any RDB URL (``postgresql://``, ``mysql://``,
``sqlite://``) → optuna's ``RDBStorage``. RDB workers send heartbeats: a trial whose worker died
is marked ``FAIL`` by the next worker and its settings are tried again, so a study survives a
killed worker. Results go to ``<log_folder>/<algo>/<env>_optuna/<study>/``: ``trials.csv``,
``best_hyperparams.yml`` (a file ``seqmarl train -conf`` accepts), and optuna's history and
importance plots.
"""

from __future__ import annotations

import csv
import inspect
import math
import os
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import optuna
import yaml
from optuna.exceptions import ExperimentalWarning
from optuna.storages import BaseStorage, JournalStorage, RDBStorage
from optuna.storages.journal import JournalFileBackend
from optuna.study import MaxTrialsCallback
from optuna.trial import TrialState

from seqmarl.zoo.callbacks import TeamEvalCallback
from seqmarl.zoo.experiment import Experiment, TrainingFlags, UsageError, make_env, run_training
from seqmarl.zoo.hyperparams import load_entry_or_default, with_overrides
from seqmarl.zoo.run_folder import safe_env_name
from seqmarl.zoo.samplers import HYPERPARAMS_SAMPLER

SAMPLERS = ("tpe", "random")
PRUNERS = ("median", "halving", "none")
FINISHED = (TrialState.COMPLETE, TrialState.PRUNED)


class TrialEvalCallback(TeamEvalCallback):
    """:class:`TeamEvalCallback` that reports each score to an optuna trial and stops pruned trials.

    :param trial: the optuna trial.
    :param args: see :class:`TeamEvalCallback`.
    """

    def __init__(self, *args: Any, trial: optuna.Trial, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.trial = trial
        self.is_pruned = False
        self.diverged = False

    def _continue_training(self) -> bool:
        if not math.isfinite(self.last_score):
            self.diverged = True
            return False
        self.trial.report(self.last_score, step=len(self.scores) - 1)
        if self.trial.should_prune():
            self.is_pruned = True
            return False
        return True


def resolve_storage(storage: str | None, study_dir: Path, heartbeat_interval: int = 20) -> BaseStorage:
    """The optuna storage of a ``--storage`` value (see the module docstring).

    :param storage: ``None``, a ``*.log`` journal file path, or an RDB URL.
    :param study_dir: where the default SQLite file ``study.db`` goes.
    :param heartbeat_interval: seconds between an RDB worker's heartbeats; a trial without one for
        twice as long is considered dead.
    :raises UsageError: an unreachable server, a missing database driver, or a bad value.
    """
    if storage is None:
        study_dir.mkdir(parents=True, exist_ok=True)
        storage = f"sqlite:///{(study_dir / 'study.db').resolve()}"
    if storage.endswith(".log") and "://" not in storage:
        Path(storage).resolve().parent.mkdir(parents=True, exist_ok=True)
        return JournalStorage(JournalFileBackend(storage))
    if "://" not in storage:
        raise UsageError(
            f"--storage {storage!r} is neither a journal file (*.log) nor a database URL: use e.g. "
            "study.log, sqlite:///study.db or postgresql://user:password@host:5432/db."
        )
    try:
        return _open_rdb(storage, heartbeat_interval)
    except ImportError as exc:  # optuna's message for a missing driver; the module is in __cause__
        missing = getattr(exc.__cause__, "name", None) or "a database driver"
        raise UsageError(
            f"The database driver for {storage.split('://')[0]!r} is missing ({missing}): "
            'pip install "seqmarl[optuna]" (PostgreSQL: psycopg) or the driver of your database.'
        ) from exc
    except Exception as exc:  # sqlalchemy's errors: unreachable host, bad credentials, missing database
        reason = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise UsageError(
            f"Cannot open the optuna storage {_redact(storage)}: {reason}. Check that the server runs and the "
            "URL (user, password, host, port, database) is right, or omit --storage for a local SQLite file."
        ) from exc


def _open_rdb(url: str, heartbeat_interval: int, attempts: int = 5) -> RDBStorage:
    """``RDBStorage``, retried when workers that start together race to create optuna's tables."""
    for attempt in range(attempts):
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", ExperimentalWarning)  # heartbeats are "experimental" in optuna
                return RDBStorage(url, **_heartbeat_kwargs(heartbeat_interval))
        except Exception as exc:
            text = str(exc)
            racing = "IntegrityError" in type(exc).__name__ or "duplicate key" in text or "already exists" in text
            if not racing or attempt == attempts - 1:
                raise
            time.sleep(0.5 * (attempt + 1))
    raise AssertionError("unreachable")


def _heartbeat_kwargs(interval: int) -> dict[str, Any]:
    """Heartbeats, and a retry of a dead worker's trial, in the spelling of the installed optuna."""
    kwargs: dict[str, Any] = {"heartbeat_interval": interval, "grace_period": 2 * interval}
    if "heartbeat_stale_trial_callback" in inspect.signature(RDBStorage.__init__).parameters:  # optuna >= 4.9
        kwargs["heartbeat_stale_trial_callback"] = optuna.storages.RetryHeartbeatStaleTrialCallback(max_retry=1)
    else:
        kwargs["failed_trial_callback"] = optuna.storages.RetryFailedTrialCallback(max_retry=1)
    return kwargs


def _redact(url: str) -> str:
    scheme, sep, rest = url.partition("://")
    credentials, at, host = rest.rpartition("@")
    if not at or ":" not in credentials:
        return url
    return f"{scheme}{sep}{credentials.split(':')[0]}:***@{host}"


def create_sampler(name: str, seed: int | None, n_startup_trials: int) -> optuna.samplers.BaseSampler:
    """``"tpe"`` (multivariate TPE after ``n_startup_trials`` random ones) or ``"random"``."""
    if name == "tpe":
        return optuna.samplers.TPESampler(n_startup_trials=n_startup_trials, seed=seed, multivariate=True)
    if name == "random":
        return optuna.samplers.RandomSampler(seed=seed)
    raise UsageError(f"Unknown --sampler {name!r}; choose one of {list(SAMPLERS)}.")


def create_pruner(name: str, n_evaluations: int, n_startup_trials: int) -> optuna.pruners.BasePruner:
    """``"median"`` (after ``n_startup_trials`` trials and a third of the evaluations), ``"halving"`` or ``"none"``."""
    if name == "median":
        return optuna.pruners.MedianPruner(n_startup_trials=n_startup_trials, n_warmup_steps=n_evaluations // 3)
    if name == "halving":
        return optuna.pruners.SuccessiveHalvingPruner(min_resource=1, reduction_factor=4, min_early_stopping_rate=0)
    if name == "none":
        return optuna.pruners.NopPruner()
    raise UsageError(f"Unknown --pruner {name!r}; choose one of {list(PRUNERS)}.")


@dataclass
class SearchSettings:
    """One optuna search (the ``-optimize`` flags of ``seqmarl train``).

    :param algo: algorithm key.
    :param env_id: env id.
    :param log_folder: root of the log layout.
    :param n_trials: trials this worker runs (before ``max_total_trials`` stops it).
    :param n_jobs: trials run at once in this process (threads).
    :param sampler: ``"tpe"`` or ``"random"``.
    :param pruner: ``"median"``, ``"halving"`` or ``"none"``.
    :param n_evaluations: evaluations (pruning points) per trial.
    :param study_name: the study; workers with the same name and storage share it.
    :param storage: see :func:`resolve_storage`.
    :param max_total_trials: stop once the study has this many finished trials (all workers together).
    :param n_timesteps: SB3 timesteps per trial (``None``: the config's).
    :param seed: training seed of every trial, and the sampler's seed.
    :param n_startup_trials: random trials before TPE and before the median pruner acts.
    :param eval_episodes: episodes per evaluation.
    :param eval_deterministic: score trials on greedy episodes (``False``: sampled actions).
    :param overrides: ``-params`` overrides applied under the sampled settings.
    :param env_kwargs: ``--env-kwargs``.
    :param config_dir: ``-conf``.
    :param device: torch device.
    :param verbose: print each trial's result.
    """

    algo: str
    env_id: str
    log_folder: str | Path = "logs"
    n_trials: int = 10
    n_jobs: int = 1
    sampler: str = "tpe"
    pruner: str = "median"
    n_evaluations: int = 4
    study_name: str | None = None
    storage: str | None = None
    max_total_trials: int | None = None
    n_timesteps: int | None = None
    seed: int = 0
    n_startup_trials: int = 5
    eval_episodes: int = 10
    eval_deterministic: bool = True
    overrides: dict[str, Any] = field(default_factory=dict)
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    config_dir: str | Path | None = None
    device: str = "cpu"
    verbose: int = 1
    heartbeat_interval: int = 20

    def __post_init__(self) -> None:
        if self.algo not in HYPERPARAMS_SAMPLER:
            raise UsageError(f"No search space for {self.algo!r}; choose one of {sorted(HYPERPARAMS_SAMPLER)}.")
        for name in ("n_trials", "n_jobs", "n_evaluations"):
            if getattr(self, name) < 1:
                raise UsageError(f"--{name.replace('_', '-')} must be at least 1, got {getattr(self, name)}.")
        if self.max_total_trials is not None and self.max_total_trials < 1:
            raise UsageError(f"--max-total-trials must be at least 1, got {self.max_total_trials}.")
        if self.study_name is None:
            self.study_name = f"{self.algo}-{safe_env_name(self.env_id)}"

    @property
    def study_dir(self) -> Path:
        """``<log_folder>/<algo>/<env>_optuna/<study_name>/``: the default storage and the reports."""
        assert self.study_name is not None
        return Path(self.log_folder) / self.algo / f"{safe_env_name(self.env_id)}_optuna" / self.study_name


def objective_fn(settings: SearchSettings) -> Any:
    """The optuna objective: train with the trial's settings, return the last evaluation's score."""
    experiment = Experiment.resolve(
        settings.algo, settings.env_id, settings.overrides, settings.env_kwargs, settings.config_dir
    )
    config = experiment.config
    n_agents = experiment.n_learners()  # the agents that take turns: n_timesteps counts their sub-steps
    n_timesteps = settings.n_timesteps or config.n_timesteps
    eval_freq = max(1, n_timesteps // n_agents // settings.n_evaluations)
    sampler = HYPERPARAMS_SAMPLER[settings.algo]
    entry_buffer = config.model_kwargs.get("rollout_buffer_class")  # a trial keeps it unless the space chooses one
    probe = make_env(experiment.env_id, experiment.env_kwargs)
    n_actions = int(getattr(probe.action_space(probe.possible_agents[0]), "n", 0))
    probe.close()

    def objective(trial: optuna.Trial) -> float:
        sampled = sampler(
            trial,
            n_actions,
            config.n_envs,
            {"n_agents": n_agents, "n_timesteps": n_timesteps, "rollout_buffer_class": entry_buffer},
        )
        hyperparams = {**settings.overrides, **sampled}
        if "callbacks" in settings.overrides and "callbacks" in sampled:  # -params callbacks run too
            hyperparams["callbacks"] = [*settings.overrides["callbacks"], *sampled["callbacks"]]
        trial.set_user_attr("hyperparams", hyperparams)
        try:
            trial_experiment = Experiment.resolve(
                settings.algo, settings.env_id, hyperparams, settings.env_kwargs, settings.config_dir
            )
            flags = TrainingFlags(
                seed=settings.seed,
                n_timesteps=n_timesteps,
                eval_freq=eval_freq,
                eval_episodes=settings.eval_episodes,
                eval_deterministic=settings.eval_deterministic,
                device=settings.device,
            )
            result = run_training(
                trial_experiment,
                None,
                flags,
                eval_callback_cls=TrialEvalCallback,
                eval_callback_kwargs={"trial": trial},
            )
        except UsageError as exc:
            # A sampled combination the algorithm refuses: not a result, not a crash of the study.
            trial.set_user_attr("pruned_because", str(exc))
            raise optuna.TrialPruned(str(exc)) from exc
        except (ValueError, RuntimeError, AssertionError, FloatingPointError) as exc:
            if "nan" in str(exc).lower() or "inf" in str(exc).lower():
                trial.set_user_attr("pruned_because", f"diverged: {exc}")
                raise optuna.TrialPruned(f"diverged: {exc}") from exc
            raise
        evaluation = result.evaluation
        assert isinstance(evaluation, TrialEvalCallback)
        if evaluation.diverged or not math.isfinite(evaluation.last_score):
            trial.set_user_attr("pruned_because", "diverged: non-finite evaluation score")
            raise optuna.TrialPruned("diverged: non-finite evaluation score")
        if evaluation.is_pruned:
            raise optuna.TrialPruned()
        trial.set_user_attr("real_steps", result.summary["real_steps"])
        if "first_optimal_real_step" in result.summary:
            trial.set_user_attr("first_optimal_real_step", result.summary["first_optimal_real_step"])
        if settings.verbose:
            print(f"trial {trial.number}: score {evaluation.last_score:.4g} with {sampled}")
        return evaluation.last_score

    return objective


def optimize(settings: SearchSettings) -> optuna.Study:
    """Run (or join) a study; write ``trials.csv``, ``best_hyperparams.yml`` and the plots.

    :return: the study.
    """
    study_dir = settings.study_dir
    storage = resolve_storage(settings.storage, study_dir, settings.heartbeat_interval)
    # A local default study is reproducible; workers sharing a storage draw different settings.
    seed = settings.seed if settings.storage is None else settings.seed + os.getpid()
    study = optuna.create_study(
        study_name=settings.study_name,
        storage=storage,
        sampler=create_sampler(settings.sampler, seed, settings.n_startup_trials),
        pruner=create_pruner(settings.pruner, settings.n_evaluations, settings.n_startup_trials),
        direction="maximize",
        load_if_exists=True,
    )
    callbacks = []
    if settings.max_total_trials is not None:
        callbacks.append(MaxTrialsCallback(settings.max_total_trials, states=FINISHED))
        if _finished(study) >= settings.max_total_trials:
            print(f"The study has {_finished(study)} finished trials already (--max-total-trials reached).")
    if settings.max_total_trials is None or _finished(study) < settings.max_total_trials:
        study.optimize(
            objective_fn(settings),
            n_trials=settings.n_trials,
            n_jobs=settings.n_jobs,
            callbacks=callbacks,
            gc_after_trial=True,
        )
    write_reports(study, settings)
    return study


def _finished(study: optuna.Study) -> int:
    return len(study.get_trials(deepcopy=False, states=FINISHED))


def best_hyperparams(study: optuna.Study, settings: SearchSettings) -> dict[str, Any]:
    """The best trial's YAML entry: the searched entry with the trial's settings, as ``-conf`` reads it."""
    _, entry = load_entry_or_default(settings.algo, settings.env_id, settings.config_dir)
    # as load_config merges them: a trial's gae_lambda replaces the entry's marl_gae_lambda
    entry = with_overrides(entry, study.best_trial.user_attrs.get("hyperparams", {}))
    if settings.n_timesteps:
        entry["n_timesteps"] = settings.n_timesteps
    return {settings.env_id: entry}


def write_reports(study: optuna.Study, settings: SearchSettings) -> Path:
    """``trials.csv``, ``best_hyperparams.yml`` and the history / importance plots; :return: their folder."""
    out = settings.study_dir
    out.mkdir(parents=True, exist_ok=True)
    trials = study.get_trials(deepcopy=False)
    names = sorted({name for trial in trials for name in trial.params})
    with (out / "trials.csv").open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["number", "state", "value", "duration_s", *names])
        for trial in trials:
            duration = trial.duration.total_seconds() if trial.duration is not None else ""
            writer.writerow(
                [trial.number, trial.state.name, trial.value, duration, *(trial.params.get(n, "") for n in names)]
            )
    completed = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
    if not completed:
        print(f"No completed trial yet in study {settings.study_name!r}; reports in {out}.")
        return out
    best = best_hyperparams(study, settings)
    header = (
        f"# Best trial {study.best_trial.number} of study {settings.study_name!r}: score {study.best_value:.6g}.\n"
        f"# seqmarl train --algo {settings.algo} --env {settings.env_id} -conf {out / 'best_hyperparams.yml'}\n"
    )
    (out / "best_hyperparams.yml").write_text(header + yaml.safe_dump(best, sort_keys=True))
    _plot(study, out, len(completed))
    print(
        f"best score {study.best_value:.6g} (trial {study.best_trial.number}); "
        f"{len(completed)} completed, {len(trials) - len(completed)} other trials; reports in {out}"
    )
    return out


def _plot(study: optuna.Study, out: Path, n_completed: int) -> None:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        from optuna.visualization import matplotlib as optuna_plots
    except ImportError:
        print('Plots skipped: pip install "seqmarl[plots]" for matplotlib.')
        return
    plots: dict[str, Any] = {"optimization_history": optuna_plots.plot_optimization_history}
    if n_completed >= 2:
        plots["param_importances"] = optuna_plots.plot_param_importances
    for name, plot in plots.items():
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # optuna's "experimental" and few-trials warnings
                axes = plot(study)
        except (ValueError, RuntimeError) as exc:  # e.g. importances when no parameter varied
            print(f"{name} plot skipped: {exc}")
            continue
        figure: Any = axes.figure  # a Figure (typed Figure | SubFigure)
        figure.savefig(out / f"{name}.png", dpi=100, bbox_inches="tight")
        plt.close(figure)
