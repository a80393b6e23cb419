"""Atomic writes: a file is complete or untouched, never partial."""

import pytest

from seqmarl.files import atomic_path


def test_the_file_appears_only_once_written(tmp_path):
    target = tmp_path / "model.zip"
    with atomic_path(target) as tmp:
        tmp.write_bytes(b"new")
        assert not target.exists() and tmp.parent == tmp_path
    assert target.read_bytes() == b"new"
    assert list(tmp_path.iterdir()) == [target]  # no temporary file left


def test_an_interrupted_write_leaves_the_old_file(tmp_path):
    target = tmp_path / "model.zip"
    target.write_bytes(b"old")
    with pytest.raises(KeyboardInterrupt), atomic_path(target) as tmp:
        tmp.write_bytes(b"half")
        raise KeyboardInterrupt
    assert target.read_bytes() == b"old"
    assert list(tmp_path.iterdir()) == [target]
