"""The report's tables: the README's headline table and the docs' diagnostics, in markdown and CSV."""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Any

from .methods import METHOD_NAMES, METHODS
from .references import Published
from .runs import UNLABELLED
from .stats import VERDICT_RULE, counted, seeds_text
from .tasks import TASKS


def _estimate_cell(row: dict[str, Any] | None, label: str | None = None) -> str:
    """``mean [95 % CI]`` over seeds (the seed count where it is below 5), ``-`` for no runs."""
    if row is None:
        return "-"
    ci = row.get("mean_ci")
    cell = f"{row['mean']:.3g}" + (f" [{ci[0]:.3g}, {ci[1]:.3g}]" if ci else f" ± {row['std']:.2g}")
    if row.get("win_rate") is not None:
        cell += f", {100 * row['win_rate']:.0f} % won"
        reported = row.get("win_rate_per_seed")
        if reported is not None and len(reported) < row["seeds"]:  # runs from before their env reported one
            cell += f" over {counted(len(reported), 'seed')}"
    if row["seeds"] < 5:
        cell += f" ({counted(row['seeds'], 'seed')})"
    if row.get("same_runs_as"):
        cell = "= T-PPO as shipped"
    return cell + (f" ({label})" if label else "")


Table = tuple[list[str], list[list[str]]]


def headline_rows(table: dict[str, Any]) -> Table:
    """The README's table: task, budget, random, the three headline methods, T-DQN where the suite ran
    it (``-`` elsewhere; :class:`~seqmarl.algos.MaskableDQN` on masked tasks), the verdict (rliable CIs)."""
    header = [
        "task (evaluation)",
        "real steps",
        "random",
        "T-PPO (paper)",
        "T-PPO as shipped",
        "T-DQN",
        "shared PPO (SuperSuit)",
        "shipped vs shared: P(improvement) [95 % CI]",
    ]
    lines = []
    for name, entry in table.items():
        rows = entry["methods"]
        real = next(iter(rows.values()))["real_steps"] if rows else 0
        rand = "-" if entry.get("random") is None else f"{entry['random']:.3g}"
        zoo = entry.get("zoo_method", "tppo")  # the method the verdict compares
        shipped = entry.get("labels", {}).get(zoo, "T-PPO")
        added = (
            shipped.removeprefix("T-PPO + ")
            if shipped.startswith("T-PPO + ")
            else (None if shipped == "T-PPO" else shipped)
        )
        improvement = entry.get("improvement", {}).get("shared")
        verdict_cell = (
            "-"
            if improvement is None
            else (
                f"**{improvement['verdict']}**: {improvement['p']:.2f} [{improvement['ci'][0]:.2f}, "
                f"{improvement['ci'][1]:.2f}]"
            )
        )
        lines.append(
            [
                f"{name} ({entry.get('eval_policy', 'greedy')})",
                f"{real:,}",
                rand,
                _estimate_cell(rows.get("tppo-paper")),
                _estimate_cell(rows.get(zoo), added and (added if added == UNLABELLED else "+ " + added)),
                _estimate_cell(rows.get("tdqn"), "masked" if name in TASKS and TASKS[name].masked else None),
                _estimate_cell(rows.get("shared")),
                verdict_cell,
            ]
        )
    return header, lines


def headline_notes(over_tasks: dict[str, Any]) -> list[str]:
    """What the headline table's cells and verdicts mean, and the aggregate over tasks."""
    notes = [
        VERDICT_RULE,
        "Cells: mean over seeds [95 % bootstrap CI of the mean] (rliable); the IQMs and every "
        "method's row are in the JSON and in the diagnostics table.",
    ]
    methods = over_tasks.get("methods")
    if methods:
        notes.append(
            f"Over {counted(len(over_tasks['tasks']), 'task')} ({', '.join(over_tasks['tasks'])}; "
            f"{seeds_text(over_tasks['seeds'], {})}, normalised random 0 "
            "-> best headline mean 1), IQM [95 % CI]: "
            + "; ".join(
                f"{m}: {v['iqm']['point']:.2f} [{v['iqm']['ci'][0]:.2f}, {v['iqm']['ci'][1]:.2f}]"
                for m, v in methods.items()
            )
        )
    return notes


def render_markdown(rows: Table, notes: list[str]) -> str:
    header, lines = rows
    out = ["| " + " | ".join(header) + " |", "|---" * len(header) + "|"]
    out += ["| " + " | ".join(line) + " |" for line in lines]
    return "\n".join([*out, "", *notes]) + "\n"


def write_csv(path: Path, rows: Table) -> None:
    """The table as CSV, for the docs' ``csv-table`` (cells keep their reST-compatible ``**bold**``)."""
    with path.open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(rows[0])
        writer.writerows(rows[1])


def headline_table(table: dict[str, Any], over_tasks: dict[str, Any]) -> str:
    """:func:`headline_rows` in markdown, with :func:`headline_notes`."""
    return render_markdown(headline_rows(table), headline_notes(over_tasks))


def diagnostics_rows(table: dict[str, Any]) -> Table:
    """The diagnostics table (docs): every method, mean ± std and IQM over seeds, verdict, gap, wall ratios.

    One line per task in its reported evaluation mode, and one below it in the other mode where
    it was measured (in italics). The cell of T-PPO as shipped names what its entry adds.
    """
    header = [
        "task",
        "evaluation",
        "real steps",
        "random",
        *["T-PPO as shipped" if m == "tppo" else METHOD_NAMES[m] for m in METHODS],
        "shipped vs shared",
        "distilled gap",
        "wall ratio (same stepping / best stepping)",
    ]
    lines: list[list[str]] = []
    for task_name, entry in table.items():
        real = next(iter(entry["methods"].values()))["real_steps"] if entry["methods"] else 0
        rand = "-" if entry["random"] is None else f"{entry['random']:.3g}"
        views = [(entry, task_name, wall_ratio_cell(entry))]
        if "other" in entry:
            views.append((entry["other"], f"*{task_name}*", ""))
        for view, label, ratio_cell in views:
            cells = []
            for method in METHODS:
                row = view["methods"].get(method)
                cell = "-" if row is None else f"{row['mean']:.3g} ± {row['std']:.2g}"
                if row is not None and row.get("iqm") is not None:
                    cell += f", IQM {row['iqm']:.3g}"
                if row is not None and row["win_rate"] is not None:
                    cell += f" ({100 * row['win_rate']:.0f} % won)"
                if row is not None:
                    cell += f" ({counted(row['seeds'], 'seed')})"
                if row is not None and row.get("same_runs_as"):
                    cell = "= T-PPO as shipped"
                if row is not None and method == "tppo" and entry.get("labels", {}).get("tppo", "T-PPO") != "T-PPO":
                    cell += f" ({entry['labels']['tppo']})"
                cells.append(cell)
            gap = view.get("distill_gap")
            gap_cell = (
                "-"
                if gap is None
                else (
                    f"{100 * gap:.1f} %"
                    + (f" ± {100 * view['distill_gap_se']:.1f}" if "distill_gap_se" in view else "")
                )
            )
            lines.append(
                [
                    label,
                    view.get("eval_policy", "greedy"),
                    f"{real:,}",
                    rand,
                    *cells,
                    view.get("tppo_vs_shared", "-"),
                    gap_cell,
                    ratio_cell,
                ]
            )
    return header, lines


def markdown_table(table: dict[str, Any]) -> str:
    """:func:`diagnostics_rows` in markdown, with the verdict rule."""
    return render_markdown(diagnostics_rows(table), [VERDICT_RULE])


def wall_ratio_cell(entry: dict[str, Any]) -> str:
    """T-PPO's wall time per real step over the shared route's: stepping the same env objects, and each
    on its best stepping (T-PPO on the family's native batch where it has one), from ``--timing``."""
    timing = entry.get("timing") or {}
    same, best = timing.get("ratio_same_stepping"), timing.get("ratio")
    if same is None and best is None:
        ratio = entry.get("wall_ratio_in_runs")
        return "-" if ratio is None else f"{ratio:.2f} (in the runs)"
    if same is None and timing.get("native_batch") is not False:  # timed before both were measured
        return f"{best:.2f} (best stepping; same stepping not measured)"
    if same is None or abs(same - best) < 1e-12:
        return f"{best:.2f} (both)"
    return f"{same:.2f} / {best:.2f}"


def print_table(table: dict[str, Any]) -> None:
    print(f"{'task':22} {'random':>8} " + " ".join(f"{m:>16}" for m in METHODS) + "  T-PPO vs shared  wall ratio")
    for task_name, entry in table.items():
        cells = []
        for method in METHODS:
            row = entry["methods"].get(method)
            cells.append(f"{row['mean']:>8.3f}±{row['std']:<7.3f}" if row else f"{'-':>16}")
        ratio = entry.get("wall_ratio_tppo_over_shared", entry.get("wall_ratio_in_runs"))
        tail = f"  {entry.get('tppo_vs_shared', '-'):>15}  " + (f"{ratio:.2f}" if ratio else "-")
        rand = "-" if entry["random"] is None else f"{entry['random']:.3f}"
        print(f"{task_name:22} {rand:>8} " + " ".join(cells) + tail)


def _published_cell(published: list[dict[str, Any]]) -> str:
    """``"MAPPO 1.00 ± 0.00, IPPO 1.00 ± 0.00 (20M env steps; EPyMARL, Table 3)"``, one such group per
    table cited, a group that is not the headline number named by its label."""
    if not published:
        return "-"
    groups: dict[tuple[str, str, str], list[Published]] = {}
    for p in (Published(**p) for p in published):
        groups.setdefault((p.label, p.budget, p.cite), []).append(p)
    cells = []
    for (label, budget, cite), found in groups.items():
        where = "; ".join(w for w in (budget, cite) if w)
        cells.append((f"{label}: " if label else "") + ", ".join(p.cell() for p in found) + f" ({where})")
    return "; ".join(cells)


def _variant(label: str) -> str | None:
    """What a zoo entry adds to the paper's T-PPO, for its cell (``None``: the paper's T-PPO)."""
    return None if label == "T-PPO" else label


def targets_rows(table: dict[str, Any]) -> Table:
    """The long runs' table: each task's target for the zoo T-PPO (met or not, and where its
    seed-mean curve first reached it), the shared route beside it, and the published numbers (theirs)."""
    header = [
        "task (evaluation)",
        "real steps",
        "target",
        "T-PPO as shipped",
        "met",
        "seed-mean curve first reached it at",
        "shared PPO (SuperSuit)",
        "published (theirs: their budget)",
    ]
    lines = []
    for name, entry in table.items():
        if "target" not in entry and "published" not in entry:
            continue
        rows = entry["methods"]
        real = next(iter(rows.values()))["real_steps"] if rows else 0
        zoo = entry.get("zoo_method", "tppo")
        target = entry.get("target")
        if target is None:
            met = reached = "-"
        else:
            shown = f"{100 * target['final']:.0f} % won" if target["metric"] == "win_rate" else f"{target['final']:.3g}"
            met = ("**yes**" if target["met"] else "no") + f" ({shown})"
            first = target.get("first_reached_real_steps")
            reached = (
                "- (no curves)"
                if "first_reached_real_steps" not in target
                else ("never" if first is None else f"{first:,} real steps")
            )
        lines.append(
            [
                f"{name} ({entry.get('eval_policy', 'greedy')})",
                f"{real:,}",
                "-" if target is None else target["text"],
                _estimate_cell(rows.get(zoo), _variant(entry.get("labels", {}).get(zoo, "T-PPO"))),
                met,
                reached,
                _estimate_cell(rows.get("shared")),
                _published_cell(entry.get("published", [])),
            ]
        )
    return header, lines


def targets_notes(table: dict[str, Any]) -> list[str]:
    """The rule of the targets' column and every published number's source and metric."""
    notes = [
        "Met: the seed mean of the final evaluations reaches the target (the CI is in the T-PPO cell); "
        "first reached: the first curve evaluation at which the seed mean of the curves reaches it "
        "(the curve's points play fewer episodes than its last one, the final evaluation).",
    ]
    seen: set[tuple[str, str]] = set()
    for entry in table.values():
        for p in entry.get("published", []):
            key = (p["source"], p["metric"])
            if key not in seen:
                seen.add(key)
                budget = f"; {p['budget']}" if p["budget"] else ""  # a task no paper reports has none
                notes.append(f"Published: {p['source']}: {p['metric']}{budget}.")
    return notes


def targets_table(table: dict[str, Any], cpu_hours: dict[str, Any] | None = None) -> str:
    """:func:`targets_rows` in markdown, with :func:`targets_notes` and the CPU-hours of the runs."""
    notes = targets_notes(table)
    if cpu_hours:
        spent = ", ".join(f"{METHOD_NAMES.get(m, m)} {h:.2f}" for m, h in cpu_hours["methods"].items())
        notes.append(f"CPU-hours of these runs' training: {cpu_hours['total']:.2f} ({spent}).")
    return render_markdown(targets_rows(table), notes)
