"""Finished benchmark jobs kept on disk, so that ``interkey benchmark --resume`` does only what is
missing after an interrupted run.

**Where.** In a hidden sibling of the output folder, ``.NAME.jobs/`` (:func:`cache_dir`), not in
the output itself: the output is filled as ``.NAME.tmp-XXXX`` and swapped in only when complete
(:func:`interkey.fileio.atomic_dir`), so a cache inside it would be removed with the temporary
folder on the very interrupt it is meant to survive, and an interrupted run has no marker that
could name another place. The sibling is outside the swap: the leftovers cleanup of
:mod:`interkey.fileio` removes only ``.NAME.tmp-*`` and ``.NAME.old-*``, and the command holds the
output's lock (``.NAME.lock``) from its claim until the cache is removed, so no other writer uses
it meanwhile.

**What.** One file per finished job (sequence, seed), ``<sequence>_seed<seed>.job``, written
atomically as soon as the job finishes: one JSON line, the header (the job, a SHA-256 of the
resolved configuration, the methods, the resolved data folder, the interkey version and a digest
of the package's source files), then the pickle of exactly what
:func:`~interkey.evaluation.accuracy.benchmark_job` returned (the value ``map_jobs`` already sends
between processes). A file whose header differs from this run's is never unpickled nor reused:
:meth:`JobCache.load` gives the reason, the job is computed again and its file replaced.

**When.** A run without ``--resume`` empties the cache first (behaviour as before: every job is
computed); every run writes its jobs' files; a run that completed removes the cache after its
report is swapped in (:func:`kept_until_done`), so a finished benchmark leaves nothing beside its
output. Only ``*.job`` files (and their temporary siblings) are removed, never other files.
"""

from __future__ import annotations

import functools
import hashlib
import json
import pickle
from collections.abc import Iterator, Sequence
from contextlib import contextmanager, suppress
from pathlib import Path
from typing import Any

from .. import __version__
from ..config import Config, to_dict
from ..errors import InputFileError
from ..fileio import atomic_write_bytes

FORMAT = "interkey-benchmark-job/1"


def cache_dir(out: Path) -> Path:
    """The job cache of output folder ``out``: ``.NAME.jobs`` beside it."""
    return out.with_name(f".{out.name}.jobs")


@functools.cache
def source_digest() -> str:
    """SHA-256 of the package's ``.py`` files (relative paths and contents, in path order): a job
    computed by other code is not reused even when ``__version__`` did not change."""
    root = Path(__file__).resolve().parents[1]
    h = hashlib.sha256()
    for p in sorted(root.rglob("*.py")):
        h.update(p.relative_to(root).as_posix().encode() + b"\0")
        h.update(p.read_bytes() + b"\0")
    return h.hexdigest()


def job_key(cfg: Config, *, methods: Sequence[str], data_dir: Path) -> dict[str, Any]:
    """What a job's result depends on besides its (sequence, seed): compared field by field."""
    text = json.dumps(to_dict(cfg), sort_keys=True, default=str)
    return {
        "config": hashlib.sha256(text.encode()).hexdigest(),
        "methods": list(methods),
        "data": str(Path(data_dir).resolve()),
        "interkey_version": __version__,
        "code": source_digest(),
    }


_WHAT = {
    "config": "another configuration",
    "methods": "other --methods",
    "data": "another --data folder",
    "interkey_version": "another interkey version",
    "code": "other interkey code",
}


class JobCache:
    """The job files of one output folder (module docstring); ``folder`` need not exist yet."""

    def __init__(self, folder: Path) -> None:
        self.folder = folder
        if folder.exists() and not folder.is_dir():
            raise InputFileError(folder, "is the benchmark's job cache but not a folder; remove it")

    def path(self, job: tuple[str, int]) -> Path:
        sequence, seed = job
        return self.folder / f"{sequence}_seed{seed}.job"

    def save(self, job: tuple[str, int], key: dict[str, Any], result: object) -> Path:
        """Write ``result`` of ``job`` atomically, with its header."""
        header = {"format": FORMAT, "job": [job[0], job[1]], **key}
        data = json.dumps(header, sort_keys=True).encode() + b"\n" + pickle.dumps(result, protocol=5)
        return atomic_write_bytes(self.path(job), data)

    def load(self, job: tuple[str, int], key: dict[str, Any]) -> tuple[Any, str | None]:
        """``(result, None)`` when the job's file is there and was written for this key;
        ``(None, reason)`` when a file is there but is not reused; ``(None, None)`` without one."""
        path = self.path(job)
        try:
            with open(path, "rb") as fh:
                head = fh.readline(1 << 20)
                try:
                    header = json.loads(head)
                except ValueError:
                    return None, "not a job file of this format"
                if not isinstance(header, dict) or header.get("format") != FORMAT:
                    return None, "not a job file of this format"
                if header.get("job") != [job[0], job[1]]:
                    return None, "written for another job"
                for field, value in key.items():
                    if header.get(field) != value:
                        return None, f"written with {_WHAT.get(field, field)}"
                return pickle.load(fh), None
        except FileNotFoundError:
            return None, None
        except Exception as exc:  # a damaged file of any kind: the job is computed again
            return None, f"unreadable ({type(exc).__name__}: {exc})"

    def clear(self) -> None:
        """Remove the job files (and temporary ones of an interrupted write), then the folder when
        nothing else is in it."""
        if not self.folder.is_dir():
            return
        for p in [*self.folder.glob("*.job"), *self.folder.glob(".*.job.*")]:
            with suppress(OSError):
                p.unlink()
        with suppress(OSError):
            self.folder.rmdir()


@contextmanager
def kept_until_done(out: Path) -> Iterator[JobCache]:
    """The :class:`JobCache` of ``out`` for the ``with`` block, removed when the block completes
    (after the report's swap when the ``atomic_dir`` is nested inside), kept on any error or
    interrupt so that ``--resume`` can use it."""
    cache = JobCache(cache_dir(out))
    yield cache
    cache.clear()


__all__ = ["JobCache", "cache_dir", "job_key", "kept_until_done", "source_digest"]
