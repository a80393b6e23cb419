"""Throughput: T-PPO on SequentialVecEnv vs T-PPO on DummyVecEnv(SequentialEnv) vs the SuperSuit route.

Same machine, same run, same PPO hyperparameters (SB3 defaults but ``n_steps``) and network,
same number of real env transitions (one real transition = one step of one env copy):

(a) ``seq-batched``  T-PPO on :class:`seqmarl.SequentialVecEnv` (single process)
(b) ``seq-dummy``    T-PPO on ``DummyVecEnv([Monitor(SequentialEnv(env))] * n_envs)``
(c) ``supersuit``    shared-policy PPO on ``concat_vec_envs_v1(pettingzoo_env_to_vec_env_v1(env))``

and, on the MPE envs, (a') ``seq-batched-2w`` (the PettingZoo envs in 2 worker processes),
(a'') ``seq-batched-1w+main`` (1 worker steps 9 copies while the main process steps 7),
(a3) ``seq-batched-1w+main-spin`` (8 + 8 copies, both processes busy-polling their pipe), and
``sb3-floor``: T-PPO on a VecEnv with (a)'s spaces whose steps cost nothing, i.e. SB3's
``collect_rollouts`` plus the policy alone: the least rollout time of any VecEnv under
unmodified SB3 PPO, so ``b / floor`` bounds what any VecEnv can gain over (b); and
``seq-batched-nocheck``: (a) with ``check_env_contract="off"``, so ``a / a_nocheck`` is the cost of
the default env-contract checks.

Each rollout collects ``T`` real steps from each of ``n_envs`` copies: ``n_steps = T * n_agents``
sub-steps for (a)/(b), ``n_steps = T`` for (c) (whose VecEnv has ``n_envs * n_agents`` slots),
so every path fills a buffer of the same ``n_envs * T * n_agents`` samples and does the same update.

The paths are measured interleaved (repeat r: a, b, c for every env), each measurement in a
forked child process (so its peak RSS is its own), and medians over repeats are reported:
the machine is shared and timings are noisy.

    OMP_NUM_THREADS=1 python benchmarks/throughput.py            # full run (~5-8 min on 2 cores)
    OMP_NUM_THREADS=1 python benchmarks/throughput.py --quick    # smoke test
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import json
import multiprocessing as mp
import platform
import resource
import statistics
import sys
import time
import warnings
from collections.abc import Callable
from typing import Any

import numpy as np
import torch as th
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv, VecMonitor

from seqmarl import make_sequential_vec_env, transformed_gamma

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from shared_policy import shared_policy_vec_env

PATHS = ("seq-batched", "seq-dummy", "supersuit")
#: optional (a'): (a) with the PettingZoo envs stepped in 2 worker processes (MPE only)
MP_PATH = "seq-batched-2w"
#: optional (a''): 1 worker process steps 9 of the 16 copies while the main process steps 7
SPLIT_PATH = "seq-batched-1w+main"
#: (a3) busy-polling pipes: 1 worker steps 8 copies, the main process 8, neither sleeps between messages
SPIN_PATH = "seq-batched-1w+main-spin"
#: SB3's own rollout cost on (a)'s spaces with an env that costs nothing: a floor for any T-PPO VecEnv
FLOOR_PATH = "sb3-floor"
#: (a) without the env-contract checks (``check_env_contract="off"``): what the default checks cost
NOCHECK_PATH = "seq-batched-nocheck"


def spread(n: int) -> Callable[[], Any]:
    from seqmarl.envs import make

    return lambda: make("mpe2/simple_spread_v3", N=n, max_cycles=25)  # simple_spread_v4 in mpe2 >= 1.2


def balance() -> Callable[[], Any]:
    from seqmarl.adapters.vmas import VmasParallelEnv

    return lambda: VmasParallelEnv("balance", max_steps=100)


def markov() -> Callable[[], Any]:
    from seqmarl.envs import make

    return lambda: make("matrix-markov")


# name -> (factory builder, n_agents, n_envs, real steps per rollout T, PPO iterations)
ENVS: dict[str, tuple[Callable[[], Callable[[], Any]], int, int, int, int]] = {
    "spread-N3": (lambda: spread(3), 3, 16, 32, 3),
    "spread-N10": (lambda: spread(10), 10, 16, 16, 2),
    "vmas-balance": (balance, 3, 16, 32, 2),
    "matrix-markov": (markov, 2, 16, 64, 3),
}


class TimedPPO(PPO):
    """PPO that clocks its rollout collection and its update, in wall and process CPU time."""

    def _setup_model(self) -> None:
        super()._setup_model()
        self.clock = {"rollout_wall": 0.0, "rollout_cpu": 0.0, "update_wall": 0.0, "update_cpu": 0.0}

    def _timed(self, key: str, fn: Callable[[], Any]) -> Any:
        wall, cpu = time.perf_counter(), time.process_time()
        out = fn()
        self.clock[f"{key}_wall"] += time.perf_counter() - wall
        self.clock[f"{key}_cpu"] += time.process_time() - cpu
        return out

    def collect_rollouts(self, *args: Any, **kwargs: Any) -> bool:
        return self._timed("rollout", lambda: super(TimedPPO, self).collect_rollouts(*args, **kwargs))

    def train(self) -> None:
        self._timed("update", lambda: super(TimedPPO, self).train())


class NullVecEnv(VecEnv):
    """(a)'s spaces and first observation, and steps that cost nothing (no env, no encoder).

    T-PPO on it measures what SB3's ``collect_rollouts`` and the policy cost by themselves per
    sub-step: no VecEnv under unmodified SB3 PPO can collect a rollout faster.
    """

    def __init__(self, like: VecEnv) -> None:
        super().__init__(like.num_envs, like.observation_space, like.action_space)
        like.seed(0)
        self._obs = like.reset()
        like.close()
        self._rewards = np.zeros(self.num_envs, dtype=np.float32)
        self._dones = np.zeros(self.num_envs, dtype=bool)
        self._infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]

    def reset(self) -> Any:
        return self._obs

    def step_async(self, actions: np.ndarray) -> None:
        pass

    def step_wait(self) -> Any:
        return self._obs, self._rewards, self._dones, self._infos

    def close(self) -> None:
        pass

    def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
        return [None] * self.num_envs

    def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
        pass

    def env_method(self, method_name: str, *args: Any, indices: Any = None, **kwargs: Any) -> list[Any]:
        return [None] * self.num_envs

    def env_is_wrapped(self, wrapper_class: Any, indices: Any = None) -> list[bool]:
        return [False] * self.num_envs


def build_vec_env(path: str, env_name: str, vmas_native: bool) -> tuple[Any, int]:
    factory_builder, n_agents, n_envs, _, _ = ENVS[env_name]
    if path == "seq-batched" and env_name == "vmas-balance" and vmas_native:
        from seqmarl import SequentialVecEnv
        from seqmarl.adapters.vmas import VmasEnvBatch

        vec = SequentialVecEnv(VmasEnvBatch("balance", n_envs, max_steps=100, seed=0))
        vec.seed(0)
        return VecMonitor(vec), n_agents
    env_fn = factory_builder()
    if path == FLOOR_PATH:
        return NullVecEnv(make_sequential_vec_env(env_fn, n_envs=n_envs, seed=0)), n_agents
    if path == SPLIT_PATH:
        split = {"n_workers": 1, "main_envs": 7, "start_method": "fork"}
        return make_sequential_vec_env(env_fn, n_envs=n_envs, seed=0, vec_env_kwargs=split), n_agents
    if path == SPIN_PATH:
        spin = {"n_workers": 1, "main_envs": 8, "start_method": "fork", "spin_s": 0.01}
        return make_sequential_vec_env(env_fn, n_envs=n_envs, seed=0, vec_env_kwargs=spin), n_agents
    if path == MP_PATH:
        workers = {"n_workers": 2, "start_method": "fork"}
        return make_sequential_vec_env(env_fn, n_envs=n_envs, seed=0, vec_env_kwargs=workers), n_agents
    if path == "seq-batched":
        return make_sequential_vec_env(env_fn, n_envs=n_envs, seed=0), n_agents
    if path == NOCHECK_PATH:
        return make_sequential_vec_env(env_fn, n_envs=n_envs, seed=0, check_env_contract="off"), n_agents
    if path == "seq-dummy":
        return make_sequential_vec_env(env_fn, n_envs=n_envs, seed=0, vec_env_cls=DummyVecEnv), n_agents
    # SuperSuit's SB3 wrapper with the seed() that SB3 2.9 calls (benchmarks/shared_policy.py)
    return shared_policy_vec_env(env_fn, n_envs), n_agents


def time_contract_checks() -> list[float]:
    """Clock the env-contract checks of this (child) process: returns ``[seconds so far]``."""
    from seqmarl.sequential.contract import EnvContract

    clock = [0.0]
    check = EnvContract.check

    def timed(self: Any, *args: Any, **kwargs: Any) -> None:
        start = time.perf_counter()
        try:
            check(self, *args, **kwargs)
        finally:
            clock[0] += time.perf_counter() - start

    EnvContract.check = timed  # type: ignore[method-assign]
    return clock


def rss_kib(field: str) -> int:
    with open("/proc/self/status") as status:
        for line in status:
            if line.startswith(field):
                return int(line.split()[1])
    return 0


def measure(path: str, env_name: str, quick: bool, vmas_native: bool) -> dict[str, float]:
    """One measurement (runs in a child process)."""
    warnings.filterwarnings("ignore")
    th.set_num_threads(1)
    rss_start = rss_kib("VmRSS")
    _, n_agents, n_envs, real_steps_per_rollout, iterations = ENVS[env_name]
    if quick:
        iterations = 1
    contract_clock = time_contract_checks() if path == "seq-batched" else None
    vec_env, n_agents = build_vec_env(path, env_name, vmas_native)
    sequential = path != "supersuit"
    n_steps = real_steps_per_rollout * (n_agents if sequential else 1)
    gamma = transformed_gamma(0.99, n_agents) if sequential else 0.99
    model = TimedPPO("MlpPolicy", vec_env, n_steps=n_steps, gamma=gamma, seed=0, device="cpu", verbose=0)
    children_cpu = resource.getrusage(resource.RUSAGE_CHILDREN)
    model.learn(iterations * n_steps * vec_env.num_envs)
    vec_env.close()  # joins worker processes, so that their CPU time is counted below
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    # worker processes only step envs during rollouts
    model.clock["rollout_cpu"] += (after.ru_utime + after.ru_stime) - (children_cpu.ru_utime + children_cpu.ru_stime)
    real = iterations * real_steps_per_rollout * n_envs
    if contract_clock is not None:  # wall seconds inside the env-contract checks (all of them rollout time)
        model.clock["contract_check_wall"] = contract_clock[0]
    per_1k = {key: value / real * 1000 for key, value in model.clock.items()}
    return {
        **per_1k,
        "total_wall": per_1k["rollout_wall"] + per_1k["update_wall"],
        "total_cpu": per_1k["rollout_cpu"] + per_1k["update_cpu"],
        "real_transitions": real,
        "samples": iterations * n_steps * vec_env.num_envs,
        "peak_rss_mib": rss_kib("VmHWM") / 1024,
        "buffer_mib": sum(
            getattr(model.rollout_buffer, name).nbytes for name in ("observations", "actions", "rewards", "values")
        )
        / 2**20,
        "rss_start_mib": rss_start / 1024,
    }


def _child(queue: Any, args: tuple) -> None:
    try:
        queue.put(("ok", measure(*args)))
    except Exception as error:  # report, do not hang the parent
        queue.put(("error", repr(error)))


def run_in_child(*args: Any) -> dict[str, float]:
    ctx = mp.get_context("fork")
    queue = ctx.Queue()
    process = ctx.Process(target=_child, args=(queue, args))
    process.start()
    status, value = queue.get()
    process.join()
    if status != "ok":
        raise RuntimeError(f"{args}: {value}")
    return value


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--envs", nargs="+", default=list(ENVS), choices=list(ENVS))
    parser.add_argument("--quick", action="store_true", help="1 repeat, 1 PPO iteration: a smoke test")
    parser.add_argument("--no-workers", action="store_true", help=f"skip {MP_PATH} (2 worker processes, MPE)")
    parser.add_argument("--vmas-per-copy", action="store_true", help="(a) on VMAS with one VMAS env per copy")
    parser.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "results", "throughput.json"))
    args = parser.parse_args()
    repeats = 1 if args.quick else args.repeats

    paths = {
        e: PATHS
        + (() if args.no_workers or not e.startswith("spread") else (MP_PATH, SPLIT_PATH, SPIN_PATH))
        + (() if e == "vmas-balance" else (FLOOR_PATH,))
        + ((NOCHECK_PATH,) if e.startswith("spread") else ())
        for e in args.envs
    }
    raw: dict[str, dict[str, list[dict[str, float]]]] = {e: {p: [] for p in paths[e]} for e in args.envs}
    start = time.time()
    for r in range(repeats):
        for env_name in args.envs:
            for path in paths[env_name]:  # interleaved: a, b, c back to back
                result = run_in_child(path, env_name, args.quick, not args.vmas_per_copy)
                raw[env_name][path].append(result)
                elapsed = time.time() - start
                line = f"total {result['total_wall']:.3f}s/1k (rollout {result['rollout_wall']:.3f})"
                print(f"[{elapsed:6.0f}s] repeat {r} {env_name:14s} {path:14s} {line}", flush=True)

    keys = ["rollout_wall", "update_wall", "total_wall", "rollout_cpu", "update_cpu", "total_cpu", "peak_rss_mib"]
    keys += ["buffer_mib"]
    medians = {
        e: {p: {k: statistics.median(m[k] for m in raw[e][p]) for k in keys} for p in paths[e]} for e in args.envs
    }
    ratios = {}
    for e in args.envs:
        med = medians[e]
        ratios[e] = {
            "a/c total_wall": med["seq-batched"]["total_wall"] / med["supersuit"]["total_wall"],
            "a/c total_cpu": med["seq-batched"]["total_cpu"] / med["supersuit"]["total_cpu"],
            "a/c rollout_wall": med["seq-batched"]["rollout_wall"] / med["supersuit"]["rollout_wall"],
            "b/c total_wall": med["seq-dummy"]["total_wall"] / med["supersuit"]["total_wall"],
            "b/a rollout_wall": med["seq-dummy"]["rollout_wall"] / med["seq-batched"]["rollout_wall"],
            "b/a rollout_cpu": med["seq-dummy"]["rollout_cpu"] / med["seq-batched"]["rollout_cpu"],
        }
        if MP_PATH in med:
            ratios[e]["a'/c total_wall"] = med[MP_PATH]["total_wall"] / med["supersuit"]["total_wall"]
            ratios[e]["b/a' rollout_wall"] = med["seq-dummy"]["rollout_wall"] / med[MP_PATH]["rollout_wall"]
        if SPLIT_PATH in med:
            ratios[e]["a''/c total_wall"] = med[SPLIT_PATH]["total_wall"] / med["supersuit"]["total_wall"]
            ratios[e]["b/a'' rollout_wall"] = med["seq-dummy"]["rollout_wall"] / med[SPLIT_PATH]["rollout_wall"]
        if SPIN_PATH in med:
            ratios[e]["a3/c total_wall"] = med[SPIN_PATH]["total_wall"] / med["supersuit"]["total_wall"]
            ratios[e]["b/a3 rollout_wall"] = med["seq-dummy"]["rollout_wall"] / med[SPIN_PATH]["rollout_wall"]
        checks = [
            m["contract_check_wall"] / m["rollout_wall"] for m in raw[e]["seq-batched"] if "contract_check_wall" in m
        ]
        if checks:  # measured inside (a): the share of its rollout spent in the default checks
            ratios[e]["contract checks % of a rollout_wall"] = 100 * statistics.median(checks)
        if NOCHECK_PATH in med:  # the cost of the default env-contract checks, side by side
            ratios[e]["a/a_nocheck rollout_wall"] = (
                med["seq-batched"]["rollout_wall"] / med[NOCHECK_PATH]["rollout_wall"]
            )
            ratios[e]["a/a_nocheck total_wall"] = med["seq-batched"]["total_wall"] / med[NOCHECK_PATH]["total_wall"]
        if FLOOR_PATH in med:
            # the most any VecEnv could gain over (b) under unmodified SB3 PPO
            ratios[e]["b/floor rollout_wall"] = med["seq-dummy"]["rollout_wall"] / med[FLOOR_PATH]["rollout_wall"]
            ratios[e]["a/floor rollout_wall"] = med["seq-batched"]["rollout_wall"] / med[FLOOR_PATH]["rollout_wall"]

    print(f"\nSeconds per 1k real transitions, median of {repeats} interleaved repeats (wall | process CPU)")
    header = f"{'env':14s} {'path':14s} {'rollout':>8s} {'update':>8s} {'total':>8s} | {'rollout':>8s} {'update':>8s} {'total':>8s} | {'peak RSS':>9s} {'buffer':>8s}"  # noqa: E501
    print(header)
    print("-" * len(header))
    for e in args.envs:
        for p in paths[e]:
            m = medians[e][p]
            wall = f"{m['rollout_wall']:8.3f} {m['update_wall']:8.3f} {m['total_wall']:8.3f}"
            cpu = f"{m['rollout_cpu']:8.3f} {m['update_cpu']:8.3f} {m['total_cpu']:8.3f}"
            print(f"{e:14s} {p:14s} {wall} | {cpu} | {m['peak_rss_mib']:5.0f} MiB {m['buffer_mib']:6.2f} MiB")
    print(
        f"\nRatios (a = seq-batched, b = seq-dummy, c = supersuit, a' = {MP_PATH}, a'' = {SPLIT_PATH}, "
        f"a3 = {SPIN_PATH}, floor = {FLOOR_PATH}; CPU of a'/a''/a3 includes their workers)"
    )
    for e in args.envs:
        print(f"{e:14s} " + "  ".join(f"{k} {v:.2f}" + ("" if "%" in k else "x") for k, v in ratios[e].items()))

    os.makedirs(os.path.dirname(args.out), exist_ok=True)
    with open(args.out, "w") as f:
        json.dump(
            {
                "command": " ".join(["OMP_NUM_THREADS=1 python benchmarks/throughput.py", *sys.argv[1:]]),
                "machine": {"python": platform.python_version(), "cpus": os.cpu_count(), "torch": th.__version__},
                "config": {
                    e: dict(zip(["n_agents", "n_envs", "T", "iterations"], ENVS[e][1:], strict=True)) for e in args.envs
                },
                "medians_per_1k_real_transitions": medians,
                "ratios": ratios,
                "raw": raw,
                "wall_seconds": time.time() - start,
            },
            f,
            indent=2,
        )
    print(f"\nwrote {args.out} ({time.time() - start:.0f}s)")


if __name__ == "__main__":
    np.set_printoptions(precision=3)
    main()
