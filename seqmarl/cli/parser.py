"""The argument parser of ``seqmarl`` (rl-baselines3-zoo's flag names)."""

from __future__ import annotations

import argparse
from typing import Any

from seqmarl.cli.commands import distill_command, enjoy, plot, train
from seqmarl.envs import registered_ids
from seqmarl.evaluation import MAX_EPISODE_STEPS
from seqmarl.zoo.hyperparams import ALGOS


class _Parser(argparse.ArgumentParser):
    """argparse, but a wrong flag or value is one line (with where to look) and exit code 2."""

    def error(self, message: str) -> Any:
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _add_common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--algo", default="ppo", choices=sorted(ALGOS))
    p.add_argument(
        "--env",
        default="matrix-multitask",
        help=f"env id ({', '.join(i for i in registered_ids() if i.startswith('matrix'))}, "
        "<family>/<task> such as mpe2/simple_spread_v3 or smax/3m, or package.module:factory)",
    )
    p.add_argument("-f", "--log-folder", default="logs")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--env-kwargs", nargs="*", default=[], metavar="KEY:VALUE")
    p.add_argument("--device", default="cpu")
    p.add_argument("--verbose", type=int, default=0)
    p.add_argument(
        "--gym-packages",
        nargs="*",
        default=[],
        metavar="MODULE",
        help="modules to import first (e.g. packages that register envs)",
    )
    p.add_argument(
        "--max-episode-steps",
        type=int,
        default=MAX_EPISODE_STEPS,
        help="an evaluation episode longer than this is an error (an env without a time limit)",
    )


def _add_run_choice(p: argparse.ArgumentParser) -> None:
    p.add_argument("--exp-id", type=int, default=0, help="run number (0: the latest)")
    choice = p.add_mutually_exclusive_group()
    choice.add_argument("--load-best", action="store_true", help="the best model of the run's evaluations")
    choice.add_argument("--load-checkpoint", type=int, default=None, metavar="N", help="the checkpoint at N timesteps")


def build_parser(description: str | None = None) -> argparse.ArgumentParser:
    """The parser of every command; ``args.func(args)`` runs the chosen one."""
    parser = _Parser(prog="seqmarl", description=description, formatter_class=argparse.RawDescriptionHelpFormatter)
    commands = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    p = commands.add_parser("train", help="train a sequential learner (or search its hyperparameters)")
    _add_common(p)
    p.add_argument("-n", "--n-timesteps", type=int, default=-1, help="SB3 timesteps (sub-steps); default: config")
    p.add_argument("-params", "--hyperparams", dest="params", nargs="*", default=[], metavar="KEY:VALUE")
    p.add_argument("-conf", "--conf-file", dest="conf", default=None, help="a YAML file or a folder of <algo>.yml")
    p.add_argument("--vec-env", default="sequential", choices=["sequential", "dummy", "subproc"])
    p.add_argument("--n-workers", type=int, default=0, help="worker processes of --vec-env sequential")
    p.add_argument("--eval-freq", type=int, default=1000, help="real env steps between evaluations (<=0: end only)")
    p.add_argument("--eval-episodes", type=int, default=10)
    p.add_argument(
        "--eval-stochastic",
        action="store_true",
        help="evaluate (and score optuna trials) with sampled actions instead of greedy ones, as EPyMARL "
        "evaluates actor-critic methods on LBF and RWARE",
    )
    p.add_argument("--save-freq", type=int, default=-1, help="SB3 timesteps between checkpoints (<=0: none)")
    p.add_argument("-P", "--progress", action="store_true", help="show a progress bar")
    p.add_argument("-i", "--trained-agent", default=None, help="continue training a saved model or checkpoint zip")
    p.add_argument(
        "--check-env", action="store_true", help="check every observation against its space (space.contains)"
    )
    search = p.add_argument_group("hyperparameter search (optuna)")
    search.add_argument("-optimize", "--optimize-hyperparameters", dest="optimize", action="store_true")
    search.add_argument("--n-trials", type=int, default=10, help="trials of this worker")
    search.add_argument("--n-jobs", type=int, default=1, help="trials at once in this process")
    search.add_argument("--sampler", default="tpe", choices=["tpe", "random"])
    search.add_argument("--pruner", default="median", choices=["median", "halving", "none"])
    search.add_argument("--n-evaluations", type=int, default=4, help="evaluations (pruning points) per trial")
    search.add_argument("--n-startup-trials", type=int, default=5)
    search.add_argument("--study-name", default=None)
    search.add_argument("--storage", default=None, help="*.log journal file or database URL (default: SQLite)")
    search.add_argument("--max-total-trials", type=int, default=None, help="finished trials of all workers")
    search.add_argument(
        "--heartbeat-interval",
        type=int,
        default=20,
        help="seconds between a worker's heartbeats (database storages); a trial silent for twice as long "
        "is marked FAIL and retried",
    )
    p.set_defaults(func=train)

    p = commands.add_parser("enjoy", help="evaluate a trained run in the original env")
    _add_common(p)
    _add_run_choice(p)
    p.add_argument("--n-episodes", type=int, default=10)
    p.add_argument("--stochastic", action="store_true", help="sample actions instead of greedy ones")
    p.set_defaults(func=enjoy)

    p = commands.add_parser("distill", help="distill a trained run into decentralized per-agent policies")
    _add_common(p)
    _add_run_choice(p)
    p.add_argument(
        "--n-samples",
        type=int,
        default=None,
        help="agent decisions recorded for cloning (default: the config's `distill` entry, else 20000)",
    )
    p.add_argument("--dagger", type=int, default=None, help="DAgger rounds (default: the config's, else 0)")
    p.add_argument("--eval-episodes", type=int, default=100)
    p.add_argument("-P", "--progress", action="store_true")
    p.set_defaults(func=distill_command)

    p = commands.add_parser("plot", help="learning curves of the runs in a log folder (+ matrix heatmaps)")
    p.add_argument("-f", "--log-folder", default="logs")
    p.add_argument("--algo", nargs="*", default=None)
    p.add_argument("--env", nargs="*", default=None)
    p.add_argument("-x", default="real_steps", choices=["real_steps", "timesteps"])
    p.add_argument("-y", default="results", choices=["results", "matrix_scores"])
    p.add_argument("-o", "--output", default=None, help="PNG path (default: <log-folder>/learning_curves.png)")
    p.add_argument("--matrix", action="store_true", help="also draw the joint policy of the latest run")
    p.add_argument("--exp-id", type=int, default=0)
    p.set_defaults(func=plot)
    return parser
