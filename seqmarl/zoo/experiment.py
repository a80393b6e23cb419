"""One experiment, rl-zoo style: env id + YAML entry → VecEnv, model, callbacks, run folder.

The command line (``seqmarl train / enjoy / distill``) and the optuna search both build their
runs here, so a trial trains exactly what ``seqmarl train`` with the trial's settings would.

The run folder's files: :mod:`seqmarl.zoo.run_folder`.
"""

from __future__ import annotations

import copy
import json
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

import yaml
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import configure
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecEnv, VecMonitor

from seqmarl.envs import make
from seqmarl.envs.families import NATIVE_BATCHES, make_family_batch
from seqmarl.evaluation import ExactlyScorable, WinRate, evaluate_joint, exact_score
from seqmarl.joint import JointPolicy, read_policy_entry
from seqmarl.sequential.contract import ContractLevel
from seqmarl.sequential.options import SequentialOptions
from seqmarl.sequential.parallel import as_parallel_env
from seqmarl.sequential.serialization import import_object
from seqmarl.sequential.teams import learner_agents
from seqmarl.sequential.vec_env import SequentialVecEnv, make_sequential_vec_env
from seqmarl.zoo.callbacks import PolicyCheckpointCallback, TeamEvalCallback
from seqmarl.zoo.errors import UsageError
from seqmarl.zoo.hyperparams import (
    ExperimentConfig,
    config_file,
    imported_with_kwargs,
    inject_layout,
    load_config,
    load_entry_or_default,
)
from seqmarl.zoo.interrupt import Interruption
from seqmarl.zoo.run_folder import RunFolder, write_text

VecEnvClass = type[DummyVecEnv] | type[SubprocVecEnv] | None
VEC_ENVS: dict[str, VecEnvClass] = {"sequential": None, "dummy": DummyVecEnv, "subproc": SubprocVecEnv}


def make_env(
    env_id: str, env_kwargs: dict[str, Any] | None = None, wrappers: list[tuple[Any, dict[str, Any]]] | None = None
) -> Any:
    """A new PettingZoo parallel env from a registry id or an import path ``package.module:factory``.

    :param env_id: an id of :func:`seqmarl.envs.make` or ``package.module:factory``
        (the factory returns a PettingZoo parallel or AEC env).
    :param env_kwargs: keyword arguments of the factory.
    :param wrappers: ``[(wrapper, kwargs), ...]`` applied to the env in order (a config's ``parallel_wrappers``).
    :raises UsageError: unknown id, unimportable path or missing package, or arguments the factory refuses.
    """
    env_kwargs = env_kwargs or {}
    try:
        if ":" in env_id:
            factory = import_object(env_id)
            env = as_parallel_env(factory(**env_kwargs))
        else:
            env = make(env_id, **env_kwargs)
        for wrapper, kwargs in wrappers or []:
            env = as_parallel_env(wrapper(env, **kwargs))
        return env
    except TypeError as exc:
        raise UsageError(f"Cannot build env {env_id!r} with env_kwargs {env_kwargs}: {exc}") from exc
    except (ValueError, ImportError) as exc:
        raise UsageError(str(exc)) from exc


def wrappers_of(raw_config: dict[str, Any]) -> list[tuple[Any, dict[str, Any]]]:
    """The ``parallel_wrappers`` of a saved ``config.yml``, imported."""
    try:
        return imported_with_kwargs(list(raw_config.get("parallel_wrappers") or []), "parallel_wrappers")
    except (ValueError, TypeError) as exc:
        raise UsageError(str(exc)) from exc


def resolve_config(
    algo: str,
    env_id: str,
    overrides: dict[str, Any] | None = None,
    env_kwargs: dict[str, Any] | None = None,
    config_dir: str | Path | None = None,
    warn: Callable[[str], None] | None = None,
) -> tuple[ExperimentConfig, dict[str, Any]]:
    """The YAML entry of ``env_id`` (else ``default``) with ``overrides``, and the merged env kwargs.

    :param config_dir: a folder of ``<algo>.yml`` files or one YAML file (as ``-conf`` takes).
    :param warn: called with a line when the file has no entry for ``env_id`` and ``default`` is used.
    :return: the config and the env kwargs (the entry's, updated by ``env_kwargs``).
    :raises UsageError: for an unknown algorithm, env, key or value.
    """
    try:
        entry_key, entry = load_entry_or_default(algo, env_id, config_dir)
        merged_env_kwargs = {
            **(entry.get("env_kwargs") or {}),
            **(overrides or {}).get("env_kwargs", {}),
            **(env_kwargs or {}),
        }
        # The number of agents (for marl_gamma) is the one of the env as it will be built.
        probe = make_env(env_id, merged_env_kwargs)
        n_agents = len(probe.possible_agents)
        probe.close()
        config = load_config(algo, entry_key, n_agents=n_agents, overrides=overrides, config_dir=config_dir)
        learner_agents(probe.possible_agents, config.options)  # a learner that is no agent: one clear line
        if entry_key == "default" and warn is not None:  # once the env and the entry are known to be good
            warn(f"{config_file(algo, config_dir)} has no entry for {env_id!r}: training with its `default` entry.")
    except UsageError:
        raise
    except (ValueError, TypeError) as exc:
        raise UsageError(str(exc)) from exc
    return config, merged_env_kwargs


def build_vec_env(
    env_fn: Callable[[], Any],
    config: ExperimentConfig,
    seed: int | None,
    vec_env: str = "sequential",
    n_workers: int = 0,
    check_env_contract: ContractLevel = "cheap",
    native_batch: Callable[[int, int | None], Any] | None = None,
) -> VecEnv:
    """The training VecEnv of a config.

    :param vec_env: ``"sequential"`` (:class:`~seqmarl.SequentialVecEnv`), ``"dummy"`` or ``"subproc"``
        (SB3's VecEnvs over ``SequentialEnv`` copies).
    :param n_workers: worker processes that step the PettingZoo envs of a ``"sequential"`` VecEnv.
    :param check_env_contract: how strictly the envs' results are checked (``"full"``: ``--check-env``).
    :param native_batch: ``(num_envs, seed) -> EnvBatch`` of a natively batched family (VMAS, SMAX,
        JaxMARL): a ``"sequential"`` VecEnv without workers runs on it instead of ``env_fn`` copies.
    """
    if vec_env not in VEC_ENVS:
        raise UsageError(f"Unknown --vec-env {vec_env!r}; choose one of {sorted(VEC_ENVS)}.")
    if n_workers and vec_env != "sequential":
        raise UsageError("--n-workers applies to --vec-env sequential; subproc already uses one process per env.")
    if n_workers < 0:
        raise UsageError(f"--n-workers must be >= 0, got {n_workers}.")
    if native_batch is not None and vec_env == "sequential" and not n_workers:
        batched = SequentialVecEnv(
            native_batch(config.n_envs, seed), config.options, check_env_contract=check_env_contract
        )
        if seed is not None:
            batched.seed(seed)
            batched.action_space.seed(seed)
        return VecMonitor(batched)
    vec_env_kwargs = {"n_workers": n_workers} if n_workers else None
    return make_sequential_vec_env(
        env_fn,
        n_envs=config.n_envs,
        seed=seed,
        vec_env_cls=VEC_ENVS[vec_env],
        options=config.options,
        vec_env_kwargs=vec_env_kwargs,
        check_env_contract=check_env_contract,
    )


def load_model(path: str | Path, config: ExperimentConfig, vec_env: VecEnv, device: str) -> BaseAlgorithm:
    """A saved model or checkpoint (a ``JointPolicy.save`` or SB3 zip), set to train on ``vec_env``.

    :raises UsageError: for a file that cannot be read, another algorithm, or other options or spaces.
    """
    try:
        if read_policy_entry(path) is not None:
            policy = JointPolicy.load(path, env=vec_env, device=device)
            if policy.options != config.options:
                raise UsageError(
                    f"{path} was trained with the options {policy.options.to_dict()}, but the config "
                    f"{config.env_id!r} sets {config.options.to_dict()}: train it with the same options."
                )
            model = policy.model
        else:
            model = config.algo_class.load(path, device=device)
        if not isinstance(model, config.algo_class):
            raise UsageError(f"{path} holds a {type(model).__name__} model; pass the --algo it was trained with.")
        model.set_env(vec_env)
    except (ValueError, TypeError, KeyError) as exc:
        raise exc if isinstance(exc, UsageError) else UsageError(f"Cannot continue from {path}: {exc}") from exc
    return model


def build_model(
    config: ExperimentConfig, vec_env: VecEnv, seed: int | None, device: str, verbose: int
) -> BaseAlgorithm:
    """The algorithm of a config on ``vec_env`` (the env's encoder is given to extractors that take one)."""
    model_kwargs = inject_layout(config.model_kwargs, vec_env.get_attr("encoder")[0])
    try:
        return config.algo_class(env=vec_env, seed=seed, device=device, verbose=verbose, **model_kwargs)
    except (ValueError, TypeError, AssertionError) as exc:
        # SB3 checks its arguments with asserts and ValueErrors (e.g. batch_size > n_steps * n_envs).
        raise UsageError(f"{config.algo_class.__name__} refused the settings of {config.env_id!r}: {exc}") from exc


def options_of(raw_config: dict[str, Any]) -> SequentialOptions:
    """The :class:`~seqmarl.SequentialOptions` of a saved ``config.yml``."""
    return SequentialOptions.from_dict({key: raw_config[key] for key in SequentialOptions.keys() if key in raw_config})


@dataclass
class TrainingResult:
    """What :func:`run_training` returns.

    :param model: the trained model.
    :param summary: the run's summary (as in ``summary.json``).
    :param evaluation: the evaluation callback, with every evaluation's results.
    """

    model: BaseAlgorithm
    summary: dict[str, Any]
    evaluation: TeamEvalCallback


def run_training(
    algo: str,
    env_id: str,
    run: RunFolder | None,
    seed: int | None = 0,
    overrides: dict[str, Any] | None = None,
    env_kwargs: dict[str, Any] | None = None,
    config_dir: str | Path | None = None,
    n_timesteps: int | None = None,
    eval_freq: int = 1000,
    eval_episodes: int = 10,
    save_freq: int = -1,
    vec_env: str = "sequential",
    n_workers: int = 0,
    progress_bar: bool = False,
    device: str = "cpu",
    verbose: int = 0,
    extra_callbacks: list[BaseCallback] | None = None,
    eval_callback_cls: type[TeamEvalCallback] = TeamEvalCallback,
    eval_callback_kwargs: dict[str, Any] | None = None,
    initial_model: str | Path | None = None,
    interruption: Interruption | None = None,
    check_env: bool = False,
) -> TrainingResult:
    """Train one run of ``algo`` on ``env_id`` from its YAML entry; write its files when ``run`` is given.

    Everything that can refuse the run (config, env, model, callbacks) is built before the first
    file is written, and refusals are :class:`UsageError` s.

    :param run: the run folder (``None``: nothing is written, as in an optuna trial).
    :param n_timesteps: SB3 timesteps (sub-steps); ``None``: the config's (with ``initial_model``:
        timesteps trained on top of the loaded model's).
    :param eval_freq: real env steps between evaluations (team return in the original env and, for
        matrix games, the exact greedy score); ``<= 0``: only the final evaluation.
    :param eval_episodes: episodes per evaluation.
    :param save_freq: SB3 timesteps between checkpoints (``<= 0``: none).
    :param eval_callback_cls: the evaluation callback (optuna's trials pass one that reports and prunes).
    :param initial_model: a saved model or checkpoint to continue training (``seqmarl train -i``).
    :param interruption: an active :class:`~seqmarl.zoo.interrupt.Interruption`: a signal stops
        training at the next step; the model is saved and the summary says ``"interrupted": true``.
    :param check_env: check the env's results against its spaces in full (``check_env_contract="full"``).
    :return: the model, its summary (also written to ``summary.json``) and the evaluation callback.
    """
    config, merged_env_kwargs = resolve_config(algo, env_id, overrides, env_kwargs, config_dir)
    total = n_timesteps if n_timesteps is not None and n_timesteps > 0 else config.n_timesteps

    def env_fn() -> Any:
        return make_env(env_id, merged_env_kwargs, config.parallel_wrappers)

    native = None
    if not config.parallel_wrappers and NATIVE_BATCHES.get(env_id.partition("/")[0]):

        def native(num_envs: int, batch_seed: int | None) -> Any:
            return make_family_batch(env_id, num_envs, batch_seed, **merged_env_kwargs)

    contract: ContractLevel = "full" if check_env else "cheap"
    train_env = build_vec_env(env_fn, config, seed, vec_env, n_workers, contract, native)
    try:
        if initial_model is None:
            model = build_model(config, train_env, seed, device, verbose)
        else:
            model = load_model(initial_model, config, train_env, device)
        evaluation = eval_callback_cls(
            env_fn,
            eval_freq=eval_freq,
            n_eval_episodes=eval_episodes,
            seed=seed,
            options=config.options,
            log_path=None if run is None else run.path,
            best_model_save_path=None if run is None else run.path,
            **(eval_callback_kwargs or {}),
        )
    except (ValueError, TypeError) as exc:
        train_env.close()
        raise exc if isinstance(exc, UsageError) else UsageError(str(exc)) from exc
    callbacks: list[BaseCallback] = [*config.callbacks, evaluation, *(extra_callbacks or [])]
    if interruption is not None:  # first in line, so that a stop request skips the step's evaluation too
        interruption.on_request(evaluation.stop_evaluating)
        callbacks.insert(0, interruption.callback())
    if run is not None:
        formats = ["csv", "tensorboard"] + (["stdout"] if verbose else [])
        model.set_logger(configure(str(run.path), formats))
        saved = copy.deepcopy(config.raw)
        saved["env_kwargs"] = merged_env_kwargs
        write_text(run.path / "config.yml", yaml.safe_dump(saved, sort_keys=True))
        if save_freq > 0:
            every = max(save_freq // config.n_envs, 1)
            callbacks.append(PolicyCheckpointCallback(every, run.path, evaluation.env, config.options))

    start = time.perf_counter()
    try:
        model.learn(total, callback=callbacks, progress_bar=progress_bar, reset_num_timesteps=initial_model is None)
    finally:
        train_env.close()
    wall = time.perf_counter() - start
    interrupted = interruption is not None and interruption.requested

    game = env_fn()
    policy = JointPolicy(model, game, config.options)
    wins = WinRate()
    mean: float | None = None
    std: float | None = None
    if not interrupted:
        mean, std = cast(
            "tuple[float, float]",
            evaluate_joint(policy, game, n_eval_episodes=eval_episodes, seed=seed, episode_end_callback=wins),
        )
    summary: dict[str, Any] = {
        "algo": algo,
        "env": env_id,
        "seed": seed,
        "sub_steps": int(model.num_timesteps),
        "real_steps": evaluation.real_steps_at_end,
        "team_return_mean": mean,
        "team_return_std": std,
        "eval_episodes": eval_episodes,
        "best_eval_score": evaluation.best_score,
        **({} if wins.rate is None else {"win_rate": wins.rate}),
        "wall_time_s": round(wall, 2),
        "interrupted": interrupted,
    }
    if initial_model is not None:
        summary["initial_model"] = str(initial_model)
    if isinstance(game, ExactlyScorable) and not interrupted:
        summary["matrix_score"] = exact_score(policy, game)
        summary["matrix_optimum"] = float(game.exact_optimum())
        summary["first_optimal_real_step"] = evaluation.first_optimal_real_step
    if run is not None:
        policy.save(run.model_path)
        write_text(run.path / "summary.json", json.dumps(summary, indent=2))
    return TrainingResult(model, summary, evaluation)
