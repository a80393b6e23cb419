"""Image observations: T-PPO on pistonball (20 pistons), flat mode vs dict mode (a CNN), same PPO.

Each setting trains PPO for ``--iterations`` rollouts of ``--n-steps`` sub-steps in a forked child
process (so its peak RSS is its own) and reports sub-steps per second (rollout and update, wall)
and the peak memory:

``flat``             the observation flattened (``observation_mode="flat"``, ``MlpPolicy``): what
                     seqmarl did before images were kept as images;
``dict``             ``observation_mode="dict"``, ``MultiInputPolicy``: SB3's NatureCNN on the
                     ``uint8`` image (channels first), the flat parts through an MLP;
``dict-84``          the same on SuperSuit's ``resize_v1`` to 84 x 84 (a ``parallel_wrappers`` entry);
``dict-84-attention`` that with :class:`~seqmarl.AgentAttentionExtractor` (NatureCNN, then attention).

    OMP_NUM_THREADS=1 python benchmarks/image_envs.py --out benchmarks/results/image_envs.json
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import json
import multiprocessing as mp
import resource
import time
import warnings
from typing import Any

from stable_baselines3 import PPO

from seqmarl import AgentAttentionExtractor, make_sequential_vec_env
from seqmarl.envs import make

SETTINGS = ("flat", "dict", "dict-84", "dict-84-attention")


def env_fn(setting: str, n_pistons: int) -> Any:
    def build() -> Any:
        env = make("butterfly/pistonball_v6", n_pistons=n_pistons)
        if "84" in setting:
            import supersuit

            env = supersuit.resize_v1(env, x_size=84, y_size=84)
        return env

    return build


class TimedPPO(PPO):
    """PPO that clocks its rollouts and its updates (wall seconds)."""

    def _setup_model(self) -> None:
        super()._setup_model()
        self.clock = {"rollout": 0.0, "update": 0.0}

    def collect_rollouts(self, *args: Any, **kwargs: Any) -> bool:
        start = time.perf_counter()
        try:
            return super().collect_rollouts(*args, **kwargs)
        finally:
            self.clock["rollout"] += time.perf_counter() - start

    def train(self) -> None:
        start = time.perf_counter()
        super().train()
        self.clock["update"] += time.perf_counter() - start


def measure(setting: str, args: argparse.Namespace) -> dict[str, Any]:
    warnings.filterwarnings("ignore")
    options = {"observation_mode": "flat" if setting == "flat" else "dict"}
    vec_env = make_sequential_vec_env(env_fn(setting, args.n_pistons), n_envs=args.n_envs, seed=0, options=options)
    kwargs: dict[str, Any] = {}
    if setting.endswith("attention"):
        kwargs["policy_kwargs"] = AgentAttentionExtractor.policy_kwargs(vec_env)
    policy = "MlpPolicy" if setting == "flat" else "MultiInputPolicy"
    model = TimedPPO(
        policy,
        vec_env,
        n_steps=args.n_steps,
        batch_size=args.batch_size,
        n_epochs=args.n_epochs,
        seed=0,
        device="cpu",
        **kwargs,
    )
    sub_steps = args.iterations * args.n_steps * args.n_envs
    start = time.perf_counter()
    model.learn(sub_steps)
    wall = time.perf_counter() - start
    vec_env.close()
    return {
        "setting": setting,
        "sub_steps": sub_steps,
        "sub_steps_per_s": sub_steps / wall,
        "rollout_sub_steps_per_s": sub_steps / model.clock["rollout"],
        "update_s": model.clock["update"],
        "rollout_s": model.clock["rollout"],
        "parameters": sum(p.numel() for p in model.policy.parameters()),
        "peak_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        "observation_space": str(vec_env.observation_space)[:200],
    }


def _child(queue: Any, setting: str, args: argparse.Namespace) -> None:
    try:
        queue.put(("ok", measure(setting, args)))
    except Exception as error:  # report, do not hang the parent
        queue.put(("error", repr(error)))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--settings", nargs="+", default=list(SETTINGS), choices=SETTINGS)
    parser.add_argument("--n-pistons", type=int, default=20)
    parser.add_argument("--n-envs", type=int, default=4)
    parser.add_argument("--n-steps", type=int, default=128)
    parser.add_argument("--batch-size", type=int, default=256)  # rl-zoo's Atari PPO: 8 x 128 steps, 256, 4 epochs
    parser.add_argument("--n-epochs", type=int, default=4)
    parser.add_argument("--iterations", type=int, default=2)
    parser.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "results", "image_envs.json"))
    args = parser.parse_args()
    ctx = mp.get_context("fork")
    results = []
    for setting in args.settings:
        queue = ctx.Queue()
        process = ctx.Process(target=_child, args=(queue, setting, args))
        process.start()
        status, value = queue.get()
        process.join()
        if status != "ok":
            raise RuntimeError(f"{setting}: {value}")
        results.append(value)
        rates = f"{value['sub_steps_per_s']:7.1f} sub-steps/s (rollout alone {value['rollout_sub_steps_per_s']:7.1f})"
        print(f"{setting:18s} {rates} peak RSS {value['peak_rss_mib']:6.0f} MiB, {value['parameters']:,} parameters")
    os.makedirs(os.path.dirname(args.out), exist_ok=True)
    with open(args.out, "w") as handle:
        command = "OMP_NUM_THREADS=1 python benchmarks/image_envs.py " + " ".join(
            f"--{k.replace('_', '-')} {' '.join(v) if isinstance(v, list) else v}"
            for k, v in vars(args).items()
            if k != "out"
        )
        json.dump({"command": command, "results": results}, handle, indent=1)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
