"""The random baseline of every task: the floor of the normalised scores, kept next to the task's runs."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, cast

import numpy as np

from benchmarks.shared_policy import homogenize
from seqmarl.evaluation import play_episodes
from seqmarl.sequential.options import SequentialOptions
from seqmarl.zoo.experiment import make_env

from .tasks import EVAL_SEED, Task


def random_return(task: Task, episodes: int) -> float:
    """Mean team return of uniform random (valid) actions: the floor of the normalised gaps."""
    env = homogenize(make_env(task.env_id, task.env_kwargs), ())
    rng = np.random.default_rng(0)

    def act(observations: Any, infos: Any, live: list[str]) -> dict[str, Any]:
        actions = {}
        for agent in live:
            space = env.action_space(agent)
            mask = (infos.get(agent) or {}).get("action_mask")
            if mask is not None and np.any(mask):
                actions[agent] = int(rng.choice(np.flatnonzero(mask)))
            else:
                space.seed(int(rng.integers(1 << 31)))
                actions[agent] = space.sample()
        return actions

    options = SequentialOptions(team_reward=cast(Any, task.team_reward))
    returns, _ = play_episodes(env, env.possible_agents, act, options, episodes, EVAL_SEED)
    return float(np.mean(returns))


def cached_random_return(folder: Path, task: Task) -> float | None:
    """:func:`random_return`, kept in ``<task folder>/random.json`` (SMAX's is computed in its own environment)."""
    cache = folder / "random.json"
    if cache.is_file():
        return float(json.loads(cache.read_text())["return_mean"])
    try:
        value = random_return(task, task.eval_episodes)
    except (ImportError, ValueError) as exc:  # the family's package is not in this environment
        print(f"{task.env_id}: no random baseline here ({exc}); run --report where the package is installed")
        return None
    cache.write_text(json.dumps({"return_mean": value, "episodes": task.eval_episodes, "seed": EVAL_SEED}))
    return value
