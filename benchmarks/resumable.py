"""Studies that can be stopped and continued: their jobs kept on disk as they finish.

The studies of ``benchmarks/`` (:mod:`benchmarks.directions`, :mod:`benchmarks.sensitivity`) run
many independent jobs of minutes each. :func:`map_resumable` runs them as
:func:`interkey.evaluation.parallel.map_jobs` does and keeps each finished job in a hidden
sibling of the study's output folder (``.NAME.jobs/``), with the header of
:class:`interkey.evaluation.jobcache.JobCache`: the study's settings, the data folder, the
interkey version and a digest of its code. With ``resume`` a later run reuses every job whose
file was written for the same settings and code, and computes only the others; without it the
kept jobs are removed first. :func:`finished` removes them once the study's report is written.
"""

from __future__ import annotations

import hashlib
import re
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from interkey.evaluation.jobcache import JobCache, cache_dir
from interkey.evaluation.parallel import map_jobs
from interkey.progress import ProgressFn


class StudyCache(JobCache):
    """A :class:`JobCache` for jobs named by any two strings or numbers (a variant's name may
    hold spaces and brackets): the file name is a readable slug and a digest of the job."""

    def path(self, job: tuple[Any, Any]) -> Path:
        text = f"{job[0]}|{job[1]}"
        slug = re.sub(r"[^A-Za-z0-9._-]+", "-", text).strip("-")[:60]
        return self.folder / f"{slug}-{hashlib.sha256(text.encode()).hexdigest()[:12]}.job"


def settings_digest(settings: object) -> str:
    """SHA-256 of ``repr(settings)`` (e.g. a study's variants): two runs reuse each other's jobs
    only when their settings print the same."""
    return hashlib.sha256(repr(settings).encode()).hexdigest()


def map_resumable(
    fn: Callable[..., Any],
    jobs: Sequence[tuple[Any, Any]],
    *,
    out: Path,
    key: dict[str, Any],
    resume: bool,
    workers: int = 1,
    shared: dict[str, Any] | None = None,
    progress: ProgressFn | None = None,
    say: Callable[[str], None] = print,
) -> list[Any]:
    """``[fn(job, **shared) for job in jobs]`` in job order (:func:`map_jobs`), each finished job
    kept in ``.NAME.jobs/`` beside ``out`` under ``key`` (what the results depend on besides the
    job). With ``resume`` the jobs kept for the same ``key`` are reused and only the others run;
    without it they are removed first. ``say`` gets one line on what is reused."""
    cache = StudyCache(cache_dir(out))
    done: dict[tuple[Any, Any], Any] = {}
    if resume:
        for job in jobs:
            result, why = cache.load(job, key)
            if why is None and result is not None:
                done[job] = result
            elif why is not None:
                say(f"not reusing {cache.path(job)}: {why}")
    else:
        cache.clear()
    todo = [job for job in jobs if job not in done]
    if resume:
        say(f"{len(done)} of {len(jobs)} jobs reused from {cache.folder}, {len(todo)} to run")
    computed = map_jobs(
        fn,
        todo,
        workers=workers,
        shared=shared,
        progress=progress,
        on_result=lambda job, result: cache.save(job, key, result),
    )
    done.update(zip(todo, computed, strict=True))
    return [done[job] for job in jobs]


def finished(out: Path) -> None:
    """Remove the jobs kept for ``out`` (call once its report is written)."""
    StudyCache(cache_dir(out)).clear()


__all__ = ["StudyCache", "finished", "map_resumable", "settings_digest"]
