"""The long runs' references: the targets for T-PPO (met or not, when first reached) and the
published numbers beside them, in the report's targets table."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from benchmarks.suite.references import PUBLISHED, TARGETS, Published, Target, first_reached, target_entry
from benchmarks.suite.tables import targets_rows
from benchmarks.suite.tasks import TASKS


def test_a_strict_target_needs_more_than_its_threshold() -> None:
    deliver = Target(1.0, "return", "more than one shelf", strict=True)
    assert not deliver.reached(1.0) and deliver.reached(1.01)
    assert Target(0.9, "return", "0.9").reached(0.9)
    assert Target(1.0, "return", "all food").reached(0.9999999999999999)  # LBF's sums of fractions
    assert not deliver.reached(1.0000000000000002)
    with pytest.raises(ValueError, match="metric"):
        Target(0.8, "wins", "typo")


def test_first_reached_is_the_first_evaluation_at_or_over_the_target_and_skips_missing_points() -> None:
    target = Target(0.8, "win_rate", "80 %")
    steps = np.array([0, 100, 200, 300])
    assert first_reached(steps, np.array([0.1, np.nan, 0.85, 0.7]), target) == 200
    assert first_reached(steps, np.array([0.1, 0.2, 0.3, 0.79]), target) is None


def test_the_target_entry_averages_the_seeds_curves_point_by_point() -> None:
    target = Target(0.9, "return", "0.9")
    # two seeds evaluated at slightly different real steps; the second seed's curve is one point shorter
    curves = [
        (np.array([0, 1000, 2000, 3000]), np.array([0.0, 0.8, 1.0, 1.0])),
        (np.array([0, 1002, 2002]), np.array([0.0, 0.9, 0.9])),
    ]
    entry = target_entry(target, finals=[1.0, 0.7], curves=curves)
    assert entry["final"] == pytest.approx(0.85) and not entry["met"] and entry["seeds"] == 2
    assert entry["first_reached_real_steps"] == 2001  # the mean of 1.0 and 0.9 at the third point
    assert entry["first_reached_per_seed"] == [2000, 1002]


def test_every_reference_names_a_task_of_the_suite_and_a_source() -> None:
    assert set(TARGETS) <= set(TASKS) and set(PUBLISHED) <= set(TASKS)
    for published in PUBLISHED.values():
        for p in published:
            assert p.source and p.cite and (p.value is None or p.budget)
    assert Published("MAPPO", 1.0, "± 0.00", "20M", "max", "src", "T3").cell() == "MAPPO 1.00 ± 0.00"
    assert Published("MAPPO", None, "", "10M", "curves", "src", "F19").cell() == "MAPPO: curve only"


def _row(mean: float, seeds: int = 3) -> dict:
    return {"mean": mean, "mean_ci": [mean - 0.1, mean + 0.1], "std": 0.1, "seeds": seeds, "win_rate": None,
            "real_steps": 1_000_000}  # fmt: skip


def test_the_targets_table_says_whether_each_target_was_met_beside_the_published_numbers() -> None:
    lbf = [dataclasses.asdict(p) for p in PUBLISHED["lbf-2p-coop-1m"]]
    table = {
        "lbf-2p-coop-1m": {
            "methods": {"tppo": _row(0.95), "shared": _row(0.5)},
            "eval_policy": "stochastic",
            "target": target_entry(TARGETS["lbf-2p-coop-1m"], [0.9, 1.0], []),
            "published": lbf,
        },
        "rware-2m": {
            "methods": {"tppo": _row(0.6)},
            "target": target_entry(TARGETS["rware-2m"], [0.6], [(np.array([0, 10]), np.array([0.0, 0.5]))]),
        },
        "spread": {"methods": {"tppo": _row(-20.0)}},  # no reference: not in the table
    }
    header, lines = targets_rows(table)
    assert [line[0] for line in lines] == ["lbf-2p-coop-1m (stochastic)", "rware-2m (greedy)"]
    met, reached, published = header.index("met"), header.index("seed-mean curve first reached it at"), -1
    assert lines[0][met] == "**yes** (0.95)" and lines[0][reached] == "- (no curves)"
    assert lines[1][met] == "no (0.6)" and lines[1][reached] == "never"
    assert lines[0][published] == (
        "MAPPO 1.00 ± 0.00, IPPO 1.00 ± 0.00 (20M env steps; EPyMARL, Table 3); "
        "average over training: MAPPO 0.95 ± 0.01, IPPO 0.94 ± 0.02 (20M env steps; EPyMARL, Table 6)"
    )
    assert lines[1][published] == "-"


def test_the_targets_table_ends_with_the_cpu_hours_spent() -> None:
    from benchmarks.suite.tables import targets_table

    table = {"rware-2m": {"methods": {"tppo": _row(0.6)}, "target": target_entry(TARGETS["rware-2m"], [0.6], [])}}
    text = targets_table(table, {"methods": {"tppo": 1.5, "shared": 0.25}, "total": 1.75})
    assert text.rstrip().endswith("CPU-hours of these runs' training: 1.75 (T-PPO 1.50, shared PPO (SuperSuit) 0.25).")


def test_the_notes_give_each_source_once_and_a_budget_only_where_the_paper_has_one() -> None:
    from benchmarks.suite.tables import targets_notes

    as_dicts = {task: [dataclasses.asdict(p) for p in PUBLISHED[task]] for task in ("lbf-2p-coop-1m", "lbf-2p-1m")}
    notes = targets_notes({task: {"published": published} for task, published in as_dicts.items()})
    table3 = [n for n in notes if "Table 3, 8x8-2p-2f-c" in n]
    assert len(table3) == 1 and table3[0].endswith("; 20M env steps.")  # MAPPO and IPPO share the row
    (table6,) = [n for n in notes if "Table 6, 8x8-2p-2f-c" in n]
    assert "average return over training" in table6
    (missing,) = [n for n in notes if "not among" in n]
    assert missing.endswith("not among the LBF tasks of EPyMARL's Table 3.")
