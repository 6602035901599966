"""The pose between and across intersections: the fixes of matched intersections and the
registrations of every window fused over the drive (beyond the paper, ``register.enabled``).

The paper sets the alignment ``A = T_G_O`` at each fix and carries the pose by odometry until the
next (:func:`interkey.pose.track`). Here ``A`` is a Kalman state (:mod:`.filter`): the first
fix starts it, every later window's registration (:mod:`.register`) corrects it along the
directions its fit constrains, and a later fix is fused when it agrees with the track (squared
Mahalanobis distance at most ``register.gate_chi2``) and restarts the track when it does not, as
the paper would. With ``register.restart_after_m`` > 0 a disagreeing fix is held back while the
map confirms the track (a registration applied within ``register.confirmed_m`` of travel), until
another fix at least that far apart (another intersection) agrees with it. A track whose
windows stop fitting the map (``register.lost_after`` registrations in a row that find too few
inliers, no correspondences or too large a correction) is dropped: a wrong fix puts the track
where the scans do not match the map, and no estimate is worth more to a user than a wrong one.
Everything is causal: a window's registration and fix act from the frame at which the window is complete
(``causal``), and only on the frames after it.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..config import RegisterConfig
from ..geo import SE2, planar
from ..pose import Fix
from .filter import AlignmentState, Drift, delta_between
from .register import TOO_FEW_POINTS, MapGeometry, ScanPoints, register

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class WindowScan:
    """What one keyframe window gives the registration: its middle keyframe ``centre`` (frame
    index of L_c), the first frame ``available`` at which the window is complete, and its
    ``points`` (frame L_c)."""

    centre: int
    available: int
    points: ScanPoints


@dataclass(frozen=True)
class Tracking:
    """The registration's inputs for one sequence: the map ``geometry`` (frame G), the windows'
    ``scans`` and the settings."""

    geometry: MapGeometry
    scans: tuple[WindowScan, ...]
    cfg: RegisterConfig


@dataclass(frozen=True)
class TrackStats:
    """Counts of one tracked drive: registrations ``applied``, ``refused`` (too few points to
    test), ``misfit`` (the points do not fit the map near the track: too few inliers, no
    correspondences, too large a correction), ``gated`` (disagreeing with the track); fixes
    ``fused`` into the track, ``restarts`` and ``held`` (disagreeing with a track the map
    confirms); tracks ``lost`` (dropped after ``register.lost_after`` misfits in a row)."""

    applied: int = 0
    refused: int = 0
    misfit: int = 0
    gated: int = 0
    fused: int = 0
    restarts: int = 0
    held: int = 0
    lost: int = 0


def odometry_distance(T_O_L: np.ndarray) -> np.ndarray:
    """(N,) metres: the odometry path length from frame 0 to each frame of (N, 4, 4) poses."""
    xy = np.asarray(T_O_L, dtype=float)[:, :2, 3]
    step = np.hypot(*np.diff(xy, axis=0).T) if len(xy) > 1 else np.zeros(0)
    return np.concatenate(([0.0], np.cumsum(step)))


def _fix_sigma(cfg: RegisterConfig) -> np.ndarray:
    return np.array([cfg.fix_sigma_m, cfg.fix_sigma_m, math.radians(cfg.fix_sigma_deg)])


def _drift(cfg: RegisterConfig) -> Drift:
    return Drift(position=cfg.drift_per_m, heading=math.radians(cfg.drift_deg_per_100m) ** 2 / 100.0)


def track_registered(
    fixes: Sequence[Fix], T_O_L: np.ndarray, tracking: Tracking, *, causal: bool = True
) -> tuple[np.ndarray, np.ndarray, TrackStats]:
    """Global pose of every frame from the fixes, the registrations and the odometry.

    ``fixes`` as for :func:`interkey.pose.track` (any order), ``T_O_L`` (N, 4, 4) the
    odometry. Returns (N, 3) x, y (metres, G), yaw (radians) per frame (NaN before the first fix),
    (N,) the index into ``fixes`` of the fix the track last started from or fused (-1: none) and
    the drive's counts."""
    T_O_L = np.asarray(T_O_L, dtype=float)
    n = len(T_O_L)
    cfg = tracking.cfg
    travelled = odometry_distance(T_O_L)
    drift = _drift(cfg)
    fix_cov = np.diag(_fix_sigma(cfg) ** 2)
    # Events in the order they can happen online; at the same frame a fix before its window's
    # registration, which then refines it.
    events: list[tuple[int, int, int, int]] = []
    for i, f in enumerate(fixes):
        events.append((f.available if causal else f.centre, f.centre, 0, i))
    for i, w in enumerate(tracking.scans):
        events.append((w.available if causal else w.centre, w.centre, 1, i))
    events.sort()
    poses = np.full((n, 3), np.nan)
    source = np.full(n, -1, dtype=np.int64)
    state: AlignmentState | None = None
    last_fix = -1
    last_registered = -math.inf  # odometry distance of the latest registration applied
    held: list[tuple[SE2, float]] = []  # disagreeing fixes held back: alignment, distance
    misfits = 0  # registrations in a row that found the map not where the track puts it
    stats = dict(applied=0, refused=0, misfit=0, gated=0, fused=0, restarts=0, held=0, lost=0)
    for e, (start, centre, kind, i) in enumerate(events):
        if kind == 0:
            fix = fixes[i]
            s = float(travelled[centre])
            A_fix = fix.T_G_Lc @ SE2.from_matrix(T_O_L[centre]).inverse()
            if state is not None:
                state = state.moved(T_O_L[centre], s, drift)
                z = delta_between(state.pose(T_O_L[centre]), fix.T_G_Lc)
                if state.mahalanobis2(z, fix_cov) <= cfg.gate_chi2:
                    state, _ = state.update(z, np.linalg.inv(fix_cov))
                    stats["fused"] += 1
                    last_fix = i
                elif (
                    cfg.restart_after_m > 0
                    and s - last_registered <= cfg.confirmed_m
                    and not _confirmed(A_fix, T_O_L[centre], s, held, fix_cov, cfg)
                ):
                    # The map confirms the track: one disagreeing fix does not overturn it.
                    held.append((A_fix, s))
                    stats["held"] += 1
                else:
                    state = None
            if state is None:
                state = AlignmentState.start(A_fix, T_O_L[centre], s, _fix_sigma(cfg))
                stats["restarts"] += 1
                last_fix = i
                held = []
                misfits = 0
        elif state is not None:
            state, outcome = _registered(state, tracking.scans[i], T_O_L, travelled, tracking)
            stats[outcome] += 1
            if outcome == "applied":
                last_registered = float(travelled[centre])
                misfits = 0
            elif outcome == "misfit":
                misfits += 1
        if state is not None and 0 < cfg.lost_after <= misfits:
            state, misfits, held, last_fix = None, 0, [], -1
            stats["lost"] += 1
        if state is None:
            continue
        first = max(start, 0)
        last = events[e + 1][0] if e + 1 < len(events) else n
        if first >= min(last, n):
            continue
        frames = np.arange(first, min(last, n))
        poses[frames] = _carried(state.A, T_O_L[frames])
        source[frames] = last_fix
    stats["restarts"] -= 1 if stats["restarts"] else 0  # the first start is not a restart
    return poses, source, TrackStats(**stats)


def _confirmed(
    A_fix: SE2,
    T_O_Lc: np.ndarray,
    s: float,
    held: list[tuple[SE2, float]],
    fix_cov: np.ndarray,
    cfg: RegisterConfig,
) -> bool:
    """Whether a fix held back at least ``register.restart_after_m`` of travel before (another
    intersection, not the same one seen again) implies the same alignment as ``A_fix`` (the
    vehicle at ``T_O_Lc`` within ``fix_cov``'s gate)."""
    here = A_fix @ SE2.from_matrix(T_O_Lc)
    info = np.linalg.inv(2.0 * fix_cov)
    for A_held, s_held in held:
        if s - s_held < cfg.restart_after_m:
            continue
        z = delta_between(here, A_held @ SE2.from_matrix(T_O_Lc))
        if float(z @ info @ z) <= cfg.gate_chi2:
            return True
    return False


def _registered(
    state: AlignmentState,
    scan: WindowScan,
    T_O_L: np.ndarray,
    travelled: np.ndarray,
    tracking: Tracking,
) -> tuple[AlignmentState, str]:
    """The state after one window's registration and what became of it: ``applied``,
    ``refused`` (too few points to test), ``misfit`` (the fit's other tests failed: the map is not
    where the track puts the window) or ``gated`` (a fit that disagrees with the track). The
    state is unchanged but for its reference point unless ``applied``: odometry carries the pose."""
    cfg = tracking.cfg
    state = state.moved(T_O_L[scan.centre], travelled[scan.centre], _drift(cfg))
    reg = register(scan.points, tracking.geometry, state.pose(T_O_L[scan.centre]), cfg)
    if not reg.ok:
        return state, "refused" if reg.reason == TOO_FEW_POINTS else "misfit"
    information = reg.information / cfg.point_sigma_m**2
    # The fit says nothing along its unconstrained directions: a tiny information there keeps
    # the gate's covariance finite without letting those directions pass the test.
    covariance = np.linalg.inv(information + 1e-9 * np.eye(3))
    if state.mahalanobis2(reg.delta, covariance) > cfg.gate_chi2:
        return state, "gated"
    return state.update(reg.delta, information)[0], "applied"


def _carried(A: SE2, T_O_Lk: np.ndarray) -> np.ndarray:
    """(F, 3) x, y, yaw in G of frames whose odometry poses are (F, 4, 4), under ``A = T_G_O``."""
    p = planar(T_O_Lk)
    xy = A.apply(p[:, :2])
    yaw = np.mod(A.yaw + p[:, 2] + np.pi, 2.0 * np.pi) - np.pi
    return np.column_stack((xy, yaw))
