"""seqmarl.plots: log discovery, aggregation of learning curves, and the figures."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

matplotlib = pytest.importorskip("matplotlib")

from seqmarl.zoo.plots import RunLog, find_runs, learning_curves, plot_learning_curves  # noqa: E402
from tests.helpers import is_png  # noqa: E402


def write_run(
    root: Path,
    algo: str,
    env_id: str,
    n: int,
    real_steps,
    results,
    matrix_scores=None,
    n_agents: int = 2,
    summary: bool = True,
) -> Path:
    """A run folder as ``seqmarl train`` lays it out."""
    run_dir = root / algo / f"{env_id.replace('/', '-').replace(':', '-')}_{n}"
    run_dir.mkdir(parents=True)
    real_steps = np.asarray(real_steps)
    results = np.asarray(results, dtype=np.float64)
    arrays = {
        "timesteps": real_steps * n_agents,
        "real_steps": real_steps,
        "results": results,
        "ep_lengths": np.ones_like(results, dtype=np.int64),
    }
    if matrix_scores is not None:
        arrays["matrix_scores"] = np.asarray(matrix_scores, dtype=np.float64)
    np.savez(run_dir / "evaluations.npz", **arrays)
    if summary:
        (run_dir / "summary.json").write_text(json.dumps({"algo": algo, "env": env_id, "seed": n}))
    return run_dir


@pytest.fixture
def seeded_logs(tmp_path):
    """3 PPO seeds and 2 DQN seeds on a shared grid, plus one run of an mpe2 env; returns (root, data)."""
    rng = np.random.default_rng(0)
    grid = np.array([100, 200, 300, 400, 500])
    data = {}
    for algo, n_seeds in (("ppo", 3), ("dqn", 2)):
        data[algo] = rng.normal(size=(n_seeds, len(grid), 4))
        scores = rng.normal(size=(n_seeds, len(grid)))
        for i in range(n_seeds):
            write_run(tmp_path, algo, "matrix-climbing", i + 1, grid, data[algo][i], matrix_scores=scores[i])
        data[f"{algo}_scores"] = scores
    data["spread"] = rng.normal(size=(len(grid), 2))
    write_run(tmp_path, "ppo", "mpe2/simple_spread_v3", 1, grid, data["spread"], n_agents=3)
    (tmp_path / "ppo" / "matrix-climbing_9").mkdir()  # a run without evaluations: skipped
    return tmp_path, data


def test_find_runs_layout_and_filters(seeded_logs):
    root, _ = seeded_logs
    runs = find_runs(root)
    assert len(runs) == 6
    assert {(r.algo, r.env) for r in runs} == {
        ("ppo", "matrix-climbing"),
        ("dqn", "matrix-climbing"),
        ("ppo", "mpe2/simple_spread_v3"),
    }
    spread = next(r for r in runs if r.env == "mpe2/simple_spread_v3")
    assert spread.env_folder == "mpe2-simple_spread_v3" and spread.run_id == 1 and spread.summary["seed"] == 1
    assert spread.name == "ppo/mpe2-simple_spread_v3_1"
    np.testing.assert_array_equal(spread.timesteps, spread.real_steps * 3)
    # The env filter takes the id or the folder stem; algos a name or a list.
    assert [r.env for r in find_runs(root, env="mpe2/simple_spread_v3")] == ["mpe2/simple_spread_v3"]
    assert len(find_runs(root, env="mpe2-simple_spread_v3")) == 1
    assert {r.algo for r in find_runs(root, algos="dqn")} == {"dqn"}
    assert len(find_runs(root, algos=["ppo", "dqn"], env=["matrix-climbing"])) == 5


def test_env_id_falls_back_to_folder_stem(tmp_path):
    write_run(tmp_path, "a2c", "matrix-table1", 12, [1, 2], [[0.0], [1.0]], summary=False)
    (run,) = find_runs(tmp_path)
    assert (run.algo, run.env, run.env_folder, run.run_id) == ("a2c", "matrix-table1", "matrix-table1", 12)
    assert run.matrix_scores is None


def test_no_runs_is_a_clear_error(tmp_path):
    expected = re.escape(f"No runs with evaluations.npz found in '{tmp_path}'") + ".*<algo>/<env>_<N>"
    with pytest.raises(ValueError, match=expected):
        find_runs(tmp_path)
    (tmp_path / "ppo" / "matrix-climbing_1").mkdir(parents=True)  # run folder, but no evaluations
    with pytest.raises(ValueError, match="No runs"):
        plot_learning_curves(tmp_path)
    with pytest.raises(ValueError, match="does not exist"):
        find_runs(tmp_path / "missing")
    write_run(tmp_path, "ppo", "matrix-climbing", 2, [1], [[0.0]])
    with pytest.raises(ValueError, match=r"matching algos=\['dqn'\]"):
        find_runs(tmp_path, algos="dqn")


def test_mean_and_std_over_runs_on_a_shared_grid(seeded_logs):
    root, data = seeded_logs
    curves = learning_curves(find_runs(root))
    assert list(curves) == [("dqn", "matrix-climbing"), ("ppo", "matrix-climbing"), ("ppo", "mpe2/simple_spread_v3")]
    for algo in ("ppo", "dqn"):
        x, mean, std, n_runs = curves[(algo, "matrix-climbing")]
        per_eval = data[algo].mean(axis=2)  # mean over each evaluation's episodes
        np.testing.assert_array_equal(x, [100, 200, 300, 400, 500])
        np.testing.assert_allclose(mean, per_eval.mean(axis=0), rtol=0, atol=1e-12)
        np.testing.assert_allclose(std, per_eval.std(axis=0), rtol=0, atol=1e-12)
        assert n_runs == len(per_eval)
    single = curves[("ppo", "mpe2/simple_spread_v3")]
    np.testing.assert_allclose(single.mean, data["spread"].mean(axis=1))
    np.testing.assert_array_equal(single.std, 0.0)
    # x in SB3 sub-steps: the same curves, x scaled by the number of agents.
    by_substeps = learning_curves(find_runs(root), x="timesteps")
    np.testing.assert_array_equal(by_substeps[("ppo", "mpe2/simple_spread_v3")].x, single.x * 3)
    np.testing.assert_array_equal(by_substeps[("ppo", "matrix-climbing")].mean, curves[("ppo", "matrix-climbing")].mean)


def test_matrix_scores_leave_out_runs_without_them(seeded_logs):
    root, data = seeded_logs
    curves = learning_curves(find_runs(root), y="matrix_scores")
    assert set(curves) == {("ppo", "matrix-climbing"), ("dqn", "matrix-climbing")}
    np.testing.assert_allclose(curves[("ppo", "matrix-climbing")].mean, data["ppo_scores"].mean(axis=0))
    np.testing.assert_allclose(curves[("dqn", "matrix-climbing")].std, data["dqn_scores"].std(axis=0))
    with pytest.raises(ValueError, match="only matrix games log matrix_scores"):
        learning_curves(find_runs(root, env="mpe2/simple_spread_v3"), y="matrix_scores")


def test_different_grids_are_interpolated_on_the_overlap(tmp_path):
    write_run(tmp_path, "ppo", "matrix-climbing", 1, [0, 10, 20, 30], [[0.0], [1.0], [2.0], [3.0]])
    write_run(tmp_path, "ppo", "matrix-climbing", 2, [5, 15, 25], [[10.0, 10.0], [16.0, 24.0], [30.0, 30.0]])
    ((x, mean, std, n_runs),) = learning_curves(find_runs(tmp_path)).values()
    # Union of the evaluation points inside [5, 25], the range both runs cover; no extrapolation.
    np.testing.assert_array_equal(x, [5, 10, 15, 20, 25])
    run_1 = np.array([0.5, 1.0, 1.5, 2.0, 2.5])
    run_2 = np.array([10.0, 15.0, 20.0, 25.0, 30.0])
    np.testing.assert_allclose(mean, (run_1 + run_2) / 2)
    np.testing.assert_allclose(std, np.abs(run_2 - run_1) / 2)
    assert n_runs == 2


def test_runs_without_overlap_or_real_steps_are_refused(tmp_path):
    write_run(tmp_path, "ppo", "matrix-climbing", 1, [0, 10], [[0.0], [1.0]])
    write_run(tmp_path, "ppo", "matrix-climbing", 2, [20, 30], [[0.0], [1.0]])
    with pytest.raises(ValueError, match="share no real_steps range"):
        learning_curves(find_runs(tmp_path))
    sb3_only = tmp_path / "sb3" / "CartPole-v1_1"
    sb3_only.mkdir(parents=True)
    np.savez(sb3_only / "evaluations.npz", timesteps=np.array([1, 2]), results=np.zeros((2, 3)))
    runs = find_runs(tmp_path, algos="sb3")
    with pytest.raises(ValueError, match="no 'real_steps' array; plot with x='timesteps'"):
        learning_curves(runs)
    assert learning_curves(runs, x="timesteps")[("sb3", "CartPole-v1")].n_runs == 1
    with pytest.raises(ValueError, match="x must be one of"):
        runs[0].curve(x="steps")  # type: ignore[arg-type]


def test_load_refuses_a_foreign_npz(tmp_path):
    run_dir = tmp_path / "ppo" / "matrix-climbing_1"
    run_dir.mkdir(parents=True)
    np.savez(run_dir / "evaluations.npz", rewards=np.zeros(3))
    with pytest.raises(ValueError, match=r"has no \['timesteps', 'results'\]"):
        RunLog.load(run_dir)


def test_plot_learning_curves_writes_a_png(seeded_logs, tmp_path_factory):
    root, _ = seeded_logs
    backend = matplotlib.get_backend()
    default = plot_learning_curves(root)
    assert default == root / "learning_curves.png" and is_png(default)
    out = tmp_path_factory.mktemp("figures") / "sub" / "scores.png"
    assert plot_learning_curves(root, out=out, env="matrix-climbing", y="matrix_scores", title="climbing") == out
    assert is_png(out)
    assert matplotlib.get_backend() == backend  # private Agg canvas, no global switch
