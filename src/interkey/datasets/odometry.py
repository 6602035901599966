"""Odometry and ground-truth pose files of the readers that are not the KITTI layout.

One rule for every reader: a pose file is KITTI (12 columns, one line per frame, in
``odometry_frame``) or TUM (8 columns ``t x y z qx qy qz qw``, LiDAR frame, matched to the frame
times by the nearest stamp within half a frame period). Without a file the reader refuses to
guess, unless ``"ground-truth"`` asks for the ground truth as (perfect) odometry.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputFileError, SequenceError
from ..formats import kitti as kf
from ..formats import tum
from ..formats.text import read_numeric_rows
from .frames import odometry_frame_problem, odometry_in_lidar_frame

log = logging.getLogger(__name__)

GROUND_TRUTH = "ground-truth"
"""Value of ``odometry=`` that uses the ground truth poses as odometry."""

DEFAULT_PERIOD_S = 0.1
"""Frame period assumed for a single-frame sequence (KITTI's Velodyne spins at 10 Hz)."""

MAX_SPEED_MPS = 70.0
"""Fastest step between two frames that odometry may claim, metres per second (252 km/h): any
road vehicle stays under it, and a jump beyond it is a corrupt file, not a drive."""

MAX_YAW_RATE_RAD_S = float(np.pi)
"""Fastest turn between two frames, radians per second (180°/s; a car turning on the spot at
walking pace turns about 1 rad/s)."""


@dataclass(frozen=True)
class PoseFile:
    """A pose file read as written: ``T`` (M, 4, 4) float64 in the file's own frame convention;
    ``stamps`` (M,) float64 seconds for the TUM format, ``None`` for KITTI's (one line per frame)."""

    T: np.ndarray
    stamps: np.ndarray | None


def read_pose_file(path: Path) -> PoseFile:
    """A KITTI (12 columns, one line per frame) or TUM (8 columns ``t x y z qx qy qz qw``) pose
    file, told apart by the number of columns; ``#`` comments are allowed in both."""
    rows = read_numeric_rows(path, comments=True)
    if not rows:
        raise InputFileError(path, "empty pose file")
    ncols = len(rows[0][1])
    if ncols == 12:
        return PoseFile(kf.poses_from_rows(path, rows), None)
    if ncols == 8:
        stamps, T = tum.poses_from_rows(path, rows)
        return PoseFile(T, stamps)
    raise InputFileError(
        path,
        f"line {rows[0][0]}: {ncols} columns; expected 12 (KITTI 3x4 pose) or 8 (TUM t x y z qx qy qz qw)",
    )


Rows = Callable[[np.ndarray, Path], np.ndarray]
"""Maps the (M, 4, 4) poses of a 12-column file to the sequence's (N, 4, 4), or raises."""


def load_odometry(
    odometry: str | Path | None,
    *,
    default: Path,
    ground_truth: np.ndarray | None,
    times: np.ndarray,
    frame: str,
    tr: Callable[[], np.ndarray],
    owner: str | Path,
    rows: Rows | None = None,
    clock: Callable[[np.ndarray], np.ndarray] | None = None,
    ground_truth_file: str = "ground truth",
) -> tuple[np.ndarray, Path | None]:
    """The odometry ``T_O_Lk`` (N, 4, 4) of a sequence and the file it came from.

    Parameters
    ----------
    odometry
        A pose file, ``"ground-truth"``, or ``None`` for ``default`` (which must then exist).
    ground_truth
        (N, 4, 4) ``T_W_Lk`` of the sequence, or ``None``.
    times
        (N,) float64 seconds of the frames in the clock of the TUM stamps.
    frame, tr
        Convention of a 12-column file (``"lidar"`` or ``"camera"``) and ``Tr = T_cam0_velo``.
    owner
        The sequence's path, for messages.
    rows
        How a 12-column file's lines map to frames; default one line per frame.
    clock
        The frame times in the clock of a TUM file's stamps (given them); default ``times``.
    ground_truth_file
        What the sequence lacks when it has no ground truth, for the message.
    """
    if isinstance(odometry, str) and odometry == GROUND_TRUTH:
        if ground_truth is None:
            raise SequenceError(
                f"{owner}: --odometry ground-truth asked for, but the sequence has no {ground_truth_file}"
            )
        return ground_truth.copy(), None
    path = Path(odometry) if odometry is not None else default
    if not path.is_file():
        if odometry is None:
            raise SequenceError(
                f"{path}: no odometry file; pass --odometry PATH (KITTI or TUM format) or "
                "--odometry ground-truth to use the ground truth poses as odometry"
            )
        raise InputFileError(path, "odometry file not found")
    poses = read_pose_file(path)
    if poses.stamps is not None:
        frame_times = times if clock is None else clock(poses.stamps)
        T = match_by_time(poses.stamps, poses.T, frame_times, source=path)
        problem = odometry_frame_problem(T)
        if problem is not None:
            log.warning("%s: TUM odometry is read in the LiDAR frame, and %s", path, problem)
        check_steps(T, times, source=path)
        return T, path
    T = odometry_in_lidar_frame((rows or _one_per_frame(len(times)))(poses.T, path), frame, tr, source=path)
    check_steps(T, times, source=path)
    return T, path


def check_steps(
    T: np.ndarray,
    times: np.ndarray,
    *,
    source: str | Path,
    max_speed_mps: float = MAX_SPEED_MPS,
    max_yaw_rate: float = MAX_YAW_RATE_RAD_S,
) -> None:
    """Refuse odometry ``T`` (N, 4, 4), LiDAR axes, with a step between consecutive frames that
    no vehicle makes: faster than ``max_speed_mps`` (m/s) or turning faster than ``max_yaw_rate``
    (rad/s) over the frame times ``times`` (N,) s. A step with no time between its frames (equal
    or unordered stamps) is judged over the median frame period. Raises :class:`SequenceError`
    naming the file and the first such frame."""
    if len(T) < 2:
        return
    dt = np.diff(np.asarray(times, dtype=float))
    positive = dt[np.isfinite(dt) & (dt > 0)]
    period = float(np.median(positive)) if positive.size else DEFAULT_PERIOD_S
    dt = np.where(np.isfinite(dt) & (dt > 0), dt, period)
    step = np.linalg.norm(np.diff(T[:, :3, 3], axis=0), axis=1)
    # The yaw of each relative motion: its rotation's x axis in the previous frame's x-y plane.
    R_rel = np.einsum("nji,njk->nik", T[:-1, :3, :3], T[1:, :3, :3])
    turn = np.abs(np.arctan2(R_rel[:, 1, 0], R_rel[:, 0, 0]))
    bad = ~np.isfinite(step) | (step > max_speed_mps * dt) | (turn > max_yaw_rate * dt)
    if bad.any():
        k = int(np.argmax(bad))
        raise SequenceError(
            f"{source}: the odometry moves {step[k]:.4g} m and turns {np.degrees(turn[k]):.1f}° between "
            f"frames {k} and {k + 1} ({dt[k]:.3g} s), beyond any vehicle ({max_speed_mps:g} m/s, "
            f"{np.degrees(max_yaw_rate):.0f}°/s); is it the right file for this sequence?"
        )


def load_poses(path: Path, *, times: np.ndarray) -> np.ndarray:
    """Ground truth ``T_W_Lk`` (N, 4, 4) from a pose file in the LiDAR frame: KITTI (one line per
    frame) or TUM (matched to ``times``)."""
    poses = read_pose_file(path)
    if poses.stamps is not None:
        return match_by_time(poses.stamps, poses.T, times, source=path)
    return _one_per_frame(len(times))(poses.T, path)


def _one_per_frame(n: int) -> Rows:
    def rows(T: np.ndarray, path: Path) -> np.ndarray:
        if len(T) != n:
            raise SequenceError(
                f"{path}: {len(T)} poses but the sequence has {n} frames (missing or extra frames)"
            )
        return T

    return rows


def match_by_time(
    stamps: np.ndarray, T: np.ndarray, times: np.ndarray, *, source: str | Path = "odometry"
) -> np.ndarray:
    """Pick for each frame the pose of the nearest stamp.

    ``stamps`` (S,) float64 seconds and ``T`` (S, 4, 4) the stamped poses; ``times`` (N,) the frame
    times in the same clock. A frame whose nearest stamp is more than half a frame period away
    (the median spacing of ``times``) raises :class:`SequenceError`. Returns (N, 4, 4) float64."""
    times = np.asarray(times, dtype=float)
    order = np.argsort(stamps, kind="stable")
    stamps, T = np.asarray(stamps, dtype=float)[order], T[order]
    if len(times) == 0:
        return np.zeros((0, 4, 4))
    if len(stamps) == 0:
        raise SequenceError(f"{source}: no poses to match with the {len(times)} frames")
    period = float(np.median(np.diff(times))) if len(times) > 1 else DEFAULT_PERIOD_S
    tol = 0.5 * period
    if stamps[-1] < times[0] - tol or stamps[0] > times[-1] + tol:
        raise SequenceError(
            f"{source}: stamps {stamps[0]:.3f}..{stamps[-1]:.3f} s do not overlap the frame times "
            f"{times[0]:.3f}..{times[-1]:.3f} s of times.txt; write the stamps in the clock of times.txt"
        )
    if len(stamps) == 1:
        nearest = np.zeros(len(times), dtype=np.int64)
    else:
        right = np.clip(np.searchsorted(stamps, times), 1, len(stamps) - 1)
        left = right - 1
        nearest = np.where(np.abs(stamps[left] - times) <= np.abs(stamps[right] - times), left, right)
    gap = np.abs(stamps[nearest] - times)
    bad = np.flatnonzero(gap > tol + 1e-9)
    if bad.size:
        k = int(bad[0])
        raise SequenceError(
            f"{source}: no pose within {tol:.3f} s (half a frame period) of frame {k} at "
            f"t = {times[k]:.3f} s (nearest {gap[k]:.3f} s away; {bad.size} frames unmatched)"
        )
    return T[nearest].copy()
