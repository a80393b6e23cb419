"""Benchmark: sequential learners vs the shared-policy baseline on the paper's matrix games.

Reproduces the paper's Figure 1 (multi-task game: the sum over the 10 matrices of the greedy
joint policy's payoff; 100 is optimal) and the small games of its Tables 1, 3 and 5. Every
score is exact (the games enumerate their outcomes), so no evaluation noise enters the table.

    OMP_NUM_THREADS=1 python benchmarks/matrix_games.py --algo dqn qrdqn ppo ppo-shared \\
        --game matrix-table1 matrix-table3 matrix-table5 --seeds 5 --out results/matrix.json

``--algo X-shared`` trains algorithm X on the same wrapper with ``share_actions=False``:
independent learners with one shared policy (what PettingZoo + SuperSuit + SB3 gives).
Hyperparameters come from ``zoo_configs/<algo>.yml`` (key: the game id, else ``default``).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")  # several times faster on small CPUs

import yaml

from seqmarl import make_sequential_vec_env
from seqmarl.envs import make
from seqmarl.zoo import load_config
from seqmarl.zoo.callbacks import MatrixScoreCallback
from seqmarl.zoo.hyperparams import inject_layout, load_entry


def _entry_key(algo: str, game: str, config_dir: str | None) -> str:
    try:
        load_entry(algo, game, config_dir)
        return game
    except ValueError:
        return "default"


def run_one(
    algo: str,
    game: str,
    seed: int,
    steps: int | None,
    eval_freq: int,
    params: dict[str, Any],
    config_dir: str | None,
    config_key: str | None = None,
) -> dict[str, Any]:
    """Train one seed and score it; returns a JSON-ready record."""
    base_algo, shared = (algo[: -len("-shared")], True) if algo.endswith("-shared") else (algo, False)
    n_agents = len(make(game).possible_agents)
    overrides = dict(params)
    if shared:
        overrides["share_actions"] = False
    config = load_config(
        base_algo,
        config_key or _entry_key(base_algo, game, config_dir),
        n_agents=n_agents,
        overrides=overrides,
        config_dir=config_dir,
    )
    real_steps = steps if steps is not None else config.n_timesteps // n_agents
    vec_env = make_sequential_vec_env(
        lambda: make(game, **config.env_kwargs), n_envs=config.n_envs, seed=seed, options=config.options
    )
    model_kwargs = inject_layout(config.model_kwargs, vec_env.get_attr("encoder")[0])
    model = config.algo_class(env=vec_env, seed=seed, device="cpu", **model_kwargs)
    scorer = MatrixScoreCallback(make(game, **config.env_kwargs), eval_freq=eval_freq, options=config.options)
    wall, cpu = time.perf_counter(), time.process_time()
    model.learn(real_steps * n_agents, callback=[scorer, *config.callbacks])
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    return {
        "algo": algo,
        "game": game,
        "seed": seed,
        "real_steps": real_steps,
        "final_score": scorer.history[-1][1],
        "optimum": scorer.optimum,
        "first_optimal_step": scorer.first_optimal_step,
        "wall_s": round(wall, 2),
        "cpu_s": round(cpu, 2),
        "curve": scorer.history,
        "config": {k: v for k, v in config.raw.items()},
    }


def summarize(records: list[dict[str, Any]]) -> list[dict[str, Any]]:
    rows = []
    keys = sorted({(r["game"], r["algo"]) for r in records})
    for game, algo in keys:
        runs = sorted((r for r in records if r["game"] == game and r["algo"] == algo), key=lambda r: r["seed"])
        firsts = [r["first_optimal_step"] for r in runs]
        solved = [r for r in runs if abs(r["final_score"] - r["optimum"]) < 1e-6]
        reached = [f for f in firsts if f is not None]
        rows.append(
            {
                "game": game,
                "algo": algo,
                "final_scores": [round(r["final_score"], 2) for r in runs],
                "optimum": runs[0]["optimum"],
                "solved": f"{len(solved)}/{len(runs)}",
                "first_optimal_median": statistics.median(reached) if len(reached) == len(runs) else None,
                "first_optimal_worst": max(reached) if len(reached) == len(runs) else None,
                "first_optimal_steps": firsts,
                "cpu_s_median": round(statistics.median(r["cpu_s"] for r in runs), 1),
            }
        )
    return rows


def print_table(rows: list[dict[str, Any]]) -> None:
    header = (
        f"{'game':<18} {'algo':<12} {'solved':>6} {'optimum':>7}  {'first opt. (median/worst)':>26}  "
        f"{'cpu s':>6}  final scores per seed"
    )
    print(header)
    print("-" * len(header))
    for row in rows:
        first = (
            "—"
            if row["first_optimal_median"] is None
            else f"{row['first_optimal_median']:.0f} / {row['first_optimal_worst']:.0f}"
        )
        print(
            f"{row['game']:<18} {row['algo']:<12} {row['solved']:>6} {row['optimum']:>7.1f}  {first:>26}  "
            f"{row['cpu_s_median']:>6}  {row['final_scores']}"
        )


def plot_curves(records: list[dict[str, Any]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    games = sorted({r["game"] for r in records})
    fig, axes = plt.subplots(1, len(games), figsize=(5 * len(games), 3.6), squeeze=False)
    for ax, game in zip(axes[0], games, strict=True):
        for algo in sorted({r["algo"] for r in records if r["game"] == game}):
            runs = [r for r in records if r["game"] == game and r["algo"] == algo]
            grid = np.linspace(0, max(r["real_steps"] for r in runs), 60)
            curves = np.array([np.interp(grid, *np.array(r["curve"]).T) for r in runs])
            mean, std = curves.mean(0), curves.std(0)
            ax.plot(grid, mean, label=algo)
            ax.fill_between(grid, mean - std, mean + std, alpha=0.2)
        ax.axhline(runs[0]["optimum"], color="k", ls="--", lw=0.8)
        ax.set_title(game)
        ax.set_xlabel("real env steps")
        ax.set_ylabel("greedy score (exact)")
        ax.legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)


def parse_params(pairs: list[str]) -> dict[str, Any]:
    params = {}
    for pair in pairs:
        key, sep, value = pair.partition(":")
        if not sep:
            raise SystemExit(f"error: -params takes key:value pairs, got {pair!r}")
        params[key] = yaml.safe_load(value)
    return params


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--algo", nargs="+", default=["ppo", "dqn", "qrdqn", "ppo-shared"])
    parser.add_argument("--game", nargs="+", default=["matrix-multitask"])
    parser.add_argument("--seeds", type=int, default=5, help="number of seeds (0..N-1)")
    parser.add_argument("--seed-list", type=int, nargs="*", help="explicit seeds (overrides --seeds)")
    parser.add_argument("--steps", type=int, default=None, help="real env steps (default: the config's)")
    parser.add_argument("--eval-freq", type=int, default=500, help="real env steps between exact scores")
    parser.add_argument("--jobs", type=int, default=1, help="runs in parallel (timings are noisier)")
    parser.add_argument("-params", "--params", nargs="*", default=[], help="hyperparameter overrides key:value")
    parser.add_argument("--config-dir", default=None)
    parser.add_argument(
        "--config-key",
        default=None,
        help="YAML entry to use for every game (default: the game id if present, else `default`), "
        "e.g. --config-key matrix-multitask to try the multi-task settings on other games",
    )
    parser.add_argument("--out", default="benchmarks/results/matrix_games.json")
    args = parser.parse_args(argv)

    seeds = args.seed_list if args.seed_list else list(range(args.seeds))
    params = parse_params(args.params)
    jobs = [
        (a, g, s, args.steps, args.eval_freq, params, args.config_dir, args.config_key)
        for g in args.game
        for a in args.algo
        for s in seeds
    ]
    if args.jobs > 1:
        with ProcessPoolExecutor(args.jobs) as pool:
            records = list(pool.map(run_one, *zip(*jobs, strict=True)))
    else:
        records = [run_one(*job) for job in jobs]
    rows = summarize(records)
    print_table(rows)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"command": " ".join(sys.argv), "summary": rows, "runs": records}, indent=1))
    plot_curves(records, out.with_suffix(".png"))
    print(f"wrote {out} and {out.with_suffix('.png')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
