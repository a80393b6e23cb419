"""Writing files so that an interrupted write never leaves a partial file behind."""

from __future__ import annotations

import contextlib
import os
import zipfile
import zlib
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


def write_archive(path: str | Path, entries: dict[str, bytes]) -> Path:
    """Write ``{name: bytes}`` as one zip file, atomically (see :func:`atomic_path`)."""
    with atomic_path(path) as tmp, zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED) as archive:
        for name, data in entries.items():
            archive.writestr(name, data)
    return Path(path)


def read_archive(path: str | Path, what: str) -> dict[str, bytes]:
    """Every entry of a zip file, after checking each entry's CRC (a flipped byte is caught).

    :param what: what the file should be, for the error (e.g. ``"a saved DecentralizedPolicy"``).
    :raises ValueError: naming the file, when it is missing, not a zip, truncated or corrupted.
    """
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{path} does not exist (expected {what}).")
    try:
        with zipfile.ZipFile(path) as archive:
            bad = archive.testzip()
            if bad is not None:
                raise ValueError(f"{path} is corrupted (entry {bad!r} fails its checksum): it is not {what}.")
            return {name: archive.read(name) for name in archive.namelist()}
    except (zipfile.BadZipFile, OSError, EOFError, zlib.error) as exc:
        raise ValueError(f"{path} is not {what}: it is truncated or not a zip file ({exc}).") from exc
