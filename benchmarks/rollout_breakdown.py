"""Where T-PPO's rollout time goes: the env alone, each VecEnv path without a policy, SB3's floor.

``benchmarks/throughput.py`` times whole PPO rollouts. This script splits them: on mpe2
``simple_spread_v3`` with 16 copies it steps

``raw-env``              the 16 PettingZoo envs themselves, random actions, no wrapper (the env's cost)
``seq-batched``          :class:`seqmarl.SequentialVecEnv`, single process           (path a)
``seq-batched-2w``       the same, PettingZoo envs in 2 worker processes             (path a')
``seq-batched-1w+main``  1 worker steps 9 copies while the main process steps 7      (path a'')
``seq-batched-1w+main-spin``  8 + 8 copies, both processes busy-polling the pipe (``spin_s=0.01``)
``seq-dummy``            ``DummyVecEnv(Monitor(SequentialEnv))``                     (path b)

with the same random sub-step actions (no policy, no buffer), and reports seconds per 1,000 real
transitions (median over interleaved repeats). Add ``throughput.py``'s ``sb3-floor`` (SB3's loop
and the policy alone) to a path's figure here to get the least rollout time PPO can have on it.

    OMP_NUM_THREADS=1 python benchmarks/rollout_breakdown.py --repeats 5
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import json
import statistics
import time
from collections.abc import Callable
from typing import Any

import numpy as np
from stable_baselines3.common.vec_env import DummyVecEnv

from seqmarl import make_sequential_vec_env

N_ENVS = 16
PATHS: dict[str, dict[str, Any]] = {
    "seq-batched": {},
    "seq-batched-2w": {"vec_env_kwargs": {"n_workers": 2, "start_method": "fork"}},
    "seq-batched-1w+main": {"vec_env_kwargs": {"n_workers": 1, "main_envs": 7, "start_method": "fork"}},
    "seq-batched-1w+main-spin": {
        "vec_env_kwargs": {"n_workers": 1, "main_envs": 8, "start_method": "fork", "spin_s": 0.01}
    },
    "seq-dummy": {"vec_env_cls": DummyVecEnv},
}


def spread(n: int) -> Callable[[], Any]:
    from seqmarl.envs import make

    return lambda: make("mpe2/simple_spread_v3", N=n, max_cycles=25)  # simple_spread_v4 in mpe2 >= 1.2


def raw_env(env_fn: Callable[[], Any], rounds: int, seed: int) -> float:
    """Seconds per 1k real transitions of the PettingZoo envs alone."""
    envs = [env_fn() for _ in range(N_ENVS)]
    for i, env in enumerate(envs):
        env.reset(seed=seed + i)
    rng = np.random.default_rng(seed)
    actions = rng.integers(0, 5, size=(rounds, N_ENVS, len(envs[0].possible_agents))).tolist()
    start = time.perf_counter()
    for r in range(rounds):
        for i, env in enumerate(envs):
            if not env.agents:
                env.reset()
            env.step(dict(zip(env.agents, actions[r][i], strict=False)))
    return (time.perf_counter() - start) / (rounds * N_ENVS) * 1000


def vec_env(env_fn: Callable[[], Any], n_agents: int, rounds: int, seed: int, **kwargs: Any) -> float:
    """Seconds per 1k real transitions of a VecEnv path, stepped with random sub-step actions."""
    venv = make_sequential_vec_env(env_fn, n_envs=N_ENVS, seed=seed, **kwargs)
    try:
        venv.reset()
        actions = np.random.default_rng(seed).integers(0, 5, size=(rounds * n_agents, N_ENVS))
        start = time.perf_counter()
        for step in actions:
            venv.step(step)
        return (time.perf_counter() - start) / (rounds * N_ENVS) * 1000
    finally:
        venv.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--agents", type=int, nargs="+", default=[3, 10])
    parser.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "results", "rollout_breakdown.json"))
    args = parser.parse_args()
    results: dict[str, dict[str, float]] = {}
    for n in args.agents:
        env_fn, rounds = spread(n), (600 if n <= 3 else 200)
        raw: dict[str, list[float]] = {"raw-env": [], **{p: [] for p in PATHS}}
        for r in range(args.repeats):  # interleaved
            raw["raw-env"].append(raw_env(env_fn, rounds, seed=r))
            for path, kwargs in PATHS.items():
                raw[path].append(vec_env(env_fn, n, rounds, seed=r, **kwargs))
        med = {path: statistics.median(values) for path, values in raw.items()}
        results[f"spread-N{n}"] = med
        print(f"simple_spread N={n}: s per 1k real transitions, median of {args.repeats}")
        for path, value in med.items():
            extra = ""
            if path != "raw-env":
                extra = f"  (env x{value / med['raw-env']:.2f}, b/this {med['seq-dummy'] / value:.2f}x)"
            print(f"  {path:26s} {value:7.3f}{extra}", flush=True)
    os.makedirs(os.path.dirname(args.out), exist_ok=True)
    with open(args.out, "w") as f:
        command = f"OMP_NUM_THREADS=1 python benchmarks/rollout_breakdown.py --repeats {args.repeats}"
        json.dump({"command": command, "n_envs": N_ENVS, "seconds_per_1k_real_transitions": results}, f, indent=1)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
