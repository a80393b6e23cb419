"""Sub-steps per second of each env family, with random actions and with PPO, as `seqmarl train` runs it.

For every id: the zoo entry of the algorithm (``ppo``; ``ppo_mask`` for SMAX) is resolved as the
command line does (its ``env_kwargs``, ``parallel_wrappers``, options, ``n_envs``), then

- **random**: ``SequentialEnv`` over one env, uniform valid actions (``action_masks()``), sub-steps
  per second over ``--random-steps`` sub-steps after a warm-up, median of ``--repeats``;
- **PPO**: the training VecEnv and model of ``seqmarl train`` (natively batched families on their
  batch), sub-steps per second of ``model.learn(--ppo-steps)`` after one warm-up rollout
  (collection and updates), median of ``--repeats``.

Ids whose package is missing are reported as skipped with the reason. JaxMARL (SMAX) needs its own
environment (gymnasium < 1.4): run this script there with ``--ids smax/3m ...`` and another ``--out``.

    OMP_NUM_THREADS=1 python benchmarks/families.py --out benchmarks/results/families.json
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from seqmarl import SequentialEnv
from seqmarl.zoo.experiment import Experiment

DEFAULT_IDS = [
    "mpe2/simple_spread_v3",
    "lbf/Foraging-8x8-2p-3f-v3",
    "rware/rware-tiny-2ag-v2",
    "vmas/balance",
    "mamujoco/HalfCheetah-6x1",
    "butterfly/pistonball_v6",
    "magent2/battle_v4",
]
ENV_KWARGS: dict[str, dict[str, Any]] = {"magent2/battle_v4": {"map_size": 15}}


def algo_of(env_id: str) -> str:
    return "ppo_mask" if env_id.startswith("smax/") else "ppo"


def random_rate(experiment: Experiment, steps: int, repeats: int) -> dict[str, Any]:
    env = SequentialEnv(experiment.make_env(), experiment.config.options)
    rng = np.random.default_rng(0)
    env.action_space.seed(0)
    discrete = hasattr(env.action_space, "n")
    env.reset(seed=0)

    def run(n: int) -> float:
        start = time.perf_counter()
        for _ in range(n):
            action = rng.choice(np.flatnonzero(env.action_masks())) if discrete else env.action_space.sample()
            _, _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                env.reset()
        return n / (time.perf_counter() - start)

    run(min(200, steps))  # warm-up (JIT compilation, caches)
    rates = [run(steps) for _ in range(repeats)]
    env.close()
    return {"random_sub_steps_per_s": statistics.median(rates), "random_runs": rates, "n_agents": env.n_agents}


def ppo_rate(experiment: Experiment, steps: int, repeats: int) -> dict[str, Any]:
    vec_env = experiment.make_vec_env(0)  # natively batched families on their batch, as seqmarl train
    model = experiment.make_model(vec_env, 0)
    rollout = int(model.n_steps) * vec_env.num_envs
    model.learn(rollout)  # warm-up
    rates = []
    for _ in range(repeats):
        start = time.perf_counter()
        model.learn(steps, reset_num_timesteps=False)
        rates.append(steps / (time.perf_counter() - start))
    backend = type(vec_env.unwrapped.batch).__name__ if hasattr(vec_env.unwrapped, "batch") else type(vec_env).__name__
    vec_env.close()
    return {
        "ppo_sub_steps_per_s": statistics.median(rates),
        "ppo_runs": rates,
        "n_envs": vec_env.num_envs,
        "n_steps": int(model.n_steps),
        "policy": type(model.policy).__name__,
        "backend": backend,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--ids", nargs="+", default=DEFAULT_IDS)
    parser.add_argument("--random-steps", type=int, default=2000)
    parser.add_argument("--ppo-steps", type=int, default=4096)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--out", type=Path, default=Path("benchmarks/results/families.json"))
    args = parser.parse_args()
    rows: list[dict[str, Any]] = []
    for env_id in args.ids:
        row: dict[str, Any] = {"id": env_id, "algo": algo_of(env_id)}
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                experiment = Experiment.resolve(row["algo"], env_id, env_kwargs=ENV_KWARGS.get(env_id))
                row["env_kwargs"] = experiment.env_kwargs
                row.update(random_rate(experiment, args.random_steps, args.repeats))
                row.update(ppo_rate(experiment, args.ppo_steps, args.repeats))
        except ImportError as exc:
            row["skipped"] = str(exc)
        rows.append(row)
        shown = {k: (round(v, 1) if isinstance(v, float) else v) for k, v in row.items() if not k.endswith("runs")}
        print(json.dumps(shown), flush=True)
    print(f"\n{'id':32} {'agents':>6} {'random sub-steps/s':>19} {'PPO sub-steps/s':>16}  backend")
    for row in rows:
        if "skipped" in row:
            print(f"{row['id']:32} skipped: {row['skipped'][:70]}")
            continue
        print(
            f"{row['id']:32} {row['n_agents']:>6} {row['random_sub_steps_per_s']:>19.0f} "
            f"{row['ppo_sub_steps_per_s']:>16.0f}  {row['backend']}"
        )
    meta = {
        "command": "OMP_NUM_THREADS=1 python benchmarks/families.py "
        + " ".join(
            f"--{k.replace('_', '-')} {' '.join(v) if isinstance(v, list) else v}" for k, v in vars(args).items()
        ),
        "python": platform.python_version(),
        "machine": platform.machine(),
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"meta": meta, "rows": rows}, indent=2))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
