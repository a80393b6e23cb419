"""Accepting PettingZoo envs: parallel or AEC, one new instance per copy, and what they declare.

The wrapper (:mod:`seqmarl.sequential.env`) and the env batches (:mod:`seqmarl.sequential.backends`)
both build envs through these helpers.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import gymnasium as gym
from pettingzoo.utils.conversions import aec_to_parallel
from pettingzoo.utils.env import AECEnv, ParallelEnv


def as_parallel_env(env: Any) -> ParallelEnv:
    """Accept a PettingZoo ``ParallelEnv`` (returned as is) or ``AECEnv`` (converted).

    :raises TypeError: for anything else, saying what to pass instead.
    :raises ValueError: for a turn-based AEC env, which PettingZoo's ``aec_to_parallel`` cannot convert.
    """
    if isinstance(env, ParallelEnv):
        return env
    if isinstance(env, AECEnv):
        try:
            return aec_to_parallel(env)
        except AssertionError as exc:  # PettingZoo asserts metadata["is_parallelizable"]
            raise ValueError(
                f"{type(env.unwrapped).__name__} is a turn-based PettingZoo AEC env (its metadata has no "
                "is_parallelizable: True), which aec_to_parallel cannot convert: the sequential transformation "
                "needs a ParallelEnv, where every agent acts at each step. Pass the package's parallel env "
                "(`module.parallel_env()`), or set metadata['is_parallelizable'] = True if the env updates once "
                "per cycle of all agents (then aec_to_parallel applies)."
            ) from exc
    if isinstance(env, gym.Env):
        raise TypeError(
            f"{type(env).__name__} is a single-agent Gymnasium env; SequentialEnv wraps PettingZoo "
            "multi-agent envs. Pass a pettingzoo ParallelEnv or AECEnv (e.g. `module.parallel_env()`)."
        )
    raise TypeError(
        f"Expected a PettingZoo ParallelEnv or AECEnv, got {type(env).__name__}. "
        "Most PettingZoo packages build one with `module.parallel_env(...)`."
    )


def new_parallel_env(env_fn: Any, seen: set[int]) -> ParallelEnv:
    """Call a factory for one env copy; refuse an instance already built for another copy.

    :param env_fn: factory returning a PettingZoo env.
    :param seen: ids of the instances built so far for this vec env (updated).
    """
    env = as_parallel_env(env_fn())
    if id(env) in seen:
        raise ValueError(
            "env_fn returned the same PettingZoo env instance twice; every copy needs its own "
            "env. Pass a factory that builds a new one, e.g. `lambda: module.parallel_env()`."
        )
    seen.add(id(env))
    return env


class EnvSpec(NamedTuple):
    """What the sequential transformation needs to know about an env (or the envs of a batch)."""

    possible_agents: list[str]
    observation_spaces: dict[str, Any]
    action_spaces: dict[str, Any]
    state_space: Any
    metadata: dict[str, Any]
    render_mode: str | None


def spec_of(env: Any) -> EnvSpec:
    """The :class:`EnvSpec` of a PettingZoo parallel env.

    :raises TypeError: for an env without ``possible_agents``.
    """
    if not hasattr(env, "possible_agents"):
        raise TypeError(
            f"{type(env).__name__} has no `possible_agents`: a PettingZoo ParallelEnv lists every agent it "
            "can have in `self.possible_agents` (set it in __init__)."
        )
    agents = list(env.possible_agents)
    return EnvSpec(
        agents,
        {a: env.observation_space(a) for a in agents},
        {a: env.action_space(a) for a in agents},
        getattr(env, "state_space", None),
        dict(getattr(env, "metadata", {}) or {}),
        getattr(env, "render_mode", None),
    )
