"""Atomic file output: a failed or interrupted run never leaves a half-written file or folder,
and never replaces a folder it did not write.

Every command that writes a folder goes through :func:`atomic_dir` (and, to fail before its work
starts, :func:`claim_output`); the rules are the same for all of them:

* **Ownership.** An output folder holds a marker file (``run.json`` of a run, the
  ``interkey_*.json`` of the other kinds). An existing folder is replaced only when it is empty
  or holds the marker of the same kind: a folder of the user's files, a file, or the output of
  another command is refused with :class:`~interkey.errors.InputFileError`.
* **Atomic replacement.** The new folder is filled as a hidden sibling ``.NAME.tmp-XXXX`` and
  renamed into place when complete; on any error or interrupt (SIGINT, and SIGTERM, which the
  CLI turns into the same) it is removed and the old folder is untouched. The two renames of the
  swap run with SIGINT and SIGTERM held back, so an interrupt cannot fall between them.
* **A lock.** ``fcntl.flock`` on ``.NAME.lock`` beside the folder is held from the claim to the
  rename, so a second command writing the same folder fails at once with a clear message
  instead of racing (last writer wins). The lock file is removed on release. Leftovers of a
  process killed with SIGKILL (``.NAME.tmp-*``, ``.NAME.old-*``) are removed by the next writer,
  which holds the lock and so knows that nobody else is using them.

Errors of the file system (permission denied, a parent that is a file, a full disk) become
:class:`~interkey.errors.InputFileError` naming the path, so the CLI reports them in one line.
Files and folders get the permissions an ordinary ``open`` / ``mkdir`` would give (the umask
applies), not the private ones of :mod:`tempfile`.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import tempfile
import threading
from collections.abc import Iterator
from contextlib import contextmanager, suppress
from pathlib import Path

from . import __version__
from .errors import InputFileError

try:  # POSIX; elsewhere outputs are atomic and owned but not locked
    import fcntl
except ImportError:  # pragma: no cover - Windows
    fcntl = None  # type: ignore[assignment]


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextmanager
def atomic_file(path: str | Path, *, suffix: str = "") -> Iterator[Path]:
    """Yield a temporary sibling path of ``path`` (not yet existing, ending in ``suffix``) for the
    caller to write; on success it is renamed over ``path``, on any error removed."""
    p = Path(path)
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
        fd, name = tempfile.mkstemp(prefix=f".{p.name}.", suffix=suffix, dir=p.parent)
        os.close(fd)
        os.unlink(name)  # some writers refuse to overwrite a file
    except OSError as exc:
        raise _fs_error(p, exc) from exc
    tmp = Path(name)
    try:
        yield tmp
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, p)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise _fs_error(p, exc) from exc
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def atomic_write_bytes(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to a temporary sibling of ``path``, then rename it over ``path``."""
    with atomic_file(path) as tmp:
        tmp.write_bytes(data)
    return Path(path)


def atomic_write_text(path: str | Path, text: str) -> Path:
    """Text (UTF-8) variant of :func:`atomic_write_bytes`."""
    return atomic_write_bytes(path, text.encode("utf-8"))


def _fs_error(path: Path, exc: OSError) -> InputFileError:
    return InputFileError(path, f"cannot write ({exc.strerror or exc})")


# ---------------------------------------------------------------------------------------------
# Locks: one per output path, re-entrant within a process
# ---------------------------------------------------------------------------------------------

_held: dict[Path, tuple[int, int]] = {}  # output path -> (lock file descriptor, depth)
_held_guard = threading.Lock()


def lock_path(out: Path) -> Path:
    """The lock file of output ``out``: ``.NAME.lock`` beside it."""
    return out.with_name(f".{out.name}.lock")


@contextmanager
def output_lock(out_path: str | Path) -> Iterator[Path]:
    """Hold the exclusive lock of an output path (a folder or a file) for the ``with`` block.

    A second process asking for it gets :class:`InputFileError` at once (it does not wait); the
    same process may nest claims of one path. Yields the resolved path."""
    out = Path(out_path).resolve()
    with _held_guard:
        if out in _held:
            fd, depth = _held[out]
            _held[out] = (fd, depth + 1)
            nested = True
        else:
            nested = False
    if nested:
        try:
            yield out
        finally:
            with _held_guard:
                fd, depth = _held[out]
                _held[out] = (fd, depth - 1)
        return
    fd = _acquire(out)
    with _held_guard:
        _held[out] = (fd, 1)
    try:
        yield out
    finally:
        with _held_guard:
            del _held[out]
        _release(out, fd)


def _acquire(out: Path) -> int:
    """Open and lock ``.NAME.lock``; retried when the file was removed by its last holder between
    our open and our lock (then we hold a lock on a file nobody else can see)."""
    lock = lock_path(out)
    try:
        lock.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise _fs_error(out, exc) from exc
    for _ in range(100):
        try:
            fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o666)
        except OSError as exc:
            raise _fs_error(out, exc) from exc
        if fcntl is None:  # pragma: no cover - Windows
            return fd
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _read_holder(fd)
            os.close(fd)
            raise InputFileError(
                out,
                f"is being written by another interkey process{holder}; wait for it to finish or "
                "choose another output",
            ) from None
        except OSError as exc:  # a file system without locks: proceed unlocked, as on Windows
            if exc.errno not in (getattr(os, "ENOLCK", -1), getattr(os, "EOPNOTSUPP", -1)):
                os.close(fd)
                raise _fs_error(out, exc) from exc
            return fd
        try:
            same = os.fstat(fd).st_ino == os.stat(lock).st_ino
        except FileNotFoundError:
            same = False
        if same:
            os.ftruncate(fd, 0)
            os.write(fd, f"{os.getpid()}\n".encode())
            return fd
        os.close(fd)
    raise InputFileError(out, "cannot take its lock (the lock file keeps being replaced)")


def _read_holder(fd: int) -> str:
    try:
        pid = os.pread(fd, 32, 0).decode("ascii", "replace").strip()
    except OSError:
        return ""
    return f" (pid {pid})" if pid.isdigit() else ""


def _release(out: Path, fd: int) -> None:
    # Unlink while holding the lock: a waiter that opened the old file sees that it is gone.
    with suppress(OSError):
        lock_path(out).unlink(missing_ok=True)
    os.close(fd)


@contextmanager
def _signals_held() -> Iterator[None]:
    """SIGINT and SIGTERM held back for the block (in the main thread) and delivered after it.

    The Python handlers are swapped for one that only records the signal, then restored and the
    recorded signals raised again. (A thread's signal mask would not do: the kernel hands a
    process-directed signal to any thread that does not block it, e.g. one of numba's or Dask's,
    and Python then runs the handler in the main thread at once.)"""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    pending: list[int] = []

    def record(signum: int, _frame: object) -> None:
        pending.append(signum)

    old = {s: signal.signal(s, record) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, handler in old.items():
            signal.signal(s, handler if handler is not None else signal.SIG_DFL)
        for s in dict.fromkeys(pending):
            signal.raise_signal(s)


# ---------------------------------------------------------------------------------------------
# Output folders
# ---------------------------------------------------------------------------------------------


def _check_owned(out: Path, marker: str) -> None:
    """Refuse an ``out`` that exists and is not an earlier output with ``marker``."""
    if out.exists() and not out.is_dir():
        raise InputFileError(out, "exists and is not a folder")
    try:
        foreign = out.is_dir() and any(out.iterdir()) and not (out / marker).is_file()
    except OSError as exc:
        raise InputFileError(out, f"cannot read ({exc.strerror or exc})") from exc
    if foreign:
        others = sorted(p.name for p in out.glob("interkey_*.json")) + (
            ["run.json"] if (out / "run.json").is_file() else []
        )
        what = f"holds another kind of interkey output ({others[0]})" if others else "holds other files"
        raise InputFileError(
            out,
            f"exists and {what}, not an earlier output of this command (no {marker} in it); "
            "choose another folder",
        )


def _remove_leftovers(out: Path) -> None:
    """Temporary siblings of ``out`` left by a killed writer (the caller holds the lock)."""
    for stale in out.parent.glob(f".{out.name}.tmp-*"):
        shutil.rmtree(stale, ignore_errors=True)
    for stale in out.parent.glob(f".{out.name}.old-*"):
        shutil.rmtree(stale, ignore_errors=True)


@contextmanager
def claim_output(out_dir: str | Path, *, marker: str) -> Iterator[Path]:
    """Lock output folder ``out_dir`` and check that it may be replaced (empty, absent, or an
    earlier output holding ``marker``) for the ``with`` block, before any work is done; the
    :func:`atomic_dir` that writes it inside the block re-enters the same lock. Yields the
    resolved path."""
    with output_lock(out_dir) as out:
        _check_owned(out, marker)
        yield out


@contextmanager
def atomic_dir(out_dir: str | Path, *, marker: str) -> Iterator[Path]:
    """Yield a temporary sibling folder to fill; on success it replaces ``out_dir``, on any error
    or interrupt it is removed and ``out_dir`` is untouched (rules: module docstring).

    ``marker`` names the file that identifies this kind of output (``run.json`` for a run
    folder); it is written into the folder (a small JSON naming the interkey version) unless the
    caller wrote it. An existing ``out_dir`` is replaced only when it is empty or holds
    ``marker``: a folder of other files, or a file, is refused with :class:`InputFileError`, so a
    mistyped ``--out`` never deletes a user's data."""
    with claim_output(out_dir, marker=marker) as out:
        _remove_leftovers(out)
        tmp: Path | None = None
        try:
            out.parent.mkdir(parents=True, exist_ok=True)
            # Held back so that an interrupt cannot fall between mkdtemp and the assignment: it
            # is delivered on leaving the block, where ``tmp`` is known and removed below.
            with _signals_held():
                tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.tmp-", dir=out.parent))
        except OSError as exc:
            raise _fs_error(out, exc) from exc
        except BaseException:
            if tmp is not None:
                shutil.rmtree(tmp, ignore_errors=True)
            raise
        try:
            yield tmp
            if not (tmp / marker).exists():
                (tmp / marker).write_text(
                    json.dumps({"written_by": "interkey", "interkey_version": __version__}) + "\n",
                    encoding="utf-8",
                )
            os.chmod(tmp, 0o777 & ~_umask())
        except OSError as exc:
            shutil.rmtree(tmp, ignore_errors=True)
            raise _fs_error(out, exc) from exc
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        _swap_in(tmp, out)


def _swap_in(tmp: Path, out: Path) -> None:
    """Rename ``tmp`` to ``out``, the old ``out`` (if any) first moved aside and then removed."""
    old = None
    with _signals_held():
        try:
            if out.exists():
                old = out.with_name(f".{out.name}.old-{os.getpid()}")
                os.replace(out, old)
            os.replace(tmp, out)
        except OSError as exc:
            if old is not None and not out.exists():
                os.replace(old, out)  # put the user's earlier output back
                old = None
            shutil.rmtree(tmp, ignore_errors=True)
            raise _fs_error(out, exc) from exc
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def check_not_input(out: str | Path, *inputs: str | Path | None) -> None:
    """Refuse an output path that is one of the command's inputs (``build-db map.osm -o map.osm``
    would replace the map with the database)."""
    o = Path(out)
    for i in inputs:
        if i is None:
            continue
        p = Path(i)
        try:
            same = o.exists() and p.exists() and os.path.samefile(o, p)
        except OSError:
            same = False
        if same or (not o.exists() and o.resolve() == p.resolve()):
            raise InputFileError(o, f"is also an input of this command ({p}); choose another output")
