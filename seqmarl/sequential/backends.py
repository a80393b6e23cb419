"""Where the real multi-agent envs of the sequential transformation live and step.

A backend (:class:`EnvBatch`) holds a batch of PettingZoo-style envs and answers for them in
one call: ``reset(indices, ...)`` and ``step(indices, joint_actions, ...)`` return the raw
PettingZoo results, one per index. The round engine keeps every sub-step in its own process;
only the last sub-step of a round reaches a backend, so intermediate sub-steps never cross a
process boundary.

- :class:`LocalEnvBatch`: the envs in this process (the default; one env for ``SequentialEnv``).
- :class:`seqmarl.sequential.workers.SubprocEnvBatch`: the envs split over worker processes.
- :class:`seqmarl.adapters.vmas.VmasEnvBatch`: one natively batched VMAS simulator.
- :class:`seqmarl.adapters.jaxmarl.JaxMarlEnvBatch`: JaxMARL's pure functions, jitted and vmapped.

:class:`EnvBatch` is the abstract base of them all; :class:`BatchParallelEnv` shows one copy of
any of them as a PettingZoo ``ParallelEnv`` (``VmasParallelEnv`` and ``SmaxParallelEnv`` are
that view over a batch of one).
"""

from __future__ import annotations

import abc
from collections.abc import Callable, Iterator, Mapping, Sequence
from typing import Any, NamedTuple

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from seqmarl.sequential.parallel import EnvSpec, as_parallel_env, new_parallel_env, spec_of

__all__ = [
    "BatchParallelEnv",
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


class EnvBatch(abc.ABC):
    """A batch of ``num_envs`` copies of one multi-agent env, answering for many copies in one call.

    The round engine (:class:`~seqmarl.SequentialVecEnv`, :class:`~seqmarl.SequentialEnv`) reaches
    the real env only through this interface. A subclass implements the six abstract methods
    below; :meth:`step_parts` has a default. :class:`BatchParallelEnv` then presents any copy of
    it as a PettingZoo ``ParallelEnv``, with nothing more to write.

    Conventions shared by every method:

    - ``indices`` are distinct copy numbers in ``range(num_envs)``, in any order; a list-valued
      answer has one entry per index, **in the order of** ``indices``.
    - A per-copy argument (``seeds[k]``, ``options[k]``, ``joint_actions[k]``) belongs to copy
      ``indices[k]``.
    - Copies not in ``indices`` keep their state: they do not reset and do not advance.
    - Observations, rewards, terminations, truncations and infos are PettingZoo's dicts,
      ``{agent: value}``, for one copy.
    """

    #: number of copies; copy numbers are ``0 .. num_envs - 1``
    num_envs: int
    #: what every copy declares: ``possible_agents``, per-agent observation and action spaces,
    #: ``state_space`` (``None`` without a global state), ``metadata`` and ``render_mode``
    spec: EnvSpec

    @abc.abstractmethod
    def reset(
        self, indices: Sequence[int], seeds: Sequence[int | None], options: Sequence[dict | None], with_state: bool
    ) -> list[ResetResult]:
        """Start a new episode in each copy of ``indices``.

        :param indices: the copies to reset.
        :param seeds: ``seeds[k]`` seeds copy ``indices[k]``; ``None``: unseeded (the copy goes on
            with its own random stream). A batch with one random state for all its copies may
            re-seed it from the first seed given (and say so).
        :param options: ``options[k]`` is passed as PettingZoo's ``reset(options=...)`` of copy
            ``indices[k]``; ``None``: none.
        :param with_state: whether the caller reads the global state: fill
            :attr:`ResetResult.state` with the copy's ``state()``. When ``False`` it is ``None``
            (a batch may skip computing it); a copy without a global state may leave it ``None``
            or raise ``NotImplementedError`` / ``AttributeError``.
        :return: one :class:`ResetResult` per index, in the order of ``indices``: the
            observations and infos of the agents that start (``agents``).
        """

    @abc.abstractmethod
    def step(
        self, indices: Sequence[int], joint_actions: Sequence[dict[str, Any]], with_state: bool
    ) -> list[StepResult]:
        """Advance each copy of ``indices`` by one real (simultaneous) step.

        :param indices: the copies to step; every other copy stays where it is.
        :param joint_actions: ``joint_actions[k]`` is the ``{agent: action}`` of copy
            ``indices[k]``, one action (an element of the agent's action space) per agent live
            in that copy (the ``agents`` of its last result).
        :param with_state: as in :meth:`reset`: fill :attr:`StepResult.state` with ``state()``
            after the step.
        :return: one :class:`StepResult` per index, in the order of ``indices``. Its dicts have
            the agents live before the step; ``agents`` are the ones live after it (an agent
            that terminated or truncated leaves; ``[]`` ends the episode).
        """

    def step_parts(
        self, indices: Sequence[int], joint_actions: Sequence[dict[str, Any]], with_state: bool
    ) -> Iterator[tuple[list[int], list[StepResult]]]:
        """``step``, answered in parts as they complete: ``(positions in indices, their results)``.

        The caller may work on a part while the rest still steps (:class:`SubprocEnvBatch`).
        It must exhaust or ``close()`` the iterator. Default: one part, from :meth:`step`.

        :return: an iterator of ``(positions, results)``: ``results[j]`` is the
            :class:`StepResult` of copy ``indices[positions[j]]``; every position comes exactly once.
        """
        yield list(range(len(indices))), self.step(indices, joint_actions, with_state)

    @abc.abstractmethod
    def get_attr(self, name: str, indices: Sequence[int]) -> list[Any]:
        """The attribute ``name`` of each copy (``VecEnv.get_attr``).

        :param name: an attribute of the env copies (a batch with one simulator for all copies
            may answer its own, the same value for each index).
        :param indices: the copies asked.
        :return: one value per index, in the order of ``indices``.
        :raises AttributeError: when the copies have no such attribute.
        """

    @abc.abstractmethod
    def set_attr(self, name: str, value: Any, indices: Sequence[int]) -> None:
        """Set the attribute ``name`` of each copy of ``indices`` to ``value`` (``VecEnv.set_attr``).

        :param name: the attribute.
        :param value: its new value, the same for every copy.
        :param indices: the copies to change.
        :raises AttributeError: when the batch cannot change it (say why).
        """

    @abc.abstractmethod
    def env_method(self, name: str, args: tuple, kwargs: dict, indices: Sequence[int]) -> list[Any]:
        """Call the method ``name(*args, **kwargs)`` of each copy (``VecEnv.env_method``).

        ``env_method("render", (), {}, [i])`` is how :meth:`BatchParallelEnv.render` draws copy
        ``i``: it should return what that copy's PettingZoo ``render()`` would.

        :param name: a method of the env copies.
        :param args: positional arguments, the same for every copy.
        :param kwargs: keyword arguments, the same for every copy.
        :param indices: the copies called.
        :return: one return value per index, in the order of ``indices``.
        """

    @abc.abstractmethod
    def close(self) -> None:
        """Release what the batch holds (env copies, worker processes, devices).

        Called when its owner (a vec env, a :class:`BatchParallelEnv`) closes; no other method
        is called after it, but ``close`` itself may come again. A batch with nothing to
        release does nothing.
        """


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


class BatchParallelEnv(ParallelEnv):
    """One copy of any :class:`EnvBatch` as a PettingZoo ``ParallelEnv``.

    A family with a native batch (:class:`~seqmarl.adapters.vmas.VmasEnvBatch`,
    :class:`~seqmarl.adapters.jaxmarl.JaxMarlEnvBatch`, or one of your own) gets its single-env
    form from this view: for :class:`~seqmarl.SequentialEnv`, :class:`~seqmarl.JointPolicy`,
    evaluation, SuperSuit's vec envs or PettingZoo's tests. ``reset`` and ``step`` are the
    batch's, for one index; ``state()`` is the state the last of them returned.

    .. code-block:: python

        env = BatchParallelEnv(VmasEnvBatch("balance", num_envs=1, seed=0))
        observations, infos = env.reset(seed=0)

    :param batch: the batch; the view owns it (:meth:`close` closes it). A batch of one copy is
        the usual case; the copies the view does not show stay where they are (a batch that
        steps all its copies together, like VMAS, still steps them).
    :param index: the copy shown.
    :raises TypeError: when ``batch`` is not an :class:`EnvBatch`.
    :raises IndexError: for an index outside ``range(batch.num_envs)``.
    """

    metadata: dict[str, Any] = {"name": "env_batch", "render_modes": []}

    def __init__(self, batch: EnvBatch, index: int = 0) -> None:
        if not isinstance(batch, EnvBatch):
            raise TypeError(f"BatchParallelEnv shows a copy of an EnvBatch, got {type(batch).__name__}.")
        if not 0 <= index < batch.num_envs:
            raise IndexError(f"index {index} is not a copy of this batch of {batch.num_envs}.")
        self.batch = batch
        self.index = int(index)
        spec = batch.spec
        self.metadata = {**type(self).metadata, **spec.metadata, "is_parallelizable": True}
        self.possible_agents: list[str] = list(spec.possible_agents)
        self.agents: list[str] = []
        self.render_mode = spec.render_mode
        self._state: Any = None

    @property
    def state_space(self) -> spaces.Space:
        """The batch's ``spec.state_space``; no attribute when it has none (as PettingZoo envs do)."""
        space = self.batch.spec.state_space
        if space is None:
            raise AttributeError(f"{self.metadata['name']} has no state_space: its batch declares no global state.")
        return space

    def observation_space(self, agent: str) -> spaces.Space:
        return self.batch.spec.observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Space:
        return self.batch.spec.action_spaces[agent]

    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        result = self.batch.reset([self.index], [seed], [options], self._with_state)[0]
        self.agents = list(result.agents)
        self._state = result.state
        return dict(result.observations), result.infos

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        result = self.batch.step([self.index], [dict(actions)], self._with_state)[0]
        self.agents = list(result.agents)
        self._state = result.state
        return dict(result.observations), result.rewards, result.terminations, result.truncations, result.infos

    def state(self) -> np.ndarray:
        """The global state after the last reset or step.

        :raises NotImplementedError: when the batch declares no ``state_space``.
        :raises RuntimeError: before the first reset.
        """
        if not self._with_state:
            raise NotImplementedError(f"{self.metadata['name']} has no global state (its batch declares none).")
        if self._state is None:
            raise RuntimeError("Call reset() before state().")
        return self._state

    def render(self) -> Any:
        """The copy's frame: the batch's ``env_method("render")`` for this index."""
        return self.batch.env_method("render", (), {}, [self.index])[0]

    def close(self) -> None:
        self.batch.close()

    @property
    def _with_state(self) -> bool:
        return self.batch.spec.state_space is not None
