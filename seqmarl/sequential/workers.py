"""Env batches in worker processes: :class:`SubprocEnvBatch` and its wire format.

Only real env steps (the last sub-step of a round) and resets travel between processes;
observations travel as one array per message and joint actions as one array.
"""

from __future__ import annotations

import multiprocessing as mp
import signal
import time
from collections.abc import Callable, Iterator, Sequence
from multiprocessing.connection import Connection
from typing import Any

import cloudpickle
import numpy as np

from seqmarl.sequential.backends import (
    EnvBatch,
    JointActions,
    LocalEnvBatch,
    ResetResult,
    StackedObservations,
    StepResult,
    check_same_agents,
)


def pack_results(results: Sequence[ResetResult | StepResult]) -> tuple[np.ndarray | None, list[tuple]]:
    """Results in a compact form for a pipe: the observation arrays of all of them in one array.

    A result whose observation dict holds only numpy arrays of one shape and dtype (the first
    such array's) gives ``(tuple of its agents, *other fields)``; any other keeps its dict.
    """
    arrays: list[np.ndarray] = []
    rows = []
    shape, dtype = None, None
    for result in results:
        observations = result.observations
        fields = tuple(result)
        if type(observations) is dict and observations:
            values = list(observations.values())
            if shape is None and type(values[0]) is np.ndarray:
                shape, dtype = values[0].shape, values[0].dtype
            if all(type(v) is np.ndarray and v.shape == shape and v.dtype == dtype for v in values):
                arrays.extend(values)
                fields = (tuple(observations), *fields[1:])
        rows.append(fields)
    return (np.stack(arrays) if arrays else None), rows


def unpack_results(packed: tuple[np.ndarray | None, list[tuple]], kind: type) -> list[Any]:
    """The results of :func:`pack_results`, as ``kind`` (``StepResult`` or ``ResetResult``)."""
    block, rows = packed
    results = []
    start = 0
    for fields in rows:
        observations = fields[0]
        if type(observations) is tuple:
            assert block is not None
            stop = start + len(observations)
            fields = (StackedObservations(observations, block[start:stop]), *fields[1:])
            start = stop
        results.append(kind(*fields))
    return results


def _pack_joints(joint_actions: Sequence[dict[str, Any]], positions: Sequence[int]) -> Any:
    packed = getattr(joint_actions, "packed", None)
    if packed is None:
        return [joint_actions[p] for p in positions]
    agents, values = packed
    return ("packed", [agents[p] for p in positions], values[np.asarray(positions, dtype=np.int64)])


def _unpack_joints(message: Any) -> Sequence[dict[str, Any]]:
    if isinstance(message, tuple) and message and message[0] == "packed":
        return JointActions.from_packed(message[1], message[2])
    return message


def receive(remote: Connection, spin_s: float) -> Any:
    """``remote.recv()``, after busy-polling the pipe for up to ``spin_s`` seconds.

    A process blocked in ``recv`` sleeps, and waking it (and its idle CPU) takes time; where
    that costs more than the work between messages (as on 2 KVM vCPUs: benchmarks/README.md,
    "Throughput"), polling keeps the answer's latency at the pipe's own.
    """
    if spin_s > 0.0:
        deadline = time.perf_counter() + spin_s
        while not remote.poll() and time.perf_counter() < deadline:
            pass
    return remote.recv()


def _worker(remote: Connection, parent_remote: Connection, payload: bytes, spin_s: float = 0.0) -> None:
    parent_remote.close()
    # Ctrl-C reaches the whole process group: the main process decides (it stops training and closes us).
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    batch: LocalEnvBatch | None = None
    try:
        batch = LocalEnvBatch(cloudpickle.loads(payload))
        remote.send(("ok", batch.spec))
        while True:
            command, args = receive(remote, spin_s)
            if command == "step":
                indices, joints, with_state = args
                remote.send(("ok", pack_results(batch.step(indices, _unpack_joints(joints), with_state))))
            elif command == "reset":
                remote.send(("ok", pack_results(batch.reset(*args))))
            elif command == "close":
                batch.close()
                remote.send(("ok", None))
                break
            else:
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


#: where an env lives: ``_LOCAL`` (the main process) or a worker's number
_LOCAL = -1

#: what a pipe raises when the process at its other end is gone
_PIPE_ERRORS = (BrokenPipeError, ConnectionResetError, EOFError)

#: signals that usually mean a crash inside the env (often in native code)
_CRASH_SIGNALS = frozenset({"SIGSEGV", "SIGBUS", "SIGABRT", "SIGFPE", "SIGILL"})


class WorkerDiedError(RuntimeError):
    """A worker process of a :class:`SubprocEnvBatch` died: its env copies cannot step any more.

    :ivar copies: the env copies (indices in the batch) that the dead workers served.
    :ivar pids: the dead workers' process ids.
    :ivar exitcodes: their exit codes (negative: ``-signal``; ``None``: not known yet).
    """

    def __init__(self, message: str, copies: list[int], pids: list[int | None], exitcodes: list[int | None]) -> None:
        super().__init__(message)
        self.copies, self.pids, self.exitcodes = copies, pids, exitcodes


def _copies_text(copies: Sequence[int]) -> str:
    if len(copies) == 1:
        return f"env copy {copies[0]}"
    if len(copies) == 2:
        return f"env copies {copies[0]} and {copies[1]}"
    return f"env copies {copies[0]} to {copies[-1]}"  # a worker's copies are contiguous


def _how_it_died(exitcode: int | None) -> tuple[str, str]:
    """``(how, hint)`` for a worker's exit code."""
    if exitcode is None:
        return "its end of the pipe closed, but the process still runs", (
            "the worker is stuck while it exits, or its env closed file descriptors it did not open"
        )
    if exitcode >= 0:
        return f"it exited with code {exitcode}", (
            "its env (or a library the env uses) ended the process, e.g. with sys.exit, os._exit or a C exit()"
        )
    try:
        name = signal.Signals(-exitcode).name
    except ValueError:
        name = f"signal number {-exitcode}"
    how = f"it was killed by signal {name}"
    if name == "SIGKILL":
        return how, (
            "SIGKILL usually comes from the kernel's out-of-memory killer (check the machine's memory "
            "and `dmesg`; fewer env copies or workers need less) or from a job scheduler or a user"
        )
    if name in _CRASH_SIGNALS:
        return how, "its env crashed, most likely in native code (run it with n_workers=0 to see the crash)"
    return how, "something outside this process sent it that signal"


class SubprocEnvBatch(EnvBatch):
    """The envs split over ``n_workers`` processes, stepped in parallel; optionally a share in this one.

    Each call sends every involved worker its share first, then steps the ``main_envs`` envs
    kept in this process (so it works too instead of waiting), then collects the workers'
    answers. Only real env steps (the last sub-step of a round) and resets travel; the
    sequential sub-steps stay in the main process. Observations travel as one array per
    message and joint actions as one array (:func:`pack_results`, :class:`JointActions`).

    With ``c`` cores, ``n_workers = c - 1`` and ``main_envs`` a bit under ``num_envs / c`` keep
    every core busy during the real step (the main process also reads every copy's result).

    :param env_fns: factories of the PettingZoo envs; they are pickled with ``cloudpickle``.
    :param n_workers: number of worker processes (at most ``len(env_fns) - main_envs``).
    :param start_method: ``multiprocessing`` start method; default ``"forkserver"`` where
        available, else ``"spawn"`` (as SB3's ``SubprocVecEnv``). ``"fork"`` starts fastest.
    :param main_envs: how many envs (the first ones) this process steps itself; the others are
        split into contiguous chunks over the workers.
    :param spin_s: seconds a process busy-polls its pipe before it blocks (workers between
        commands, this process for the workers' answers); ``0`` blocks at once. Polling burns
        CPU: only worth it with fewer busy processes than cores (e.g. 1 worker on 2 cores).

    A worker that dies (killed, out of memory, or its env ends the process) makes every later
    call raise :class:`WorkerDiedError`, naming its env copies, its pid and how it ended.
    """

    def __init__(
        self,
        env_fns: Sequence[Callable[[], Any]],
        n_workers: int,
        start_method: str | None = None,
        main_envs: int = 0,
        spin_s: float = 0.0,
    ) -> None:
        if n_workers < 1:
            raise ValueError(f"n_workers must be at least 1, got {n_workers}.")
        if not env_fns:
            raise ValueError("A batch needs at least one env factory.")
        self.num_envs = len(env_fns)
        if not 0 <= main_envs < self.num_envs:
            raise ValueError(
                f"main_envs must be in [0, {self.num_envs - 1}] (the workers need at least one env), got {main_envs}."
            )
        if spin_s < 0:
            raise ValueError(f"spin_s must be >= 0, got {spin_s}.")
        self.main_envs = main_envs
        self.spin_s = spin_s
        n_workers = min(n_workers, self.num_envs - main_envs)
        if start_method is None:
            start_method = "forkserver" if "forkserver" in mp.get_all_start_methods() else "spawn"
        ctx = mp.get_context(start_method)
        chunks = np.array_split(np.arange(main_envs, self.num_envs), n_workers)
        #: the global indices of each worker's envs
        self._copies: list[list[int]] = [chunk.tolist() for chunk in chunks]
        #: global index -> (worker or _LOCAL, index inside it)
        self._where = [(_LOCAL, k) for k in range(main_envs)]
        self._where += [(w, k) for w, chunk in enumerate(chunks) for k in range(len(chunk))]
        self.remotes: list[Connection] = []
        self.processes = []
        self.closed = False
        self.local: LocalEnvBatch | None = None
        for chunk in chunks:
            remote, work_remote = ctx.Pipe()
            payload = cloudpickle.dumps([env_fns[i] for i in chunk])
            process = ctx.Process(target=_worker, args=(work_remote, remote, payload, spin_s), daemon=True)  # type: ignore[attr-defined]
            process.start()
            work_remote.close()
            self.remotes.append(remote)
            self.processes.append(process)
        try:
            specs = [self._receive(w) for w in range(len(self.remotes))]
            if main_envs:
                self.local = LocalEnvBatch(env_fns[:main_envs])
                specs.insert(0, self.local.spec)
        except BaseException:
            self.close()
            raise
        self.spec = specs[0]
        for spec in specs[1:]:
            check_same_agents(self.spec, spec.possible_agents)

    def _receive(self, worker: int) -> Any:
        status, value = self._recv(worker)
        if status == "error":
            raise value
        return value

    def _send(self, worker: int, message: Any) -> None:
        try:
            self.remotes[worker].send(message)
        except _PIPE_ERRORS as error:
            raise self._died([worker]) from error

    def _recv(self, worker: int, spin_s: float = 0.0) -> Any:
        try:
            return receive(self.remotes[worker], spin_s)
        except _PIPE_ERRORS as error:
            raise self._died([worker]) from error

    def _died(self, workers: Sequence[int]) -> WorkerDiedError:
        """The error for workers whose pipe broke: which copies they served, and how they ended."""
        copies: list[int] = []
        pids: list[int | None] = []
        exitcodes: list[int | None] = []
        lines = []
        for worker in sorted(set(workers)):
            process = self.processes[worker]
            process.join(timeout=5)  # the pipe closes as the process exits: its exit code follows
            how, hint = _how_it_died(process.exitcode)
            served = _copies_text(self._copies[worker])
            lines.append(f"The worker process of {served} (pid {process.pid}) died: {how}. Likely cause: {hint}.")
            copies += self._copies[worker]
            pids.append(process.pid)
            exitcodes.append(process.exitcode)
        lines.append(
            "The vec env cannot go on: close it and build a new one (e.g. restart training from the last checkpoint)."
        )
        return WorkerDiedError(" ".join(lines), copies, pids, exitcodes)

    def _groups(self, indices: Sequence[int]) -> dict[int, tuple[list[int], list[int]]]:
        """``{worker or _LOCAL: (positions in indices, indices inside it)}``."""
        groups: dict[int, tuple[list[int], list[int]]] = {}
        where = self._where
        for position, i in enumerate(indices):
            worker, local = where[i]
            group = groups.get(worker)
            if group is None:
                group = groups[worker] = ([], [])
            group[0].append(position)
            group[1].append(local)
        return groups

    def _parts(
        self,
        command: str,
        indices: Sequence[int],
        local_args: Callable[[list[int], list[int]], tuple],
        worker_args: Callable[[list[int], list[int]], tuple],
        kind: type,
    ) -> Iterator[tuple[list[int], list[Any]]]:
        """Send ``command`` to the workers, run this process's share, then yield the workers' answers.

        Yields ``(positions in indices, results)``; raises the first error once every answer is in.
        """
        groups = self._groups(indices)
        local = groups.pop(_LOCAL, None)
        pending: list[int] = []
        dead: list[tuple[int, BaseException]] = []  # workers whose pipe broke, and how
        for worker, (positions, local_indices) in groups.items():
            try:
                self.remotes[worker].send((command, worker_args(positions, local_indices)))
            except _PIPE_ERRORS as broken:
                dead.append((worker, broken))
            else:
                pending.append(worker)
        error: BaseException | None = None
        try:
            if local is not None:
                assert self.local is not None
                try:
                    results = getattr(self.local, command)(*local_args(*local))
                except Exception as local_error:
                    error = local_error
                else:
                    yield local[0], results
            while pending:
                worker = pending.pop(0)
                answer = self._answer(worker, self.spin_s, dead)
                if answer is not None and answer[0] == "error":
                    error = error or answer[1]
                elif answer is not None and error is None and not dead:
                    yield groups[worker][0], unpack_results(answer[1], kind)
        finally:  # collect every answer, so the pipes stay in step (also when the caller stops early)
            for worker in pending:
                answer = self._answer(worker, 0.0, dead)
                if answer is not None and answer[0] == "error":
                    error = error or answer[1]
        if dead:  # a dead worker first: the batch cannot go on, whatever else happened
            raise self._died([worker for worker, _ in dead]) from dead[0][1]
        if error is not None:
            raise error

    def _answer(self, worker: int, spin_s: float, dead: list[tuple[int, BaseException]]) -> tuple[str, Any] | None:
        """A worker's answer; ``None`` (and the worker noted in ``dead``) when its pipe broke."""
        try:
            return receive(self.remotes[worker], spin_s)
        except _PIPE_ERRORS as broken:
            dead.append((worker, broken))
            return None

    def _gather(self, parts: Iterator[tuple[list[int], list[Any]]], n: int) -> list[Any]:
        answers: list[Any] = [None] * n
        for positions, results in parts:
            for position, result in zip(positions, results, strict=True):
                answers[position] = result
        return answers

    def reset(
        self, indices: Sequence[int], seeds: Sequence[int | None], options: Sequence[dict | None], with_state: bool
    ) -> list[ResetResult]:
        def args(positions: list[int], local: list[int]) -> tuple:
            return local, [seeds[p] for p in positions], [options[p] for p in positions], with_state

        return self._gather(self._parts("reset", indices, args, args, ResetResult), len(indices))

    def step_parts(
        self, indices: Sequence[int], joint_actions: Sequence[dict[str, Any]], with_state: bool
    ) -> Iterator[tuple[list[int], list[StepResult]]]:
        def local_args(positions: list[int], local: list[int]) -> tuple:
            return local, [joint_actions[p] for p in positions], with_state

        def worker_args(positions: list[int], local: list[int]) -> tuple:
            return local, _pack_joints(joint_actions, positions), with_state

        return self._parts("step", indices, local_args, worker_args, StepResult)

    def step(
        self, indices: Sequence[int], joint_actions: Sequence[dict[str, Any]], with_state: bool
    ) -> list[StepResult]:
        return self._gather(self.step_parts(indices, joint_actions, with_state), len(indices))

    def get_attr(self, name: str, indices: Sequence[int]) -> list[Any]:
        return self._call_each("get_attr", indices, name)

    def set_attr(self, name: str, value: Any, indices: Sequence[int]) -> None:
        self._call_each("set_attr", indices, name, value)

    def env_method(self, name: str, args: tuple, kwargs: dict, indices: Sequence[int]) -> list[Any]:
        return self._call_each("env_method", indices, name, args, kwargs)

    def _call_each(self, command: str, indices: Sequence[int], *args: Any) -> list[Any]:
        answers = []
        for i in indices:
            worker, local = self._where[i]
            if worker == _LOCAL:
                assert self.local is not None
                answer = getattr(self.local, command)(*args, [local])
            else:
                self._send(worker, (command, (*args, [local])))
                answer = self._receive(worker)
            answers.append(None if answer is None else answer[0])
        return answers

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        if self.local is not None:
            self.local.close()
        for remote in self.remotes:
            try:
                remote.send(("close", None))
                remote.recv()
            except (BrokenPipeError, EOFError, OSError):
                pass
        for process in self.processes:
            process.join(timeout=5)
            if process.is_alive():  # pragma: no cover - a worker stuck in its env
                process.terminate()
                process.join(timeout=1)
        for remote in self.remotes:
            remote.close()
