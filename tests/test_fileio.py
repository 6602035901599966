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
    with atomic_dir(out, marker="run.json") as tmp:  # an earlier output: its marker says so
        (tmp / "run.json").write_text("{}")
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
    # The marker is written when the caller did not, so the folder is recognised next time.
    assert sorted(p.name for p in out.iterdir()) == ["new.txt", "run.json"]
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
    assert sorted(p.name for p in empty.iterdir()) == ["a", "run.json"]


def test_atomic_write_text(tmp_path: Path) -> None:
    p = atomic_write_text(tmp_path / "a" / "b.txt", "hello")
    assert p.read_text() == "hello"
    assert [q.name for q in p.parent.iterdir()] == ["b.txt"]


def test_unwritable_destination_is_an_input_file_error(tmp_path: Path) -> None:
    blocker = tmp_path / "blocker"
    blocker.write_text("a file, not a folder")
    with pytest.raises(InputFileError, match="blocker"):
        atomic_write_text(blocker / "out.txt", "x")


# ---------------------------------------------------------------------------------------------
# Locks, ownership by kind, leftovers of killed writers
# ---------------------------------------------------------------------------------------------

HOLDER = """\
import sys, time
from interkey.fileio import output_lock
with output_lock(sys.argv[1]):
    print("held", flush=True)
    sys.stdin.read()
"""


def test_a_second_process_is_refused_while_the_first_holds_the_lock(tmp_path: Path) -> None:
    import subprocess
    import sys

    from interkey.fileio import claim_output

    out = tmp_path / "run"
    holder = subprocess.Popen(
        [sys.executable, "-c", HOLDER, str(out)], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
    )
    try:
        assert holder.stdout is not None and holder.stdout.readline().strip() == "held"
        with (
            pytest.raises(
                InputFileError, match=rf"being written by another interkey process \(pid {holder.pid}\)"
            ),
            claim_output(out, marker="run.json"),
        ):
            pass
    finally:
        holder.communicate("", timeout=30)
    # Released: the lock file is gone and the folder can be claimed.
    assert not (tmp_path / ".run.lock").exists()
    with atomic_dir(out, marker="run.json") as tmp:
        (tmp / "run.json").write_text("{}")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


def test_claims_nest_within_one_process(tmp_path: Path) -> None:
    from interkey.fileio import claim_output

    out = tmp_path / "run"
    with claim_output(out, marker="run.json"), atomic_dir(out, marker="run.json") as tmp:
        (tmp / "run.json").write_text("{}")
        assert (tmp_path / ".run.lock").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


def test_another_kind_of_output_is_refused(tmp_path: Path) -> None:
    report = tmp_path / "report"
    report.mkdir()
    (report / "interkey_report.json").write_text("{}")
    with (
        pytest.raises(
            InputFileError, match=r"holds another kind of interkey output \(interkey_report.json\)"
        ),
        atomic_dir(report, marker="run.json"),
    ):
        pass
    assert [p.name for p in report.iterdir()] == ["interkey_report.json"]


def test_leftovers_of_a_killed_writer_are_removed_by_the_next(tmp_path: Path) -> None:
    out = _old_run(tmp_path)
    for stale in (".run.tmp-abc123", ".run.old-4242"):
        (tmp_path / stale).mkdir()
        (tmp_path / stale / "half.txt").write_text("half")
    (tmp_path / ".run.lock").write_text("4242\n")  # its lock file, no longer locked by anyone
    with atomic_dir(out, marker="run.json") as tmp:
        (tmp / "run.json").write_text("{}")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


def test_an_interrupt_as_the_temporary_folder_is_made_leaves_nothing(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """SIGINT arriving the moment mkdtemp has created the folder (before its name is returned),
    with another thread alive that could take the signal (as numba's and Dask's do): the folder is
    removed all the same (the interrupt is held back until the name is known)."""
    import select
    import signal
    import tempfile
    import threading

    real = tempfile.mkdtemp
    # The C-level handler writes to the wakeup fd in whichever thread the kernel chose; waiting
    # for that byte makes the test deterministic under load (the signal is process-directed and
    # may be taken by the other thread a while after os.kill returns).
    wake_r, wake_w = os.pipe()
    os.set_blocking(wake_w, False)

    def mkdtemp_then_interrupt(*args: object, **kwargs: object) -> str:
        made = real(*args, **kwargs)  # type: ignore[arg-type]
        os.kill(os.getpid(), signal.SIGINT)
        ready, _, _ = select.select([wake_r], [], [], 10.0)
        assert ready, "SIGINT was not delivered within 10 s"
        return made

    monkeypatch.setattr(tempfile, "mkdtemp", mkdtemp_then_interrupt)
    stop = threading.Event()
    other = threading.Thread(target=stop.wait, daemon=True)
    other.start()
    out = tmp_path / "out"
    previous_fd = signal.set_wakeup_fd(wake_w)
    # Python's own SIGINT handler, whatever this process inherited: a job started in the
    # background by a shell (``make test &``) starts with SIGINT ignored, and then the held-back
    # interrupt would be delivered to SIG_IGN.
    previous_handler = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        with pytest.raises(KeyboardInterrupt), atomic_dir(out, marker="m.json"):
            pytest.fail("the block must not run")
    finally:
        signal.set_wakeup_fd(previous_fd)
        signal.signal(signal.SIGINT, previous_handler)
        os.close(wake_r)
        os.close(wake_w)
        stop.set()
        other.join()
    assert sorted(p.name for p in tmp_path.iterdir()) == []
