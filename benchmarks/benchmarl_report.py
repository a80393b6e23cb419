"""T-PPO beside BenchMARL's MAPPO and IPPO on VMAS, at equal frames: the side-by-side report.

Gathers the seqmarl runs of the suite's ``benchmarl-*`` tasks (``python -m benchmarks.suite --tasks
benchmarl-balance ...``: T-PPO and the SuperSuit shared route, BenchMARL's task configs) and
BenchMARL's own runs (``benchmarks/benchmarl_vmas.py``, in BenchMARL's environment), and reports,
per task and method, the final greedy evaluation over seeds (mean and IQM with rliable's 95 %
bootstrap CIs), T-PPO's verdict against each baseline (the suite's rule,
:data:`benchmarks.suite.stats.VERDICT_RULE`), learning curves with 95 % CI bands, the CPU and wall
seconds per frame, and the frames and CPU seconds to 90 % of the best final score (from random);
over tasks, rliable's aggregate and performance profiles of the scores normalised random 0 -> best method 1.

One frame is one real env step of one copy for both sides. The evaluation is BenchMARL's for both:
10 greedy episodes of the task's ``max_steps`` (100), cut at the first done, team return = the mean
over agents of their summed rewards (seqmarl's ``team_reward="mean"``).

Run (seqmarl's environment; it reads the BenchMARL JSONs, it does not run BenchMARL)::

    OMP_NUM_THREADS=1 python -m benchmarks.benchmarl_report --suite-runs benchmarks/results/benchmarl_vmas/seqmarl \\
        --benchmarl benchmarks/results/benchmarl_vmas/benchmarl --out benchmarks/results/benchmarl_vmas.json
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.suite.baseline import cached_random_return
from benchmarks.suite.curves import Curve, curve_band, plot_bands, run_curves
from benchmarks.suite.references import Target, first_reached
from benchmarks.suite.report import command_line, cpu_hours, method_rows
from benchmarks.suite.stats import (
    VERDICT_RULE,
    aggregate,
    counted,
    normalised_matrices,
    plot_aggregate,
    probability_of_improvement,
    seed_estimates,
    seeds_text,
)
from benchmarks.suite.tasks import BENCHMARL_TASK_CONFIGS, TASKS

#: the seqmarl methods of the side-by-side (on VMAS the shipped T-PPO is the paper's: its entries add nothing)
SEQMARL_METHODS = ("tppo", "shared")
BENCHMARL_METHODS = ("mappo", "ippo")
LABELS = {
    "tppo": "T-PPO (as shipped = paper)",
    "shared": "shared PPO (SuperSuit)",
    "mappo": "MAPPO (BenchMARL)",
    "ippo": "IPPO (BenchMARL)",
}
#: each task's time-to-score threshold: this fraction of the way from random to the best method's final
#: seed mean (a score every method could be timed to; a baseline's own final score can lie below
#: random where its runs diverged)
THRESHOLD_FRACTION = 0.9


def benchmarl_runs(folder: Path) -> dict[str, list[dict[str, Any]]]:
    """BenchMARL's run JSONs of one task, per algorithm, by seed."""
    return {
        algorithm: [json.loads(p.read_text()) for p in sorted((folder / algorithm).glob("seed_*.json"))]
        for algorithm in BENCHMARL_METHODS
        if (folder / algorithm).is_dir()
    }


def benchmarl_row(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """Over seeds: the final evaluation (mean of its episodes) and the cost, as :func:`method_rows` gives seqmarl's."""
    # a failed run (benchmarl_vmas.py records it) scores its last evaluation before the failure
    finals = [float(np.mean(r["curve"]["returns"][-1])) for r in runs]
    failed = [r for r in runs if r.get("failure")]
    frames = {int(r["frames"]) for r in runs}
    if len(frames) != 1:
        raise ValueError(f"BenchMARL runs of different budgets {sorted(frames)}: move one budget's runs away.")
    (budget,) = frames
    # per frame it collected, as the CPU: a diverged run stopped short of the budget
    training_wall = [
        (r["timers_s"]["collection_time"] + r["timers_s"]["training_time"]) / frames_done(r)
        for r in runs
        if r.get("timers_s")
    ]
    return {
        "mean": float(np.mean(finals)),
        "std": float(np.std(finals)),
        "seeds": len(finals),
        "per_seed": finals,
        "seed_ids": [int(r["seed"]) for r in runs],
        "real_steps": budget,
        # the process's CPU: BenchMARL's own evaluations (vectorised, a few % of its wall) and set-up included
        "cpu_ms_per_frame": 1e3 * float(np.median([r["cpu_s"] / frames_done(r) for r in runs])),
        "cpu_hours": sum(r["cpu_s"] for r in runs) / 3600,  # whole processes
        "failed_seeds": [int(r["seed"]) for r in failed],
        "failures": {int(r["seed"]): r["failure"] for r in failed},
        "train_wall_ms_per_frame": 1e3 * float(np.median(training_wall)) if training_wall else None,
        "versions": runs[0]["versions"],
        **seed_estimates(finals),
    }


def frames_done(run: Mapping[str, Any]) -> int:
    """The frames a BenchMARL run collected: its budget, or as far as it got before it failed."""
    failure = run.get("failure")
    return int(failure["frames_done"]) if failure else int(run["frames"])


def benchmarl_curves(runs: list[dict[str, Any]]) -> list[Curve]:
    """Every seed's curve: (frames, mean evaluation return); a failed run's last evaluation is carried
    forward to the frames the others evaluated at and to the budget, as its final score is."""
    curves = []
    everyone = sorted({int(f) for r in runs for f in r["curve"]["frames"]} | {int(r["frames"]) for r in runs})
    for r in runs:
        frames = np.asarray(r["curve"]["frames"])
        values = np.asarray([np.mean(x) for x in r["curve"]["returns"]])
        if r.get("failure"):
            later = np.asarray([f for f in everyone if f > frames[-1]], dtype=frames.dtype)
            frames, values = np.r_[frames, later], np.r_[values, np.full(len(later), values[-1])]
        curves.append((frames, values))
    return curves


def time_to_score(
    band: Mapping[str, list[float]],
    threshold: float,
    cpu_ms_per_frame: float | None,
    wall_ms_per_frame: float | None = None,
) -> dict[str, Any]:
    """The first evaluated frame where the seeds' mean reaches ``threshold``, and its CPU and training
    wall seconds (the method's median cost per frame times the frames)."""
    target = Target(threshold, "return", "time to score")
    frame = first_reached(np.array(band["frames"]), np.array(band["mean"]), target)
    if frame is None:
        return {"frames": None, "cpu_s": None, "wall_s": None}
    return {
        "frames": frame,
        "cpu_s": None if cpu_ms_per_frame is None else frame * cpu_ms_per_frame / 1e3,
        "wall_s": None if wall_ms_per_frame is None else frame * wall_ms_per_frame / 1e3,
    }


def task_entry(task_name: str, suite_folder: Path, benchmarl_folder: Path, figures: Path) -> dict[str, Any]:
    """One task: every method's row and curve, T-PPO's verdicts, the time to 90 % of the best score."""
    task = TASKS[task_name]
    rows: dict[str, Any] = {}
    curves: dict[str, list[Curve]] = {}
    if suite_folder.is_dir():
        for method, row in method_rows(suite_folder, "greedy", task).items():
            if method in SEQMARL_METHODS:
                rows[method] = {  # cpu_hours: training only, the suite's evaluations are not in train_cpu_s
                    **row,
                    "cpu_ms_per_frame": 1e3 * row["train_cpu_s"] / row["real_steps"] if row["train_cpu_s"] else None,
                    "train_wall_ms_per_frame": row["wall_ms_per_real_step"],
                }
                curves[method] = run_curves(suite_folder / method)
    for algorithm, runs in benchmarl_runs(benchmarl_folder).items():
        if runs:
            rows[algorithm] = benchmarl_row(runs)
            curves[algorithm] = benchmarl_curves(runs)
    entry: dict[str, Any] = {
        "env_id": task.env_id,
        "env_kwargs": task.env_kwargs,
        "methods": rows,
        "labels": {m: LABELS[m] for m in rows},
        "random": cached_random_return(suite_folder, task) if suite_folder.is_dir() else None,
    }
    if "tppo" in rows:
        entry["tppo_vs"] = {
            m: probability_of_improvement(rows["tppo"]["per_seed"], row["per_seed"])
            for m, row in rows.items()
            if m != "tppo"
        }
    bands = {m: curve_band(c) for m, c in curves.items() if c}
    entry["curves"] = bands
    if rows and entry["random"] is not None:
        best = max(rows, key=lambda m: rows[m]["mean"])
        threshold = entry["random"] + THRESHOLD_FRACTION * (rows[best]["mean"] - entry["random"])
        entry["time_to_score"] = {
            "threshold": threshold,
            "of": f"{100 * THRESHOLD_FRACTION:.0f} % of the way from random to {LABELS[best]}'s final mean",
            "methods": {
                m: time_to_score(b, threshold, rows[m].get("cpu_ms_per_frame"), rows[m].get("train_wall_ms_per_frame"))
                for m, b in bands.items()
            },
        }
    if bands:
        figure = plot_bands(
            bands,
            LABELS,
            figures / f"{task_name}.png",
            f"{task_name} ({task.env_id})",
            xlabel="frames (real env steps of one copy)",
            ylabel="team return (greedy, mean over seeds, 95 % CI)",
        )
        entry["figure"] = str(figure)
    return entry


def aggregate_over_tasks(table: Mapping[str, Any], figures: Path) -> dict[str, Any]:
    """rliable's aggregate of the methods every task has, normalised random 0 -> best method's mean 1."""
    methods = [m for m in (*SEQMARL_METHODS, *BENCHMARL_METHODS) if all(m in e["methods"] for e in table.values())]
    tasks = [
        n
        for n, e in table.items()
        if e.get("random") is not None and methods and max(e["methods"][m]["mean"] for m in methods) > e["random"]
    ]
    left_out = [n for n in table if n not in tasks]  # no random baseline, or no method above it
    if len(methods) < 2 or not tasks:
        return {
            "tasks": [],
            "left_out": left_out,
            "note": "fewer than two methods with runs on every task above random",
        }
    matrices, seeds = normalised_matrices(table, tasks, methods)
    result: dict[str, Any] = {
        "tasks": tasks,
        "left_out": left_out,
        "seeds": seeds,
        "normalisation": "random 0, best method's mean 1",
        "methods": aggregate(matrices),
    }
    title = f"VMAS, BenchMARL task configs: {counted(len(tasks), 'task')}, {seeds_text(seeds, LABELS)}"
    result["figure"] = str(plot_aggregate(matrices, LABELS, figures / "aggregate.png", title))
    return result


def _cell(row: Mapping[str, Any] | None) -> str:
    if row is None:
        return "-"
    ci = row.get("mean_ci")
    cell = f"{row['mean']:.3g}" + (f" [{ci[0]:.3g}, {ci[1]:.3g}]" if ci else "")
    failed = row.get("failed_seeds")
    failures = f", {len(failed)} diverged: their last evaluation" if failed else ""
    return cell + f" ({row['seeds']} seed{'s' if row['seeds'] != 1 else ''}{failures})"


def headline_rows(table: Mapping[str, Any]) -> tuple[list[str], list[list[str]]]:
    """The side-by-side table's header and rows: final greedy return per method, T-PPO's verdicts."""
    methods = [*SEQMARL_METHODS, *BENCHMARL_METHODS]
    header = ["task", "frames", "random", *(LABELS[m] for m in methods), "T-PPO vs MAPPO", "T-PPO vs IPPO"]
    rows = []
    for name, entry in table.items():
        found = entry["methods"]
        frames = f"{next(iter(found.values()))['real_steps']:,}" if found else "-"
        verdicts = []
        for baseline in BENCHMARL_METHODS:
            versus = entry.get("tppo_vs", {}).get(baseline)
            verdicts.append(
                "-" if versus is None else f"{versus['verdict']} (P = {versus['p']:.2f}, p = {versus['p_value']:.3f})"
            )
        random = "-" if entry.get("random") is None else f"{entry['random']:.3g}"
        rows.append([name, frames, random, *(_cell(found.get(m)) for m in methods), *verdicts])
    return header, rows


def _per_frame(row: Mapping[str, Any] | None) -> str:
    """``CPU (wall)`` milliseconds per frame of a method's row, ``-`` where it has none."""
    if not row or row.get("cpu_ms_per_frame") is None:
        return "-"
    wall = row.get("train_wall_ms_per_frame")
    return f"{row['cpu_ms_per_frame']:.2f}" + ("" if wall is None else f" ({wall:.2f})")


def _time_to_score_cell(reached: Mapping[str, Any] | None) -> str:
    """``frames (CPU s, wall s)`` of a method's time to score."""
    if reached is None:
        return "-"
    if reached["frames"] is None:
        return "not reached"
    units = (("cpu_s", "CPU s"), ("wall_s", "wall s"))
    costs = [f"{reached[k]:,.0f} {unit}" for k, unit in units if reached.get(k) is not None]  # 0 s is a cost
    return f"{reached['frames']:,}" + (f" ({', '.join(costs)})" if costs else "")


def cost_rows(table: Mapping[str, Any]) -> tuple[list[str], list[list[str]]]:
    """CPU (training wall) milliseconds per frame, medians over seeds, and the frames (CPU and wall
    seconds) to 90 % of the best final score, per method."""
    methods = [*SEQMARL_METHODS, *BENCHMARL_METHODS]
    header = [
        "task",
        *(f"{LABELS[m]}: ms / frame, CPU (wall)" for m in methods),
        *(f"{LABELS[m]}: frames to {100 * THRESHOLD_FRACTION:.0f} % of the best (CPU s, wall s)" for m in methods),
    ]
    rows = []
    for name, entry in table.items():
        found = entry["methods"]
        reached = entry.get("time_to_score", {}).get("methods", {})
        costs = [_per_frame(found.get(m)) for m in methods]
        rows.append([name, *costs, *(_time_to_score_cell(reached.get(m)) for m in methods)])
    return header, rows


def write_csv(path: Path, table: tuple[list[str], list[list[str]]]) -> None:
    import csv

    with path.open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(table[0])
        writer.writerows(table[1])


def markdown(table: Mapping[str, Any], over_tasks: Mapping[str, Any]) -> str:
    """The side-by-side table and the cost table in markdown, the aggregate, the verdict rule."""
    lines = []
    for header, rows in (headline_rows(table), cost_rows(table)):
        lines += ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
        lines += ["| " + " | ".join(row) + " |" for row in rows]
        lines.append("")
    if over_tasks.get("methods"):
        lines.append(
            f"Aggregate over {counted(len(over_tasks['tasks']), 'task')}, {seeds_text(over_tasks['seeds'], LABELS)} "
            "(normalised random 0 -> best method 1), IQM [95 % CI]: "
            + "; ".join(
                f"{LABELS[m]} {v['iqm']['point']:.2f} [{v['iqm']['ci'][0]:.2f}, {v['iqm']['ci'][1]:.2f}]"
                for m, v in over_tasks["methods"].items()
            )
        )
        lines.append("")
    hours = cpu_hours(table)
    lines.append(
        f"CPU-hours of these runs: {hours['total']:.2f} ("
        + ", ".join(f"{LABELS[m]} {h:.2f}" for m, h in hours["methods"].items())
        + "; seqmarl's training without its evaluations, BenchMARL's whole processes)."
    )
    lines.append("")
    lines.append(VERDICT_RULE)
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.benchmarl_report", description=__doc__.split("\n")[0])
    results = Path(__file__).parent / "results"
    parser.add_argument("--suite-runs", type=Path, default=results / "benchmarl_vmas" / "seqmarl")
    parser.add_argument("--benchmarl", type=Path, default=results / "benchmarl_vmas" / "benchmarl")
    parser.add_argument("--out", type=Path, default=results / "benchmarl_vmas.json")
    parser.add_argument("--figures", type=Path, default=results / "benchmarl_vmas")
    args = parser.parse_args(argv)
    table = {}
    for name in BENCHMARL_TASK_CONFIGS:
        suite_folder, benchmarl_folder = args.suite_runs / f"benchmarl-{name}", args.benchmarl / name
        if suite_folder.is_dir() or benchmarl_folder.is_dir():
            table[f"benchmarl-{name}"] = task_entry(f"benchmarl-{name}", suite_folder, benchmarl_folder, args.figures)
    if not table:
        parser.error(f"no runs under {args.suite_runs} or {args.benchmarl}")
    over_tasks = aggregate_over_tasks(table, args.figures)
    text = markdown(table, over_tasks)
    print(text)
    meta = {
        "command": command_line().replace("benchmarks.suite", "benchmarks.benchmarl_report"),
        "verdict_rule": VERDICT_RULE,
        "cpu_hours": cpu_hours(table),
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"meta": meta, "tasks": table, "aggregate": over_tasks}, indent=2, default=str))
    args.out.with_suffix(".md").write_text(text)
    write_csv(args.out.with_suffix(".csv"), headline_rows(table))  # the docs' Benchmarks page reads both
    write_csv(args.out.with_name(args.out.stem + "_cost.csv"), cost_rows(table))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
