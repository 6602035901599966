"""SimulatedSequence and the KITTI export: round trip through the KITTI loader, keyframes only,
byte-identical repeats, atomic writes, bad trajectories."""

from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest

from interkey.config import SimConfig
from interkey.datasets.kitti import KittiSequence
from interkey.datasets.sim import SimulatedSequence, frame_seed
from interkey.errors import InterkeyError
from interkey.fileio import OWNER_KEY
from interkey.formats.kitti import KITTI00_TR
from interkey.geo import Projection
from interkey.sim.export import write_kitti
from interkey.sim.world import World
from interkey.types import ScanSequence
from interkey.viz.scan import render_top_view
from test_sim_world import small_map


def straight_drive(n: int = 12) -> tuple[np.ndarray, np.ndarray]:
    """n frames along the residential street, 1 m apart, heading east, right lane."""
    x = np.linspace(-120.0, -120.0 + n - 1, n)
    return np.column_stack((x, np.full(n, -1.5), np.zeros(n))), np.arange(n) * 0.1


@pytest.fixture(scope="module")
def seq() -> SimulatedSequence:
    poses, times = straight_drive()
    return SimulatedSequence(small_map(), poses, times, SimConfig(seed=5), name="straight")


def test_sequence_protocol_and_frames(seq):
    assert isinstance(seq, ScanSequence)
    assert len(seq) == 12
    gt = seq.ground_truth
    np.testing.assert_allclose(gt[3, :3, 3], [-117.0, -1.5, 0.0])
    np.testing.assert_array_equal(seq.odometry[0], gt[0])
    assert seq.georef.convention == "tmerc"
    assert (seq.georef.lat0, seq.georef.lon0) == (49.0, 8.4)
    np.testing.assert_array_equal(seq.georef.T_local_W, np.eye(4))
    # Frame k is the same whatever was simulated before (seed from (cfg.seed, k)).
    a = seq.scan(7)
    seq.scan(2)
    b = seq.scan(7)
    assert np.array_equal(a.points, b.points) and np.array_equal(a.labels, b.labels)
    assert frame_seed(5, 7) != frame_seed(5, 8) != frame_seed(6, 7)
    t = seq.true_scan(7)
    assert np.array_equal(t.points, a.points) and not np.array_equal(t.labels, a.labels)
    with pytest.raises(IndexError):
        seq.scan(12)


def test_export_round_trip_through_the_kitti_loader(seq, tmp_path):
    out = write_kitti(seq, tmp_path / "00")
    back = KittiSequence(out)
    assert len(back) == len(seq)
    for k in (0, 5, 11):
        s, r = seq.scan(k), back.scan(k)
        assert np.array_equal(s.points, r.points) and np.array_equal(s.labels, r.labels)
    np.testing.assert_allclose(back.ground_truth, seq.ground_truth, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(back.odometry, seq.odometry, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(back.times, seq.times, atol=1e-9)
    assert back.georef.to_dict() == seq.georef.to_dict()
    # poses.txt is in KITTI's camera convention: P = Tr T Tr^-1.
    P0 = np.loadtxt(out / "poses.txt")[0].reshape(3, 4)
    np.testing.assert_allclose(
        P0, (KITTI00_TR @ seq.ground_truth[0] @ np.linalg.inv(KITTI00_TR))[:3], atol=1e-9
    )
    assert (out / "calib.txt").read_text().splitlines()[4].startswith("Tr: 4.276802385584e-04")


def test_keyframes_only_writes_those_scans(seq, tmp_path):
    out = write_kitti(seq, tmp_path / "kf", keyframes=[0, 5, 10])
    assert sorted(p.name for p in (out / "velodyne").iterdir()) == ["000000.bin", "000005.bin", "000010.bin"]
    back = KittiSequence(out)
    assert len(back) == 12 and back.has_scan(5) and not back.has_scan(4)
    assert len(np.loadtxt(out / "odometry.txt")) == 12
    with pytest.raises(InterkeyError, match="keyframe 12 out of range"):
        write_kitti(seq, tmp_path / "bad", keyframes=[0, 12])


def digest(folder) -> dict[str, str]:
    """SHA-256 of every file; the marker without its ownership record (a random id per folder,
    ``fileio.OWNER_KEY``), which says which folder it is, not what the simulator wrote."""
    out = {}
    for p in sorted(folder.rglob("*")):
        if not p.is_file():
            continue
        data = p.read_bytes()
        if p.name == "interkey_export.json":
            marker = json.loads(data)
            assert OWNER_KEY in marker  # the folder is ours by content
            data = json.dumps({k: v for k, v in marker.items() if k != OWNER_KEY}, sort_keys=True).encode()
        out[str(p.relative_to(folder))] = hashlib.sha256(data).hexdigest()
    return out


def test_same_seed_same_bytes(tmp_path):
    data = small_map()
    poses, times = straight_drive(4)
    a = write_kitti(SimulatedSequence(data, poses, times, SimConfig(seed=2)), tmp_path / "a")
    b = write_kitti(SimulatedSequence(data, poses, times, SimConfig(seed=2)), tmp_path / "b")
    c = write_kitti(SimulatedSequence(data, poses, times, SimConfig(seed=3)), tmp_path / "c")
    assert digest(a) == digest(b)
    assert digest(a)["velodyne/000001.bin"] != digest(c)["velodyne/000001.bin"]


class _Failing(SimulatedSequence):
    def scan(self, k: int):
        if k == 2:
            raise RuntimeError("disk full")
        return super().scan(k)


def test_an_interrupted_export_leaves_nothing(tmp_path):
    poses, times = straight_drive(4)
    seq = _Failing(small_map(), poses, times, SimConfig())
    with pytest.raises(RuntimeError, match="disk full"):
        write_kitti(seq, tmp_path / "out")
    assert list(tmp_path.iterdir()) == []


def test_trajectories_that_leave_the_map_or_are_malformed():
    data = small_map()
    poses, times = straight_drive(3)
    far = poses + np.array([0.0, 500.0, 0.0])
    with pytest.raises(InterkeyError, match="trajectory 'lost' leaves the map small-map at frame 0"):
        SimulatedSequence(data, far, times, SimConfig(), name="lost")
    with pytest.raises(InterkeyError, match="expected \\(N, 3\\) planar poses"):
        SimulatedSequence(data, poses[:, :2], times, SimConfig())
    with pytest.raises(InterkeyError, match="3 poses but 2 times"):
        SimulatedSequence(data, poses, times[:2], SimConfig())
    world = World.build(data, SimConfig())
    with pytest.raises(InterkeyError, match="leaves the map"):
        SimulatedSequence(world, far, times, SimConfig())


def test_random_sequence_drives_in_the_world(tmp_path):
    data = small_map()
    cfg = SimConfig(seed=1, offset_sigma_m=3.0)
    seq = SimulatedSequence.random(data, 100.0, cfg)
    assert seq.name == "random-100m-seed1"
    # The route is planned on OSM and moved by the world's offset, so it is off the map's line.
    world_ground = seq.world.ground_code(seq.poses[:, :2])
    assert np.all(world_ground == 1)  # on the world's road
    scan = seq.scan(len(seq) // 2)
    assert 60_000 < len(scan.points) <= 64 * 2000
    png = render_top_view(scan, tmp_path / "scan.png", title="test", bearing_deg=90.0)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_csv_builder(tmp_path):
    proj = Projection(49.0, 8.4)
    lat, lon = proj.inverse(np.array([[-100.0, -1.5], [-99.0, -1.5]]))
    path = tmp_path / "gps.csv"
    path.write_text(f"time,lat,lon,yaw\n0,{lat[0]:.9f},{lon[0]:.9f},0\n0.1,{lat[1]:.9f},{lon[1]:.9f},0\n")
    seq = SimulatedSequence.from_csv(small_map(), path, SimConfig())
    assert seq.name == "gps" and len(seq) == 2
    np.testing.assert_allclose(seq.poses[1], [-99.0, -1.5, 0.0], atol=1e-4)
