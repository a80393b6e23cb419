"""A/B throughput of two source trees of seqmarl (e.g. a commit before a refactor and after), interleaved.

Runs ``benchmarks/throughput.py --repeats 1`` of tree A, then of tree B, ``--repeats`` times
(each tree's own script and package, through ``PYTHONPATH``), and reports the medians of both side
by side: seconds per 1k real transitions of (a) SequentialVecEnv, (b) DummyVecEnv(SequentialEnv)
and (c) the SuperSuit route, and the ratios a/c and B/A. Interleaving keeps the machine's load
drift out of the comparison.

    git worktree add /tmp/seqmarl-old <commit>
    OMP_NUM_THREADS=1 python benchmarks/compare_trees.py /tmp/seqmarl-old . --repeats 5 \\
        --envs spread-N3 spread-N10 --out benchmarks/results/refactor_throughput.json
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

PATHS = ("seq-batched", "seq-dummy", "supersuit")
KEYS = ("rollout_wall", "total_wall", "rollout_cpu", "total_cpu")


def run_tree(tree: Path, envs: list[str], out: Path) -> dict:
    """One ``throughput.py --repeats 1`` run of ``tree``'s script and package."""
    env = {**os.environ, "PYTHONPATH": str(tree), "OMP_NUM_THREADS": "1"}
    command = [sys.executable, str(tree / "benchmarks" / "throughput.py"), "--repeats", "1", "--no-workers"]
    command += ["--envs", *envs, "--out", str(out)]
    subprocess.run(command, env=env, check=True, stdout=subprocess.DEVNULL)
    return json.loads(out.read_text())["raw"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("tree_a", type=Path, help="the baseline source tree (e.g. a worktree of the old commit)")
    parser.add_argument("tree_b", type=Path, help="the tree to compare (e.g. .)")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--envs", nargs="+", default=["spread-N3", "spread-N10"])
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "compare_trees.json")
    args = parser.parse_args()
    trees = {"A": args.tree_a.resolve(), "B": args.tree_b.resolve()}
    raw: dict[str, dict[str, dict[str, list[dict]]]] = {t: {} for t in trees}
    start = time.time()
    with tempfile.TemporaryDirectory() as scratch:
        for r in range(args.repeats):
            for name, tree in trees.items():
                result = run_tree(tree, args.envs, Path(scratch) / f"{name}{r}.json")
                for env_name, paths in result.items():
                    for path, runs in paths.items():
                        raw[name].setdefault(env_name, {}).setdefault(path, []).extend(runs)
                print(f"[{time.time() - start:6.0f}s] repeat {r} tree {name} done", flush=True)
    medians = {
        t: {e: {p: {k: statistics.median(m[k] for m in raw[t][e][p]) for k in KEYS} for p in PATHS} for e in args.envs}
        for t in trees
    }
    print(
        f"\nSeconds per 1k real transitions, median of {args.repeats} interleaved repeats (A = {trees['A']}, "
        f"B = {trees['B']})"
    )
    print(f"{'env':12s} {'path':12s} {'A total':>8s} {'B total':>8s} {'A roll.':>8s} {'B roll.':>8s}  B/A total")
    ratios: dict[str, dict[str, float]] = {}
    for e in args.envs:
        for p in PATHS:
            a, b = medians["A"][e][p], medians["B"][e][p]
            print(
                f"{e:12s} {p:12s} {a['total_wall']:8.3f} {b['total_wall']:8.3f} {a['rollout_wall']:8.3f} "
                f"{b['rollout_wall']:8.3f}  {b['total_wall'] / a['total_wall']:.3f}x"
            )
        ratios[e] = {}
        for t in trees:
            m = medians[t][e]
            ratios[e][f"{t} a/c total_wall"] = m["seq-batched"]["total_wall"] / m["supersuit"]["total_wall"]
            ratios[e][f"{t} b/a rollout_wall"] = m["seq-dummy"]["rollout_wall"] / m["seq-batched"]["rollout_wall"]
        for p in PATHS:
            ratios[e][f"B/A {p} total_wall"] = medians["B"][e][p]["total_wall"] / medians["A"][e][p]["total_wall"]
            ratios[e][f"B/A {p} rollout_wall"] = medians["B"][e][p]["rollout_wall"] / medians["A"][e][p]["rollout_wall"]
        print(f"{e:12s} " + "  ".join(f"{k} {v:.3f}" for k, v in ratios[e].items() if "/c" in k or "b/a" in k))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(
        json.dumps(
            {
                "command": " ".join(["OMP_NUM_THREADS=1 python benchmarks/compare_trees.py", *sys.argv[1:]]),
                "trees": {t: str(p) for t, p in trees.items()},
                "medians_per_1k_real_transitions": medians,
                "ratios": ratios,
                "raw": raw,
                "wall_seconds": time.time() - start,
            },
            indent=1,
        )
    )
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
