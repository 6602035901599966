"""Vehicle pose georeferencing and tracking (Sec. III-D2, eq. 8).

An accepted match equates the observed intersection frame I with the map intersection frame Y, so

    T_G_Lk = T_G_Y · T_Lc_I⁻¹ · T_Lc_Lk                                  (eq. 8)

where ``T_G_Y`` is the map keypoint's pose in G, ``T_Lc_I`` the query keypoint's pose in the
middle keyframe's vehicle frame L_c, and ``T_Lc_Lk`` the odometry from L_c to the current frame.
Between matches the pose is carried by odometry from the latest accepted match; frames before the
first accepted match have no estimate.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .geo import SE2, planar


@dataclass(frozen=True)
class Fix:
    """One accepted match, turned into the vehicle pose at its window centre.

    * ``query`` -- index of the query that produced it.
    * ``centre`` -- frame index of L_c (the window's middle keyframe).
    * ``available`` -- first frame index at which the fix exists online (the window's last
      keyframe: the query can only be made once the whole window has been recorded).
    * ``T_G_Lc`` -- vehicle pose at the window centre in G (metres, radians).
    """

    query: int
    centre: int
    available: int
    T_G_Lc: SE2


def georeference(T_G_Y: SE2, T_Lc_I: SE2) -> SE2:
    """The vehicle pose at the window centre, ``T_G_Lc = T_G_Y · T_Lc_I⁻¹`` (first factors of eq. 8)."""
    return T_G_Y @ T_Lc_I.inverse()


def consistent_fixes(
    matches: Sequence[Fix],
    T_O_L: np.ndarray,
    *,
    min_agreeing: int,
    agree_m: float,
    agree_rad: float,
    memory: int,
) -> list[Fix]:
    """The accepted matches that become fixes: those that at least ``min_agreeing`` of the last
    ``memory`` accepted matches (itself included) agree with. This consistency check goes beyond
    the paper, where every accepted match is a fix (``min_agreeing = 1``).

    Every match i implies an alignment of the odometry frame O with G, ``T_G_O = T_G_Lc ·
    T_O_Lc⁻¹``. True matches imply nearly the same alignment (odometry drifts slowly), false ones
    a random one. Match j agrees with a newer match i when j's alignment places the vehicle at
    i's centre frame within ``agree_m`` metres and ``agree_rad`` of i's own estimate. Matches are
    taken in the order they become available, so the decision is causal.
    """
    T_O_L = np.asarray(T_O_L, dtype=float)
    ordered = sorted(matches, key=lambda f: (f.available, f.centre))
    out: list[Fix] = []
    for i, fi in enumerate(ordered):
        support = 1
        for fj in ordered[max(0, i - memory) : i]:
            rel = SE2.from_matrix(np.linalg.inv(T_O_L[fj.centre]) @ T_O_L[fi.centre])
            predicted = fj.T_G_Lc @ rel
            d_yaw = abs((predicted.yaw - fi.T_G_Lc.yaw + np.pi) % (2 * np.pi) - np.pi)
            if (
                np.hypot(predicted.x - fi.T_G_Lc.x, predicted.y - fi.T_G_Lc.y) <= agree_m
                and d_yaw <= agree_rad
            ):
                support += 1
        if support >= min_agreeing:
            out.append(fi)
    return out


def track(fixes: Sequence[Fix], T_O_L: np.ndarray, *, causal: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Global pose of every frame from the accepted fixes and the odometry (eq. 8).

    Parameters
    ----------
    fixes
        Accepted matches, in any order.
    T_O_L
        (N, 4, 4) float64 odometry poses ``T_O_Lk`` of all frames.
    causal
        When true a fix is used from its ``available`` frame on (what an online system can do);
        when false already from its ``centre`` frame.

    Returns
    -------
    poses
        (N, 3) float64 x, y (metres, frame G) and yaw (radians) per frame; NaN where no estimate.
    source
        (N,) int64 index into ``fixes`` (as given) of the fix that produced each frame's pose;
        -1 where no estimate.
    """
    T_O_L = np.asarray(T_O_L, dtype=float)
    n = len(T_O_L)
    poses = np.full((n, 3), np.nan)
    source = np.full(n, -1, dtype=np.int64)
    start = [f.available if causal else f.centre for f in fixes]
    order = sorted(range(len(fixes)), key=lambda i: (start[i], fixes[i].centre))
    for rank, i in enumerate(order):
        first = max(start[i], 0)
        last = start[order[rank + 1]] if rank + 1 < len(order) else n
        if first >= min(last, n):
            continue
        frames = np.arange(first, min(last, n))
        poses[frames] = _carry(fixes[i].T_G_Lc, T_O_L[fixes[i].centre], T_O_L[frames])
        source[frames] = i
    return poses, source


def _carry(T_G_Lc: SE2, T_O_Lc: np.ndarray, T_O_Lk: np.ndarray) -> np.ndarray:
    """(F, 3) x, y, yaw in G of frames whose odometry poses are (F, 4, 4), from the fix at L_c."""
    T_Lc_Lk = planar(np.linalg.inv(T_O_Lc) @ T_O_Lk)
    xy = T_G_Lc.apply(T_Lc_Lk[:, :2])
    yaw = np.mod(T_G_Lc.yaw + T_Lc_Lk[:, 2] + np.pi, 2.0 * np.pi) - np.pi
    return np.column_stack((xy, yaw))
