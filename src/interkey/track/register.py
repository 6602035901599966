"""Registration between intersections: the window's LiDAR imprints aligned with the OSM map around
the tracked pose (beyond the paper, ``register.enabled``).

Between two matched intersections the paper carries the pose by odometry alone, so it drifts, and
a fix inherits the whole offset of its junction. Here every keyframe window's road centreline
and building pixels (the imprints the detector made anyway, frame L_c) are aligned with the map's
road centrelines and building outlines near the tracked pose by point-to-line ICP
(Gauss-Newton on the perpendicular distances, robust weights, correspondences gated by
distance). On a straight street only the across-street direction is constrained by the roads:
the information matrix of the fit says which directions are (:attr:`Registration.information`),
and the tracker updates the pose along those only (:mod:`interkey.track.filter`), odometry
carrying the rest.

Frames: the map geometry is in G; scan points are in L_c (metres); a correction is an SE(2) that
acts in G on the left, ``T_G_Lc(new) = correction @ T_G_Lc(predicted)``, parametrised about the
vehicle position (a rotation about it, then a translation).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numba
import numpy as np

from ..config import RegisterConfig, RoadsConfig
from ..geo import SE2, pixel_centres_to_metric
from ..lidar.imprint import pixels
from ..osm.graph import drivable_graph
from ..types import MapData
from .filter import correction_about
from .nearest import CellIndex, normal_equations, residuals


@dataclass(frozen=True)
class LineSamples:
    """Points sampled along line segments, with the unit normal of their segment.

    * ``xy`` (P, 2) float64 metres, frame G; ``normal`` (P, 2) float64 unit vectors; ``index``
      the cells of ``xy`` (:class:`~interkey.track.nearest.CellIndex`: the nearest sample within a
      gate)."""

    xy: np.ndarray
    normal: np.ndarray
    index: CellIndex

    @staticmethod
    def from_segments(a: np.ndarray, b: np.ndarray, step_m: float) -> LineSamples:
        """Samples every ``step_m`` (at most) along each segment ``a[i] -> b[i]`` ((S, 2) each),
        both ends included; zero-length segments give none."""
        a = np.asarray(a, dtype=float).reshape(-1, 2)
        b = np.asarray(b, dtype=float).reshape(-1, 2)
        d = b - a
        length = np.hypot(d[:, 0], d[:, 1])
        keep = length > 1e-6
        a, d, length = a[keep], d[keep], length[keep]
        n = np.maximum(1, np.ceil(length / step_m).astype(np.int64)) + 1
        seg = np.repeat(np.arange(len(a)), n)
        start = np.cumsum(n) - n
        t = (np.arange(int(n.sum())) - np.repeat(start, n)) / np.repeat(n - 1, n)
        xy = a[seg] + d[seg] * t[:, None]
        unit = d / length[:, None]
        normal = np.column_stack((-unit[:, 1], unit[:, 0]))[seg]
        if len(xy) == 0:
            xy = np.zeros((0, 2))
            normal = np.zeros((0, 2))
        return LineSamples(xy, normal, CellIndex.build(xy))

    def __len__(self) -> int:
        return len(self.xy)


@dataclass(frozen=True)
class MapGeometry:
    """The map as the tracking sees it: road centrelines of every road of ``register.roads`` and
    building outlines (exterior and inner rings), sampled; ``junctions`` (K, 2) metres in G, the
    nodes of that road graph with three or more edges (:mod:`.verify`)."""

    roads: LineSamples
    buildings: LineSamples
    junctions: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 2)))

    @staticmethod
    def build(data: MapData, cfg: RegisterConfig) -> MapGeometry:
        graph = drivable_graph(data.roads, RoadsConfig(preset=cfg.roads), source=data.source)
        e = graph.edges
        roads = LineSamples.from_segments(graph.xy[e[:, 0]], graph.xy[e[:, 1]], cfg.map_step_m)
        starts, ends = [], []
        for b in data.buildings:
            polys = b.polygon.geoms if hasattr(b.polygon, "geoms") else [b.polygon]
            for p in polys:
                for ring in (p.exterior, *p.interiors):
                    v = np.asarray(ring.coords, dtype=float)[:, :2]
                    starts.append(v[:-1])
                    ends.append(v[1:])
        if starts:
            buildings = LineSamples.from_segments(
                np.concatenate(starts), np.concatenate(ends), cfg.map_step_m
            )
        else:
            buildings = LineSamples.from_segments(np.zeros((0, 2)), np.zeros((0, 2)), cfg.map_step_m)
        junctions = graph.xy[np.flatnonzero(graph.degree() >= 3)].reshape(-1, 2)
        return MapGeometry(roads, buildings, junctions)


@dataclass(frozen=True)
class ScanPoints:
    """What one window contributes to a registration, frame L_c, metres: ``road`` (R, 2) points of
    the road centreline and ``building`` (B, 2) of the building imprint, thinned to one per cell
    of ``register.scan_cell_m``."""

    road: np.ndarray
    building: np.ndarray

    @staticmethod
    def from_imprints(
        skeleton: np.ndarray, building: np.ndarray, resolution: float, cfg: RegisterConfig
    ) -> ScanPoints:
        """The points of an (M, M) bool centreline and building imprint (frame L_c)."""
        return ScanPoints(
            _thinned(skeleton, resolution, cfg.scan_cell_m, cfg.scan_radius_m),
            _thinned(building, resolution, cfg.scan_cell_m, cfg.scan_radius_m),
        )


def _thinned(mask: np.ndarray, resolution: float, cell_m: float, radius_m: float) -> np.ndarray:
    """(n, 2) metres: the first set pixel's centre of every ``cell_m`` cell, within ``radius_m``."""
    rows, cols = pixels(mask)
    if len(rows) == 0:
        return np.zeros((0, 2))
    xy = pixel_centres_to_metric(rows, cols, mask.shape[0], resolution)
    xy = xy[np.hypot(xy[:, 0], xy[:, 1]) <= radius_m]
    if len(xy) == 0:
        return xy
    cells = np.floor(xy / cell_m).astype(np.int64)
    _, first = np.unique(cells[:, 0] * 1_000_003 + cells[:, 1], return_index=True)
    return xy[np.sort(first)]


@dataclass(frozen=True)
class Registration:
    """The outcome of one alignment.

    * ``correction`` -- SE(2) in G applied on the left of the predicted pose (module docstring);
      identity when the alignment failed.
    * ``delta`` -- (3,) the same as (dx, dy, dyaw) about the vehicle position (metres, radians).
    * ``information`` -- (3, 3) the fit's information matrix in those coordinates, per unit
      variance of a point's residual: ``sum w J^T J`` over the inlier points (the robust weights
      ``w``); its small eigenvalues are the directions the map does not constrain.
    * ``inliers`` -- points within ``register.inlier_m`` of the map after the fit;
      ``points`` the points used; ``rms_m`` their residual RMS.
    * ``ok`` -- enough points and inliers (``reason`` says which test failed otherwise).
    """

    correction: SE2
    delta: np.ndarray
    information: np.ndarray
    inliers: int
    points: int
    rms_m: float
    ok: bool
    reason: str | None = None

    @property
    def inlier_share(self) -> float:
        return self.inliers / self.points if self.points else 0.0


TOO_FEW_POINTS = "too few points"
"""The :attr:`Registration.reason` of a window with too few points to test the map at all (every
other failure says the points do not fit the map there)."""


def register(scan: ScanPoints, geometry: MapGeometry, T_G_Lc: SE2, cfg: RegisterConfig) -> Registration:
    """Align ``scan`` (frame L_c) with ``geometry`` (frame G) starting from ``T_G_Lc``.

    Point-to-line Gauss-Newton: every scan point is paired with its nearest map sample of its
    class (road with road, building with building) within ``register.max_distance_m``, the
    residual is the distance along that sample's normal, weighted by a Cauchy kernel of scale
    ``register.robust_m`` (building points by ``register.building_weight``); the gate shrinks to
    ``register.inlier_m`` over the iterations."""
    centre = np.array([T_G_Lc.x, T_G_Lc.y])
    classes = [
        (T_G_Lc.apply(scan.road) if len(scan.road) else np.zeros((0, 2)), geometry.roads, 1.0),
        (
            T_G_Lc.apply(scan.building) if len(scan.building) else np.zeros((0, 2)),
            geometry.buildings,
            cfg.building_weight,
        ),
    ]
    n_points = sum(len(p) for p, _, _ in classes)
    fail = Registration(SE2.identity(), np.zeros(3), np.zeros((3, 3)), 0, n_points, math.nan, False)
    if n_points < cfg.min_points:
        return dataclasses.replace(fail, reason=TOO_FEW_POINTS)
    gates = np.geomspace(cfg.max_distance_m, cfg.inlier_m, cfg.iterations)
    (road, roads, _), (building, buildings, building_weight) = classes
    # The whole loop is compiled: its steps are a few hundred points each, and numpy's fixed
    # cost per call (the pairing, the sums, the 3 x 3 solve) was most of a registration.
    delta, info, converged = _gauss_newton(
        road,
        roads.normal,
        roads.index.arrays,
        building,
        buildings.normal,
        buildings.index.arrays,
        float(building_weight),
        float(centre[0]),
        float(centre[1]),
        gates,
        float(cfg.robust_m),
        float(cfg.damping),
    )
    if not converged:
        return dataclasses.replace(fail, reason="no correspondences")
    inliers, rms = _residuals(classes, delta, centre, cfg.inlier_m)
    ok = inliers >= cfg.min_points and inliers >= cfg.min_inlier_share * n_points
    shift = float(np.hypot(delta[0], delta[1]))
    reason = None if ok else "too few inliers"
    if ok and shift > cfg.max_correction_m:
        ok, reason = False, "correction too large"
    return Registration(
        correction=correction_about(delta, centre) if ok else SE2.identity(),
        delta=delta if ok else np.zeros(3),
        information=info,
        inliers=inliers,
        points=n_points,
        rms_m=rms,
        ok=ok,
        reason=reason,
    )


@numba.njit(cache=True)
def _gauss_newton(
    road: np.ndarray,
    road_normal: np.ndarray,
    road_index: tuple,
    building: np.ndarray,
    building_normal: np.ndarray,
    building_index: tuple,
    building_weight: float,
    cx: float,
    cy: float,
    gates: np.ndarray,
    robust: float,
    damping: float,
) -> tuple[np.ndarray, np.ndarray, bool]:  # pragma: no cover - compiled
    """The Gauss-Newton steps of :func:`register`, one per gate of ``gates`` (metres): the road
    points (n, 2) and building points (m, 2) (frame G, before the correction) paired with the
    map samples of their class (normals and :attr:`CellIndex.arrays`), the normal equations
    summed (:func:`~interkey.track.nearest.normal_equations`) and solved with Levenberg damping
    about the centre (cx, cy). Returns the correction (dx, dy, dyaw), the last step's ``H``
    (3, 3), and False where a step had no usable pairs (``H`` not finite or of zero trace)."""
    delta = np.zeros(3)
    info = np.zeros((3, 3))
    for gate in gates:
        motion = (math.cos(delta[2]), math.sin(delta[2]), delta[0], delta[1], cx, cy)
        H = np.zeros((3, 3))
        g = np.zeros(3)
        _add_pairs(H, g, road, road_normal, road_index, motion, gate, robust, 1.0)
        _add_pairs(H, g, building, building_normal, building_index, motion, gate, robust, building_weight)
        trace = H[0, 0] + H[1, 1] + H[2, 2]
        if not np.isfinite(H).all() or trace <= 0:
            return delta, info, False
        # Levenberg damping keeps an unconstrained direction (a straight street) where it is.
        step = -np.linalg.solve(H + damping * trace / 3.0 * np.eye(3), g)
        delta = delta + step
        info = H
    return delta, info, True


@numba.njit(cache=True)
def _add_pairs(
    H: np.ndarray,
    g: np.ndarray,
    pts: np.ndarray,
    normal: np.ndarray,
    index: tuple,
    motion: tuple,
    gate: float,
    robust: float,
    weight: float,
) -> None:  # pragma: no cover - compiled
    """Add one class's normal equations within ``gate`` to ``H`` (3, 3) and ``g`` (3,) in place
    (nothing where the class has no points or no map samples)."""
    if pts.shape[0] and index[0].shape[0]:
        H_c, g_c, _ = normal_equations(pts, motion, normal, gate * gate, robust, weight, index)
        H += H_c
        g += g_c


def _motion(delta: np.ndarray, centre: np.ndarray) -> tuple[float, float, float, float, float, float]:
    """``delta`` (dx, dy, dyaw) about ``centre`` (2,) as the kernels of :mod:`.nearest` take it:
    (cos, sin, dx, dy, centre x, centre y)."""
    return (
        math.cos(delta[2]),
        math.sin(delta[2]),
        float(delta[0]),
        float(delta[1]),
        float(centre[0]),
        float(centre[1]),
    )


def _residuals(
    classes: list[tuple[np.ndarray, LineSamples, float]], delta: np.ndarray, centre: np.ndarray, gate: float
) -> tuple[int, float]:
    """Inlier count and RMS of the point-to-line residuals within ``gate`` after ``delta``."""
    n, ss = 0, 0.0
    for pts0, lines, _ in classes:
        if len(pts0) and len(lines):
            k, s = residuals(
                pts0,
                _motion(delta, centre),
                lines.normal,
                gate * gate,
                lines.index.arrays,
            )
            n, ss = n + k, ss + s
    return n, math.sqrt(ss / n) if n else math.nan
