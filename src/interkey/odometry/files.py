"""Odometry files matched to a sequence's frames: read, matched by time, checked for steps no
vehicle makes.

A pose file is KITTI (12 columns, one line per frame) or TUM (8 columns ``t x y z qx qy qz qw``).
A KITTI file has no stamps, so it must have one line per frame. A TUM file is matched to the
frames by time (:func:`poses_at_times`), which accepts a file of another rate or count than the
scans (KISS-ICP's, a LiDAR-inertial odometry at 100 Hz, one with a frame dropped): each frame's
pose is interpolated between the two stamps around its time, linearly in position and by slerp in
rotation (SE(3) split into R^3 x SO(3), exact for a constant velocity and a constant turn rate
about a fixed axis). A frame a little outside the stamps (at most ``tolerance_s``, by default half
a frame period) takes the nearest end pose; farther out, or in a gap wider than ``max_gap_s``
between two stamps, it cannot be matched and the file is refused. A TUM file whose stamps are
frame indices (0, 1, 2, ... as some tools write) is read as one pose per frame when its count is
the sequence's, and refused otherwise, since indices carry no time.

Every refusal is a :class:`~interkey.errors.SequenceError` whose one-line message names the file.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputFileError, SequenceError
from ..formats import kitti as kf
from ..formats import tum
from ..formats.text import read_numeric_rows

log = logging.getLogger(__name__)

DEFAULT_PERIOD_S = 0.1
"""Frame period assumed for a single-frame sequence (KITTI's Velodyne spins at 10 Hz)."""

MAX_SPEED_MPS = 70.0
"""Fastest step between two frames that odometry may claim, metres per second (252 km/h): any
road vehicle stays under it, and a jump beyond it is a corrupt file, not a drive."""

MAX_YAW_RATE_RAD_S = float(np.pi)
"""Fastest turn between two frames, radians per second (180°/s; a car turning on the spot at
walking pace turns about 1 rad/s)."""

MAX_GAP_S = 1.0
"""Widest gap between two stamps that a frame's pose is interpolated across, seconds: a car
keeps its speed and turn rate well enough over a second (a few centimetres off at city
speeds); over longer gaps a straight line is a guess."""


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


def frame_period(times: np.ndarray) -> float:
    """The median spacing of the frame times ``times`` (N,) seconds; :data:`DEFAULT_PERIOD_S`
    for fewer than two frames or no positive spacing."""
    dt = np.diff(np.asarray(times, dtype=float))
    positive = dt[np.isfinite(dt) & (dt > 0)]
    return float(np.median(positive)) if positive.size else DEFAULT_PERIOD_S


def is_frame_index(stamps: np.ndarray) -> bool:
    """Whether ``stamps`` (M,) are the frame indices 0, 1, ..., M-1 rather than times (at least
    two of them: a single stamp 0 is as much a time as an index)."""
    s = np.asarray(stamps, dtype=float)
    return len(s) >= 2 and bool(np.array_equal(s, np.arange(len(s), dtype=float)))


def match_stamped(
    stamps: np.ndarray,
    T: np.ndarray,
    times: np.ndarray,
    *,
    source: str | Path,
    tolerance_s: float | None = None,
    max_gap_s: float = MAX_GAP_S,
) -> np.ndarray:
    """The poses of a TUM file at the frames of a sequence: one per frame for frame-index stamps
    (:func:`is_frame_index`) of the sequence's count, else :func:`poses_at_times`.

    ``stamps`` (M,) float64 s and ``T`` (M, 4, 4) as read; ``times`` (N,) float64 s, the frame
    times in the clock the stamps are written in. Returns (N, 4, 4) float64."""
    times = np.asarray(times, dtype=float)
    if is_frame_index(stamps) and not np.allclose(times, np.arange(len(times))):
        if len(stamps) != len(times):
            raise SequenceError(
                f"{source}: its stamps are frame indices 0..{len(stamps) - 1} but the sequence has "
                f"{len(times)} frames; write one pose per frame, or stamps in the clock of the frame times"
            )
        log.info("%s: stamps are frame indices; one pose per frame", source)
        return np.asarray(T, dtype=float).copy()
    return poses_at_times(stamps, T, times, source=source, tolerance_s=tolerance_s, max_gap_s=max_gap_s)


def poses_at_times(
    stamps: np.ndarray,
    T: np.ndarray,
    times: np.ndarray,
    *,
    source: str | Path = "odometry",
    tolerance_s: float | None = None,
    max_gap_s: float = MAX_GAP_S,
) -> np.ndarray:
    """Stamped poses interpolated at the frame times (the module docstring gives the rule).

    Parameters
    ----------
    stamps
        (M,) float64 seconds, strictly increasing (else refused, naming the first that is not).
    T
        (M, 4, 4) float64 poses at ``stamps``.
    times
        (N,) float64 seconds, the frame times in the stamps' clock.
    source
        The file, for messages.
    tolerance_s
        How far outside the stamps a frame may lie and take the end pose; default half the
        median frame period.
    max_gap_s
        Widest gap between the two stamps around a frame.

    Returns
    -------
    (N, 4, 4) float64 poses, in the frame of ``T``.
    """
    times = np.asarray(times, dtype=float)
    stamps = np.asarray(stamps, dtype=float)
    T = np.asarray(T, dtype=float)
    if len(times) == 0:
        return np.zeros((0, 4, 4))
    if len(stamps) == 0:
        raise SequenceError(f"{source}: no poses to match with the {len(times)} frames")
    steps = np.diff(stamps)
    bad = np.flatnonzero(~(steps > 0))
    if bad.size:
        k = int(bad[0]) + 1
        raise SequenceError(
            f"{source}: stamps must increase, but pose {k + 1} (t = {stamps[k]:.6f} s) does not come "
            f"after pose {k} (t = {stamps[k - 1]:.6f} s)"
        )
    tol = 0.5 * frame_period(times) if tolerance_s is None else float(tolerance_s)
    if stamps[-1] < times[0] - tol or stamps[0] > times[-1] + tol:
        raise SequenceError(
            f"{source}: stamps {stamps[0]:.3f}..{stamps[-1]:.3f} s do not overlap the frame times "
            f"{times[0]:.3f}..{times[-1]:.3f} s; write the stamps in the clock of the frame times"
        )
    outside = np.maximum(stamps[0] - times, times - stamps[-1])
    far = np.flatnonzero(outside > tol + 1e-9)
    if far.size:
        k = int(far[0])
        raise SequenceError(
            f"{source}: frame {k} at t = {times[k]:.3f} s lies {outside[k]:.3f} s outside the stamps "
            f"{stamps[0]:.3f}..{stamps[-1]:.3f} s, beyond the {tol:.3f} s one may extrapolate "
            f"({far.size} frames unmatched)"
        )
    t = np.clip(times, stamps[0], stamps[-1])
    if len(stamps) == 1:
        return np.repeat(T[:1], len(times), axis=0)
    right = np.clip(np.searchsorted(stamps, t, side="right"), 1, len(stamps) - 1)
    gap = stamps[right] - stamps[right - 1]
    exact = np.isclose(t, stamps[right - 1], rtol=0.0, atol=1e-9) | np.isclose(
        t, stamps[right], rtol=0.0, atol=1e-9
    )
    wide = np.flatnonzero((gap > max_gap_s) & ~exact)
    if wide.size:
        k = int(wide[0])
        raise SequenceError(
            f"{source}: frame {k} at t = {times[k]:.3f} s falls in a gap of {gap[k]:.3f} s between "
            f"two poses, wider than the {max_gap_s:g} s one may interpolate across"
        )
    return interpolate_se3(stamps, T, t)


def interpolate_se3(stamps: np.ndarray, T: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Poses ``T`` (M, 4, 4) at increasing ``stamps`` (M,) s, M >= 2, evaluated at ``t`` (N,) s
    inside ``[stamps[0], stamps[-1]]``: position linear in time, rotation by slerp (the shortest
    arc between the two stamps' rotations). Returns (N, 4, 4) float64."""
    from scipy.spatial.transform import Rotation, Slerp  # here: the CLI starts without scipy

    R = Rotation.from_matrix(T[:, :3, :3])
    out = np.tile(np.eye(4), (len(t), 1, 1))
    out[:, :3, :3] = Slerp(stamps, R)(t).as_matrix()
    for axis in range(3):
        out[:, axis, 3] = np.interp(t, stamps, T[:, axis, 3])
    return out


def check_steps(
    T: np.ndarray,
    times: np.ndarray,
    *,
    source: str | Path,
    max_speed_mps: float = MAX_SPEED_MPS,
    max_yaw_rate: float = MAX_YAW_RATE_RAD_S,
) -> None:
    """Refuse odometry ``T`` (N, 4, 4), LiDAR axes, with a step between consecutive frames that
    no vehicle makes (:func:`implausible_steps`). Raises :class:`SequenceError` naming the file
    and the first such frame."""
    bad, step, turn, dt = implausible_steps(T, times, max_speed_mps=max_speed_mps, max_yaw_rate=max_yaw_rate)
    if bad.any():
        k = int(np.argmax(bad))
        raise SequenceError(
            f"{source}: the odometry moves {step[k]:.4g} m and turns {np.degrees(turn[k]):.1f}° between "
            f"frames {k} and {k + 1} ({dt[k]:.3g} s), beyond any vehicle ({max_speed_mps:g} m/s, "
            f"{np.degrees(max_yaw_rate):.0f}°/s); is it the right file for this sequence?"
        )


def implausible_steps(
    T: np.ndarray,
    times: np.ndarray,
    *,
    max_speed_mps: float = MAX_SPEED_MPS,
    max_yaw_rate: float = MAX_YAW_RATE_RAD_S,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The steps of odometry ``T`` (N, 4, 4), LiDAR axes, that no vehicle makes: faster than
    ``max_speed_mps`` (m/s), turning faster than ``max_yaw_rate`` (rad/s), or not finite, over the
    frame times ``times`` (N,) s. A step with no time between its frames (equal or unordered
    stamps) is judged over the median frame period.

    Returns four (N-1,) arrays, entry k for the step from frame k to k+1: ``bad`` (bool), the
    step's length (m), its yaw (rad, absolute) and its duration (s)."""
    T = np.asarray(T, dtype=float)
    if len(T) < 2:
        empty = np.zeros(0)
        return empty.astype(bool), empty, empty, empty
    dt = np.diff(np.asarray(times, dtype=float))
    dt = np.where(np.isfinite(dt) & (dt > 0), dt, frame_period(times))
    step = np.linalg.norm(np.diff(T[:, :3, 3], axis=0), axis=1)
    # The yaw of each relative motion: its rotation's x axis in the previous frame's x-y plane.
    R_rel = np.einsum("nji,njk->nik", T[:-1, :3, :3], T[1:, :3, :3])
    turn = np.abs(np.arctan2(R_rel[:, 1, 0], R_rel[:, 0, 0]))
    bad = ~np.isfinite(step) | ~np.isfinite(turn) | (step > max_speed_mps * dt) | (turn > max_yaw_rate * dt)
    return bad, step, turn, dt


def match_by_time(
    stamps: np.ndarray, T: np.ndarray, times: np.ndarray, *, source: str | Path = "odometry"
) -> np.ndarray:
    """Stamped poses at the frame times for a source whose stamps may arrive out of order (the
    messages of a bag topic): sorted by stamp, the first of equal stamps kept, then
    :func:`poses_at_times` with its defaults. Returns (N, 4, 4) float64."""
    stamps = np.asarray(stamps, dtype=float)
    order = np.argsort(stamps, kind="stable")
    keep = np.concatenate(([True], np.diff(stamps[order]) > 0)) if len(order) else order.astype(bool)
    order = order[keep]
    return poses_at_times(stamps[order], np.asarray(T)[order], times, source=source)
