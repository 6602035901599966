"""Atomic file output: a failed or interrupted run never leaves a half-written file or folder,
and never replaces a folder it did not write.

Every command that writes a folder goes through :func:`atomic_dir` (and, to fail before its work
starts, :func:`claim_output`); the rules are the same for all of them:

* **Ownership.** An output folder holds a marker file (``run.json`` of a run, the
  ``interkey_*.json`` of the other kinds). An existing folder is replaced only when it is empty
  or holds the marker of the same kind: a folder of the user's files, a file, or the output of
  another command is refused with :class:`~interkey.errors.InputFileError`. Ownership is read
  from the marker's *content* (:data:`OWNER_KEY`: kind, version, a random id and the files
  written; a user's file named ``run.json`` does not count), and a folder holding files the
  earlier output did not write is refused, naming them, unless ``force`` (``--force``).
* **The output-path policy** (issue 37), for folders (:func:`check_output_folder`) and files
  (:func:`check_output_file`, :func:`check_file_target` in every :func:`atomic_file`): no output
  is, holds or lies inside an input (resolved paths); ``/``, the home folder, devices, FIFOs and
  links to anything but a file or folder are refused; ``-o FILE`` replaces only a file its
  ``accept`` recognises (a database, a GeoJSON file, a PNG).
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

import errno
import json
import os
import shutil
import stat
import tempfile
import threading
import uuid
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager, suppress
from pathlib import Path

from . import __version__
from .errors import InputFileError
from .signals import signals_held as _signals_held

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
    check_file_target(p)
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


# ---------------------------------------------------------------------------------------------
# Output folders
# ---------------------------------------------------------------------------------------------


def _check_owned(out: Path, marker: str, *, force: bool = False) -> None:
    """Refuse an ``out`` that exists and is not an earlier output with ``marker`` (by the marker's
    content: :func:`read_owner`), or that holds files the earlier output did not (unless ``force``)."""
    if out.exists() and not out.is_dir():
        raise InputFileError(out, "exists and is not a folder")
    try:
        entries = _entries(out) if out.is_dir() else []
    except OSError as exc:
        raise InputFileError(out, f"cannot read ({exc.strerror or exc})") from exc
    if not entries:
        return
    if not (out / marker).is_file():
        others = sorted(p.name for p in out.glob("interkey_*.json")) + (
            ["run.json"] if (out / "run.json").is_file() else []
        )
        what = f"holds another kind of interkey output ({others[0]})" if others else "holds other files"
        raise InputFileError(
            out,
            f"exists and {what}, not an earlier output of this command (no {marker} in it); "
            "choose another folder",
        )
    owner = read_owner(out / marker, marker)
    if owner is None:
        raise InputFileError(
            out,
            f"exists and holds a {marker} that interkey did not write, not an earlier output of "
            "this command; choose another folder",
        )
    files = owner.get("files")
    if force or files is None:  # a legacy output lists no files: all of them are its own
        return
    extra = sorted(set(entries) - set(files) - {marker})
    if extra:
        shown = ", ".join(extra[:3]) + (f" and {len(extra) - 3} more" if len(extra) > 3 else "")
        raise InputFileError(
            out,
            f"is an earlier output but holds files interkey did not write ({shown}); move them "
            "or pass --force to replace the folder with them",
        )


def _entries(folder: Path) -> list[str]:
    """Every entry under ``folder`` that is not a folder (files, links, devices), as relative
    POSIX paths; links to folders are not followed."""
    found: list[str] = []

    def fail(exc: OSError) -> None:
        raise exc

    for root, dirs, files in os.walk(folder, onerror=fail):
        rel = Path(root).relative_to(folder)
        for d in list(dirs):
            if os.path.islink(os.path.join(root, d)):
                dirs.remove(d)
                files.append(d)
        found += [(rel / f).as_posix() for f in files]
    return found


OWNER_KEY = "interkey_output"
"""The key of an output folder's marker (a JSON object) that makes the folder interkey's: an
object with the folder's ``kind`` (the marker's name), the ``interkey_version`` that wrote it,
a random ``id`` and the ``files`` it wrote (relative paths)."""

LEGACY_MARKER_KEYS = {
    "run.json": {"sequence", "frames", "method", "projection"},
    "interkey_export.json": {"sequence", "frames", "scans"},
}
"""Markers written before :data:`OWNER_KEY` existed that are recognised by their keys (the
others of that time say ``"written_by": "interkey"``)."""

MARKER_MAX_BYTES = 16 * 2**20


def read_owner(marker_file: Path, marker: str) -> dict | None:
    """The ownership record of an output folder from its marker file, or None when the marker is
    not interkey's: not a JSON object, of another ``kind``, or neither of this version nor a
    genuine older marker. An older marker gives ``{"files": None}`` (its files are not known)."""
    try:
        with open(marker_file, "rb") as fh:
            data = fh.read(MARKER_MAX_BYTES + 1)
        meta = json.loads(data) if len(data) <= MARKER_MAX_BYTES else None
    except (OSError, ValueError, RecursionError):
        return None
    if not isinstance(meta, dict):
        return None
    owner = meta.get(OWNER_KEY)
    if owner is not None:
        ok = (
            isinstance(owner, dict)
            and owner.get("kind") == marker
            and isinstance(owner.get("id"), str)
            and len(owner["id"]) == 32
            and isinstance(owner.get("files"), list)
            and all(isinstance(f, str) for f in owner["files"])
        )
        return owner if ok else None
    legacy = meta.get("written_by") == "interkey" or LEGACY_MARKER_KEYS.get(marker, {None}) <= meta.keys()
    return {"files": None} if legacy else None


def _write_owner(tmp: Path, marker: str) -> None:
    """Record in ``tmp``'s marker (written by the caller, or a small one here) that the folder is
    interkey's, with every file in it."""
    path = tmp / marker
    meta: object = {"written_by": "interkey", "interkey_version": __version__}
    if path.exists():
        meta = json.loads(path.read_text(encoding="utf-8"))
        if not isinstance(meta, dict):
            raise ValueError(f"the marker {marker} must be a JSON object")
    files = sorted(set(_entries(tmp)) | {marker})
    meta[OWNER_KEY] = {
        "kind": marker,
        "interkey_version": __version__,
        "id": uuid.uuid4().hex,
        "files": files,
    }
    path.write_text(json.dumps(meta, indent=2) + "\n", encoding="utf-8")


def _remove_leftovers(out: Path) -> None:
    """Temporary siblings of ``out`` left by a killed writer (the caller holds the lock)."""
    for stale in out.parent.glob(f".{out.name}.tmp-*"):
        shutil.rmtree(stale, ignore_errors=True)
    for stale in out.parent.glob(f".{out.name}.old-*"):
        shutil.rmtree(stale, ignore_errors=True)


_claimed: set[Path] = set()  # output folders checked under a lock this process holds


@contextmanager
def claim_output(
    out_dir: str | Path, *, marker: str, inputs: Iterable[str | Path | None] = (), force: bool = False
) -> Iterator[Path]:
    """Lock output folder ``out_dir`` and check that it may be replaced for the ``with`` block,
    before any work is done (:func:`check_output_folder`: not ``/`` or the home folder, not a link
    to anything but a folder, no input inside it or around it; then empty, absent, or an earlier
    output holding ``marker`` and no file it did not write, unless ``force``). The
    :func:`atomic_dir` that writes it inside the block re-enters the same lock (and does not check
    again). Yields the resolved path."""
    inputs = tuple(inputs)
    check_output_folder(out_dir, *inputs)
    with output_lock(out_dir) as out:
        if out in _claimed:
            yield out
            return
        _check_owned(out, marker, force=force)
        _claimed.add(out)
        try:
            yield out
        finally:
            _claimed.discard(out)


@contextmanager
def atomic_dir(
    out_dir: str | Path, *, marker: str, inputs: Iterable[str | Path | None] = (), force: bool = False
) -> Iterator[Path]:
    """Yield a temporary sibling folder to fill; on success it replaces ``out_dir``, on any error
    or interrupt it is removed and ``out_dir`` is untouched (rules: module docstring).

    ``marker`` names the file that identifies this kind of output (``run.json`` for a run
    folder); it is written into the folder (a small JSON naming the interkey version) unless the
    caller wrote it. An existing ``out_dir`` is replaced only when it is empty or holds
    ``marker``: a folder of other files, or a file, is refused with :class:`InputFileError`, so a
    mistyped ``--out`` never deletes a user's data."""
    with claim_output(out_dir, marker=marker, inputs=inputs, force=force) as out:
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
            _write_owner(tmp, marker)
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
    would replace the map with the database), holds one (``--db run/town.ikdb -o run``: replacing
    the folder deletes it) or lies inside one (``evaluate run -o run/report``); paths are compared
    resolved (links followed), by containment, not only equality."""
    o = Path(out)
    real_out = _resolved(o)
    for i in inputs:
        if i is None:
            continue
        p = Path(i)
        real_in = _resolved(p)
        try:
            same = o.exists() and p.exists() and os.path.samefile(o, p)
        except OSError:
            same = False
        if same or real_out == real_in:
            raise InputFileError(o, f"is also an input of this command ({p}); choose another output")
        if real_out in real_in.parents:
            raise InputFileError(o, f"holds an input of this command ({p}); choose another output")
        if real_in in real_out.parents:
            raise InputFileError(o, f"lies inside an input of this command ({p}); choose another output")


def _resolved(p: Path) -> Path:
    try:
        return p.resolve()
    except (OSError, RuntimeError):
        return Path(os.path.abspath(p))


def _kind_of(mode: int) -> str:
    if stat.S_ISDIR(mode):
        return "a folder"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "a device"
    if stat.S_ISFIFO(mode):
        return "a FIFO"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return "a regular file" if stat.S_ISREG(mode) else "a special file"


def not_a_file(path: str | Path) -> str | None:
    """What ``path`` is when it exists but is no regular file (nor a link to one): ``"a folder"``,
    ``"a FIFO"``, ``"a device"``, ``"a socket"``, ``"a symlink loop"``, ``"a dangling link"``;
    None for a regular file and for nothing at all. Never opens it (a FIFO would block)."""
    try:
        os.lstat(path)
    except OSError:
        return None
    try:
        mode = os.stat(path).st_mode
    except OSError as exc:
        return "a symlink loop" if exc.errno == errno.ELOOP else "a dangling link"
    return None if stat.S_ISREG(mode) else _kind_of(mode)


def _check_link(o: Path, wanted: str, is_wanted: Callable[[int], bool]) -> None:
    """Refuse the link ``o`` unless it points at ``wanted`` (``"a file"``, ``"a folder"``; tested on
    the target's mode by ``is_wanted``): a dangling link or a link to a device would be replaced."""
    try:
        target = os.stat(o).st_mode
    except OSError:
        raise InputFileError(o, f"is a dangling link, not {wanted}; choose another output") from None
    if not is_wanted(target):
        raise InputFileError(o, f"is a link to {_kind_of(target)}, not {wanted}; choose another output")


def check_file_target(out: str | Path) -> None:
    """Refuse a file output that exists and is not a regular file, or a link to one: a folder, a
    device, a FIFO, a socket, a dangling link (writing would replace it with a regular file)."""
    o = Path(out)
    try:
        st = os.lstat(o)
    except (FileNotFoundError, NotADirectoryError):
        return
    except OSError as exc:
        raise _fs_error(o, exc) from exc
    if stat.S_ISREG(st.st_mode):
        return
    if stat.S_ISLNK(st.st_mode):
        _check_link(o, "a file", stat.S_ISREG)
        return
    raise InputFileError(o, f"is {_kind_of(st.st_mode)}, not a regular file; choose another output")


def check_output_file(
    out: str | Path,
    *inputs: str | Path | None,
    kind: str | None = None,
    accept: Callable[[Path], bool] | None = None,
) -> None:
    """The policy for a command's ``-o FILE`` (and ``--geojson`` ...), before its work: not a
    special file (:func:`check_file_target`), not an input, inside one or around one
    (:func:`check_not_input`), and, when ``accept`` is given, an existing file is replaced only
    when ``accept(path)`` says it is ``kind`` (an interkey database, a PNG ...)."""
    o = Path(out)
    check_file_target(o)
    check_not_input(o, *inputs)
    if accept is not None and o.is_file():
        try:
            ok = accept(o)
        except OSError:
            ok = False
        if not ok:
            what = kind or "a file of this kind"
            raise InputFileError(o, f"exists and is not {what}; choose another output")


def file_starts_with(*magics: bytes) -> Callable[[Path], bool]:
    """An ``accept`` for :func:`check_output_file`: the file starts with one of ``magics``."""

    def accept(path: Path) -> bool:
        with open(path, "rb") as fh:
            head = fh.read(max(map(len, magics)))
        return any(head.startswith(m) for m in magics)

    return accept


def check_output_folder(out: str | Path, *inputs: str | Path | None) -> None:
    """Refuse an output folder that is ``/`` or the home folder, a link to anything but a folder,
    or that holds or lies inside one of the command's inputs (:func:`check_not_input`)."""
    o = Path(out)
    real = _resolved(o)
    if real == Path(real.anchor) or not real.name:
        raise InputFileError(o, "is the root folder; choose a folder of its own for the output")
    with suppress(RuntimeError, KeyError, OSError):
        if real == Path.home().resolve():
            raise InputFileError(o, "is the home folder; choose a folder of its own for the output")
    try:
        st = os.lstat(o)
    except (FileNotFoundError, NotADirectoryError):
        st = None
    except OSError as exc:
        raise _fs_error(o, exc) from exc
    if st is not None and stat.S_ISLNK(st.st_mode):
        _check_link(o, "a folder", stat.S_ISDIR)
    elif st is not None and not stat.S_ISDIR(st.st_mode) and not stat.S_ISREG(st.st_mode):
        raise InputFileError(o, f"is {_kind_of(st.st_mode)}, not a folder; choose another output")
    check_not_input(o, *inputs)
