"""benchmarks/benchmarl_report.py: the BenchMARL side-by-side gathers both sides' runs and compares them."""

import json

import numpy as np
import pytest

pytest.importorskip("rliable")

from benchmarks import benchmarl_report as report
from benchmarks.suite import stats as suite_stats


@pytest.fixture(autouse=True)
def fewer_bootstrap_samples(monkeypatch):
    # a test needs no precise interval
    monkeypatch.setattr(suite_stats, "REPS", 300)


def _suite_run(folder, method, seed, final, curve):
    path = folder / method / f"{folder.name}_{seed}"
    path.mkdir(parents=True)
    steps = np.array([0, 150_000, 300_000, 300_000])
    np.savez(
        path / "evaluations.npz",
        timesteps=steps * 3,
        real_steps=steps,
        results=np.array([*curve, final]),
        ep_lengths=np.full(4, 100.0),
    )
    result = {
        "return_mean": final,
        "train_wall_s": 300.0,
        "train_cpu_s": 150.0,
        "real_steps": 300_000,
        "label": "T-PPO" if method == "tppo" else "shared PPO (SuperSuit)",
        "config_fingerprint": method,
    }
    (path / "result.json").write_text(json.dumps(result))


def _benchmarl_run(folder, algorithm, seed, returns):
    path = folder / algorithm / f"seed_{seed}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    frames = [6_000, 150_000, 300_000]
    run = {
        "algorithm": algorithm,
        "seed": seed,
        "frames": 300_000,
        "cpu_s": 1200.0,
        "wall_s": 1300.0,
        "timers_s": {"collection_time": 200.0, "training_time": 1000.0, "evaluation_time": 40.0},
        "curve": {"frames": frames, "returns": [[r] * 10 for r in returns]},
        "versions": {"benchmarl": "x"},
    }
    path.write_text(json.dumps(run))


def test_the_report_compares_t_ppo_with_benchmarl_at_equal_frames(tmp_path):
    suite, benchmarl = tmp_path / "seqmarl", tmp_path / "benchmarl"
    task = suite / "benchmarl-balance"
    for seed in range(5):
        _suite_run(task, "tppo", seed, 20.0 + seed, [-5.0, 15.0 + seed, 19.0 + seed])
        _suite_run(task, "shared", seed, 5.0 + seed, [-5.0, 0.0, 4.0])
        _benchmarl_run(benchmarl / "balance", "mappo", seed, [-5.0, 2.0 + seed, 10.0 + seed])
    (task / "random.json").write_text(json.dumps({"return_mean": -5.0}))

    out = tmp_path / "report.json"
    report.main(
        [
            "--suite-runs",
            str(suite),
            "--benchmarl",
            str(benchmarl),
            "--out",
            str(out),
            "--figures",
            str(tmp_path / "figures"),
        ]
    )
    entry = json.loads(out.read_text())["tasks"]["benchmarl-balance"]

    assert entry["methods"]["mappo"]["per_seed"] == [10.0, 11.0, 12.0, 13.0, 14.0]  # the final evaluation
    assert entry["methods"]["mappo"]["cpu_ms_per_frame"] == pytest.approx(4.0)
    assert entry["methods"]["mappo"]["train_wall_ms_per_frame"] == pytest.approx(4.0)
    assert entry["methods"]["tppo"]["cpu_ms_per_frame"] == pytest.approx(0.5)
    # 5 seeds that all beat 5 others: the exact test rejects at alpha = 0.05
    assert entry["tppo_vs"]["mappo"]["verdict"] == "better"
    assert entry["tppo_vs"]["mappo"]["p_value"] < 0.05
    assert entry["tppo_vs"]["shared"]["verdict"] == "better"
    # the best final mean is T-PPO's 22, random -5: the threshold is -5 + 0.9 * 27 = 19.3, which T-PPO's
    # seed mean passes at its end (17 at 150,000 frames), MAPPO (12) and the shared route never
    assert entry["time_to_score"]["threshold"] == pytest.approx(19.3)
    reached = entry["time_to_score"]["methods"]
    # T-PPO's 150 CPU s and 300 wall s of training over 300,000 frames
    assert reached["tppo"] == {"frames": 300_000, "cpu_s": pytest.approx(150.0), "wall_s": pytest.approx(300.0)}
    assert reached["mappo"]["frames"] is None and reached["shared"]["frames"] is None
    # the final evaluation is the curve's last point, once
    assert entry["curves"]["tppo"]["frames"] == [0, 150_000, 300_000]
    assert entry["curves"]["tppo"]["mean"][-1] == pytest.approx(22.0)
    low, high = entry["curves"]["tppo"]["ci_low"][-1], entry["curves"]["tppo"]["ci_high"][-1]
    assert low < 22.0 < high
    assert (tmp_path / "figures" / "benchmarl-balance.png").is_file()
    assert "| benchmarl-balance | 300,000 |" in out.with_suffix(".md").read_text()
    # 5 T-PPO and 5 shared runs of 150 CPU s of training, 5 MAPPO processes of 1,200 s
    hours = json.loads(out.read_text())["meta"]["cpu_hours"]
    assert hours["methods"]["tppo"] == pytest.approx(750 / 3600)
    assert hours["total"] == pytest.approx((750 + 750 + 6000) / 3600)
    assert f"CPU-hours of these runs: {hours['total']:.2f}" in out.with_suffix(".md").read_text()
    cost = out.with_name("report_cost.csv").read_text().splitlines()
    # CPU (wall) ms per frame: T-PPO 0.50 (1.00); MAPPO's process 4.00, its collection + training 4.00
    assert cost[1].startswith("benchmarl-balance,0.50 (1.00),") and ",4.00 (4.00)," in cost[1]
    assert "not reached" in cost[1] and '"300,000 (150 CPU s, 300 wall s)"' in cost[1]


def test_benchmarl_runs_of_different_budgets_are_not_pooled(tmp_path):
    _benchmarl_run(tmp_path, "mappo", 0, [0.0, 1.0, 2.0])
    _benchmarl_run(tmp_path, "mappo", 1, [0.0, 1.0, 2.0])
    other = json.loads((tmp_path / "mappo" / "seed_1.json").read_text())
    (tmp_path / "mappo" / "seed_1.json").write_text(json.dumps({**other, "frames": 60_000}))
    with pytest.raises(ValueError, match="different budgets"):
        report.benchmarl_row(report.benchmarl_runs(tmp_path)["mappo"])


def test_a_diverged_benchmarl_run_scores_its_last_evaluation_and_is_marked(tmp_path):
    _benchmarl_run(tmp_path, "mappo", 0, [0.0, 1.0, 2.0])
    _benchmarl_run(tmp_path, "mappo", 1, [0.0, 5.0, 6.0])
    diverged = json.loads((tmp_path / "mappo" / "seed_1.json").read_text())
    # what benchmarl_vmas.py writes when BenchMARL raises at frame 200,000: the evaluations made before
    diverged["curve"] = {"frames": [6_000, 150_000], "returns": [[0.0] * 10, [5.0] * 10]}
    diverged["failure"] = {"error": "AssertionError: ", "frames_done": 200_000}
    (tmp_path / "mappo" / "seed_1.json").write_text(json.dumps(diverged))
    runs = report.benchmarl_runs(tmp_path)["mappo"]

    row = report.benchmarl_row(runs)
    assert row["per_seed"] == [2.0, 5.0]
    assert row["failed_seeds"] == [1] and row["failures"][1]["frames_done"] == 200_000
    # CPU per frame over the frames it collected: 1,200 s / 200,000 and 1,200 s / 300,000, median
    assert row["cpu_ms_per_frame"] == pytest.approx(1e3 * (1200 / 200_000 + 1200 / 300_000) / 2)
    # and its training wall (collection + training: 1,200 s) over the same frames
    assert row["train_wall_ms_per_frame"] == pytest.approx(1e3 * (1200 / 200_000 + 1200 / 300_000) / 2)
    assert report._cell(row).endswith("(2 seeds, 1 diverged: their last evaluation)")
    # its curve holds its last evaluation to the end, so the band spans the whole budget
    (frames, values), (frames_1, values_1) = report.benchmarl_curves(runs)
    assert frames_1.tolist() == [6_000, 150_000, 300_000] and values_1.tolist() == [0.0, 5.0, 5.0]
    assert report.curve_band([(frames, values), (frames_1, values_1)])["frames"] == [6_000, 150_000, 300_000]
    # every seed failed: the curve still reaches the budget
    (alone,) = report.benchmarl_curves([diverged])
    assert alone[0].tolist() == [6_000, 150_000, 300_000] and alone[1].tolist() == [0.0, 5.0, 5.0]


def test_the_aggregate_keeps_every_methods_own_seeds(tmp_path):
    suite, benchmarl = tmp_path / "seqmarl", tmp_path / "benchmarl"
    task = suite / "benchmarl-balance"
    for seed in range(5):
        _suite_run(task, "tppo", seed, 20.0 + seed, [-5.0, 15.0, 19.0])
        if seed < 2:  # a method with fewer seeds must not cut the others' to its count
            _suite_run(task, "shared", seed, 5.0 + seed, [-5.0, 0.0, 4.0])
        if seed < 3:
            _benchmarl_run(benchmarl / "balance", "mappo", seed, [-5.0, 2.0, 10.0 + seed])
    (task / "random.json").write_text(json.dumps({"return_mean": -5.0}))
    out = tmp_path / "report.json"
    figures = str(tmp_path / "figures")
    report.main(["--suite-runs", str(suite), "--benchmarl", str(benchmarl), "--out", str(out), "--figures", figures])
    aggregate = json.loads(out.read_text())["aggregate"]
    assert aggregate["seeds"] == {"tppo": 5, "shared": 2, "mappo": 3}
    # normalised random -5 -> best mean (T-PPO's 22) 1: T-PPO's mean over all 5 seeds, not its first 2
    assert aggregate["methods"]["tppo"]["mean"]["point"] == pytest.approx(1.0)
    assert aggregate["methods"]["mappo"]["mean"]["point"] == pytest.approx((11.0 + 5.0) / 27.0)
    aggregate_line = (
        "Aggregate over 1 task, seeds: T-PPO (as shipped = paper) 5, shared PPO (SuperSuit) 2, MAPPO (BenchMARL) 3"
    )
    assert aggregate_line in out.with_suffix(".md").read_text()
