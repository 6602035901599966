"""The tiled build's spill folder (issue 37, item 5): ours by a marker, removed on every way out,
found and removed by the next build after a SIGKILL (only when provably ours and stale), and a
full disk or a file-size limit named with the path (interkey.database.tiles)."""

from __future__ import annotations

import errno
import json
import logging
import os
import re
import resource
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from interkey.config import Config
from interkey.database import tiles
from interkey.database.build import build_tiled
from interkey.errors import InterkeyError
from synthetic import write_tiny_map


@pytest.fixture
def roads(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path, _, _ = write_tiny_map(tmp_path_factory.mktemp("map"))
    return path


def _dead_pid() -> int:
    """The pid of a process that has just exited (and been reaped)."""
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def _stale(folder: Path, **marker: object) -> Path:
    folder.mkdir()
    (folder / "tile_1_2.pkl").write_bytes(b"x")
    owner = {"kind": "interkey-tiles", "pid": _dead_pid(), "host": socket.gethostname(), "start": 1}
    owner.update(marker)
    (folder / tiles.SPILL_MARKER).write_text(json.dumps(owner))
    return folder


def test_the_spill_folder_is_marked_and_removed_on_an_error(tmp_path: Path) -> None:
    with pytest.raises(RuntimeError), tiles.spill_folder(tmp_path) as spill:
        owner = json.loads((spill / tiles.SPILL_MARKER).read_text())
        assert owner["pid"] == os.getpid() and owner["kind"] == "interkey-tiles"
        assert owner["start"] == tiles._process_start(os.getpid())
        raise RuntimeError("a failure mid-build")
    assert list(tmp_path.iterdir()) == []


def test_a_dead_builds_folder_is_removed_with_one_warning(
    tmp_path: Path, roads: Path, caplog: pytest.LogCaptureFixture
) -> None:
    stale = _stale(tmp_path / ".interkey-tiles-dead")
    with caplog.at_level(logging.WARNING, logger="interkey"):
        build_tiled(roads, Config(), work_dir=tmp_path)
    said = [r.getMessage() for r in caplog.records if "removed" in r.getMessage()]
    assert len(said) == 1 and str(stale) in said[0] and "no longer runs" in said[0]
    assert not stale.exists() and list(tmp_path.iterdir()) == []


def test_a_reused_pid_is_not_taken_for_the_build(tmp_path: Path) -> None:
    """Pid 1 lives, but it started at another time than the marker says: the build is gone."""
    assert tiles._process_start(1) not in (None, 1)
    folder = _stale(tmp_path / ".interkey-tiles-x", pid=1, start=1)
    assert tiles.remove_stale_spills(tmp_path) == [folder] and not folder.exists()


@pytest.mark.parametrize("why", ["alive", "other host", "user file", "no marker", "foreign marker", "a link"])
def test_folders_not_provably_ours_and_stale_are_left(tmp_path: Path, why: str) -> None:
    folder = tmp_path / ".interkey-tiles-x"
    if why == "alive":
        _stale(folder, pid=os.getpid(), start=tiles._process_start(os.getpid()))
    elif why == "other host":  # a shared --work-dir: a live build on another machine
        _stale(folder, host="another-host")
    elif why == "user file":
        _stale(folder)
        (folder / "notes.txt").write_text("mine")
    elif why == "no marker":
        _stale(folder)
        (folder / tiles.SPILL_MARKER).unlink()
    elif why == "foreign marker":
        _stale(folder)
        (folder / tiles.SPILL_MARKER).write_text("[1, 2]")
    else:
        real = _stale(tmp_path / "elsewhere")
        folder.symlink_to(real)
    before = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*"))
    assert tiles.remove_stale_spills(tmp_path) == []
    assert sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*")) == before


def test_a_full_disk_during_the_split_names_the_file(
    tmp_path: Path, roads: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    def full(*args: object, **kwargs: object) -> None:
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(tiles.pickle, "dump", full)
    with pytest.raises(
        InterkeyError, match=r"\.interkey-tiles-.*/tile_.*\.pkl: cannot write the map's tile "
    ):
        build_tiled(roads, Config(), work_dir=tmp_path)
    assert list(tmp_path.iterdir()) == []


def test_a_file_size_limit_during_the_split_is_one_line_naming_the_file(tmp_path: Path, roads: Path) -> None:
    """The real thing: ``ulimit -f`` (Python ignores SIGXFSZ, the write fails with EFBIG)."""

    def limit() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (600, 600))

    exe = Path(sys.executable).with_name("interkey")
    res = subprocess.run(
        [str(exe), "build-db", str(roads), "-o", str(tmp_path / "db.ikdb"), "--work-dir", str(tmp_path)],
        capture_output=True,
        text=True,
        preexec_fn=limit,
        timeout=300,
    )
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert res.returncode == 2 and len(lines) == 1, res.stderr
    assert re.search(r"^error: .*\.interkey-tiles-[^/]+/\S+: cannot write .*\(File too large\)", lines[0])
    assert list(tmp_path.iterdir()) == []


def test_sighup_during_a_build_is_like_sigterm(tmp_path: Path) -> None:
    """A hang-up while the map is split: ``terminated (hang-up)``, exit 129, no spill folder. The
    command runs as from a terminal, with SIGHUP at its default: a suite started under ``nohup``
    passes SIGHUP ignored to its children, and the command then rightly goes on (``signals``)."""
    exe = Path(sys.executable).with_name("interkey")
    region = tmp_path / "r.osm"
    from interkey.sim.region import write_region

    write_region(region, (2, 2), 0)
    proc = subprocess.Popen(
        [str(exe), "build-db", str(region), "-o", str(tmp_path / "db.ikdb"), "--work-dir", str(tmp_path)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=lambda: signal.signal(signal.SIGHUP, signal.SIG_DFL),
    )
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and not list(tmp_path.glob(".interkey-tiles-*/*.pkl")):
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.02)
    proc.send_signal(signal.SIGHUP)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 129, err
    assert [ln for ln in err.splitlines() if ln.strip()] == ["terminated (hang-up)"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.osm"]
