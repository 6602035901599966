"""Odometry and ground-truth pose files of the readers that are not the KITTI layout.

One rule for every reader: a pose file is KITTI (12 columns, one line per frame, in
``odometry_frame``) or TUM (8 columns ``t x y z qx qy qz qw``, LiDAR frame, interpolated at the
frame times, :mod:`interkey.odometry.files`). Without a file the reader refuses to guess, unless
``"ground-truth"`` asks for the ground truth as (perfect) odometry, or :data:`FROM_SCANS` says
that the odometry will be computed from the scans (:mod:`interkey.odometry.kiss`).

The file reading, the matching by time and the step check live in
:mod:`interkey.odometry.files`; their names are importable from here as before.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from pathlib import Path

import numpy as np

from ..errors import InputFileError, SequenceError
from ..odometry.files import (
    DEFAULT_PERIOD_S,
    MAX_SPEED_MPS,
    MAX_YAW_RATE_RAD_S,
    PoseFile,
    check_steps,
    match_by_time,
    match_stamped,
    read_pose_file,
)
from .frames import odometry_frame_problem, odometry_in_lidar_frame

__all__ = [
    "DEFAULT_PERIOD_S",
    "FROM_SCANS",
    "GROUND_TRUTH",
    "MAX_SPEED_MPS",
    "MAX_YAW_RATE_RAD_S",
    "PoseFile",
    "check_steps",
    "load_odometry",
    "load_poses",
    "match_by_time",
    "read_pose_file",
]

log = logging.getLogger(__name__)

GROUND_TRUTH = "ground-truth"
"""Value of ``odometry=`` that uses the ground truth poses as odometry."""

FROM_SCANS = "from-scans"
"""Value of ``odometry=`` that opens a sequence without odometry, to compute it from its scans
(``interkey odometry``, ``--odometry kiss-icp``): the odometry is NaN until then, and nothing may
use it."""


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
        A pose file, ``"ground-truth"``, :data:`FROM_SCANS` (NaN poses, to be computed from the
        scans), or ``None`` for ``default`` (which must then exist).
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
    if isinstance(odometry, str) and odometry == FROM_SCANS:
        return np.full((len(times), 4, 4), np.nan), None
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
                f"{path}: no odometry file; pass --odometry PATH (KITTI or TUM format), "
                "--odometry kiss-icp to compute it from the scans, or --odometry ground-truth to "
                "use the ground truth poses as odometry"
            )
        raise InputFileError(path, "odometry file not found")
    poses = read_pose_file(path)
    if poses.stamps is not None:
        frame_times = times if clock is None else clock(poses.stamps)
        T = match_stamped(poses.stamps, poses.T, frame_times, source=path)
        problem = odometry_frame_problem(T)
        if problem is not None:
            log.warning("%s: TUM odometry is read in the LiDAR frame, and %s", path, problem)
        check_steps(T, times, source=path)
        return T, path
    T = odometry_in_lidar_frame((rows or _one_per_frame(len(times)))(poses.T, path), frame, tr, source=path)
    check_steps(T, times, source=path)
    return T, path


def load_poses(path: Path, *, times: np.ndarray) -> np.ndarray:
    """Ground truth ``T_W_Lk`` (N, 4, 4) from a pose file in the LiDAR frame: KITTI (one line per
    frame) or TUM (matched to ``times``)."""
    poses = read_pose_file(path)
    if poses.stamps is not None:
        return match_stamped(poses.stamps, poses.T, times, source=path)
    return _one_per_frame(len(times))(poses.T, path)


def _one_per_frame(n: int) -> Rows:
    def rows(T: np.ndarray, path: Path) -> np.ndarray:
        if len(T) != n:
            raise SequenceError(
                f"{path}: {len(T)} poses but the sequence has {n} frames (missing or extra frames); "
                "a TUM file (t x y z qx qy qz qw) is matched by time instead"
            )
        return T

    return rows
