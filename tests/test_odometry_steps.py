"""Odometry steps that no vehicle makes are refused, naming the file and the frame
(``datasets.odometry.check_steps``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from interkey.datasets.odometry import check_steps, load_odometry
from interkey.errors import SequenceError


def drive(
    n: int, speed: float = 10.0, yaw_rate: float = 0.2, dt: float = 0.1
) -> tuple[np.ndarray, np.ndarray]:
    """(n, 4, 4) poses of a car at ``speed`` m/s turning at ``yaw_rate`` rad/s, and its times."""
    t = np.arange(n) * dt
    yaw = yaw_rate * t
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, 0, 0], T[:, 0, 1], T[:, 1, 0], T[:, 1, 1] = np.cos(yaw), -np.sin(yaw), np.sin(yaw), np.cos(yaw)
    T[:, 0, 3] = np.cumsum(np.r_[0.0, speed * dt * np.cos(yaw[:-1])])
    T[:, 1, 3] = np.cumsum(np.r_[0.0, speed * dt * np.sin(yaw[:-1])])
    return T, t


def test_a_drive_passes() -> None:
    T, t = drive(50, speed=30.0, yaw_rate=1.0)
    check_steps(T, t, source="odo.txt")  # 108 km/h, 57°/s: a vehicle can


@pytest.mark.parametrize(
    ("what", "frame", "match"),
    [
        ("jump", 17, "moves 1e\\+12 m .* between frames 17 and 18"),
        ("turn", 30, "moves 1 m and turns 91.1° between frames 30 and 31"),
    ],
)
def test_an_impossible_step_is_refused_with_its_frame(what: str, frame: int, match: str) -> None:
    T, t = drive(50)
    if what == "jump":
        T[frame + 1 :, 0, 3] += 1e12
    else:
        R = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # 90° more in one frame (+1.1°)
        T[frame + 1 :, :3, :3] = T[frame + 1 :, :3, :3] @ R
    with pytest.raises(SequenceError, match=f"odo.txt: the odometry {match}"):
        check_steps(T, t, source="odo.txt")


def test_equal_stamps_are_judged_over_the_frame_period() -> None:
    T, t = drive(20)
    t[5] = t[4]  # a repeated stamp: 1 m in "0 s" is judged over 0.1 s
    check_steps(T, t, source="odo.txt")


def test_a_tum_file_with_a_jump_is_refused_by_the_reader(tmp_path: Path) -> None:
    T, t = drive(20)
    T[10:, 1, 3] += 5000.0
    quat = np.zeros((20, 4))
    quat[:, 2], quat[:, 3] = np.sin(0.1 * t), np.cos(0.1 * t)  # yaw 0.2 t: the drive's own turn
    rows = np.column_stack([t, T[:, :3, 3], quat])
    path = tmp_path / "odometry.tum"
    np.savetxt(path, rows, fmt="%.9f")
    with pytest.raises(SequenceError, match=r"odometry\.tum: the odometry moves 5000 m .* frames 9 and 10"):
        load_odometry(
            path,
            default=path,
            ground_truth=None,
            times=t,
            frame="lidar",
            tr=lambda: np.eye(4),
            owner=tmp_path,
        )
