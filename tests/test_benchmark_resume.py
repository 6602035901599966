"""``interkey benchmark --resume``: the finished jobs of an interrupted run are reused, the missing
ones computed, and results.json is that of an uninterrupted run; a job file of another
configuration is not reused."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from clihelp import run_cli
from interkey.config import Config
from interkey.evaluation import accuracy as bm
from interkey.evaluation.jobcache import JobCache, cache_dir, job_key

# The smallest real benchmark case: sequence 07 (as in test_benchmark.py), one method, two seeds.
ARGS = ["--sequences", "07", "--methods", "interkey", "--seeds", "0,1", "--workers", "1"]


def _counting(monkeypatch: pytest.MonkeyPatch, *, stop_after: int | None = None) -> list[tuple[str, int]]:
    """Wrap ``benchmark_job``: the jobs it computes, and a Ctrl-C after ``stop_after`` of them."""
    calls: list[tuple[str, int]] = []
    real = bm.benchmark_job

    def job(j: tuple[str, int], **kw: object) -> object:
        if stop_after is not None and len(calls) >= stop_after:
            raise KeyboardInterrupt
        calls.append(j)
        return real(j, **kw)

    monkeypatch.setattr(bm, "benchmark_job", job)
    return calls


def _results(out: Path) -> dict:
    results = json.loads((out / "results.json").read_text())
    results.pop("meta")
    return results


def test_resume_computes_only_the_missing_jobs(
    shared_data: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    out = tmp_path / "bench"
    base = ["benchmark", "--data", shared_data, *ARGS, "--out", out]
    with monkeypatch.context() as m:
        calls = _counting(m, stop_after=1)
        assert run_cli(base) == 130  # interrupted during the second job
    assert calls == [("07", 0)] and not out.exists()
    assert [p.name for p in cache_dir(out).iterdir()] == ["07_seed0.job"]  # the finished job kept

    with monkeypatch.context() as m:
        calls = _counting(m)
        assert run_cli([*base, "--resume"]) == 0
    assert calls == [("07", 1)]  # only the missing job
    assert not cache_dir(out).exists()  # a completed run leaves no cache beside its output
    resumed = json.loads((out / "results.json").read_text())
    assert resumed["meta"]["jobs_reused"] == 1

    clean = tmp_path / "clean"
    with monkeypatch.context() as m:
        calls = _counting(m)
        assert run_cli(["benchmark", "--data", shared_data, *ARGS, "--out", clean]) == 0
    assert calls == [("07", 0), ("07", 1)]
    assert _results(out) == _results(clean)
    assert (out / "tables.md").read_text() == (clean / "tables.md").read_text()


def test_a_job_file_of_another_config_is_not_reused(
    shared_data: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "bench"
    cache = JobCache(cache_dir(out))
    other = job_key(Config(), methods=("interkey",), data_dir=shared_data)
    other["config"] = "0" * 64  # as written by a run with another configuration
    cache.save(("07", 0), other, {"not": "a result"})
    # The first job computed tells whether the file was reused: stop there (Ctrl-C).
    calls: list[tuple[str, int]] = []

    def first_job(j: tuple[str, int], **kw: object) -> object:
        calls.append(j)
        raise KeyboardInterrupt

    with monkeypatch.context() as m:
        m.setattr(bm, "benchmark_job", first_job)
        assert run_cli(["benchmark", "--data", shared_data, *ARGS, "--out", out, "--resume"]) == 130
    assert calls == [("07", 0)]  # computed again, not taken from the file
    assert "not reusing" in capsys.readouterr().err
    assert cache.load(("07", 0), other) == ({"not": "a result"}, None)  # the file is left as it was

    key = job_key(Config(), methods=("interkey",), data_dir=shared_data)
    assert cache.load(("07", 0), key) == (None, "written with another configuration")
    assert cache.load(("07", 1), key) == (None, None)
    cache.clear()
    assert not cache.folder.exists()


def test_jobs_are_handed_to_the_workers_longest_drive_first(tmp_path: Path) -> None:
    """On several workers the benchmark submits its jobs by the length of their KITTI drive (the
    poses file's lines), longest first, keeping the given order among equals; a sequence without
    a poses file counts as empty (its job reports the missing file itself)."""
    poses = tmp_path / "kitti_odometry" / "poses"
    poses.mkdir(parents=True)
    for sequence, frames in (("00", 30), ("05", 10), ("07", 30)):
        (poses / f"{sequence}.txt").write_text("1 0 0 0 0 1 0 0 0 0 1 0\n" * frames)
    jobs = [("05", 0), ("07", 0), ("99", 0), ("00", 0), ("05", 1), ("07", 1)]
    assert bm.longest_first(jobs, tmp_path) == [
        ("07", 0),
        ("00", 0),
        ("07", 1),
        ("05", 0),
        ("05", 1),
        ("99", 0),
    ]
    # The poses may also sit directly in the folder given (kitti_odometry/ itself).
    assert bm.longest_first(jobs, tmp_path / "kitti_odometry") == bm.longest_first(jobs, tmp_path)
