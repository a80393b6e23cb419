"""Benchmark: samples to the optimum of tabular Q-learning on the joint MDP, on the transformed MDP, and QLDT.

The paper's Appendix A.4-A.5: Q-learning on the sequentially transformed MDP pays for its
``n`` times longer horizon (every intermediate sub-step is one more averaged backup), while
QLDT (Algorithm 2), which backs the deterministic intermediate transitions up directly, has the
sample complexity of Q-learning on the joint MDP (Proposition A.2). Here the three learners of
:mod:`seqmarl.tabular` train on the paper's multi-task matrix game (10 tasks, one move) and its
Markov game (the same matrices, 10 moves, uniform task transitions), with the same seeds,
exploration, learning rate and discount; every ``eval_every`` real env steps the greedy joint
policy is scored exactly (the sum over the start tasks, as the paper plots) and the first
evaluation that scores the optimum is the run's samples-to-optimal.

    OMP_NUM_THREADS=1 python benchmarks/tabular.py --seeds 20 --jobs 2

Setup -> runs (one process per (game, learner, seed), interleaved) -> summary table -> JSON -> plot.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import statistics
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")

from seqmarl.envs import make
from seqmarl.tabular import LEARNERS

RESULTS = Path(__file__).resolve().parent / "results"
#: per game: the budget (real env steps) and the evaluation period, sized so that every learner
#: gets there on every seed with room to spare
GAMES: dict[str, dict[str, int]] = {
    "matrix-multitask": {"budget": 20_000, "eval_every": 50},
    "matrix-markov": {"budget": 300_000, "eval_every": 500},
}
NAMES = {"joint": "Q-learning, joint MDP", "transformed": "Q-learning, transformed MDP", "qldt": "QLDT (Algorithm 2)"}
#: QLDT dashed over a wide joint line: where they coincide (seed by seed, here) both stay visible
STYLES: dict[str, dict[str, Any]] = {
    "joint": {"linewidth": 4, "alpha": 0.45, "color": "tab:blue"},
    "transformed": {"linewidth": 1.6, "color": "tab:orange"},
    "qldt": {"linewidth": 1.6, "linestyle": "--", "color": "tab:green"},
}


# ------------------------------------------------------------------ one run


def run_one(game: str, learner: str, seed: int, settings: dict[str, Any]) -> dict[str, Any]:
    """Train one learner on one seed until its greedy policy is optimal (or the budget ends)."""
    kwargs = {k: settings[k] for k in ("budget", "eval_every", "epsilon", "learning_rate", "gamma")}
    if learner != "joint":
        kwargs["exploration"] = settings["exploration"]
    wall, cpu = time.perf_counter(), time.process_time()
    result = LEARNERS[learner](lambda: make(game), seed=seed, stop_at_optimum=True, **kwargs)
    record = result.to_dict()
    del record["evaluations"]  # the JSON keeps what the table and the plot need
    record.update(game=game, wall_s=round(time.perf_counter() - wall, 3), cpu_s=round(time.process_time() - cpu, 3))
    return record


# ------------------------------------------------------------------ summary


def _quantile(values: list[float], q: float) -> float:
    """Linearly interpolated quantile, where unsolved runs are +inf (so a median can be "not reached")."""
    ordered = sorted(values)
    position = q * (len(ordered) - 1)
    low = math.floor(position)
    fraction = position - low
    if fraction == 0:
        return ordered[low]
    if math.isinf(ordered[low + 1]):
        return math.inf
    return ordered[low] + (ordered[low + 1] - ordered[low]) * fraction


def summarize(records: list[dict[str, Any]], learners: list[str]) -> list[dict[str, Any]]:
    """One row per (game, learner): samples-to-optimal quantiles, and per seed against joint Q-learning.

    The seeds are paired: a seed fixes the env's task draws for every learner, and with
    ``--epsilon 1`` the explored joint actions too (see :class:`seqmarl.tabular.JointQTable`).
    """
    rows = []
    for game in dict.fromkeys(r["game"] for r in records):
        by_learner = {
            learner: sorted(
                (r for r in records if r["game"] == game and r["learner"] == learner), key=lambda r: r["seed"]
            )
            for learner in learners
        }
        samples = {
            learner: [math.inf if r["samples_to_optimal"] is None else float(r["samples_to_optimal"]) for r in runs]
            for learner, runs in by_learner.items()
        }
        joint = samples.get("joint")
        for learner, runs in by_learner.items():
            if not runs:
                continue
            own = samples[learner]
            median = _quantile(own, 0.5)
            row: dict[str, Any] = {
                "game": game,
                "learner": learner,
                "seeds": len(runs),
                "reached": sum(not math.isinf(s) for s in own) / len(runs),
                "median": median,
                "q25": _quantile(own, 0.25),
                "q75": _quantile(own, 0.75),
                "optimum": runs[0]["optimum"],
                "budget": runs[0]["budget"],
                "samples_to_optimal": [r["samples_to_optimal"] for r in runs],
                "table_size_median": statistics.median(r["table_size"] for r in runs),
                "cpu_s": round(sum(r["cpu_s"] for r in runs), 1),
            }
            if joint is not None and len(joint) == len(own):
                joint_median = _quantile(joint, 0.5)
                row["median_vs_joint"] = median / joint_median if math.isfinite(median * joint_median) else None
                row["seeds_slower_equal_faster_than_joint"] = [
                    sum(a > b for a, b in zip(own, joint, strict=True)),
                    sum(a == b for a, b in zip(own, joint, strict=True)),
                    sum(a < b for a, b in zip(own, joint, strict=True)),
                ]
            rows.append(row)
    return rows


def _steps(value: float) -> str:
    return "not reached" if math.isinf(value) else f"{value:,.0f}"


def print_table(rows: list[dict[str, Any]]) -> None:
    header = (
        f"| {'game (optimum)':<24} | {'learner':<28} | {'reached':>7} | {'median':>9} | {'IQR':>19} | "
        f"{'x joint':>7} | {'seeds >/=/< joint':>17} | {'Q entries':>9} |"
    )
    print(header)
    print("|" + "|".join("-" * (len(part)) for part in header.split("|")[1:-1]) + "|")
    for row in rows:
        iqr = f"{_steps(row['q25'])} - {_steps(row['q75'])}"
        ratio = "" if row.get("median_vs_joint") is None else f"{row['median_vs_joint']:.2f}"
        paired = "/".join(str(n) for n in row.get("seeds_slower_equal_faster_than_joint", []))
        game = f"{row['game']} ({row['optimum']:g})"
        print(
            f"| {game:<24} | {NAMES[row['learner']]:<28} | {row['reached']:>7.0%} | {_steps(row['median']):>9} | "
            f"{iqr:>19} | {ratio:>7} | {paired:>17} | {row['table_size_median']:>9,.0f} |"
        )


# ------------------------------------------------------------------ plot


def plot(rows: list[dict[str, Any]], subtitle: str, path: Path) -> None:
    """Per game, the fraction of seeds whose greedy policy has reached the optimum, against real env steps."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    games = list(dict.fromkeys(r["game"] for r in rows))
    fig, axes = plt.subplots(1, len(games), figsize=(5.5 * len(games), 3.8), squeeze=False)
    for ax, game in zip(axes[0], games, strict=True):
        for row in (r for r in rows if r["game"] == game):
            reached = sorted(s for s in row["samples_to_optimal"] if s is not None)
            xs = [0, *reached, row["budget"]]
            ys = [0.0, *((i + 1) / row["seeds"] for i in range(len(reached))), len(reached) / row["seeds"]]
            ax.step(
                xs,
                ys,
                where="post",
                label=f"{NAMES[row['learner']]} (median {_steps(row['median'])})",
                **STYLES[row["learner"]],
            )
        ax.set_title(f"{game}: greedy joint policy optimal ({rows[0]['seeds']} seeds)\n{subtitle}", fontsize=10)
        ax.set_xlabel("real env steps (samples)")
        ax.set_ylabel("fraction of seeds at the optimum")
        reached = [s for r in rows if r["game"] == game for s in r["samples_to_optimal"] if s is not None]
        ax.set_xlim(0, 1.1 * max(reached, default=rows[0]["budget"]))
        ax.set_ylim(0, 1.02)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="upper left")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


# ------------------------------------------------------------------ main


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    parser.add_argument("--seeds", type=int, default=20, help="seeds per (game, learner) (default 20)")
    parser.add_argument("--games", nargs="+", default=list(GAMES), choices=list(GAMES), help="games (default both)")
    parser.add_argument("--learners", nargs="+", default=list(LEARNERS), choices=list(LEARNERS))
    parser.add_argument(
        "--budget", type=int, default=None, help="real env steps per run (default: 20,000 multi-task, 300,000 Markov)"
    )
    parser.add_argument("--eval-every", type=int, default=None, help="real steps between evaluations (50 / 500)")
    parser.add_argument(
        "--epsilon", type=float, default=1.0, help="epsilon-greedy epsilon (default 1: uniform exploration)"
    )
    parser.add_argument("--learning-rate", type=float, default=0.5, help="Q-learning step size (default 0.5)")
    parser.add_argument("--gamma", type=float, default=1.0, help="discount per real step (default 1)")
    parser.add_argument(
        "--exploration",
        choices=["round", "sub_step"],
        default="round",
        help="the transformed learners' epsilon-greedy: per round (as the joint one) or per sub-step",
    )
    parser.add_argument("--jobs", type=int, default=2, help="worker processes (default 2)")
    parser.add_argument("--out", type=Path, default=RESULTS / "tabular.json", help="JSON results")
    parser.add_argument("--plot", type=Path, default=RESULTS / "tabular.png", help="PNG figure")
    parser.add_argument("--from-json", type=Path, default=None, help="print and plot an earlier --out (no runs)")
    return parser.parse_args(argv)


def _subtitle(settings: dict[str, Any]) -> str:
    first = next(iter(settings.values()))
    return (
        f"epsilon {first['epsilon']:g} ({first['exploration']}), learning rate {first['learning_rate']:g}, "
        f"gamma {first['gamma']:g}; exact greedy scores"
    )


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    if args.from_json is not None:
        report = json.loads(args.from_json.read_text())
        rows = summarize(
            report["runs"], [name for name in LEARNERS if any(r["learner"] == name for r in report["runs"])]
        )
        print_table(rows)
        plot(rows, _subtitle(report["settings"]), args.plot)
        print(f"wrote {args.plot}")
        return 0
    settings = {
        game: {
            "budget": args.budget or GAMES[game]["budget"],
            "eval_every": args.eval_every or GAMES[game]["eval_every"],
            "epsilon": args.epsilon,
            "learning_rate": args.learning_rate,
            "gamma": args.gamma,
            "exploration": args.exploration,
        }
        for game in args.games
    }
    # Seed-major order: a slow spell of the shared machine hits every learner alike.
    jobs = [(game, learner, seed) for game in args.games for seed in range(args.seeds) for learner in args.learners]
    wall = time.perf_counter()
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        futures = [pool.submit(run_one, game, learner, seed, settings[game]) for game, learner, seed in jobs]
        records = [future.result() for future in futures]
    wall = time.perf_counter() - wall

    rows = summarize(records, args.learners)
    print_table(rows)
    cpu = sum(r["cpu_s"] for r in records)
    print(f"\n{len(records)} runs, {cpu:.0f} s CPU, {wall:.0f} s wall ({args.jobs} processes)")

    args.out.parent.mkdir(parents=True, exist_ok=True)
    report = {
        "command": "python " + " ".join([Path(sys.argv[0]).as_posix(), *(sys.argv[1:] if argv is None else argv)]),
        "settings": settings,
        "python": platform.python_version(),
        "cpu_s": round(cpu, 1),
        "wall_s": round(wall, 1),
        "summary": [{k: (None if isinstance(v, float) and math.isinf(v) else v) for k, v in r.items()} for r in rows],
        "runs": records,
    }
    args.out.write_text(json.dumps(report, indent=1) + "\n")
    plot(rows, _subtitle(settings), args.plot)
    print(f"wrote {args.out} and {args.plot}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
