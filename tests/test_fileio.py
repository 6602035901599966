"""Atomic output: an error inside leaves the old content, success replaces it, and a folder that
is not an earlier output of the same kind is never replaced."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from interkey.errors import InputFileError
from interkey.fileio import atomic_dir, atomic_write_text


def _old_run(tmp_path: Path) -> Path:
    out = tmp_path / "run"
    out.mkdir()
    (out / "run.json").write_text("{}")
    return out


def test_atomic_dir_keeps_old_folder_on_error(tmp_path: Path) -> None:
    out = _old_run(tmp_path)
    with pytest.raises(RuntimeError), atomic_dir(out, marker="run.json") as tmp:
        (tmp / "half.txt").write_text("half")
        raise RuntimeError("interrupted")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]
    assert [p.name for p in out.iterdir()] == ["run.json"]


def test_atomic_dir_replaces_an_earlier_output_on_success(tmp_path: Path) -> None:
    out = _old_run(tmp_path)
    with atomic_dir(out, marker="run.json") as tmp:
        (tmp / "new.txt").write_text("new")
    assert [p.name for p in out.iterdir()] == ["new.txt"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]
    # Ordinary permissions (the umask applies), not tempfile's private 0700.
    assert os.stat(out).st_mode & 0o077 == 0o777 & ~_umask() & 0o077


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def test_atomic_dir_refuses_foreign_folders_and_files(tmp_path: Path) -> None:
    data = tmp_path / "data"
    data.mkdir()
    (data / "precious.bin").write_bytes(b"x")
    with pytest.raises(InputFileError, match="not an earlier output"), atomic_dir(data, marker="run.json"):
        pass
    assert [p.name for p in data.iterdir()] == ["precious.bin"]
    afile = tmp_path / "afile"
    afile.write_text("x")
    with pytest.raises(InputFileError, match="not a folder"), atomic_dir(afile, marker="run.json"):
        pass
    empty = tmp_path / "empty"
    empty.mkdir()
    with atomic_dir(empty, marker="run.json") as tmp:
        (tmp / "a").write_text("a")
    assert [p.name for p in empty.iterdir()] == ["a"]


def test_atomic_write_text(tmp_path: Path) -> None:
    p = atomic_write_text(tmp_path / "a" / "b.txt", "hello")
    assert p.read_text() == "hello"
    assert [q.name for q in p.parent.iterdir()] == ["b.txt"]


def test_unwritable_destination_is_an_input_file_error(tmp_path: Path) -> None:
    blocker = tmp_path / "blocker"
    blocker.write_text("a file, not a folder")
    with pytest.raises(InputFileError, match="blocker"):
        atomic_write_text(blocker / "out.txt", "x")
