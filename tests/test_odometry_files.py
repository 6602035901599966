"""Odometry files of another rate, count or clock than the scans (``interkey.odometry.files``):
interpolated by time where they can be matched, refused with one line naming the file where they
cannot (``interkey localize``'s refusal: ``test_odometry_kiss.py``, which has a database)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from interkey.datasets.kitti import KittiSequence
from interkey.datasets.odometry import check_steps, match_by_time  # the old home still works
from interkey.errors import SequenceError
from interkey.formats import tum
from interkey.odometry.files import is_frame_index, match_stamped, poses_at_times


def constant_velocity(t: np.ndarray, *, v=(8.0, 1.0, 0.2), yaw_rate: float = 0.0) -> np.ndarray:
    """(N, 4, 4): position ``v * t`` (m/s), yaw ``yaw_rate * t`` (rad/s) at times ``t`` (s)."""
    T = np.tile(np.eye(4), (len(t), 1, 1))
    T[:, :3, 3] = np.outer(t, v)
    T[:, :3, :3] = Rotation.from_euler("z", yaw_rate * np.asarray(t, dtype=float)[:, None]).as_matrix()
    return T


def test_a_constant_velocity_drive_sampled_at_other_stamps_is_recovered_exactly() -> None:
    stamps = np.arange(0.0, 3.0, 0.033)  # a 30 Hz odometry
    times = 0.01 + np.arange(25) * 0.1  # 10 Hz scans, offset by 10 ms
    got = poses_at_times(stamps, constant_velocity(stamps), times, source="odo.txt")
    np.testing.assert_allclose(got, constant_velocity(times), atol=1e-12)


def test_a_yaw_ramp_is_slerped() -> None:
    stamps = np.array([0.0, 1.0, 2.0])
    T = constant_velocity(stamps, v=(0.0, 0.0, 0.0), yaw_rate=0.6)  # 0.6 rad/s: 34° per stamp
    times = np.array([0.25, 0.5, 1.75])
    got = poses_at_times(stamps, T, times, source="odo.txt", tolerance_s=0.0)
    yaw = Rotation.from_matrix(got[:, :3, :3]).as_euler("xyz")[:, 2]
    np.testing.assert_allclose(yaw, 0.6 * times, atol=1e-12)


def test_frames_a_little_outside_the_stamps_take_the_end_pose() -> None:
    stamps = np.arange(10) * 0.1
    times = stamps + 0.04  # the last frame 40 ms after the last stamp: within half a period
    got = poses_at_times(stamps, constant_velocity(stamps), times, source="odo.txt")
    np.testing.assert_allclose(got[-1], constant_velocity(stamps[-1:])[0])
    np.testing.assert_allclose(got[:-1], constant_velocity(times[:-1]), atol=1e-12)


def test_frame_index_stamps_give_one_pose_per_frame_when_the_counts_agree() -> None:
    T = constant_velocity(np.arange(5) * 0.1)
    assert is_frame_index(np.arange(5.0)) and not is_frame_index(np.array([0.0]))
    np.testing.assert_array_equal(match_stamped(np.arange(5.0), T, 100.0 + np.arange(5) * 0.1, source="o"), T)


@pytest.mark.parametrize(
    ("stamps", "times", "match"),
    [
        (
            np.arange(5.0),
            np.arange(7) * 0.1,
            "its stamps are frame indices 0..4 but the sequence has 7 frames",
        ),
        (
            np.array([0.0, 0.2, 0.1, 0.3]),
            np.arange(4) * 0.1,
            r"stamps must increase, but pose 3 \(t = 0.100000 s\)",
        ),
        (np.array([0.0, 0.1, 0.1, 0.3]), np.arange(4) * 0.1, "stamps must increase"),
        (
            np.arange(10) * 0.1 + 50.0,
            np.arange(10) * 0.1,
            r"stamps 50.000..50.900 s do not overlap the frame times",
        ),
        (np.arange(5) * 0.1, np.arange(10) * 0.1, r"frame 5 at t = 0.500 s lies 0.100 s outside the stamps"),
        (
            np.array([0.0, 0.1, 2.0, 2.1]),
            np.arange(22) * 0.1,
            r"frame 2 at t = 0.200 s falls in a gap of 1.900 s",
        ),
    ],
)
def test_files_that_cannot_be_matched_are_refused_naming_the_file(
    stamps: np.ndarray, times: np.ndarray, match: str
) -> None:
    T = constant_velocity(np.asarray(stamps, dtype=float))
    with pytest.raises(SequenceError, match=f"^odo.txt: {match}"):
        match_stamped(stamps, T, times, source="odo.txt")


def test_the_old_names_still_work() -> None:
    stamps = np.array([0.2, 0.0, 0.1])  # a bag's messages may come out of order
    T = constant_velocity(np.sort(stamps))[np.argsort(np.argsort(stamps))]
    np.testing.assert_allclose(
        match_by_time(stamps, T, np.array([0.05]))[0], constant_velocity(np.array([0.05]))[0]
    )
    check_steps(constant_velocity(np.arange(5) * 0.1), np.arange(5) * 0.1, source="o")


def _kitti_folder(root: Path, n: int = 6) -> Path:
    """A KITTI folder of ``n`` frames (10 Hz, times.txt from 100 s) with ground truth and no scans."""
    seq = root / "seq"
    (seq / "velodyne").mkdir(parents=True)
    (seq / "times.txt").write_text("".join(f"{100 + 0.1 * k:.6e}\n" for k in range(n)))
    (seq / "calib.txt").write_text("Tr: 1 0 0 0 0 1 0 0 0 0 1 0\n")
    return seq


def test_the_kitti_reader_interpolates_a_tum_file_of_another_rate(tmp_path: Path) -> None:
    seq = _kitti_folder(tmp_path)
    stamps = 99.95 + np.arange(14) * 0.05  # 20 Hz, starting before the first scan
    tum.write_tum(tmp_path / "odo.txt", stamps, constant_velocity(stamps))
    s = KittiSequence(seq, odometry=tmp_path / "odo.txt")
    np.testing.assert_allclose(s.odometry, constant_velocity(100 + np.arange(6) * 0.1), atol=1e-5)
