"""What the tabular methods see of a finite PettingZoo env: checked Discrete actions, table keys, team rewards.

Both the exact search (:mod:`seqmarl.tabular.optimum`) and the learners
(:mod:`seqmarl.tabular.learners`) go through :class:`TabularEnv`, so they agree on what a state
is (the live agents' observations, as bytes) and on the team reward of a step.
"""

from __future__ import annotations

import itertools
import math
import numbers
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from seqmarl import checks
from seqmarl.sequential.backends import LocalEnvBatch
from seqmarl.sequential.options import SequentialOptions, TeamReward
from seqmarl.sequential.parallel import as_parallel_env, spec_of
from seqmarl.sequential.real_step import RealStepper

__all__ = [
    "EnvFn",
    "JointAction",
    "StateKey",
    "TabularEnv",
    "check_gamma",
    "check_probability",
    "check_seed",
    "finite",
    "new_view",
]

EnvFn = Callable[[], Any]
"""A factory that builds a fresh PettingZoo env (``ParallelEnv`` or ``AECEnv``)."""
StateKey = tuple[tuple[str, ...], tuple[bytes, ...]]
"""A table key: the live agents and the bytes of each one's observation."""
JointAction = tuple[int, ...]
"""One action per live agent, in ``possible_agents`` order (the env's own action values)."""


def check_gamma(gamma: Any) -> float:
    """:return: ``gamma`` as a float in ``(0, 1]``.
    :raises TypeError: for a value that is not a real number.
    :raises ValueError: outside ``(0, 1]``.
    """
    if isinstance(gamma, bool) or not isinstance(gamma, numbers.Real):
        raise TypeError(f"gamma must be a number in (0, 1], got {gamma!r}.")
    if not 0.0 < float(gamma) <= 1.0:
        raise ValueError(f"gamma must be in (0, 1] (1: undiscounted finite episodes), got {gamma}.")
    return float(gamma)


def check_probability(name: str, value: Any, low_open: bool = False) -> float:
    """:return: ``value`` as a float in ``[0, 1]`` (``(0, 1]`` when ``low_open``).
    :raises TypeError: for a value that is not a real number.
    :raises ValueError: outside the interval.
    """
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise TypeError(f"{name} must be a number in {'(0, 1]' if low_open else '[0, 1]'}, got {value!r}.")
    value = float(value)
    if not (0.0 < value <= 1.0 if low_open else 0.0 <= value <= 1.0):
        raise ValueError(f"{name} must be in {'(0, 1]' if low_open else '[0, 1]'}, got {value}.")
    return value


def _observation_bytes(value: Any) -> bytes:
    """Hashable bytes of one agent's observation: arrays, numbers, tuples and dicts of them."""
    if type(value) is np.ndarray and value.dtype != object:  # the common case first: it runs every step
        return value.dtype.str.encode() + repr(value.shape).encode() + value.tobytes()
    if isinstance(value, Mapping):
        return b"{" + b",".join(repr(k).encode() + b":" + _observation_bytes(value[k]) for k in sorted(value)) + b"}"
    if isinstance(value, tuple | list):
        return b"(" + b",".join(_observation_bytes(v) for v in value) + b")"
    array = np.asarray(value)
    if array.dtype == object:
        raise TypeError(
            f"Cannot turn an observation of type {type(value).__name__} into a table key: tabular methods need "
            "observations made of arrays or numbers (Box, Discrete, MultiDiscrete, Tuple or Dict spaces)."
        )
    # dtype and shape take part: the same bytes in two layouts are two observations.
    return array.dtype.str.encode() + repr(array.shape).encode() + array.tobytes()


class TabularEnv:
    """A finite PettingZoo env seen as a table: agents with Discrete actions, states as bytes keys.

    .. code-block:: python

        view = TabularEnv(make("matrix-table1"))
        observations, _ = view.env.reset(seed=0)
        view.joint_actions(view.env.agents)[:2]      # [(0, 0), (0, 1)]

    :param env: a PettingZoo ``ParallelEnv`` or ``AECEnv`` whose agents all have ``Discrete``
        action spaces.
    :param team_reward: ``"mean"`` (default) or ``"sum"`` of a step's rewards over the agents
        in its reward dict, or ``callable(rewards) -> float`` (the same rule as
        :class:`~seqmarl.SequentialOptions`).
    :raises TypeError: for an env that is not PettingZoo or an agent without a Discrete action space.
    """

    def __init__(self, env: Any, team_reward: TeamReward = "mean") -> None:
        self.env: ParallelEnv = as_parallel_env(env)
        spec = spec_of(self.env)
        self.possible_agents: tuple[str, ...] = tuple(spec.possible_agents)
        if not self.possible_agents:
            raise ValueError(f"{type(self.env).__name__} has no agents (possible_agents is empty).")
        self.action_starts: dict[str, int] = {}
        self.action_counts: dict[str, int] = {}
        for agent, space in spec.action_spaces.items():
            if not isinstance(space, spaces.Discrete):
                raise TypeError(
                    f"Tabular methods need Discrete action spaces, but agent {agent!r} of "
                    f"{type(self.env).__name__} has {space}. Discretise its actions first (e.g. a PettingZoo "
                    "action wrapper), or use a function-approximation learner on the sequential env instead."
                )
            self.action_starts[agent] = int(space.start)
            self.action_counts[agent] = int(space.n)
        # SequentialOptions validates the rule and refuses non-finite rewards: one definition of it.
        self.options = SequentialOptions(team_reward=team_reward)
        # the real step of training and evaluation (team reward, who is live), over this one env
        self._stepper = RealStepper(LocalEnvBatch.of(self.env), self.options, self.possible_agents)
        self._joint_actions: dict[tuple[str, ...], list[JointAction]] = {}

    @staticmethod
    def key(observations: Mapping[str, Any], live: Sequence[str]) -> StateKey:
        """The table key of a state: the live agents and the bytes of their observations.

        :param observations: ``{agent: observation}`` (agents that are not live are ignored).
        :param live: the live agents, in ``possible_agents`` order.
        """
        try:
            return tuple(live), tuple(_observation_bytes(observations[agent]) for agent in live)
        except KeyError as exc:
            raise ValueError(
                f"The env returned no observation for the live agent {exc.args[0]!r}: every agent in "
                "env.agents needs one."
            ) from None

    def actions(self, agent: str) -> range:
        """The env's action values of ``agent`` (``Discrete(n, start)`` → ``start .. start + n - 1``)."""
        start = self.action_starts[agent]
        return range(start, start + self.action_counts[agent])

    def joint_actions(self, live: Sequence[str]) -> list[JointAction]:
        """Every joint action of the ``live`` agents, in lexicographic order (cached per live set)."""
        live = tuple(live)
        if live not in self._joint_actions:
            self._joint_actions[live] = list(itertools.product(*(self.actions(a) for a in live)))
        return self._joint_actions[live]

    def step(self, live: Sequence[str], joint: JointAction) -> tuple[dict[str, Any], float, list[str]]:
        """Play one real step.

        :param live: the acting agents.
        :param joint: one action per live agent.
        :return: ``(observations, team reward, live agents after the step)``; no live agents:
            the episode is over.
        """
        step = self._stepper.step([0], [dict(zip(live, joint, strict=True))])[0]
        return step.result.observations, step.team_reward, step.live  # type: ignore[return-value]

    def reset(self, seed: int | None) -> tuple[dict[str, Any], list[str]]:
        """:return: ``(observations, live agents)`` of a new episode (``seed=None``: unseeded).

        :raises ValueError: when the env has no live agent after ``reset()``.
        """
        results, lives = self._stepper.reset([0], [seed])
        return results[0].observations, lives[0]  # type: ignore[return-value]


def new_view(env_fn: EnvFn, team_reward: TeamReward) -> TabularEnv:
    """A :class:`TabularEnv` of a fresh env from ``env_fn``.

    :raises TypeError: when ``env_fn`` is not callable (an env instance was passed instead).
    """
    if not callable(env_fn):
        raise TypeError(
            f"env_fn must be a factory that builds the env, got {type(env_fn).__name__}: pass e.g. "
            "`lambda: make('matrix-table1')` (the search and the learners need fresh envs)."
        )
    return TabularEnv(env_fn(), team_reward)


def check_seed(seed: Any) -> int:
    """:return: ``seed`` as a non-negative int (the exact methods need a seeded, reproducible env)."""
    value = checks.seed("seed", seed)
    if value is None:
        raise TypeError("seed must be a non-negative integer: the exact search replays a seeded episode.")
    return value


def finite(name: str, value: Any) -> float:
    """:return: ``value`` as a finite float. :raises TypeError/ValueError: otherwise."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise TypeError(f"{name} must be a number, got {value!r}.")
    if not math.isfinite(float(value)):
        raise ValueError(f"{name} must be finite, got {value}.")
    return float(value)
