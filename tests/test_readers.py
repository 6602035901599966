"""Every input format behind the sequence protocol, each on small files written here: KITTI-360,
folders of PCD and PLY scans, ROS 2 bags (sqlite3 and MCAP); the format detection, and the
warning when KITTI-format odometry looks like the other frame convention."""

from __future__ import annotations

import logging
import math
from pathlib import Path

import numpy as np
import pytest

from interkey.datasets.frames import forward_share, odometry_frame_problem
from interkey.datasets.kitti import KittiSequence
from interkey.datasets.kitti360 import ORIGIN_LAT, ORIGIN_LON, read_kitti360_poses
from interkey.datasets.readers import SequenceOptions, detect_format, open_sequence
from interkey.errors import InputFileError, InterkeyError, SequenceError
from interkey.geo import EARTH_RADIUS_M
from interkey.types import ScanSequence
from sensorfiles import (
    CAM_IN_LIDAR,
    drive_poses,
    kitti_lines,
    matrix_line,
    rigid,
    rotation,
    scans,
    tum_lines,
    write_bag,
)

N = 5


def assert_same_scan(got, want) -> None:
    np.testing.assert_array_equal(got.points[:, :3], want.points[:, :3])
    np.testing.assert_array_equal(got.labels, want.labels)


# ---------------------------------------------------------------------------------------------
# KITTI-360
# ---------------------------------------------------------------------------------------------

DRIVE = "2013_05_28_drive_0003_sync"
# Calibration of the kind KITTI-360 ships: the camera looks forward from the IMU, the Velodyne
# sits above it, slightly rotated.
T_POSE_CAM0 = rigid(rotation(0.01, -0.02, 0.015) @ CAM_IN_LIDAR, (1.5, 0.1, -0.3))
T_VELO_CAM0 = rigid(rotation(0.0, 0.01, -0.02) @ CAM_IN_LIDAR, (0.8, -0.3, -0.9))


def mercator_world(lat: float, lon: float) -> np.ndarray:
    """KITTI-360's world x, y of a WGS84 position, by its devkit's definition."""
    s = math.cos(math.radians(ORIGIN_LAT))

    def m(la: float, lo: float) -> np.ndarray:
        return (
            s
            * EARTH_RADIUS_M
            * np.array([math.radians(lo), math.log(math.tan(math.pi / 4 + math.radians(la) / 2))])
        )

    return m(lat, lon) - m(ORIGIN_LAT, ORIGIN_LON)


def make_kitti360(
    root: Path, *, posed: tuple[int, ...] = (1, 2, 3, 4, 5, 6), oxts_shift_m: float = 0.0
) -> dict:
    """Seven scans of which ``posed`` have a pose, labels in a SemanticKITTI-format folder."""
    n_scans = 7
    T_W_L = drive_poses(n_scans)
    offset = mercator_world(48.99, 8.45)
    T_W_L[:, :2, 3] += offset  # the drive lies 1.7 km north-east of the origin
    T_pose_velo = T_POSE_CAM0 @ np.linalg.inv(T_VELO_CAM0)
    T_W_pose = T_W_L @ np.linalg.inv(T_pose_velo)
    velo = root / "data_3d_raw" / DRIVE / "velodyne_points"
    (velo / "data").mkdir(parents=True)
    labels = root / "data_3d_raw" / DRIVE / "labels"
    labels.mkdir()
    sc = scans(n_scans)
    for k, s in enumerate(sc):
        s.points.tofile(velo / "data" / f"{k:010d}.bin")
        s.labels.tofile(labels / f"{k:010d}.label")
    stamps = [f"2013-05-28 08:46:{2 + 0.1 * k:012.9f}" for k in range(n_scans)]
    (velo / "timestamps.txt").write_text("\n".join(stamps) + "\n")
    calib = root / "calibration"
    calib.mkdir()
    (calib / "calib_cam_to_pose.txt").write_text(
        "".join(f"image_0{i}: {matrix_line(T_POSE_CAM0)}\n" for i in range(4))
    )
    (calib / "calib_cam_to_velo.txt").write_text(matrix_line(T_VELO_CAM0) + "\n")
    poses = root / "data_poses" / DRIVE
    poses.mkdir(parents=True)
    (poses / "poses.txt").write_text("".join(f"{k} {matrix_line(T_W_pose[k])}\n" for k in posed))
    oxts = poses / "oxts" / "data"
    oxts.mkdir(parents=True)
    for k in posed:
        lat, lon = world_latlon(T_W_pose[k, :2, 3] + [oxts_shift_m, 0.0])
        (oxts / f"{k:010d}.txt").write_text(f"{lat:.9f} {lon:.9f} 115.0" + " 0" * 27 + "\n")
    return {"path": root / "data_3d_raw" / DRIVE, "T_W_L": T_W_L, "scans": sc, "posed": np.array(posed)}


def world_latlon(xy: np.ndarray) -> tuple[float, float]:
    """Inverse of :func:`mercator_world` (the devkit's ``mercatorToLatlon``)."""
    s = math.cos(math.radians(ORIGIN_LAT))
    o = mercator_world(ORIGIN_LAT, ORIGIN_LON) + s * EARTH_RADIUS_M * np.array(
        [math.radians(ORIGIN_LON), math.log(math.tan(math.pi / 4 + math.radians(ORIGIN_LAT) / 2))]
    )
    mx, my = o + xy
    lon = math.degrees(mx / (s * EARTH_RADIUS_M))
    lat = math.degrees(2 * math.atan(math.exp(my / (s * EARTH_RADIUS_M))) - math.pi / 2)
    return lat, lon


def test_kitti360_drive(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    d = make_kitti360(tmp_path)
    assert detect_format(d["path"]) == "kitti360"
    with caplog.at_level(logging.WARNING):
        seq = open_sequence(d["path"], options=SequenceOptions(odometry="ground-truth"))
    assert not caplog.records
    assert isinstance(seq, ScanSequence)
    # Scan 0 has no pose: frames are the six posed scans, their times from timestamps.txt.
    assert len(seq) == 6 and seq.frame_ids.tolist() == [1, 2, 3, 4, 5, 6]
    np.testing.assert_allclose(seq.times, 0.1 * np.arange(6), atol=1e-9)
    np.testing.assert_allclose(seq.ground_truth, d["T_W_L"][1:], atol=1e-9)
    assert_same_scan(seq.scan(0), d["scans"][1])
    # The georeference: W's origin is the devkit's, and the drive lies where it was placed.
    lat, lon = seq.georef.world_to_latlon(np.zeros((1, 3)))
    assert (lat[0], lon[0]) == pytest.approx((ORIGIN_LAT, ORIGIN_LON), abs=1e-9)
    lat, lon = seq.georef.world_to_latlon(seq.ground_truth[:, :3, 3])
    expected = np.array([world_latlon(p) for p in d["T_W_L"][1:, :2, 3]])
    np.testing.assert_allclose(np.column_stack((lat, lon)), expected, atol=1e-9)


def test_kitti360_odometry_files_and_refusals(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    d = make_kitti360(tmp_path, oxts_shift_m=300.0)
    T_O = np.linalg.inv(d["T_W_L"][0]) @ d["T_W_L"]  # odometry starting at identity, one line per scan
    odo = tmp_path / "kiss_icp.txt"
    odo.write_text(kitti_lines(T_O))
    with caplog.at_level(logging.WARNING):
        seq = open_sequence(d["path"], options=SequenceOptions(odometry=str(odo)))
    np.testing.assert_allclose(seq.odometry, T_O[1:], atol=1e-9)
    assert any("OXTS" in r.getMessage() and "300 m" in r.getMessage() for r in caplog.records)
    tum = tmp_path / "odo.tum"
    tum.write_text(tum_lines(0.1 * np.arange(7), T_O))
    np.testing.assert_allclose(
        open_sequence(d["path"], options=SequenceOptions(odometry=str(tum))).odometry, T_O[1:], atol=1e-6
    )
    odo.write_text(kitti_lines(T_O[:3]))
    with pytest.raises(SequenceError, match=r"kiss_icp\.txt: 3 poses.*7 scans.*6 frames"):
        open_sequence(d["path"], options=SequenceOptions(odometry=str(odo)))
    with pytest.raises(SequenceError, match="ground-truth"):
        open_sequence(d["path"])
    (d["path"] / "labels" / "0000000002.label").unlink()
    seq = open_sequence(d["path"], options=SequenceOptions(odometry="ground-truth"))
    with pytest.raises(SequenceError, match=r"0000000002\.label.*SemanticKITTI-format"):
        seq.scan(1)
    (tmp_path / "calibration" / "calib_cam_to_velo.txt").write_text("1 2 3\n")
    with pytest.raises(InputFileError, match=r"calib_cam_to_velo\.txt: line 1: expected 12"):
        open_sequence(d["path"], options=SequenceOptions(odometry="ground-truth"))


@pytest.mark.parametrize("frame", ["1e303", "2.5", "-3"])
def test_kitti360_poses_refuse_a_frame_number_that_is_no_index(tmp_path: Path, frame: str) -> None:
    # 1e303 was found by `make fuzz`: the cast to int64 overflowed with a RuntimeWarning
    path = tmp_path / "poses.txt"
    path.write_text(f"{frame} 1 0 0 1.5 0 1 0 2.5 0 0 1 0.1\n7 1 0 0 2.5 0 1 0 3.5 0 0 1 0.1\n")
    with pytest.raises(InputFileError, match=r"poses\.txt: line 1: frame number .* is not a frame index"):
        read_kitti360_poses(path)


# ---------------------------------------------------------------------------------------------
# PCD and PLY folders
# ---------------------------------------------------------------------------------------------


def write_pcd(path: Path, scan, encoding: str, *, label_type=np.uint32) -> None:
    from pypcd4 import Encoding, PointCloud

    cols = [
        scan.points[:, 0],
        scan.points[:, 1],
        scan.points[:, 2],
        scan.points[:, 3],
        scan.labels.astype(label_type),
    ]
    types = (np.float32, np.float32, np.float32, np.float32, label_type)
    PointCloud.from_points(cols, ("x", "y", "z", "intensity", "label"), types).save(
        path, encoding=Encoding(encoding)
    )


def write_ply(path: Path, scan, *, text: bool) -> None:
    from plyfile import PlyData, PlyElement

    v = np.zeros(len(scan.points), dtype=[("x", "f4"), ("y", "f4"), ("z", "f4"), ("label", "u4")])
    v["x"], v["y"], v["z"] = scan.points[:, 0], scan.points[:, 1], scan.points[:, 2]
    v["label"] = scan.labels
    PlyData([PlyElement.describe(v, "vertex")], text=text).write(str(path))


@pytest.mark.parametrize("encoding", ["ascii", "binary", "binary_compressed"])
def test_pcd_folder(tmp_path: Path, encoding: str) -> None:
    sc, T = scans(N), drive_poses(N)
    for k, s in enumerate(sc):
        # Names are numbers: 2.pcd sorts before 10.pcd.
        write_pcd(tmp_path / f"{k * 4}.pcd", s, encoding)
    (tmp_path / "odometry.txt").write_text(kitti_lines(T))
    seq = open_sequence(tmp_path)
    assert detect_format(tmp_path) == "pcd" and len(seq) == N
    np.testing.assert_allclose(seq.odometry, T, atol=1e-9)
    np.testing.assert_allclose(seq.times, 0.1 * np.arange(N))
    for k in range(N):
        assert_same_scan(seq.scan(k), sc[k])
    assert seq.ground_truth is None and seq.georef is None


def test_ply_folder_with_timestamps_and_ground_truth(tmp_path: Path) -> None:
    sc, T = scans(N), drive_poses(N)
    stamps = 1_600_000_000 + 0.1 * np.arange(N)
    for k, s in enumerate(sc):
        write_ply(tmp_path / f"{round(stamps[k] * 1e9)}.ply", s, text=k % 2 == 0)
    (tmp_path / "odometry.txt").write_text(tum_lines(stamps, T))
    (tmp_path / "poses.txt").write_text(kitti_lines(T))
    seq = open_sequence(tmp_path)
    assert detect_format(tmp_path) == "ply"
    np.testing.assert_allclose(seq.times, 0.1 * np.arange(N), atol=1e-6)  # from the nanosecond names
    np.testing.assert_allclose(seq.odometry, T, atol=1e-6)
    np.testing.assert_allclose(seq.ground_truth, T, atol=1e-9)
    for k in range(N):
        assert_same_scan(seq.scan(k), sc[k])


def test_point_folders_refuse_bad_scans(tmp_path: Path) -> None:
    sc, T = scans(2), drive_poses(2)
    write_pcd(tmp_path / "0.pcd", sc[0], "binary")
    write_pcd(tmp_path / "1.pcd", sc[1], "binary", label_type=np.float32)
    (tmp_path / "odometry.txt").write_text(kitti_lines(T))
    seq = open_sequence(tmp_path)
    assert_same_scan(seq.scan(1), sc[1])  # integer-valued float labels are accepted
    wrong = open_sequence(tmp_path, options=SequenceOptions(label_field="semantic"))
    with pytest.raises(
        InputFileError, match=r"0\.pcd: no field 'semantic' \(fields: x, y, z, intensity, label\)"
    ):
        wrong.scan(0)
    (tmp_path / "1.pcd").write_bytes(b"VERSION 0.7\nFIELDS x y\n")
    with pytest.raises(InputFileError, match=r"1\.pcd: not a readable PCD file"):
        seq.scan(1)
    with pytest.raises(InterkeyError, match="--labels does not apply to pcd input"):
        open_sequence(tmp_path, options=SequenceOptions(labels=tmp_path))
    (tmp_path / "x.ply").write_text("ply\n")
    with pytest.raises(InputFileError, match=r"both \.pcd and \.ply"):
        detect_format(tmp_path)


# ---------------------------------------------------------------------------------------------
# ROS 2 bags
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
def test_ros2_bag(tmp_path: Path, storage: str) -> None:
    sc, T_O_L = scans(N), drive_poses(N)
    stamps = 1_700_000_000.25 + 0.1 * np.arange(N)
    # The odometry is of base_link; the Velodyne sits 1.2 m above it, turned by 2 degrees.
    T_base_velo = rigid(rotation(0.0, 0.0, math.radians(2.0)), (0.3, 0.0, 1.2))
    bag = write_bag(
        tmp_path / "drive", stamps, sc, T_O_L @ np.linalg.inv(T_base_velo),
        storage=storage, child_frame="base_link", T_base_velo=T_base_velo,
    )  # fmt: skip
    assert detect_format(bag) == "rosbag"
    seq = open_sequence(bag)
    assert len(seq) == N and seq.cloud_topic == "/points" and seq.odometry_topic == "/odom"
    np.testing.assert_allclose(seq.times, 0.1 * np.arange(N), atol=1e-6)
    np.testing.assert_allclose(seq.odometry, T_O_L, atol=1e-6)
    for k in (0, N - 1):
        got = seq.scan(k)
        assert_same_scan(got, sc[k])
        np.testing.assert_array_equal(got.points[:, 3], sc[k].points[:, 3])
    if storage == "mcap":  # a bare .mcap file opens too
        (mcap,) = bag.glob("*.mcap")
        assert len(open_sequence(mcap)) == N


def test_ros2_bag_refusals(tmp_path: Path) -> None:
    sc, T = scans(2), drive_poses(2)
    stamps = 100.0 + 0.1 * np.arange(2)
    bag = write_bag(tmp_path / "two", stamps, sc, T, extra_cloud_topic=True)
    with pytest.raises(InputFileError, match=r"name the cloud topic.*/points, /points_raw"):
        open_sequence(bag)
    assert len(open_sequence(bag, options=SequenceOptions(cloud_topic="/points_raw"))) == 2
    with pytest.raises(InputFileError, match="topic /odom is nav_msgs/msg/Odometry, not sensor_msgs"):
        open_sequence(bag, options=SequenceOptions(cloud_topic="/odom"))
    other = write_bag(tmp_path / "frames", stamps, sc, T, child_frame="base_link")
    with pytest.raises(SequenceError, match=r"'base_link' but the clouds are in 'velodyne'.*/tf_static"):
        open_sequence(other)
    with pytest.raises(InterkeyError, match="--odometry does not apply to rosbag"):
        open_sequence(other, options=SequenceOptions(odometry="ground-truth"))
    (tmp_path / "junk.mcap").write_bytes(b"not a bag")
    with pytest.raises(InputFileError, match=r"junk\.mcap: not a readable ROS bag"):
        open_sequence(tmp_path / "junk.mcap")


# ---------------------------------------------------------------------------------------------
# Detection and the odometry frame convention
# ---------------------------------------------------------------------------------------------


def test_detect_format_names_what_it_expected(tmp_path: Path) -> None:
    (tmp_path / "seq" / "velodyne").mkdir(parents=True)
    assert detect_format(tmp_path / "seq") == "kitti"
    (tmp_path / "empty").mkdir()
    with pytest.raises(
        InputFileError, match=r"empty: not a sequence folder: expected velodyne/ \(KITTI\).*metadata\.yaml"
    ):
        detect_format(tmp_path / "empty")
    with pytest.raises(InputFileError, match="sequence not found"):
        detect_format(tmp_path / "nowhere")


# KITTI's Tr of sequences 04-10 (T_cam0_velo).
TR = np.array(
    [
        [-1.857739385241e-03, -9.999659513510e-01, -8.039975204516e-03, -4.784029760483e-03],
        [-6.481465826011e-03, 8.051860151134e-03, -9.999466081774e-01, -7.337429464231e-02],
        [9.999773098287e-01, -1.805528627661e-03, -6.496203536139e-03, -3.339968064433e-01],
        [0.0, 0.0, 0.0, 1.0],
    ]
)


def kitti_folder(root: Path, odometry_text: str, n: int) -> Path:
    (root / "velodyne").mkdir(parents=True)
    (root / "times.txt").write_text("".join(f"{0.1 * k:.6e}\n" for k in range(n)))
    (root / "calib.txt").write_text("Tr: " + matrix_line(TR) + "\n")
    (root / "odometry.txt").write_text(odometry_text)
    return root


def test_odometry_in_the_other_frame_is_warned_about(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    T_L = drive_poses(30)
    T_L = np.linalg.inv(T_L[0]) @ T_L  # KISS-ICP style: LiDAR frame, starting at identity
    assert odometry_frame_problem(T_L) is None and forward_share(T_L) > 0.99
    lidar = kitti_folder(tmp_path / "lidar", kitti_lines(T_L), 30)
    with caplog.at_level(logging.WARNING):
        seq = KittiSequence(lidar)  # read as KITTI's camera convention, the default
    (warning,) = [r.getMessage() for r in caplog.records]
    assert "odometry.txt: read in the camera frame" in warning
    assert "it looks right in the lidar frame (--odometry-frame lidar)" in warning
    assert forward_share(seq.odometry) < 0.1
    caplog.clear()
    with caplog.at_level(logging.WARNING):
        seq = KittiSequence(lidar, odometry_frame="lidar")
    assert not caplog.records
    np.testing.assert_allclose(seq.odometry, T_L)
    # A camera-convention file read as LiDAR: the car would climb.
    camera = kitti_folder(tmp_path / "camera", kitti_lines(TR @ T_L @ np.linalg.inv(TR)), 30)
    with caplog.at_level(logging.WARNING):
        KittiSequence(camera, odometry_frame="lidar")
    assert any("it looks right in the camera frame" in r.getMessage() for r in caplog.records)


def test_pointcloud2_decoding_of_big_endian_padded_clouds() -> None:
    from types import SimpleNamespace

    from interkey.datasets.rosbag import pointcloud2_fields

    # Two rows of two points, fields out of offset order, big-endian, each row padded by 3 bytes.
    dtype = np.dtype([("label", ">u2"), ("pad", "u1", (2,)), ("x", ">f4"), ("y", ">f4"), ("z", ">f4")])
    pts = np.zeros(4, dtype=dtype)
    pts["x"], pts["y"], pts["z"], pts["label"] = [1, 2, 3, 4], [5, 6, 7, 8], [9, 10, 11, 12], [40, 50, 70, 44]
    rows = [np.concatenate([pts[2 * r : 2 * r + 2].view(np.uint8), np.zeros(3, np.uint8)]) for r in (0, 1)]
    fields = [SimpleNamespace(name=n, offset=o, datatype=t, count=1) for n, o, t in
              (("x", 4, 7), ("y", 8, 7), ("z", 12, 7), ("label", 0, 4))]  # fmt: skip
    msg = SimpleNamespace(fields=fields, height=2, width=2, point_step=16, row_step=35,
                          is_bigendian=True, data=np.concatenate(rows))  # fmt: skip
    got = pointcloud2_fields(msg)
    assert got["x"].tolist() == [1, 2, 3, 4] and got["z"].tolist() == [9, 10, 11, 12]
    assert got["label"].tolist() == [40, 50, 70, 44]
    msg.row_step = 20  # fewer bytes than the points need
    with pytest.raises(InputFileError, match="do not hold 2 x 2 points"):
        pointcloud2_fields(msg)
