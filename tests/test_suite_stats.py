"""The benchmark suite's statistics (benchmarks/suite/stats.py): rliable's estimates and the verdict rule."""

import numpy as np
import pytest

pytest.importorskip("rliable")
from benchmarks.suite import stats as suite_stats
from benchmarks.suite.stats import (
    aggregate,
    counted,
    normalised,
    normalised_matrices,
    plot_aggregate,
    probability_of_improvement,
    seed_estimates,
    seeds_text,
    verdict,
)


@pytest.fixture(autouse=True)
def fewer_bootstrap_samples(monkeypatch):
    monkeypatch.setattr(suite_stats, "REPS", 500)  # fewer than the report's: a test needs no precise interval


def test_seed_estimates_are_the_mean_and_iqm_with_intervals_around_them():
    scores = [0.1, 0.5, 0.52, 0.55, 0.9]
    estimates = seed_estimates(scores)
    assert estimates["mean"] == pytest.approx(np.mean(scores))
    assert estimates["iqm"] == pytest.approx(np.mean([0.5, 0.52, 0.55]))  # the middle half of 5 seeds
    for name in ("mean", "iqm"):
        low, high = estimates[f"{name}_ci"]
        assert min(scores) <= low <= estimates[name] <= high <= max(scores)
    assert seed_estimates([0.3])["mean_ci"] is None  # no interval from one seed


def test_the_verdict_is_the_exact_test_in_the_direction_of_the_probability_of_improvement():
    clear = probability_of_improvement([0.9, 0.91, 0.92, 0.93, 0.94], [0.1, 0.2, 0.3, 0.4, 0.5])
    assert clear["p"] == 1.0 and clear["verdict"] == "better" and clear["ci"][0] > 0.5
    assert clear["p_value"] == pytest.approx(2 / 252)  # exact: 2 of the 252 splits of 5 + 5 are as extreme
    assert probability_of_improvement([0.1, 0.2, 0.3, 0.4, 0.5], [0.9, 0.91, 0.92, 0.93, 0.94])["verdict"] == "worse"
    # one standard error apart, overlapping seeds: the old "mean beyond the pooled std" rule said better
    close = probability_of_improvement([0.50, 0.60, 0.70, 0.80, 0.90], [0.45, 0.55, 0.65, 0.75, 0.85])
    assert close["verdict"] == "tie" and close["ci"][0] < 0.5 < close["ci"][1]
    # 3 seeds a side that all win: the bootstrap interval is [1, 1], yet no test can reject at 0.05
    three = probability_of_improvement([0.9, 0.91, 0.92], [0.1, 0.2, 0.3])
    assert three["ci"] == [1.0, 1.0] and three["p_value"] == pytest.approx(0.1) and three["verdict"] == "tie"
    assert probability_of_improvement([0.9], [0.1])["verdict"] == "tie"  # one seed a side
    assert probability_of_improvement([1.0, 1.0, 1.0], [1.0, 1.0, 1.0])["p"] == 0.5  # ties count one half
    assert (verdict(0.8, 0.01), verdict(0.2, 0.01), verdict(0.8, 0.2)) == ("better", "worse", "tie")


def test_aggregates_over_tasks_and_their_plots(tmp_path):
    with pytest.raises(ValueError, match="above random"):
        normalised([1.0], random=2.0, best=2.0)
    np.testing.assert_allclose(normalised([-20.0, -25.0], random=-25.0, best=-20.0), [1.0, 0.0])
    rng = np.random.default_rng(0)
    good, poor = rng.uniform(0.8, 1.0, (5, 3)), rng.uniform(0.0, 0.3, (5, 3))
    result = aggregate({"good": good, "poor": poor})
    assert result["good"]["iqm"]["ci"][0] > result["poor"]["iqm"]["ci"][1]
    assert result["good"]["mean"]["point"] == pytest.approx(good.mean())
    assert result["poor"]["optimality_gap"]["point"] == pytest.approx(np.mean(1 - poor))
    pytest.importorskip("matplotlib")
    out = plot_aggregate({"good": good, "poor": poor}, {"good": "Good", "poor": "Poor"}, tmp_path / "agg.png", "t")
    assert out.stat().st_size > 0 and (tmp_path / "agg_profiles.png").stat().st_size > 0


def test_each_method_keeps_its_own_seeds_in_the_aggregate(tmp_path):
    # "few" has 2 seeds on one task: the others keep their 5 (a global minimum would cut them to 2)
    table = {
        "a": {
            "random": 0.0,
            "methods": {
                "many": {"mean": 1.0, "per_seed": [0.8, 0.9, 1.0, 1.1, 1.2]},
                "few": {"mean": 0.5, "per_seed": [0.4, 0.5, 0.6]},
            },
        },
        "b": {
            "random": -1.0,
            "methods": {
                "many": {"mean": 0.0, "per_seed": [-0.2, -0.1, 0.0, 0.1, 0.2]},
                "few": {"mean": 1.0, "per_seed": [0.9, 1.1]},
            },
        },
    }
    matrices, seeds = normalised_matrices(table, ["a", "b"], ["many", "few"])
    assert seeds == {"many": 5, "few": 2}
    assert matrices["many"].shape == (5, 2) and matrices["few"].shape == (2, 2)
    # task a: random 0 -> best mean 1.0; task b: random -1 -> best mean 1.0 (a span of 2)
    np.testing.assert_allclose(matrices["many"][:, 1], [0.4, 0.45, 0.5, 0.55, 0.6])
    np.testing.assert_allclose(matrices["few"], [[0.4, 0.95], [0.5, 1.05]])
    result = aggregate(matrices)  # rliable bootstraps each method's runs on their own
    assert result["many"]["mean"]["point"] == pytest.approx(matrices["many"].mean())
    assert result["few"]["mean"]["point"] == pytest.approx(matrices["few"].mean())
    assert seeds_text(seeds, {"many": "Many"}) == "seeds: Many 5, few 2"
    assert seeds_text({"x": 3, "y": 3}, {}) == "3 seeds each"
    assert seeds_text({"x": 1, "y": 1}, {}) == "1 seed each"


def test_counted_puts_the_noun_in_the_number_of_the_count() -> None:
    assert [counted(n, "task") for n in (0, 1, 2)] == ["0 tasks", "1 task", "2 tasks"]
