"""Where the real multi-agent envs of the sequential transformation live and step.

A backend (:class:`EnvBatch`) holds a batch of PettingZoo-style envs and answers for them in
one call: ``reset(indices, ...)`` and ``step(indices, joint_actions, ...)`` return the raw
PettingZoo results, one per index. The round engine keeps every sub-step in its own process;
only the last sub-step of a round reaches a backend, so intermediate sub-steps never cross a
process boundary.

- :class:`LocalEnvBatch`: the envs in this process (the default; one env for ``SequentialEnv``).
- :class:`seqmarl.sequential.workers.SubprocEnvBatch`: the envs split over worker processes.
- :class:`seqmarl.adapters.vmas.VmasEnvBatch`: one natively batched VMAS simulator.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping, Sequence
from typing import Any, NamedTuple

import numpy as np

from seqmarl.sequential.parallel import EnvSpec, as_parallel_env, new_parallel_env, spec_of

__all__ = [
    "EnvBatch",
    "EnvSpec",
    "JointActions",
    "LocalEnvBatch",
    "ResetResult",
    "StackedObservations",
    "StepResult",
    "spec_of",
]


class ResetResult(NamedTuple):
    """One env's ``reset``: PettingZoo ``(observations, infos)``, its ``agents`` and ``state()``."""

    observations: Mapping[str, Any]
    infos: dict[str, Any]
    agents: list[str]
    state: Any


class StepResult(NamedTuple):
    """One env's ``step``: the 5 PettingZoo dicts, ``agents`` after the step and ``state()``."""

    observations: Mapping[str, Any]
    rewards: dict[str, Any]
    terminations: dict[str, Any]
    truncations: dict[str, Any]
    infos: dict[str, Any]
    agents: list[str]
    state: Any


class StackedObservations(Mapping[str, Any]):
    """A PettingZoo observation dict whose arrays are the rows of one array.

    Workers send observations this way (one array per message instead of one per agent); reading
    ``obs[agent]`` gives the same values, dtype and shape as the env's own array. :attr:`block`
    lets a reader copy them all at once.

    :param agents: the dict's keys, in the env's order.
    :param block: ``block[k]`` is the observation of ``agents[k]``.
    """

    __slots__ = ("_rows", "agents", "block")

    def __init__(self, agents: tuple[str, ...], block: np.ndarray) -> None:
        self.agents = agents
        self.block = block
        self._rows: dict[str, int] | None = None

    def rows(self) -> dict[str, int]:
        """``{agent: its row in block}``."""
        if self._rows is None:
            self._rows = {agent: k for k, agent in enumerate(self.agents)}
        return self._rows

    def __getitem__(self, agent: str) -> np.ndarray:
        return self.block[self.rows()[agent]]

    def __contains__(self, agent: object) -> bool:
        return agent in self.rows()

    def __iter__(self) -> Iterator[str]:
        return iter(self.agents)

    def __len__(self) -> int:
        return len(self.agents)

    def __repr__(self) -> str:
        return f"StackedObservations({dict(self)!r})"


class JointActions(list):
    """The joint actions of one ``step`` call: a list of ``{agent: action}`` dicts, one per index.

    :attr:`packed` optionally holds the same actions compactly, ``(agents, values)``: the dict
    of row ``k`` is ``dict(zip(agents[k], values[k]))`` (``values[k]`` may have more columns).
    :class:`SubprocEnvBatch` sends that form to its workers: one array instead of one pickled
    numpy scalar per agent.
    """

    packed: tuple[list[list[str]], np.ndarray] | None = None

    @classmethod
    def from_packed(cls, agents: list[list[str]], values: np.ndarray) -> JointActions:
        """The dicts of a packed form (the workers' side)."""
        # a row has a column per possible agent; a round may have fewer
        joints = cls(dict(zip(names, row, strict=False)) for names, row in zip(agents, values, strict=True))
        joints.packed = (agents, values)
        return joints


class EnvBatch:
    """Interface of a batch of multi-agent envs (see the module docstring)."""

    num_envs: int
    spec: EnvSpec

    def reset(
        self, indices: Sequence[int], seeds: Sequence[int | None], options: Sequence[dict | None], with_state: bool
    ) -> list[ResetResult]:
        raise NotImplementedError

    def step(
        self, indices: Sequence[int], joint_actions: Sequence[dict[str, Any]], with_state: bool
    ) -> list[StepResult]:
        raise NotImplementedError

    def step_parts(
        self, indices: Sequence[int], joint_actions: Sequence[dict[str, Any]], with_state: bool
    ) -> Iterator[tuple[list[int], list[StepResult]]]:
        """``step``, answered in parts as they complete: ``(positions in indices, their results)``.

        The caller may work on a part while the rest still steps (:class:`SubprocEnvBatch`).
        It must exhaust or ``close()`` the iterator. Default: one part, from :meth:`step`.
        """
        yield list(range(len(indices))), self.step(indices, joint_actions, with_state)

    def get_attr(self, name: str, indices: Sequence[int]) -> list[Any]:
        raise NotImplementedError

    def set_attr(self, name: str, value: Any, indices: Sequence[int]) -> None:
        raise NotImplementedError

    def env_method(self, name: str, args: tuple, kwargs: dict, indices: Sequence[int]) -> list[Any]:
        raise NotImplementedError

    def close(self) -> None:
        raise NotImplementedError


def check_same_agents(spec: EnvSpec, other: Sequence[str]) -> None:
    if list(other) != spec.possible_agents:
        raise ValueError(
            f"The env copies have different possible_agents ({list(other)} vs "
            f"{spec.possible_agents}); every copy must be the same multi-agent env."
        )


class LocalEnvBatch(EnvBatch):
    """PettingZoo envs in this process, built from factories.

    :param env_fns: factories, each returning a new PettingZoo ``ParallelEnv`` (or ``AECEnv``).
    """

    def __init__(self, env_fns: Sequence[Callable[[], Any]]) -> None:
        self.envs = []
        seen: set[int] = set()
        for env_fn in env_fns:
            self.envs.append(new_parallel_env(env_fn, seen))
        self._init()

    @classmethod
    def of(cls, env: Any) -> LocalEnvBatch:
        """A batch of one env instance (PettingZoo parallel or AEC), as ``SequentialEnv`` holds it."""
        batch = cls.__new__(cls)
        batch.envs = [as_parallel_env(env)]
        batch._init()
        return batch

    def _init(self) -> None:
        if not self.envs:
            raise ValueError("A batch needs at least one env factory.")
        self.num_envs = len(self.envs)
        self.spec = spec_of(self.envs[0])
        for env in self.envs[1:]:
            check_same_agents(self.spec, env.possible_agents)

    def reset(
        self, indices: Sequence[int], seeds: Sequence[int | None], options: Sequence[dict | None], with_state: bool
    ) -> list[ResetResult]:
        results = []
        for i, seed, opts in zip(indices, seeds, options, strict=True):
            env = self.envs[i]
            observations, infos = env.reset(seed=seed, options=opts)
            results.append(ResetResult(observations, infos, list(env.agents), env.state() if with_state else None))
        return results

    def step(
        self, indices: Sequence[int], joint_actions: Sequence[dict[str, Any]], with_state: bool
    ) -> list[StepResult]:
        results = []
        for i, joint in zip(indices, joint_actions, strict=True):
            env = self.envs[i]
            observations, rewards, terminations, truncations, infos = env.step(joint)
            state = env.state() if with_state else None
            results.append(StepResult(observations, rewards, terminations, truncations, infos, list(env.agents), state))
        return results

    def get_attr(self, name: str, indices: Sequence[int]) -> list[Any]:
        return [getattr(self.envs[i], name) for i in indices]

    def set_attr(self, name: str, value: Any, indices: Sequence[int]) -> None:
        for i in indices:
            setattr(self.envs[i], name, value)

    def env_method(self, name: str, args: tuple, kwargs: dict, indices: Sequence[int]) -> list[Any]:
        return [getattr(self.envs[i], name)(*args, **kwargs) for i in indices]

    def close(self) -> None:
        for env in self.envs:
            env.close()
