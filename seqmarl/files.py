"""Writing files so that an interrupted write never leaves a partial file behind."""

from __future__ import annotations

import contextlib
import os
from collections.abc import Callable, Iterator
from pathlib import Path


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """A temporary path next to ``path`` that replaces ``path`` once the block has written it.

    The file appears complete or not at all: it is written under a temporary name in the same
    folder, flushed to disk, then renamed over ``path`` (``os.replace`` is atomic). If the block
    raises (or is interrupted), ``path`` is left as it was and the temporary file is removed.

    .. code-block:: python

        with atomic_path("run/model.zip") as tmp:
            model.save(tmp)

    :param path: the file to write.
    """
    path = Path(path)
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.tmp{path.suffix}")
    try:
        yield tmp
        with open(tmp, "rb+") as handle:
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def write_atomic(path: str | Path, write: Callable[[Path], object]) -> Path:
    """Call ``write(tmp_path)`` and move the result to ``path`` atomically (see :func:`atomic_path`)."""
    with atomic_path(path) as tmp:
        write(tmp)
    return Path(path)
