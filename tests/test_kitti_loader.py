"""The KITTI / SemanticKITTI sequence loader: round trips, pose conventions, TUM odometry, and
every bad input raising an error that names the file."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from interkey.datasets.kitti import KittiSequence
from interkey.errors import InputFileError, InterkeyError, SequenceError
from interkey.formats.kitti_odometry import kitti_georeference
from interkey.formats.tum import quaternion_to_matrix
from interkey.geo import Georeference
from interkey.types import ScanSequence

# KITTI's Tr of sequences 04-10 (T_cam0_velo): a real, non-trivial camera <-> LiDAR rotation.
TR = np.array(
    [
        [-1.857739385241e-03, -9.999659513510e-01, -8.039975204516e-03, -4.784029760483e-03],
        [-6.481465826011e-03, 8.051860151134e-03, -9.999466081774e-01, -7.337429464231e-02],
        [9.999773098287e-01, -1.805528627661e-03, -6.496203536139e-03, -3.339968064433e-01],
        [0.0, 0.0, 0.0, 1.0],
    ]
)
N = 4


def lidar_poses(n: int = N) -> np.ndarray:
    """(n, 4, 4) LiDAR poses: driving forward and turning left, with a little pitch."""
    T = np.tile(np.eye(4), (n, 1, 1))
    for k in range(n):
        yaw, pitch = 0.1 * k, 0.01 * k
        cz, sz, cp, sp = np.cos(yaw), np.sin(yaw), np.cos(pitch), np.sin(pitch)
        T[k, :3, :3] = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]]) @ np.array(
            [[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]]
        )
        T[k, :3, 3] = (2.0 * k, 0.3 * k * k, 0.05 * k)
    return T


def kitti_lines(T_lidar: np.ndarray) -> str:
    """LiDAR poses written in KITTI's camera convention: P_k = Tr T_k Tr^-1."""
    P = TR @ T_lidar @ np.linalg.inv(TR)
    return "".join(" ".join(f"{v:.12e}" for v in p[:3].ravel()) + "\n" for p in P)


def matrix_to_quaternion(R: np.ndarray) -> np.ndarray:
    w = np.sqrt(max(0.0, 1 + R[0, 0] + R[1, 1] + R[2, 2])) / 2
    return np.array(
        [(R[2, 1] - R[1, 2]) / (4 * w), (R[0, 2] - R[2, 0]) / (4 * w), (R[1, 0] - R[0, 1]) / (4 * w), w]
    )


def make_sequence(
    folder: Path, *, n: int = N, scans: tuple[int, ...] = (0, 1, 2, 3), odometry: bool = True
) -> dict:
    """A tiny sequence folder; returns what was written."""
    rng = np.random.default_rng(0)
    (folder / "velodyne").mkdir(parents=True)
    (folder / "labels").mkdir()
    tr = " ".join(f"{v:.12e}" for v in TR[:3].ravel())
    (folder / "calib.txt").write_text(f"P0: 1 0 0 0 0 1 0 0 0 0 1 0\nTr: {tr}\n")
    (folder / "times.txt").write_text("".join(f"{0.1 * k:.6e}\n" for k in range(n)))
    T = lidar_poses(n)
    (folder / "poses.txt").write_text(kitti_lines(T))
    odo = T.copy()
    odo[:, 0, 3] *= 1.01  # a slightly drifting odometry
    if odometry:
        (folder / "odometry.txt").write_text(kitti_lines(odo))
    points, labels = {}, {}
    for k in scans:
        p = rng.normal(0, 10, (100 + k, 4)).astype(np.float32)
        lab = rng.choice([40, 50, 70], 100 + k).astype(np.uint32) | np.uint32(k << 16)
        p.tofile(folder / "velodyne" / f"{k:06d}.bin")
        lab.tofile(folder / "labels" / f"{k:06d}.label")
        points[k], labels[k] = p, lab
    return {"T": T, "odo": odo, "points": points, "labels": labels}


def test_round_trip(tmp_path):
    data = make_sequence(tmp_path / "00")
    seq = KittiSequence(tmp_path / "00")
    assert isinstance(seq, ScanSequence)
    assert seq.name == "00" and len(seq) == N
    np.testing.assert_allclose(seq.ground_truth, data["T"], atol=1e-9)
    np.testing.assert_allclose(seq.odometry, data["odo"], atol=1e-9)
    np.testing.assert_allclose(seq.times, np.arange(N) * 0.1)
    assert seq.georef is None
    for k in range(N):
        scan = seq.scan(k)
        np.testing.assert_array_equal(scan.points, data["points"][k])
        np.testing.assert_array_equal(scan.labels, data["labels"][k])
        assert scan.points.dtype == np.float32 and scan.labels.dtype == np.uint32
        assert set(np.unique(scan.semantic)) <= {40, 50, 70}
    with pytest.raises(IndexError):
        seq.scan(N)


def test_ground_truth_is_relative_to_lidar_frame_zero(tmp_path):
    # P_0 = identity in camera terms gives T_W_L0 = identity.
    make_sequence(tmp_path / "s")
    assert np.allclose(KittiSequence(tmp_path / "s").ground_truth[0], np.eye(4), atol=1e-9)


def test_predicted_labels_folder_name_and_lidar_frame_odometry(tmp_path):
    data = make_sequence(tmp_path / "seq")
    pred = tmp_path / "rangenet"
    pred.mkdir()
    fake = np.full(len(data["points"][2]), 44, np.uint32)
    fake.tofile(pred / "000002.label")
    lidar_odo = tmp_path / "kiss.txt"
    lidar_odo.write_text("".join(" ".join(f"{v:.12e}" for v in p[:3].ravel()) + "\n" for p in data["odo"]))
    seq = KittiSequence(
        tmp_path / "seq", labels_dir=pred, name="mine", odometry=lidar_odo, odometry_frame="lidar"
    )
    assert seq.name == "mine"
    np.testing.assert_array_equal(seq.scan(2).labels, fake)
    np.testing.assert_allclose(seq.odometry, data["odo"], atol=1e-9)
    with pytest.raises(SequenceError, match=r"000001\.label"):
        seq.scan(1)  # not in the predicted-labels folder
    with pytest.raises(InputFileError, match="nowhere"):
        KittiSequence(tmp_path / "seq", labels_dir=tmp_path / "nowhere")


def test_tum_odometry_matched_by_timestamp(tmp_path):
    data = make_sequence(tmp_path / "s")
    odo = data["odo"]
    # Stamps at 20 Hz with an extra pose between frames (which the frames' stamps give no weight
    # in the interpolation by time), and a comment at the end.
    lines = ["# timestamp tx ty tz qx qy qz qw"]
    for k in range(N):
        q = matrix_to_quaternion(odo[k, :3, :3])
        lines.append(" ".join(f"{v:.9f}" for v in (0.1 * k, *odo[k, :3, 3], *q)))
        lines.append(f"{0.1 * k + 0.05:.9f} 99 99 99 0 0 0 1")
    tum = tmp_path / "lio.tum"
    tum.write_text("\n".join(lines[1:]) + "\n" + lines[0] + "\n")
    seq = KittiSequence(tmp_path / "s", odometry=tum)
    np.testing.assert_allclose(seq.odometry, odo, atol=1e-6)
    assert seq.odometry_path == tum


def test_quaternion_convention():
    # qz = sin(45 deg): 90 degrees about z (TUM order qx qy qz qw).
    R = quaternion_to_matrix(np.array([[0.0, 0.0, np.sqrt(0.5), np.sqrt(0.5)]]))[0]
    np.testing.assert_allclose(R @ [1, 0, 0], [0, 1, 0], atol=1e-12)


def test_tum_frames_without_a_pose_raise(tmp_path):
    make_sequence(tmp_path / "s")
    tum = tmp_path / "odo.txt"
    # A gap of 1.4 s (wider than odometry.files.MAX_GAP_S) cannot be interpolated across.
    tum.write_text("0.0 0 0 0 0 0 0 1\n0.1 0 0 0 0 0 0 1\n1.5 0 0 0 0 0 0 1\n")
    with pytest.raises(SequenceError, match=r"odo\.txt.*frame 2"):
        KittiSequence(tmp_path / "s", odometry=tum)
    tum.write_text("1300000000.0 0 0 0 0 0 0 1\n1300000000.1 0 0 0 0 0 0 1\n")
    with pytest.raises(SequenceError, match="do not overlap"):
        KittiSequence(tmp_path / "s", odometry=tum)
    tum.write_text("0.0 0 0 0 0 0 0 0\n")
    with pytest.raises(InputFileError, match="line 1: zero quaternion"):
        KittiSequence(tmp_path / "s", odometry=tum)


def test_no_odometry_needs_an_explicit_choice(tmp_path):
    data = make_sequence(tmp_path / "s", odometry=False)
    with pytest.raises(SequenceError, match="ground-truth"):
        KittiSequence(tmp_path / "s")
    seq = KittiSequence(tmp_path / "s", odometry="ground-truth")
    np.testing.assert_allclose(seq.odometry, data["T"], atol=1e-9)
    with pytest.raises(InputFileError, match=r"missing\.txt"):
        KittiSequence(tmp_path / "s", odometry=tmp_path / "missing.txt")


def test_kitti_odometry_layout_poses_beside_sequences(tmp_path):
    data = make_sequence(tmp_path / "dataset" / "sequences" / "07")
    seq_dir = tmp_path / "dataset" / "sequences" / "07"
    (tmp_path / "dataset" / "poses").mkdir()
    (seq_dir / "poses.txt").rename(tmp_path / "dataset" / "poses" / "07.txt")
    seq = KittiSequence(seq_dir)
    assert seq.ground_truth_path == tmp_path / "dataset" / "poses" / "07.txt"
    np.testing.assert_allclose(seq.ground_truth, data["T"], atol=1e-9)
    (tmp_path / "dataset" / "poses" / "07.txt").unlink()
    assert KittiSequence(seq_dir).ground_truth is None
    with pytest.raises(SequenceError, match=r"no poses\.txt"):
        KittiSequence(seq_dir, odometry="ground-truth")


def test_scans_for_some_frames_only(tmp_path):
    make_sequence(tmp_path / "s", scans=(0, 2))
    seq = KittiSequence(tmp_path / "s")
    assert [seq.has_scan(k) for k in range(N)] == [True, False, True, False]
    with pytest.raises(SequenceError, match=r"velodyne/000001\.bin"):
        seq.scan(1)


def test_construction_is_lazy_and_bad_scans_fail_on_read(tmp_path):
    data = make_sequence(tmp_path / "s")
    scan0 = tmp_path / "s" / "velodyne" / "000000.bin"
    scan0.write_bytes(scan0.read_bytes()[:-5])
    labels1 = tmp_path / "s" / "labels" / "000001.label"
    data["labels"][1][:-3].tofile(labels1)
    labels3 = tmp_path / "s" / "labels" / "000003.label"
    labels3.write_bytes(labels3.read_bytes()[:-1])
    seq = KittiSequence(tmp_path / "s")  # nothing of that is read yet
    with pytest.raises(InputFileError, match=r"000000\.bin.*not a multiple of 16"):
        seq.scan(0)
    with pytest.raises(SequenceError, match=r"000001\.label.*labels but .*000001\.bin"):
        seq.scan(1)
    with pytest.raises(InputFileError, match=r"000003\.label.*truncated"):
        seq.scan(3)
    assert len(seq.scan(2).points) == 102


@pytest.mark.parametrize(
    ("file", "content", "error", "pattern"),
    [
        ("poses.txt", "drop-last", SequenceError, r"poses\.txt: 3 poses but .*times\.txt has 4"),
        ("odometry.txt", "drop-last", SequenceError, r"odometry\.txt: 3 poses but .*times\.txt has 4"),
        ("poses.txt", "short-line", InputFileError, r"poses\.txt: line 2: 11 numbers"),
        ("poses.txt", "word", InputFileError, r"poses\.txt: line 3: not a list of numbers"),
        ("poses.txt", "blank", InputFileError, r"poses\.txt: line 2: empty line"),
        ("poses.txt", "not-rotation", InputFileError, r"poses\.txt: line 1: .*not a rotation"),
        ("odometry.txt", "seven", InputFileError, r"odometry\.txt: line 1: 7 columns"),
        ("times.txt", "backwards", InputFileError, r"times\.txt: line 3: time goes backwards"),
        ("times.txt", "empty", InputFileError, r"times\.txt: no timestamps"),
        ("calib.txt", "delete", InputFileError, r"calib\.txt: calib\.txt not found"),
        ("calib.txt", "no-tr", InputFileError, r"calib\.txt: no 'Tr:' line"),
        ("calib.txt", "short-tr", InputFileError, r"calib\.txt: line 1: Tr needs 12"),
        ("times.txt", "delete", InputFileError, r"times\.txt: file not found"),
    ],
)
def test_bad_inputs_name_the_file(tmp_path, file, content, error, pattern):
    make_sequence(tmp_path / "s")
    path = tmp_path / "s" / file
    lines = path.read_text().splitlines()
    if content == "drop-last":
        path.write_text("\n".join(lines[:-1]) + "\n")
    elif content == "short-line":
        lines[1] = " ".join(lines[1].split()[:11])
        path.write_text("\n".join(lines) + "\n")
    elif content == "word":
        lines[2] = lines[2].replace(lines[2].split()[0], "abc", 1)
        path.write_text("\n".join(lines) + "\n")
    elif content == "blank":
        path.write_text("\n".join([lines[0], "", *lines[1:]]) + "\n")
    elif content == "not-rotation":
        path.write_text("2 0 0 0 0 1 0 0 0 0 1 0\n" + "\n".join(lines[1:]) + "\n")
    elif content == "seven":
        path.write_text("0 0 0 0 0 0 1\n")
    elif content == "backwards":
        path.write_text("0.0\n0.2\n0.1\n0.3\n")
    elif content == "empty":
        path.write_text("\n")
    elif content == "delete":
        path.unlink()
    elif content == "no-tr":
        path.write_text("P0: 1 0 0 0 0 1 0 0 0 0 1 0\n")
    elif content == "short-tr":
        path.write_text("Tr: 1 0 0 0 0 1 0 0 0 0 1\n")
    with pytest.raises(error, match=pattern) as info:
        KittiSequence(tmp_path / "s")
    assert isinstance(info.value, InterkeyError)


def test_missing_folder(tmp_path):
    with pytest.raises(InputFileError, match="sequence folder not found"):
        KittiSequence(tmp_path / "nope")


def test_georef_json_default_explicit_and_bad(tmp_path):
    make_sequence(tmp_path / "s")
    geo = Georeference(49.0, 8.4, 115.0, "tmerc", np.diag([1.0, 1.0, 1.0, 1.0]))
    (tmp_path / "s" / "georef.json").write_text(json.dumps(geo.to_dict()))
    got = KittiSequence(tmp_path / "s").georef
    assert got is not None and (got.lat0, got.lon0, got.convention) == (49.0, 8.4, "tmerc")
    other = tmp_path / "other.json"
    other.write_text(json.dumps({**geo.to_dict(), "lat0": 48.0}))
    assert KittiSequence(tmp_path / "s", georef=other).georef.lat0 == 48.0
    assert KittiSequence(tmp_path / "s", georef=geo).georef is geo
    other.write_text("{not json")
    with pytest.raises(InputFileError, match=r"other\.json: not valid JSON"):
        KittiSequence(tmp_path / "s", georef=other)
    other.write_text(json.dumps({"lat0": 1.0}))
    with pytest.raises(InterkeyError, match=r"other\.json"):
        KittiSequence(tmp_path / "s", georef=other)


def test_real_kitti_poses_and_georeference(shared_data, tmp_path):
    kitti = shared_data / "kitti_odometry"
    folder = tmp_path / "05"
    folder.mkdir()
    lines = (kitti / "poses" / "05.txt").read_text().splitlines()[:600]
    (folder / "poses.txt").write_text("\n".join(lines) + "\n")
    (folder / "times.txt").write_text("".join(f"{0.1036 * k:.6e}\n" for k in range(len(lines))))
    tr = next(
        line.split(":", 1)[1]
        for line in (kitti / "calib_Tr_velo_to_cam0.txt").read_text().splitlines()
        if line.startswith("Tr_04_to_10:")
    )
    (folder / "calib.txt").write_text(f"Tr:{tr}\n")
    geo = kitti_georeference(kitti, "05")
    seq = KittiSequence(folder, odometry="ground-truth", georef=geo)
    with np.load(kitti / "georef" / "opal_gps_05.npz") as opal:
        T_w_velo = opal["T_w_velo"][: len(lines)]
        lat, lon = opal["lat"][: len(lines)], opal["lon"][: len(lines)]
    # W is the Velodyne frame of frame 0; OPAL's world is that frame chained onto T_w_velo[0].
    np.testing.assert_allclose(np.linalg.inv(T_w_velo[0]) @ T_w_velo, seq.ground_truth, atol=1e-5)
    assert geo.convention == "mercator" and np.allclose(geo.T_local_W, T_w_velo[0])
    # Mercator vs OPAL's ENU inverse differ by well under 1 % of the distance from the origin.
    glat, glon = geo.world_to_latlon(seq.ground_truth[:, :3, 3])
    north = (glat - lat) * 111_200.0
    east = (glon - lon) * 111_200.0 * np.cos(np.radians(lat))
    assert np.hypot(north, east).max() < 1.0
    assert kitti_georeference(kitti / "georef", 5).lat0 == geo.lat0
    with pytest.raises(InputFileError, match="opal_gps_03"):
        kitti_georeference(kitti, "03")


def test_simulator_export_round_trip(tmp_path):
    """The simulator's KITTI export (keyframes only) reads back exactly."""
    sim_mod = pytest.importorskip("interkey.datasets.sim")
    export = pytest.importorskip("interkey.sim.export")
    town = pytest.importorskip("interkey.sim.town")
    from interkey.config import SimConfig
    from interkey.osm.read import read_map

    data = read_map(town.write_town(tmp_path / "town.osm", seed=0))
    sim = sim_mod.SimulatedSequence.random(data, 60.0, SimConfig())
    folder = export.write_kitti(sim, tmp_path / "seq", keyframes=[0, 10, 20])
    seq = KittiSequence(folder)
    assert len(seq) == len(sim)
    np.testing.assert_allclose(seq.ground_truth, sim.ground_truth, atol=1e-6)
    np.testing.assert_allclose(seq.odometry, sim.odometry, atol=1e-6)
    np.testing.assert_allclose(seq.times, sim.times, atol=1e-6)
    assert seq.georef is not None and seq.georef.to_dict() == sim.georef.to_dict()
    assert [k for k in range(len(seq)) if seq.has_scan(k)] == [0, 10, 20]
    a, b = seq.scan(10), sim.scan(10)
    np.testing.assert_array_equal(a.points, b.points)
    np.testing.assert_array_equal(a.labels, b.labels)
