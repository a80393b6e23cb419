"""``--timing``: T-PPO's wall time per real step against the shared route's, interleaved in one process."""

from __future__ import annotations

import time
from pathlib import Path
from tempfile import TemporaryDirectory
from typing import Any

import numpy as np

from seqmarl.envs.families import NATIVE_BATCHES

from .methods import zoo_method
from .runs import Run
from .tasks import TASKS, Task
from .training import build_seqmarl, build_shared

#: the timing of T-PPO on one env object per copy where the family has a native batch
OBJECTS = "tppo-env-objects"


def has_native_batch(task: Task) -> bool:
    """Whether ``seqmarl train`` steps the task's family as one native batch (VMAS, JaxMARL)."""
    return bool(NATIVE_BATCHES.get(task.env_id.partition("/")[0]))


def timing(task_name: str, repeats: int, rollouts: int) -> dict[str, Any]:
    """Wall time per real step of T-PPO (the zoo entry) vs the shared route, interleaved, medians.

    Both train ``rollouts`` rollouts per repeat (collection and update) after a warm-up rollout;
    repeats alternate between the two, so machine load falls on both alike.
    """
    task = TASKS[task_name]
    with TemporaryDirectory() as tmp:
        methods = dict.fromkeys(["tppo", zoo_method(task), "shared"])  # MLP, the zoo entry's
        trainers = {
            m: (build_seqmarl if m != "shared" else build_shared)(Run(Path(tmp), task_name, m, 0)) for m in methods
        }
        if has_native_batch(task):  # like for like: T-PPO stepping env objects, as the shared route does
            trainers[OBJECTS] = build_seqmarl(Run(Path(tmp), task_name, zoo_method(task), 0), native_batch=False)
        per_step: dict[str, list[float]] = {m: [] for m in trainers}
        for trainer in trainers.values():  # with the run's callbacks: their cost is the method's
            trainer.model.learn(trainer.model.n_steps * trainer.vec_env.num_envs, callback=trainer.callbacks)  # warm-up
        for _ in range(repeats):
            for method, trainer in trainers.items():
                model = trainer.model
                before = trainer.real_steps()
                start = time.perf_counter()
                model.learn(
                    rollouts * model.n_steps * trainer.vec_env.num_envs,
                    callback=trainer.callbacks,
                    reset_num_timesteps=False,
                )
                per_step[method].append((time.perf_counter() - start) / (trainer.real_steps() - before))
        for trainer in trainers.values():
            trainer.vec_env.close()
    medians = {m: float(np.median(v)) for m, v in per_step.items()}
    zoo = zoo_method(TASKS[task_name])
    return {
        "task": task_name,
        "method": zoo,
        "ms_per_real_step": {m: 1e3 * v for m, v in medians.items()},
        "runs_ms": {m: [1e3 * x for x in v] for m, v in per_step.items()},
        "ratio": medians[zoo] / medians["shared"],
        "ratio_mlp": medians["tppo"] / medians["shared"],
        # same stepping: both step one env object per copy; `ratio` is each on its best stepping
        "ratio_same_stepping": medians.get(OBJECTS, medians[zoo]) / medians["shared"],
        "native_batch": has_native_batch(task),
        "repeats": repeats,
        "rollouts": rollouts,
    }
