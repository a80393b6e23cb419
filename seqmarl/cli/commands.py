"""The commands of ``seqmarl``: train (and search), enjoy, distill, plot; each takes the parsed arguments."""

from __future__ import annotations

import argparse
import dataclasses
import json
import shutil
import signal
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar, cast

import yaml

from seqmarl.envs import MatrixGame
from seqmarl.joint import JointPolicy, check_env_matches
from seqmarl.zoo.errors import UsageError
from seqmarl.zoo.experiment import Experiment, TrainingFlags, make_env, run_training, wrappers_of
from seqmarl.zoo.interrupt import Interruption
from seqmarl.zoo.run_folder import RunFolder, write_text

T = TypeVar("T")


class Interrupted(Exception):
    """Training was stopped by SIGINT/SIGTERM, and what was learned is saved (exit code 130)."""


def parse_key_values(pairs: list[str], flag: str) -> dict[str, Any]:
    """``["lr:0.001", "n_envs:4"]`` → ``{"lr": 0.001, "n_envs": 4}`` (values parsed as YAML)."""
    parsed: dict[str, Any] = {}
    for pair in pairs:
        key, sep, value = pair.partition(":")
        if not sep or not key:
            raise UsageError(f"{flag} takes key:value pairs (e.g. learning_rate:0.001), got {pair!r}.")
        try:
            parsed[key] = yaml.safe_load(value)
        except yaml.YAMLError as exc:
            reason = str(exc).splitlines()[0]
            raise UsageError(f"{flag}: cannot parse the value of {key!r} ({value!r}) as YAML: {reason}") from exc
    return parsed


def _print(summary: dict[str, Any]) -> None:
    print(json.dumps(summary, indent=2))


def from_flags(settings: Callable[..., T], args: argparse.Namespace, **given: Any) -> T:
    """A settings dataclass (:class:`TrainingFlags`, ``SearchSettings``) from the command line.

    Each field takes the flag of its name; ``given`` sets the fields whose flag is named or
    parsed otherwise (``env_id`` is ``--env``, ``eval_deterministic`` is ``not --eval-stochastic``).
    """
    names = {field.name for field in dataclasses.fields(cast(Any, settings))}
    return settings(**{name: getattr(args, name) for name in names if hasattr(args, name)} | given)


def train(args: argparse.Namespace) -> None:
    env_kwargs = parse_key_values(args.env_kwargs, "--env-kwargs")
    overrides = parse_key_values(args.params, "-params")
    # what can be refused is refused before a run folder is created
    check_budgets(args)
    if args.optimize:
        optimize(args, env_kwargs, overrides)
        return
    if args.trained_agent is not None and not Path(args.trained_agent).is_file():
        raise UsageError(f"-i {args.trained_agent}: no such file (a saved model or checkpoint zip).")
    # the env id, the YAML and its keys, before a run folder is created
    experiment = Experiment.resolve(args.algo, args.env, overrides, env_kwargs, args.conf, warn=_warning)
    flags = from_flags(
        TrainingFlags,
        args,
        eval_deterministic=not args.eval_stochastic,
        initial_model=args.trained_agent,
        progress_bar=args.progress,
    )
    new_folders = [p for p in (Path(args.log_folder) / args.algo, Path(args.log_folder)) if not p.exists()]
    run = RunFolder.create(args.log_folder, args.algo, args.env)
    with Interruption() as interruption:
        try:
            write_text(run.path / "args.yml", yaml.safe_dump(vars(args) | {"func": "train"}, sort_keys=True))
            write_text(run.path / "command.txt", " ".join(["seqmarl", *sys.argv[1:]]) + "\n")
            result = run_training(experiment, run, flags, interruption=interruption)
        except UsageError:  # a run refused before training leaves no folder behind
            shutil.rmtree(run.path)
            for folder in new_folders:
                if not any(folder.iterdir()):
                    folder.rmdir()
            raise
    _print(result.summary)
    print(f"saved to {run.path}")
    if interruption.requested:
        name = signal.Signals(interruption.signal).name if interruption.signal else "a signal"
        steps = result.summary.get("sub_steps_total", result.summary["sub_steps"])  # cumulative, with -i
        raise Interrupted(f"{name}: training stopped at {steps} timesteps; saved to {run.path}")


def _warning(line: str) -> None:
    print(f"seqmarl: warning: {line}", file=sys.stderr)


def check_budgets(args: argparse.Namespace) -> None:
    """Budgets and counts that cannot work, refused with the value and the fix."""
    if args.n_timesteps is not None and args.n_timesteps <= 0:
        raise UsageError(
            f"-n must be a positive number of timesteps, got {args.n_timesteps} (omit it for the entry's n_timesteps)."
        )
    for flag, value, low in (("--eval-episodes", args.eval_episodes, 1), ("--n-workers", args.n_workers, 0)):
        if value < low:
            raise UsageError(f"{flag} must be at least {low}, got {value}.")


def optimize(args: argparse.Namespace, env_kwargs: dict[str, Any], overrides: dict[str, Any]) -> None:
    try:
        from seqmarl.zoo.optimize import SearchSettings
        from seqmarl.zoo.optimize import optimize as run_search
    except ImportError as exc:
        raise UsageError(f'-optimize needs optuna ({exc.name} is missing): pip install "seqmarl[optuna]"') from exc
    make_env(args.env, env_kwargs)
    settings = from_flags(
        SearchSettings,
        args,
        env_id=args.env,
        n_timesteps=args.n_timesteps,
        eval_deterministic=not args.eval_stochastic,
        overrides=overrides,
        env_kwargs=env_kwargs,
        config_dir=args.conf,
        verbose=max(1, args.verbose),
    )
    run_search(settings)


def _load_run(args: argparse.Namespace) -> tuple[RunFolder, JointPolicy, dict[str, Any]]:
    """The run folder, its joint policy (final or best model, with its options) and its env kwargs."""
    run = RunFolder.find(args.log_folder, args.algo, args.env, args.exp_id)
    checkpoint = getattr(args, "load_checkpoint", None)
    if checkpoint is not None:
        path = run.checkpoint_path(checkpoint)
    else:
        path = run.best_model_path if args.load_best else run.model_path
    if not path.is_file():
        raise UsageError(f"No model at {path}: {run.alternatives(path)}")
    config = run.read_config()
    env_kwargs = {**(config.get("env_kwargs") or {}), **parse_key_values(args.env_kwargs, "--env-kwargs")}
    env = make_env(args.env, env_kwargs, wrappers_of(config))
    try:
        policy = JointPolicy.load(path, device=args.device)
    except ValueError as exc:  # the file: another saved model of the run may do
        raise UsageError(f"{exc} ({run.alternatives(path)})") from exc
    try:
        check_env_matches(env, policy.encoder, policy.options)
    except ValueError as exc:  # the env: every model of the run was trained on the same one
        raise UsageError(
            f"{path} does not fit the env {args.env!r} with env_kwargs {env_kwargs}: {exc} Build the env "
            f"the run was trained on (its env_kwargs are in {run.path / 'config.yml'}; --env-kwargs overrides them)."
        ) from exc
    finally:
        env.close()
    return run, policy, env_kwargs


def enjoy(args: argparse.Namespace) -> None:
    from seqmarl.evaluation import ExactlyScorable, WinRate, evaluate_joint, exact_score
    from seqmarl.zoo.callbacks import EpisodeResults

    wins = WinRate()
    run, policy, env_kwargs = _load_run(args)
    env = make_env(args.env, env_kwargs, wrappers_of(run.read_config()))
    returns, lengths = cast(
        EpisodeResults,
        evaluate_joint(
            policy,
            env,
            n_eval_episodes=args.n_episodes,
            deterministic=not args.stochastic,
            seed=args.seed,
            return_episode_rewards=True,
            max_episode_steps=args.max_episode_steps,
            episode_end_callback=wins,
        ),
    )
    summary: dict[str, Any] = {
        "run": str(run.path),
        "model": "best" if args.load_best else "final",
        "episodes": args.n_episodes,
        "team_return_mean": float(sum(returns) / len(returns)),
        "team_return_min": float(min(returns)),
        "team_return_max": float(max(returns)),
        "episode_length_mean": float(sum(lengths) / len(lengths)),
        **({} if wins.rate is None else {"win_rate": wins.rate}),
    }
    if isinstance(env, ExactlyScorable):
        summary["matrix_score"] = exact_score(policy, env)
        summary["matrix_optimum"] = float(env.exact_optimum())
    env.close()
    _print(summary)


def distill_command(args: argparse.Namespace) -> None:
    from seqmarl.distill import distill, evaluate_decentralized
    from seqmarl.evaluation import evaluate_joint

    run, joint, env_kwargs = _load_run(args)
    config = run.read_config()
    wrappers = wrappers_of(config)
    # the entry's `distill` settings, then the flags given on the command line
    settings = {
        **(config.get("distill") or {}),
        "seed": args.seed,
        "progress_bar": args.progress,
        "device": args.device,
    }
    if args.n_samples is not None:
        settings["n_samples"] = args.n_samples
    if args.dagger is not None:
        settings["dagger_iterations"] = args.dagger
    try:
        policy = distill(joint, lambda: make_env(args.env, env_kwargs, wrappers), **settings)
    except (TypeError, ValueError) as exc:
        raise UsageError(f"distill refused the settings {settings} of {run.path / 'config.yml'}: {exc}") from exc
    out = run.path / "decentralized.pt"
    policy.save(out)
    joint_mean, _ = evaluate_joint(
        joint, make_env(args.env, env_kwargs, wrappers), n_eval_episodes=args.eval_episodes, seed=args.seed
    )
    mean, std = evaluate_decentralized(
        policy, make_env(args.env, env_kwargs, wrappers), n_eval_episodes=args.eval_episodes, seed=args.seed
    )
    summary = {
        "run": str(run.path),
        "policy": str(out),
        "samples": policy.info.n_samples,
        "dagger_iterations": settings.get("dagger_iterations", 0),
        "agreement": policy.info.agreement,
        "sequential_return_mean": joint_mean,
        "decentralized_return_mean": mean,
        "decentralized_return_std": std,
        "eval_episodes": args.eval_episodes,
    }
    write_text(run.path / "distill.json", json.dumps(summary, indent=2))
    _print(summary)


def plot(args: argparse.Namespace) -> None:
    try:
        from seqmarl.zoo import heatmaps, plots
    except ImportError as exc:
        raise UsageError(f'seqmarl plot needs matplotlib: pip install "seqmarl[plots]" ({exc})') from exc
    out = Path(args.output) if args.output else Path(args.log_folder) / "learning_curves.png"
    try:
        written = [
            plots.plot_learning_curves(args.log_folder, out=out, algos=args.algo, env=args.env, x=args.x, y=args.y)
        ]
        if args.matrix:
            if not args.algo or not args.env or len(args.algo) != 1 or len(args.env) != 1:
                raise UsageError("--matrix needs one --algo and one --env (the run whose policy to draw).")
            ns = argparse.Namespace(
                log_folder=args.log_folder,
                algo=args.algo[0],
                env=args.env[0],
                exp_id=args.exp_id,
                load_best=False,
                device="cpu",
                env_kwargs=[],
            )
            run, policy, env_kwargs = _load_run(ns)
            game = make_env(ns.env, env_kwargs)
            if not isinstance(game, MatrixGame):  # the heatmaps draw a payoff matrix
                raise UsageError(f"--matrix draws matrix games; {ns.env!r} is not one.")
            written.append(heatmaps.plot_matrix_game_policy(policy, game, run.path / "joint_policy.png"))
    except ImportError as exc:
        raise UsageError(f'seqmarl plot needs matplotlib: pip install "seqmarl[plots]" ({exc})') from exc
    except ValueError as exc:
        if isinstance(exc, UsageError):
            raise
        raise UsageError(str(exc)) from exc
    for path in written:
        print(f"saved {path}")
