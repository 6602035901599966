"""Every row of the hostile-input catalogue (tests/catalogue.py, docs/reliability.md) through the
command line in-process: exit 2, one line on stderr, no traceback, nothing overwritten, nothing
left behind. The signal rows start real processes: SIGTERM during `sim`, SIGINT at start-up."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from catalogue import (
    CASES,
    World,
    case_folders,
    judge,
    leftovers,
    release_holders,
    sigint_at_startup,
    sigterm_during_sim,
    snapshot,
)
from clihelp import run_cli


@pytest.fixture(scope="module")
def world(tmp_path_factory: pytest.TempPathFactory) -> World:
    w = World(tmp_path_factory.mktemp("catalogue"))
    w.prepare()
    return w


@pytest.mark.parametrize("case", CASES, ids=[c.row for c in CASES])
def test_catalogue_case(case, world: World, capsys: pytest.CaptureFixture[str]) -> None:
    if case.row.startswith("benchmark") and not (world.root / "shared").is_dir():
        pytest.skip("no shared folder")
    root = world.root / "cases"
    failures = []
    for folder in case_folders(case, root):
        folder.mkdir(parents=True)
        args = case.build(world, folder)
        before = snapshot(world.shared, folder)
        capsys.readouterr()
        try:
            code = run_cli(args)
        finally:
            release_holders()
        err = capsys.readouterr().err
        problems = judge(case, code, err, before, snapshot(world.shared, folder), leftovers(world.root))
        if problems:
            failures.append(f"{folder.name}: {problems}")
    assert not failures, failures[:5]


def test_non_finite_points_are_counted_in_run_json(world: World, capsys: pytest.CaptureFixture[str]) -> None:
    """The count in the warning and in run.json is that of the scan files: every point with a NaN
    or infinite coordinate of the keyframes read (every frame is a keyframe here); 1e30 is finite
    (dropped as out of range, without a numpy warning), not counted."""
    import numpy as np

    (case,) = [c for c in CASES if c.row == "scans-non-finite-some"]
    folder = world.root / "count"
    folder.mkdir()
    args = case.build(world, folder)
    capsys.readouterr()
    assert run_cli(args) == 0
    err = capsys.readouterr().err
    scans = sorted((folder / "seq" / "velodyne").iterdir())
    expected = sum(
        int((~np.isfinite(np.fromfile(p, np.float32).reshape(-1, 4)[:, :3])).any(axis=1).sum()) for p in scans
    )
    assert expected == 8 * 38
    meta = json.loads((folder / "run" / "run.json").read_text())
    assert meta["non_finite_points_dropped"] == expected
    assert f"dropped {expected} points with non-finite coordinates" in err
    assert "RuntimeWarning" not in err


def test_sigterm_during_sim_export_leaves_nothing(world: World, tmp_path: Path) -> None:
    """SIGTERM once the export's temporary folder exists: exit 143, "terminated", no traceback,
    neither the temporary folder nor the lock left beside --out, and no --out."""
    outcome = sigterm_during_sim(world, tmp_path / "sim")
    assert not outcome.problems, outcome.problems
    assert outcome.stderr.strip().splitlines()[-1] == "terminated"
    assert list((tmp_path / "sim").iterdir()) == []


@pytest.mark.skipif(not Path("/proc/self/maps").exists(), reason="needs /proc to see what a process loaded")
def test_sigint_while_importing_gives_no_traceback() -> None:
    """Ctrl-C while the command line imports PyYAML, numpy (and later): "interrupted", exit 130."""
    outcome = sigint_at_startup(delays=(0.3,))
    assert not outcome.problems, outcome.problems


def test_two_writers_of_one_folder_race_cleanly(world: World, tmp_path: Path) -> None:
    """Two real `localize` processes to one --out at the same time: one writes the run, the other
    is refused with the one-line lock message (or, if the first was done before the second
    started, both succeed one after the other); never a mixed or half-written folder."""
    exe = Path(sys.executable).with_name("interkey")
    out = tmp_path / "run"
    cmd = [
        str(exe),
        "localize",
        "--db",
        str(world.db),
        "--sequence",
        str(world.sequence),
        "--out",
        str(out),
        "--config",
        str(world.config),
        "-q",
    ]
    procs = [
        subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for _ in range(2)
    ]
    results = [(p.wait(timeout=300), p.communicate()[1]) for p in procs]
    codes = sorted(code for code, _ in results)
    assert codes in ([0, 0], [0, 2]), results
    for code, err in results:
        assert "Traceback" not in err
        if code == 2:
            assert err.strip().splitlines() == [err.strip().splitlines()[0]]
            assert "is being written by another interkey process (pid" in err
    assert json.loads((out / "run.json").read_text())["frames"] == 8
    assert not [p for p in tmp_path.iterdir() if p.name != "run"], os.listdir(tmp_path)


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc to see the build's processes")
@pytest.mark.parametrize("sig", ["SIGINT", "SIGKILL"])
def test_a_signal_to_the_group_during_a_tiled_build(world: World, tmp_path: Path, sig: str) -> None:
    """Ctrl-C to the process group of `build-db --workers 2` while the workers describe tiles: one
    line, exit 130, no spill folder, no worker left (issue 37: 65 lines of worker tracebacks
    before). SIGKILL: the spill folder stays, and the next build removes it with one warning."""
    import signal

    from catalogue import signal_during_tiled_build

    outcome = signal_during_tiled_build(world, tmp_path / sig, getattr(signal, sig))
    assert not outcome.problems, outcome.problems
