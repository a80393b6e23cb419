"""Where the real multi-agent envs of a :class:`~seqmarl.SequentialVecEnv` live and step.

A backend holds a batch of PettingZoo-style envs and answers for them in one call:
``reset(indices, ...)`` and ``step(indices, joint_actions, ...)`` return the raw PettingZoo
results, one per index. The vec env keeps every sub-step in its own process; only the last
sub-step of a round reaches a backend, so intermediate sub-steps never cross a process boundary.

- :class:`LocalEnvBatch`: the envs in this process (the default).
- :class:`SubprocEnvBatch`: the envs split over worker processes, stepped in parallel.
- :class:`seqmarl.adapters.vmas.VmasEnvBatch`: one natively batched VMAS simulator.
"""

from __future__ import annotations

import multiprocessing as mp
from collections.abc import Callable, Sequence
from multiprocessing.connection import Connection
from typing import Any, NamedTuple

import cloudpickle
import numpy as np

from seqmarl.sequential.env import new_parallel_env


class EnvSpec(NamedTuple):
    """What the vec env needs to know about the envs of a batch (taken from the first one)."""

    possible_agents: list[str]
    observation_spaces: dict[str, Any]
    action_spaces: dict[str, Any]
    state_space: Any
    metadata: dict[str, Any]
    render_mode: str | None


class ResetResult(NamedTuple):
    """One env's ``reset``: PettingZoo ``(observations, infos)``, its ``agents`` and ``state()``."""

    observations: dict[str, Any]
    infos: dict[str, Any]
    agents: list[str]
    state: Any


class StepResult(NamedTuple):
    """One env's ``step``: the 5 PettingZoo dicts, ``agents`` after the step and ``state()``."""

    observations: dict[str, Any]
    rewards: dict[str, Any]
    terminations: dict[str, Any]
    truncations: dict[str, Any]
    infos: dict[str, Any]
    agents: list[str]
    state: Any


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

    def get_attr(self, name: str, indices: Sequence[int]) -> list[Any]:
        raise NotImplementedError

    def set_attr(self, name: str, value: Any, indices: Sequence[int]) -> None:
        raise NotImplementedError

    def env_method(self, name: str, args: tuple, kwargs: dict, indices: Sequence[int]) -> list[Any]:
        raise NotImplementedError

    def close(self) -> None:
        raise NotImplementedError


def spec_of(env: Any) -> EnvSpec:
    """The :class:`EnvSpec` of a PettingZoo parallel env."""
    agents = list(env.possible_agents)
    return EnvSpec(
        agents,
        {a: env.observation_space(a) for a in agents},
        {a: env.action_space(a) for a in agents},
        getattr(env, "state_space", None),
        dict(getattr(env, "metadata", {}) or {}),
        getattr(env, "render_mode", None),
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
        if not self.envs:
            raise ValueError("A batch needs at least one env factory.")
        self.num_envs = len(self.envs)
        self.spec = spec_of(self.envs[0])
        for env in self.envs[1:]:
            if list(env.possible_agents) != self.spec.possible_agents:
                raise ValueError(
                    f"The env copies have different possible_agents ({list(env.possible_agents)} vs "
                    f"{self.spec.possible_agents}); every copy must be the same multi-agent env."
                )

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


def _worker(remote: Connection, parent_remote: Connection, payload: bytes) -> None:
    parent_remote.close()
    batch: LocalEnvBatch | None = None
    try:
        batch = LocalEnvBatch(cloudpickle.loads(payload))
        remote.send(("ok", batch.spec))
        while True:
            command, args = remote.recv()
            if command == "close":
                batch.close()
                remote.send(("ok", None))
                break
            remote.send(("ok", getattr(batch, command)(*args)))
    except KeyboardInterrupt:
        pass
    except EOFError:  # the main process went away
        pass
    except Exception as error:  # report to the main process instead of dying silently
        try:
            remote.send(("error", error))
        except Exception:  # pragma: no cover - unpicklable error
            remote.send(("error", RuntimeError(repr(error))))
    finally:
        remote.close()


class SubprocEnvBatch(EnvBatch):
    """The envs split into contiguous chunks over ``n_workers`` processes, stepped in parallel.

    Each call sends every involved worker its share first and then collects the answers, so
    envs with a costly ``step`` use all cores. Only real env steps (the last sub-step of a
    round) and resets travel; the sequential sub-steps stay in the main process.

    :param env_fns: factories of the PettingZoo envs; they are pickled with ``cloudpickle``.
    :param n_workers: number of worker processes (at most ``len(env_fns)``).
    :param start_method: ``multiprocessing`` start method; default ``"forkserver"`` where
        available, else ``"spawn"`` (as SB3's ``SubprocVecEnv``). ``"fork"`` starts fastest.
    """

    def __init__(self, env_fns: Sequence[Callable[[], Any]], n_workers: int, start_method: str | None = None) -> None:
        if n_workers < 1:
            raise ValueError(f"n_workers must be at least 1, got {n_workers}.")
        if not env_fns:
            raise ValueError("A batch needs at least one env factory.")
        self.num_envs = len(env_fns)
        n_workers = min(n_workers, self.num_envs)
        if start_method is None:
            start_method = "forkserver" if "forkserver" in mp.get_all_start_methods() else "spawn"
        ctx = mp.get_context(start_method)
        chunks = np.array_split(np.arange(self.num_envs), n_workers)
        #: global index -> (worker, index inside the worker)
        self._where = [(w, k) for w, chunk in enumerate(chunks) for k in range(len(chunk))]
        self.remotes: list[Connection] = []
        self.processes = []
        for chunk in chunks:
            remote, work_remote = ctx.Pipe()
            payload = cloudpickle.dumps([env_fns[i] for i in chunk])
            process = ctx.Process(target=_worker, args=(work_remote, remote, payload), daemon=True)  # type: ignore[attr-defined]
            process.start()
            work_remote.close()
            self.remotes.append(remote)
            self.processes.append(process)
        self.closed = False
        specs = [self._receive(remote) for remote in self.remotes]
        self.spec = specs[0]
        for spec in specs[1:]:
            if spec.possible_agents != self.spec.possible_agents:
                raise ValueError("The env copies have different possible_agents; every copy must be the same env.")

    @staticmethod
    def _receive(remote: Connection) -> Any:
        status, value = remote.recv()
        if status == "error":
            raise value
        return value

    def _call(self, command: str, indices: Sequence[int], per_index: Sequence[Sequence[Any]], *extra: Any) -> list[Any]:
        """Run ``command`` for ``indices`` on their workers in parallel; answers in ``indices`` order."""
        groups: dict[int, tuple[list[int], list[int], list[list[Any]]]] = {}
        for position, i in enumerate(indices):
            worker, local = self._where[i]
            group = groups.setdefault(worker, ([], [], [[] for _ in per_index]))
            group[0].append(position)
            group[1].append(local)
            for column, values in zip(group[2], per_index, strict=True):
                column.append(values[position])
        for worker, (_, local_indices, columns) in groups.items():
            self.remotes[worker].send((command, (local_indices, *columns, *extra)))
        answers: list[Any] = [None] * len(indices)
        error: BaseException | None = None
        for worker, (positions, _, _) in groups.items():  # collect every answer, so the pipes stay in step
            status, value = self.remotes[worker].recv()
            if status == "error":
                error = error or value
                continue
            for position, answer in zip(positions, value, strict=True):
                answers[position] = answer
        if error is not None:
            raise error
        return answers

    def reset(
        self, indices: Sequence[int], seeds: Sequence[int | None], options: Sequence[dict | None], with_state: bool
    ) -> list[ResetResult]:
        return self._call("reset", indices, [seeds, options], with_state)

    def step(
        self, indices: Sequence[int], joint_actions: Sequence[dict[str, Any]], with_state: bool
    ) -> list[StepResult]:
        return self._call("step", indices, [joint_actions], with_state)

    def get_attr(self, name: str, indices: Sequence[int]) -> list[Any]:
        return self._call_each("get_attr", indices, name)

    def set_attr(self, name: str, value: Any, indices: Sequence[int]) -> None:
        for i in indices:
            worker, local = self._where[i]
            self.remotes[worker].send(("set_attr", (name, value, [local])))
            self._receive(self.remotes[worker])

    def env_method(self, name: str, args: tuple, kwargs: dict, indices: Sequence[int]) -> list[Any]:
        return self._call_each("env_method", indices, name, args, kwargs)

    def _call_each(self, command: str, indices: Sequence[int], *args: Any) -> list[Any]:
        answers = []
        for i in indices:
            worker, local = self._where[i]
            self.remotes[worker].send((command, (*args, [local])))
            answers.append(self._receive(self.remotes[worker])[0])
        return answers

    def close(self) -> None:
        if self.closed:
            return
        for remote in self.remotes:
            try:
                remote.send(("close", None))
                remote.recv()
            except (BrokenPipeError, EOFError):
                pass
        for process in self.processes:
            process.join(timeout=5)
        self.closed = True
