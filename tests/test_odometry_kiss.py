"""Odometry from the scans by KISS-ICP (``interkey.odometry.kiss``): a hand-made structured scene
moved by a known step, the failure policy, ``interkey odometry`` and ``--odometry kiss-icp`` on a
short simulated drive written without odometry."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from clihelp import run_cli, run_cli_capture
from interkey.config import Config
from interkey.datasets.kitti import KittiSequence
from interkey.datasets.sim import SimulatedSequence
from interkey.errors import InterkeyError
from interkey.osm.read import read_map
from interkey.sim.export import write_kitti
from synthetic import write_tiny_map

kiss_icp = pytest.importorskip(
    "kiss_icp", reason="KISS-ICP is not installed (pip install 'interkey[odometry]')"
)

from interkey.odometry.kiss import KissOptions, OdometryFailure, kiss_icp_odometry  # noqa: E402

STEP = np.array([0.8, 0.1, 0.0])
"""The scene's known motion per frame, metres (8 m/s at 10 Hz), with a turn of YAW rad per frame."""
YAW = 0.02


def scene(seed: int = 0) -> np.ndarray:
    """(P, 3) world points of a structured scene: a ground plane and 30 box-shaped buildings."""
    rng = np.random.default_rng(seed)
    parts = [np.c_[rng.uniform(-40, 40, (8000, 2)), np.full(8000, -1.7)]]
    for _ in range(30):
        c, h, s = rng.uniform(-35, 35, 2), rng.uniform(2, 8), rng.uniform(0.5, 3, 2)
        u, z, side = rng.uniform(-1, 1, 300), rng.uniform(-1.7, h, 300), rng.integers(0, 4, 300)
        x = np.where(side < 2, c[0] + np.where(side == 0, -1, 1) * s[0], c[0] + u * s[0])
        y = np.where(side < 2, c[1] + u * s[1], c[1] + np.where(side == 2, -1, 1) * s[1])
        parts.append(np.c_[x, y, z])
    return np.concatenate(parts)


def true_pose(k: int) -> np.ndarray:
    c, s = np.cos(YAW * k), np.sin(YAW * k)
    T = np.eye(4)
    T[:2, :2] = [[c, -s], [s, c]]
    T[:3, 3] = STEP * k
    return T


WORLD = scene()


def scan(k: int) -> np.ndarray:
    """Frame k's points (P, 3) in L_k, within 30 m."""
    p = np.linalg.solve(true_pose(k), np.c_[WORLD, np.ones(len(WORLD))].T).T[:, :3]
    return p[np.linalg.norm(p[:, :2], axis=1) < 30.0]


OPTIONS = KissOptions(max_range_m=30.0, max_threads=1)


def test_kiss_icp_recovers_a_known_motion() -> None:
    res = kiss_icp_odometry(scan, np.arange(5) * 0.1, options=OPTIONS)
    assert res.failed == () and res.unscanned == ()
    np.testing.assert_allclose(res.T[0], np.eye(4))
    for k in range(5):
        np.testing.assert_allclose(res.T[k, :3, 3], true_pose(k)[:3, 3], atol=0.03)
        yaw = np.arctan2(res.T[k, 1, 0], res.T[k, 0, 0])
        assert abs(yaw - YAW * k) < np.radians(0.3)


def sparse_at(bad: int):
    return lambda k: scan(k)[:20] if k == bad else scan(k)


def test_a_failed_frame_stops_the_run_naming_it() -> None:
    with pytest.raises(
        OdometryFailure, match=r"^seq: KISS-ICP failed on frame 2: \d+ points in range \(fewer than 100\)"
    ):
        kiss_icp_odometry(sparse_at(2), np.arange(4) * 0.1, options=OPTIONS, source="seq")


def test_a_failed_frame_is_coasted_and_flagged() -> None:
    res = kiss_icp_odometry(sparse_at(2), np.arange(5) * 0.1, options=OPTIONS, on_failure="coast")
    assert res.failed == (2,) and "points in range" in res.reasons[0]
    # Constant velocity over frame 2, then registered again on the map.
    np.testing.assert_allclose(res.T[2, :3, 3], true_pose(2)[:3, 3], atol=0.05)
    np.testing.assert_allclose(res.T[4, :3, 3], true_pose(4)[:3, 3], atol=0.03)


def test_frames_without_a_scan_are_interpolated_not_failed() -> None:
    res = kiss_icp_odometry(lambda k: None if k in (2, 5) else scan(k), np.arange(6) * 0.1, options=OPTIONS)
    assert res.unscanned == (2, 5) and res.failed == ()
    np.testing.assert_allclose(res.T[2, :3, 3], true_pose(2)[:3, 3], atol=0.03)  # between 1 and 3
    np.testing.assert_allclose(res.T[5], res.T[4])  # after the last scan: held


def test_a_missing_extra_is_one_clear_line(monkeypatch: pytest.MonkeyPatch) -> None:
    import sys

    from interkey.odometry import kiss

    monkeypatch.setitem(sys.modules, "kiss_icp", None)
    with pytest.raises(InterkeyError, match=r"pip install 'interkey\[odometry\]'"):
        kiss.require_kiss_icp()


# -- the command line ---------------------------------------------------------------------------


@pytest.fixture(scope="module")
def drive(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """A 15 m drive on the tiny map written in the KITTI layout without odometry.txt, and the
    map's database."""
    root = tmp_path_factory.mktemp("kiss")
    roads, _, _ = write_tiny_map(root)
    sim = dataclasses.replace(Config().sim, label_error_scale=0.0)
    seq = SimulatedSequence.random(read_map(roads), 15.0, sim, name="drive")
    write_kitti(seq, root / "seq")
    (root / "seq" / "odometry.txt").unlink()
    db = root / "tiny.db"
    assert run_cli(["build-db", roads, "-o", db]) == 0
    return {"root": root, "seq": root / "seq", "db": db}


def test_the_odometry_command_writes_a_file_the_readers_accept(
    drive: dict[str, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    out = drive["root"] / "odometry.txt"
    code, stdout, err = run_cli_capture(["odometry", "--sequence", drive["seq"], "-o", out], capsys)
    assert code == 0, err
    assert "failed: 0" in stdout
    seq = KittiSequence(drive["seq"], odometry=out)
    gt = np.linalg.solve(seq.ground_truth[0], seq.ground_truth)  # in L_0, as the odometry
    assert np.abs(seq.odometry[:, :3, 3] - gt[:, :3, 3]).max() < 0.5
    again = run_cli_capture(
        ["odometry", "--sequence", drive["seq"], "-o", drive["seq"] / "poses.txt"], capsys
    )
    assert again[0] == 2 and "poses.txt" in again[2]  # an input, and not a file it wrote


def test_localize_with_kiss_icp_keeps_the_odometry_in_the_run(
    drive: dict[str, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    run = drive["root"] / "run"
    args = ["localize", "--db", drive["db"], "--sequence", drive["seq"], "-o", run]
    code, _, err = run_cli_capture(args, capsys)
    assert code == 2 and "--odometry kiss-icp" in err  # without odometry: refused, pointing to it
    code, _, err = run_cli_capture([*args, "--odometry", "kiss-icp"], capsys)
    assert code == 0, err
    odo = KittiSequence(drive["seq"], odometry=run / "odometry.txt").odometry
    assert np.isfinite(odo).all() and len(odo) == len(KittiSequence(drive["seq"], odometry="ground-truth"))


def test_localize_refuses_an_unmatched_file_in_one_line(
    drive: dict[str, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    bad = drive["root"] / "index_stamps.txt"
    T = np.tile(np.eye(4), (3, 1, 1))
    from interkey.formats import tum

    tum.write_tum(bad, np.arange(3.0), T)
    run = drive["root"] / "run_bad"
    code, _, err = run_cli_capture(
        ["localize", "--db", drive["db"], "--sequence", drive["seq"], "-o", run, "--odometry", bad], capsys
    )
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert f"{bad}: its stamps are frame indices 0..2" in err
    assert not run.exists()
