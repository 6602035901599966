"""The studies' ``--resume`` (:mod:`benchmarks.resumable`): an interrupted study keeps its finished
jobs, a resumed one runs only the missing ones and returns what an uninterrupted run returns, and
jobs kept under other settings are not reused."""

from __future__ import annotations

from pathlib import Path

import pytest
from benchmarks.resumable import StudyCache, finished, map_resumable, settings_digest

from interkey.evaluation.jobcache import cache_dir

JOBS = [("defaults (every direction kept)", "00"), ("offset search off (x = 0.0 m)", "07"), ("paper", 5)]
KEY = {"variants": settings_digest({"a": 1}), "code": "abc"}

calls: list[tuple[object, object]] = []


def _square(job: tuple[object, object], *, stop_at: object = None) -> dict[str, object]:
    """A job whose answer is known: its name and the length of it; Ctrl-C at job ``stop_at``."""
    if job == stop_at:
        raise KeyboardInterrupt
    calls.append(job)
    return {"job": list(job), "n": len(f"{job[0]}{job[1]}")}


def _expected() -> list[dict[str, object]]:
    return [{"job": list(j), "n": len(f"{j[0]}{j[1]}")} for j in JOBS]


def test_an_interrupted_study_resumes_with_only_the_missing_jobs(tmp_path: Path) -> None:
    out = tmp_path / "directions"
    calls.clear()
    with pytest.raises(KeyboardInterrupt):
        map_resumable(_square, JOBS, out=out, key=KEY, resume=False, shared={"stop_at": JOBS[2]})
    assert calls == JOBS[:2]
    kept = sorted(p.name for p in cache_dir(out).glob("*.job"))
    assert len(kept) == 2 and all(" " not in name and "(" not in name for name in kept)

    calls.clear()
    said: list[str] = []
    got = map_resumable(_square, JOBS, out=out, key=KEY, resume=True, say=said.append)
    assert calls == [JOBS[2]]  # only the missing job ran
    assert got == _expected()  # in job order, as an uninterrupted run
    assert said == [f"2 of 3 jobs reused from {cache_dir(out)}, 1 to run"]

    finished(out)
    assert not cache_dir(out).exists()


def test_jobs_kept_under_other_settings_are_run_again(tmp_path: Path) -> None:
    out = tmp_path / "sensitivity"
    calls.clear()
    map_resumable(_square, JOBS, out=out, key=KEY, resume=False)
    other = {**KEY, "variants": settings_digest({"a": 2})}
    said: list[str] = []
    calls.clear()
    got = map_resumable(_square, JOBS, out=out, key=other, resume=True, say=said.append)
    assert calls == JOBS and got == _expected()
    assert sum("written with variants" in line for line in said) == 3
    # Without --resume the kept jobs are removed first and every job runs.
    calls.clear()
    map_resumable(_square, JOBS, out=out, key=other, resume=False)
    assert calls == JOBS


def test_a_job_file_is_named_by_its_job_alone() -> None:
    cache = StudyCache(Path("/nowhere"))
    a, b = cache.path(("x y", "00")), cache.path(("x-y", "00"))
    assert a != b and a.name.startswith("x-y-00-") and a.suffix == ".job"
    assert cache.path(("x y", "00")) == a
