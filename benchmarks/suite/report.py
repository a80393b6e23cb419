"""``--report``: the finished runs gathered per task and method, compared, aggregated over tasks;
the JSON, the tables (:mod:`benchmarks.suite.tables`) and the figures."""

from __future__ import annotations

import dataclasses
import json
import platform
import sys
from pathlib import Path
from typing import Any

import numpy as np

from .baseline import cached_random_return
from .curves import curve_band, plot_bands, run_curves
from .methods import METHOD_NAMES, METHODS, method_label, zoo_method
from .references import PUBLISHED, TARGETS, target_entry
from .runs import UNLABELLED
from .stats import (
    VERDICT_RULE,
    aggregate,
    counted,
    normalised_matrices,
    plot_aggregate,
    probability_of_improvement,
    seed_estimates,
    seeds_text,
)
from .tables import (
    diagnostics_rows,
    headline_rows,
    headline_table,
    markdown_table,
    print_table,
    targets_rows,
    targets_table,
    write_csv,
)
from .tasks import STOCHASTIC, TASKS, Task


def command_line() -> str:
    """The command that runs this process, as the JSON files record it."""
    return " ".join(["OMP_NUM_THREADS=1", "python", "-m", "benchmarks.suite", *sys.argv[1:]])


def final_of(result: dict[str, Any], mode: str) -> dict[str, Any] | None:
    """A result.json's final evaluation of ``mode`` (``None``: the run predates sampled evaluations)."""
    return result if mode == "greedy" else result.get(STOCHASTIC)


def method_rows(folder: Path, mode: str, task: Task | None = None) -> dict[str, Any]:
    """Per method over seeds, of the ``mode`` final evaluations: mean, std, IQM and their 95 % CIs,
    win rate, time per real step; with ``task``, ``tppo-paper`` where the entry is the paper's T-PPO
    is the ``tppo`` row (the same runs)."""
    rows: dict[str, Any] = {}
    for method in METHODS:
        results = [json.loads(p.read_text()) for p in sorted((folder / method).glob("*/result.json"))]
        evaluations = [final_of(r, mode) for r in results]
        if not results or any(e is None for e in evaluations):
            continue
        finals = [e["return_mean"] for e in evaluations if e is not None]
        wins = [e["win_rate"] for e in evaluations if e is not None and e.get("win_rate") is not None]
        walls = [r["train_wall_s"] / r["real_steps"] for r in results if "train_wall_s" in r]
        cpus = [r["train_cpu_s"] for r in results if "train_cpu_s" in r]
        rows[method] = {
            "mean": float(np.mean(finals)),
            "std": float(np.std(finals)),
            "seeds": len(finals),
            "per_seed": finals,
            "win_rate": float(np.mean(wins)) if wins else None,
            "win_rate_per_seed": wins if wins else None,
            "wall_ms_per_real_step": 1e3 * float(np.median(walls)) if walls else None,
            "train_cpu_s": float(np.median(cpus)) if cpus else None,
            "cpu_hours": sum(cpus) / 3600,  # training, without the curve's and the final evaluations
            "real_steps": results[0]["real_steps"],
            **seed_estimates(finals),
            "labels": sorted({r.get("label", UNLABELLED) for r in results}),
        }
        # one configuration per method: seeds of different settings or budgets (in the fingerprint) must
        # not be pooled; the real steps trained overshoot the budget by a few where rounds end late
        for key in ("label", "config_fingerprint"):
            found = {str(r.get(key, "none recorded")) for r in results}
            if len(found) > 1:
                raise ValueError(
                    f"{folder / method}: its runs differ in {key} ({sorted(found)}); move the runs "
                    "of the other configuration away."
                )
    # the paper's T-PPO is the shipped one where every shipped run recorded no addition
    if "tppo" in rows and "tppo-paper" not in rows and rows["tppo"]["labels"] == ["T-PPO"]:
        rows["tppo-paper"] = {**rows["tppo"], "same_runs_as": "tppo"}
    return rows


def improvements(rows: dict[str, Any], zoo: str) -> dict[str, Any]:
    """The zoo T-PPO's probability of improvement over every other trained method, and its verdict
    against the shared route (``improvement``, ``tppo_vs_shared``; empty without the zoo T-PPO)."""
    if zoo not in rows:
        return {}
    found = {
        m: probability_of_improvement(rows[zoo]["per_seed"], row["per_seed"])
        for m, row in rows.items()
        if m not in (zoo, "distilled") and row.get("same_runs_as") != zoo
    }
    return {"improvement": found, **({"tppo_vs_shared": found["shared"]["verdict"]} if "shared" in found else {})}


def compare(folder: Path, rows: dict[str, Any], zoo: str, random: float | None, mode: str) -> dict[str, Any]:
    """The zoo T-PPO against every other trained method (probability of improvement and verdict,
    :data:`~benchmarks.suite.stats.VERDICT_RULE`), the paper's T-PPO against the shared route, and the zoo
    T-PPO against its distilled students (gap)."""
    entry: dict[str, Any] = improvements(rows, zoo)
    if "tppo-paper" in rows and "shared" in rows:
        paper = probability_of_improvement(rows["tppo-paper"]["per_seed"], rows["shared"]["per_seed"])
        entry["tppo_paper_vs_shared"] = paper["verdict"]
        entry["tppo_paper_improvement_over_shared"] = paper
    if zoo in rows and "distilled" in rows:
        gap = rows[zoo]["mean"] - rows["distilled"]["mean"]
        span = rows[zoo]["mean"] - (random or 0.0)
        episodes = [
            r
            for p in sorted((folder / zoo).glob("*/result.json"))
            for r in (final_of(json.loads(p.read_text()), mode) or {}).get("returns", [])
        ]
        resolution = 2 * float(np.std(episodes) / np.sqrt(len(episodes))) if episodes else 0.0
        # normalised by T-PPO's gain over random: undefined where T-PPO is not above random by more
        # than two standard errors of its mean return (RWARE: one delivery in 15 episodes), where the
        # ratio would be noise
        entry["distill_gap"] = gap / span if random is not None and span > max(resolution, 1e-9) else None
        # paired: teacher and student play the same evaluation episodes (same seeds), so the
        # per-episode differences are free of the episodes' own spread
        pairs = []
        for seed_run in sorted((folder / "distilled").glob("*/result.json")):
            student = final_of(json.loads(seed_run.read_text()), mode)
            teacher_file = folder / zoo / seed_run.parent.name / "result.json"
            teacher = final_of(json.loads(teacher_file.read_text()), mode) if teacher_file.is_file() else None
            if student is not None and teacher is not None:
                pairs += list(np.subtract(teacher["returns"], student["returns"]))
        if pairs and entry["distill_gap"] is not None:
            entry["distill_gap_se"] = float(np.std(pairs) / np.sqrt(len(pairs)) / span)
    return entry


def restated(entry: dict[str, Any], task: Task) -> dict[str, Any]:
    """A kept task's entry (runs not under the log folder) with this report's statistics and labels,
    recomputed from its per-seed scores (the distillation gap and the curves stay as they were)."""
    views = [entry, *([entry["other"]] if "other" in entry else [])]
    zoo = entry.get("zoo_method", "tppo")
    for view in views:
        rows = view["methods"]
        for row in rows.values():
            row.update(seed_estimates(row["per_seed"]))
        view.update(improvements(rows, zoo))
    # labels as the runs recorded them; runs of an older report recorded none, and today's entry may
    # not be what they trained: they are named as such, and no paper column is made from them
    entry["labels"] = entry.get("labels") or dict.fromkeys(entry["methods"], UNLABELLED)
    return entry


def references(task_name: str, folder: Path, rows: dict[str, Any], zoo: str) -> dict[str, Any]:
    """The task's target for the zoo T-PPO (met or not, when the curve first reached it) and the
    published numbers beside it (:mod:`benchmarks.suite.references`)."""
    entry: dict[str, Any] = {}
    target = TARGETS.get(task_name)
    if target is not None and zoo in rows:
        finals = rows[zoo]["per_seed"] if target.metric == "return" else rows[zoo].get("win_rate_per_seed")
        if finals:
            entry["target"] = target_entry(target, finals, run_curves(folder / zoo, target.metric))
    if task_name in PUBLISHED:
        entry["published"] = [dataclasses.asdict(p) for p in PUBLISHED[task_name]]
    return entry


def cpu_hours(table: dict[str, Any]) -> dict[str, Any]:
    """The CPU-hours of training per method over the report's tasks, and in all (``train_cpu_s``
    summed over the runs; the evaluations not counted)."""
    methods: dict[str, float] = {}
    for entry in table.values():
        for method, row in entry["methods"].items():
            if not row.get("same_runs_as"):
                methods[method] = methods.get(method, 0.0) + row.get("cpu_hours", 0.0)
    return {"methods": methods, "total": sum(methods.values())}


def target_level(task_name: str) -> dict[str, float]:
    """The task's return target as a level of its figure (a win-rate target is not on the return axis)."""
    target = TARGETS.get(task_name)
    return {f"target: {target.text}": target.threshold} if target and target.metric == "return" else {}


def report(root: Path, out: Path, figures: Path, timing_file: Path) -> dict[str, Any]:
    """Gather the finished runs (and the interleaved timings, if measured): table, JSON, learning curves.

    Each task's entry holds its ``eval_policy``'s rows, verdict and distillation gap; ``other``
    holds the same for the other evaluation mode.
    """
    timings = json.loads(timing_file.read_text())["tasks"] if timing_file.is_file() else {}
    # a task whose runs are not under `root` keeps its entry of the report already in `out` (a task
    # rerun at another budget, or in another environment, does not erase the others), marked so
    previous = json.loads(out.read_text())["tasks"] if out.is_file() else {}
    table: dict[str, Any] = {}
    for task_name, task in TASKS.items():
        folder = root / task_name
        if not folder.is_dir():
            if task_name in previous:
                kept = {**previous[task_name], "runs": previous[task_name].get("runs", f"kept from {out}")}
                if task_name in timings:  # timed again since: the interleaved medians to report
                    kept["wall_ratio_tppo_over_shared"] = timings[task_name]["ratio"]
                    kept["timing"] = timings[task_name]
                table[task_name] = restated(kept, task)
            continue
        mode, other = task.eval_policy, "stochastic" if task.eval_policy == "greedy" else "greedy"
        rows = method_rows(folder, mode, task)
        entry: dict[str, Any] = {
            "env_id": task.env_id,
            "team_reward": task.team_reward,
            "eval_policy": mode,
            "labels": {m: method_label(m, task) for m in METHODS},  # updated from the runs
            "methods": rows,
            "shared_wrappers": list(task.shared_wrappers),
            "note": task.note,
            "runs": str(folder),
        }
        for method, row in rows.items():  # the label each run recorded (its zoo entry may have changed since)
            entry["labels"][method] = row["labels"][0]
        entry["random"] = cached_random_return(folder, task)
        zoo = entry["zoo_method"] = zoo_method(task)
        entry.update(compare(folder, rows, zoo, entry["random"], mode))
        other_rows = method_rows(folder, other, task)
        if zoo in other_rows:  # runs older than the sampled evaluations have only the greedy one
            entry["other"] = {
                "eval_policy": other,
                "methods": other_rows,
                **compare(folder, other_rows, zoo, entry["random"], other),
            }
        if zoo in rows and "shared" in rows:
            t, s = rows[zoo], rows["shared"]
            if t["wall_ms_per_real_step"] and s["wall_ms_per_real_step"]:  # from the training runs: noisy
                entry["wall_ratio_in_runs"] = t["wall_ms_per_real_step"] / s["wall_ms_per_real_step"]
        if task_name in timings:  # interleaved, medians: the ratio to report
            entry["wall_ratio_tppo_over_shared"] = timings[task_name]["ratio"]
            entry["timing"] = timings[task_name]
        entry.update(references(task_name, folder, rows, zoo))
        trained = {m: run_curves(folder / m) for m in METHODS if m != "distilled"}  # distilled: one point
        bands = {m: curve_band(c) for m, c in trained.items() if c}
        if bands:
            figure = plot_bands(
                bands,
                {m: METHOD_NAMES[m] for m in bands},
                figures / f"{task_name}.png",
                f"{task_name}: {task.env_id}",
                ylabel=f"team return ({mode}; mean over seeds, 95 % CI)",
                levels=target_level(task_name),
            )
            entry["figure"] = str(figure)
        else:
            entry["figure"] = "none: no learning curves"
        target = TARGETS.get(task_name)
        if target is not None and target.metric == "win_rate":  # the target's own axis
            wins = {m: curve_band(c) for m in bands if (c := run_curves(folder / m, "win_rate"))}
            if wins:
                entry["win_rate_figure"] = str(
                    plot_bands(
                        wins,
                        {m: METHOD_NAMES[m] for m in wins},
                        figures / f"{task_name}_win_rate.png",
                        f"{task_name}: {task.env_id}",
                        ylabel=f"win rate ({mode}; mean over seeds, 95 % CI)",
                        levels={f"target: {target.text}": target.threshold},
                    )
                )
        table[task_name] = entry
    print_table(table)
    out.parent.mkdir(parents=True, exist_ok=True)
    over_tasks = aggregate_over_tasks(table, figures)
    out.with_suffix(".md").write_text(headline_table(table, over_tasks))
    out.with_name(out.stem + "_diagnostics.md").write_text(markdown_table(table))
    if any("target" in e or "published" in e for e in table.values()):  # the long runs' report
        out.with_name(out.stem + "_targets.md").write_text(targets_table(table, cpu_hours(table)))
        write_csv(out.with_name(out.stem + "_targets.csv"), targets_rows(table))
    write_csv(out.with_suffix(".csv"), headline_rows(table))  # the docs' results page reads both
    write_csv(out.with_name(out.stem + "_diagnostics.csv"), diagnostics_rows(table))
    meta = {
        "command": command_line(),
        "python": platform.python_version(),
        "machine": platform.machine(),
        "verdict_rule": VERDICT_RULE,
        "real_steps": {k: next(iter(v["methods"].values()))["real_steps"] for k, v in table.items() if v["methods"]},
        "cpu_hours": cpu_hours(table),
    }
    out.write_text(json.dumps({"meta": meta, "tasks": table, "aggregate": over_tasks}, indent=2))
    print(f"wrote {out}")
    return table


#: the headline columns: the paper's T-PPO, T-PPO as shipped, the SB3 user's shared-policy route
HEADLINE = ("tppo-paper", "tppo", "shared")
HEADLINE_LABELS = {"tppo-paper": "T-PPO (paper)", "tppo": "T-PPO as shipped", "shared": "shared PPO (SuperSuit)"}


def aggregate_over_tasks(table: dict[str, Any], figures: Path) -> dict[str, Any]:
    """rliable's aggregates of the headline methods over the tasks that have all of them.

    Scores are normalised per task from random (0) to the best headline method's mean (1); the
    seeds a method has on every task (its first ``k``) make its stratified bootstrap's runs
    (:func:`~benchmarks.suite.stats.normalised_matrices`).
    """
    tasks = [
        name
        for name, entry in table.items()
        if entry.get("random") is not None
        and all(m in entry["methods"] for m in HEADLINE)
        and max(entry["methods"][m]["mean"] for m in HEADLINE) > entry["random"]
    ]
    left_out = [name for name in table if name not in tasks]  # no paper column, no random baseline, or none above it
    if not tasks:
        return {"tasks": [], "left_out": left_out, "note": "no task has every headline method above a random baseline"}
    matrices, seeds = normalised_matrices(table, tasks, HEADLINE)
    result: dict[str, Any] = {
        "tasks": tasks,
        "left_out": left_out,
        "seeds": seeds,
        "normalisation": "random 0, best headline mean 1",
        "methods": aggregate(matrices),
    }
    figure = figures / "aggregate.png"
    try:
        title = f"{counted(len(tasks), 'task')}, {seeds_text(seeds, HEADLINE_LABELS)}"
        result["figure"] = str(plot_aggregate(matrices, HEADLINE_LABELS, figure, title))
    except ImportError as exc:  # matplotlib missing where --report runs
        result["figure"] = f"none: {exc}"
    return result
