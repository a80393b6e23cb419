"""Ctrl-C and SIGTERM during training: stop at the next step, keep what was learned, lose no file.

The first signal asks training to stop at the next step: the run then saves its model (files
are written atomically) and notes the interruption in ``summary.json``. A second signal raises
``KeyboardInterrupt`` at once; a file being written then is left as it was (never half-written).

A signal that this process ignores when training starts stays ignored: a job started with
SIGINT ignored (``nohup ... &``, a background job of a script, many batch systems) is not
stopped by SIGINT, as whoever started it meant. The handlers found are restored on exit.
"""

from __future__ import annotations

import signal
from collections.abc import Callable
from types import FrameType, TracebackType
from typing import Any

from stable_baselines3.common.callbacks import BaseCallback

_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class Interruption:
    """A context that turns SIGINT/SIGTERM into a request to stop training.

    .. code-block:: python

        with Interruption() as interruption:
            model.learn(100_000, callback=interruption.callback())
        if interruption.requested: ...  # stopped early

    A signal ignored on entry (``SIG_IGN``, e.g. SIGINT in a background job) stays ignored, and
    one whose handler was not installed from Python is left alone (it could not be put back);
    every handler replaced is restored on exit. Signal handlers can only be installed from the
    main thread; elsewhere this context does nothing.
    """

    def __init__(self) -> None:
        self.requested = False
        #: the signal that asked to stop (``signal.SIGINT`` or ``signal.SIGTERM``)
        self.signal: int | None = None
        self._previous: dict[int, Any] = {}
        self._on_request: list[Callable[[], None]] = []

    def __enter__(self) -> Interruption:
        try:
            for signum in _SIGNALS:
                found = signal.getsignal(signum)
                if found == signal.SIG_IGN or found is None:  # ignored on purpose, or not restorable
                    continue
                self._previous[signum] = signal.signal(signum, self._handle)
        except ValueError:  # not the main thread: leave the handlers alone
            self._restore()
        return self

    def __exit__(self, kind: type[BaseException] | None, error: BaseException | None, tb: TracebackType | None) -> None:
        self._restore()

    def _restore(self) -> None:
        for signum, handler in self._previous.items():
            signal.signal(signum, handler)
        self._previous.clear()

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        if self.requested:  # the second signal: stop now
            raise KeyboardInterrupt
        self.requested, self.signal = True, signum
        for hook in self._on_request:
            hook()

    def on_request(self, hook: Callable[[], None]) -> None:
        """Call ``hook()`` when the first signal arrives (e.g. to skip a final evaluation)."""
        self._on_request.append(hook)

    def callback(self) -> BaseCallback:
        """A callback that stops ``learn()`` at the next step once a stop was requested."""
        return StopOnInterrupt(self)


class StopOnInterrupt(BaseCallback):
    """Returns ``False`` (SB3: stop training) once :class:`Interruption` saw a signal."""

    def __init__(self, interruption: Interruption, verbose: int = 0) -> None:
        super().__init__(verbose)
        self.interruption = interruption

    def _on_step(self) -> bool:
        return not self.interruption.requested
