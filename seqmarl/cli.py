"""``seqmarl`` command line (also ``python -m seqmarl``): train a sequential learner from a zoo config.

    seqmarl train --algo dqn --env matrix-multitask --seed 0

Runs are written to ``<log-folder>/<algo>/<env>_<N>/`` (model zip, ``config.yml``,
``summary.json``). Env ids are the ones of :func:`seqmarl.envs.make` or any import path
``package.module:factory`` that returns a PettingZoo env.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import yaml

from seqmarl.envs import MatrixGame, make, registered_ids
from seqmarl.joint import evaluate_joint
from seqmarl.sequential.env import as_parallel_env
from seqmarl.sequential.vec_env import make_sequential_vec_env
from seqmarl.zoo.callbacks import MatrixScoreCallback
from seqmarl.zoo.hyperparams import ALGOS, import_object, inject_encoder, load_config, load_entry


class UsageError(Exception):
    """A user mistake: reported in one line with exit code 2, no traceback."""


def make_env(env_id: str, env_kwargs: dict[str, Any]) -> Any:
    """Build a PettingZoo env from a registry id or a ``package.module:factory`` path."""
    if ":" in env_id:
        try:
            factory = import_object(env_id)
        except (ValueError, TypeError) as exc:
            raise UsageError(str(exc)) from exc
        return as_parallel_env(factory(**env_kwargs))
    try:
        return make(env_id, **env_kwargs)
    except ValueError as exc:
        raise UsageError(str(exc)) from exc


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
            raise UsageError(f"{flag}: cannot parse the value of {key!r}: {exc}") from exc
    return parsed


def next_run_folder(root: Path, env_id: str) -> Path:
    safe = env_id.replace("/", "-").replace(":", "-")
    existing = [int(p.name.rsplit("_", 1)[1]) for p in root.glob(f"{safe}_*") if p.name.rsplit("_", 1)[1].isdigit()]
    return root / f"{safe}_{max(existing, default=0) + 1}"


def train(args: argparse.Namespace) -> dict[str, Any]:
    env_kwargs = parse_key_values(args.env_kwargs, "--env-kwargs")
    overrides = parse_key_values(args.params, "-params")
    probe = make_env(args.env, env_kwargs)
    n_agents = len(probe.possible_agents)
    try:
        load_entry(args.algo, args.env, args.conf)
        entry_key = args.env
    except ValueError:
        entry_key = "default"
    try:
        config = load_config(args.algo, entry_key, n_agents=n_agents, overrides=overrides, config_dir=args.conf)
    except ValueError as exc:
        raise UsageError(str(exc)) from exc
    env_kwargs = {**config.env_kwargs, **env_kwargs}
    n_timesteps = args.n_timesteps if args.n_timesteps > 0 else config.n_timesteps

    vec_env = make_sequential_vec_env(
        lambda: make_env(args.env, env_kwargs),
        n_envs=config.n_envs,
        seed=args.seed,
        wrapper_kwargs=config.wrapper_kwargs,
    )
    model_kwargs = inject_encoder(config.model_kwargs, vec_env.get_attr("encoder")[0])
    model = config.algo_class(env=vec_env, seed=args.seed, device=args.device, verbose=args.verbose, **model_kwargs)
    callbacks = list(config.callbacks)
    game = make_env(args.env, env_kwargs)
    scorer = None
    if isinstance(game, MatrixGame):
        scorer = MatrixScoreCallback(game, eval_freq=args.eval_freq, wrapper_kwargs=config.wrapper_kwargs)
        callbacks.append(scorer)
    start = time.perf_counter()
    model.learn(n_timesteps, callback=callbacks, progress_bar=args.progress)
    wall = time.perf_counter() - start

    mean, std = evaluate_joint(
        model,
        make_env(args.env, env_kwargs),
        n_eval_episodes=args.eval_episodes,
        seed=args.seed,
        **config.wrapper_kwargs,
    )
    run_dir = next_run_folder(Path(args.log_folder) / args.algo, args.env)
    run_dir.mkdir(parents=True, exist_ok=True)
    model.save(run_dir / f"{run_dir.name.rsplit('_', 1)[0]}.zip")
    (run_dir / "config.yml").write_text(yaml.safe_dump(config.raw, sort_keys=True))
    (run_dir / "command.txt").write_text(" ".join(sys.argv) + "\n")
    summary: dict[str, Any] = {
        "algo": args.algo,
        "env": args.env,
        "seed": args.seed,
        "sub_steps": int(model.num_timesteps),
        "real_steps": int(sum(vec_env.get_attr("real_steps"))),
        "team_return_mean": mean,
        "team_return_std": std,
        "eval_episodes": args.eval_episodes,
        "wall_time_s": round(wall, 2),
    }
    if scorer is not None:
        summary["matrix_score"] = scorer.history[-1][1]
        summary["matrix_optimum"] = scorer.optimum
        summary["first_optimal_real_step"] = scorer.first_optimal_step
    (run_dir / "summary.json").write_text(json.dumps(summary, indent=2))
    print(json.dumps(summary, indent=2))
    print(f"saved to {run_dir}")
    return summary


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="seqmarl", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    commands = parser.add_subparsers(dest="command", required=True)
    p = commands.add_parser("train", help="train a sequential learner")
    p.add_argument("--algo", default="ppo", choices=sorted(ALGOS))
    p.add_argument(
        "--env",
        default="matrix-multitask",
        help=f"env id ({', '.join(i for i in registered_ids() if i.startswith('matrix'))}, "
        "mpe2/<name>, or package.module:factory)",
    )
    p.add_argument("-n", "--n-timesteps", type=int, default=-1, help="SB3 timesteps (sub-steps); default: config")
    p.add_argument("-f", "--log-folder", default="logs")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("-params", "--hyperparams", dest="params", nargs="*", default=[], metavar="KEY:VALUE")
    p.add_argument("--env-kwargs", nargs="*", default=[], metavar="KEY:VALUE")
    p.add_argument("-conf", "--conf-file", dest="conf", default=None, help="folder of <algo>.yml files")
    p.add_argument("--eval-freq", type=int, default=1000, help="real env steps between matrix-game scores")
    p.add_argument("--eval-episodes", type=int, default=10)
    p.add_argument("-P", "--progress", action="store_true", help="show a progress bar")
    p.add_argument("--device", default="cpu")
    p.add_argument("--verbose", type=int, default=0)
    p.set_defaults(func=train)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        args.func(args)
    except UsageError as exc:
        print(f"seqmarl: error: {exc}", file=sys.stderr)
        return 2
    return 0
