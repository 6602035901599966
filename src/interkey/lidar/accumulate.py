"""Accumulation of the semantic road and building points of a keyframe window (Sec. III-B).

Each keyframe's scan is masked by the semantic labels, range-limited, cleaned and thinned to at
most one point per cell in its own frame L_k (:func:`keyframe_points`); the window's keyframes
are then moved into the middle keyframe's frame L_c by the odometry and flattened to the ground
plane (:func:`accumulate`). Consecutive windows share K - 1 of their K keyframes, so the per-
keyframe work is cached (:class:`KeyframeCache`) and each scan is read and masked once.

Choices where the paper is silent:

* Range is the horizontal distance from the scan's sensor (``cfg.lidar.max_range_m``).
* Building points lower than ``cfg.lidar.building_min_height_m`` above the scan's ground plane
  are dropped: such points are almost always mislabelled ground (segmentation error), and they
  would scatter over the road in the top view, where the ray casting of the building imprint
  (Sec. III-C1) would take them for the nearest wall. Real walls keep all their points above
  that height. The ground plane is a robust least-squares plane through the scan's road points
  (so a sloped street is handled); a scan with too few road points keeps all its building points.
  Road points are not height-filtered: the morphological opening of the surface removes the
  thin traces that mislabelled wall points leave.
* The thinning cell is half the imprint resolution, not the resolution itself: a grid of one
  point per pixel-sized cell, rotated into another keyframe's frame, leaves about a quarter of
  the covered pixels empty, which would punch holes into thin walls; at half the resolution the
  loss is below 1 %.
* With ``cfg.lidar.veto_labels`` each keyframe also keeps its points of those labels (ground seen
  as parking, sidewalk, ...), thinned like the road, which veto the closed road surface where they
  outnumber the road points (:func:`interkey.lidar.imprint.ground_veto`).
* The transform uses the full 3-D odometry pose ``T_Lc_Lk = T_O_Lc^-1 . T_O_Lk``, then drops z.
* The vehicle's own footprint is road (``cfg.lidar.fill_footprint``, beyond the paper). A
  spinning LiDAR sees no ground within a few metres of itself (the lowest beam of an HDL-64E at
  1.73 m meets the road 3.7 m away), and a vehicle standing on a junction has that blind ring
  right over the junction's centre: the road surface falls apart into pieces and no skeleton
  joins them. So each keyframe records its *free space* (:func:`free_space`): per degree of
  azimuth, the range of its first ground return, kept where that return is road (the ground
  between the vehicle and a road return is road too), 0 where it is a kerb, a sidewalk, a car.
  :func:`accumulate` turns these into polygons in L_c and adds the path driven within the window
  (every frame between the first and the last keyframe, by odometry); the imprint draws both
  into the road raster (:func:`interkey.lidar.imprint.footprint_mask`).
"""

from __future__ import annotations

import logging
from collections import OrderedDict
from dataclasses import dataclass, field
from functools import lru_cache

import numba
import numpy as np
from llvmlite import ir
from numba import types
from numba.extending import intrinsic

from ..config import Config
from ..types import Scan, ScanSequence
from .keyframes import Window

log = logging.getLogger(__name__)

CACHE_CELL_FRACTION = 0.5
"""Thinning cell of a keyframe's points, as a fraction of the imprint resolution."""

_PLANE_MIN_POINTS = 50
_PLANE_SAMPLE = 2000
_GRID_MAX_CELLS = 1 << 24
_PLANE_BANDS_M = (1.0, 0.5, 0.25, 0.25)
_PLANE_MAX_SLOPE = 0.3

FREE_SPACE_BINS = 360
"""Azimuth bins of a keyframe's free space (one degree each)."""

_NO_RETURN_LABELS = (0, 1)
"""SemanticKITTI 'unlabeled' and 'outlier': the vehicle's own body and noise near the sensor, which
neither bound the free space nor tell what the ground is."""


@dataclass(frozen=True)
class KeyframePoints:
    """The masked points of one keyframe in its own frame L_k (metres, x forward, y left, z up).

    * ``road`` -- (R, 3) float32, ``building`` -- (B, 3) float32, at most one point per thinning
      cell (see :data:`CACHE_CELL_FRACTION`).
    * ``free_range`` -- (:data:`FREE_SPACE_BINS`,) float32 metres: the keyframe's free road space
      per azimuth bin (:func:`free_space`); empty when ``cfg.lidar.fill_footprint`` is off.
    * ``ground`` -- (G, 3) float32: the points of ``cfg.lidar.veto_labels`` (ground seen as
      another class than road), thinned like the road; empty when that list is.
    """

    road: np.ndarray
    building: np.ndarray
    free_range: np.ndarray = field(default_factory=lambda: np.zeros(0, np.float32))
    ground: np.ndarray = field(default_factory=lambda: np.zeros((0, 3), np.float32))
    finite: int = 0
    non_finite: int = 0


@dataclass(frozen=True)
class Cloud:
    """The accumulated road and building points of one window, flattened to the ground plane.

    * ``road`` -- (P, 2) float32, metres, frame L_c (x forward, y left).
    * ``building`` -- (Q, 2) float32, metres, frame L_c.
    * ``centre`` -- frame index c of L_c.
    * ``keyframe_xy`` -- (K, 2) float64 positions of the window's keyframes in L_c (for plots).
    * ``building_source`` -- (Q,) int16 position in the window of the keyframe each building
      point came from (for the persistence filter of the building imprint); ``None``: unknown.
    * ``free_space`` -- (K', B, 2) float32 metres, frame L_c: per keyframe, the polygon of its free
      road space (:func:`free_space`; a vertex per azimuth bin); ``None``: no footprint fill.
    * ``path_xy`` -- (P, 2) float64 metres, frame L_c: the vehicle's position at every frame from
      the window's first to its last keyframe (odometry); ``None``: no footprint fill.
    * ``ground`` -- (G, 2) float32, metres, frame L_c: the points of ``cfg.lidar.veto_labels``,
      which veto the closed road surface where they outnumber the road points; ``None``: no veto.
    """

    road: np.ndarray
    building: np.ndarray
    centre: int
    keyframe_xy: np.ndarray
    building_source: np.ndarray | None = None
    free_space: np.ndarray | None = None
    path_xy: np.ndarray | None = None
    ground: np.ndarray | None = None


def _label_mask(semantic: np.ndarray, labels: tuple[int, ...]) -> np.ndarray:
    return _label_lut(tuple(int(v) & 0xFFFF for v in labels))[semantic]


@lru_cache(maxsize=32)
def _label_lut(labels: tuple[int, ...]) -> np.ndarray:
    """(65536,) bool, True at ``labels`` (read-only: shared by every scan of a run)."""
    lut = np.zeros(1 << 16, dtype=bool)
    lut[list(labels)] = True
    lut.flags.writeable = False
    return lut


def ground_plane(points: np.ndarray) -> np.ndarray | None:
    """A robust ground plane ``z = a x + b y + c`` through (N, 3) ground points (metres).

    Starts from the level plane at the median height and alternates least squares with keeping
    the points within a band around the current plane that narrows from 1 m to 0.25 m, so that
    cars, kerbs and mislabelled wall points do not tilt it. Uses up to a few thousand evenly
    taken points. Returns (3,) float64 ``(a, b, c)``, or ``None`` when there are too few points
    or the plane is steeper than 30 % (not a street)."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(pts) < _PLANE_MIN_POINTS:
        return None
    pts = pts[:: max(1, len(pts) // _PLANE_SAMPLE)]
    A = np.column_stack((pts[:, 0], pts[:, 1], np.ones(len(pts))))
    coef = np.array([0.0, 0.0, float(np.median(pts[:, 2]))])
    for band in _PLANE_BANDS_M:
        keep = np.abs(A @ coef - pts[:, 2]) < band
        if keep.sum() < _PLANE_MIN_POINTS:
            return None
        coef = np.linalg.lstsq(A[keep], pts[keep, 2], rcond=None)[0]
    if abs(coef[0]) > _PLANE_MAX_SLOPE or abs(coef[1]) > _PLANE_MAX_SLOPE:
        return None
    return coef


def thin_to_cells(points: np.ndarray, cell: float) -> np.ndarray:
    """Keep one of the (N, 3) points in every ``cell`` x ``cell`` square of the x-y plane;
    returns (n, 3) float32, in the input order."""
    if len(points) == 0:
        return np.zeros((0, 3), dtype=np.float32)
    # The cell of a point is floor(coordinate / cell) in the points' own precision (numpy's
    # promotion of an array by a Python float), computed in one compiled pass.
    key = np.empty(len(points), dtype=np.int64)
    n_cells = _cell_keys(points, points.dtype.type(cell), key)
    if n_cells <= _GRID_MAX_CELLS:
        # Every point's index scattered into its cell: whichever write lands last is the cell's
        # representative, and exactly one point per cell reads its own index back. No sorting.
        keep = _last_of_cells(key, n_cells)
        return np.ascontiguousarray(points[keep], dtype=np.float32)
    _, first = np.unique(key, return_index=True)
    first.sort()
    return np.ascontiguousarray(points[first], dtype=np.float32)


@numba.njit(cache=True)
def _cell_keys(points: np.ndarray, cell: float, key: np.ndarray) -> int:  # pragma: no cover - compiled
    """``key[i] = ix * span_y + iy`` of the (N, >= 2) points, ``ix = floor(x / cell)`` and
    ``iy`` likewise, each less its minimum, ``span_y`` the span of ``iy``; returns the number of
    cells of that grid, ``(max ix + 1) * span_y``. ``cell`` has the points' dtype, so that the
    division is the one numpy does."""
    n = points.shape[0]
    ix = np.empty(n, np.int64)
    iy = np.empty(n, np.int64)
    for i in range(n):
        ix[i] = np.int64(np.floor(points[i, 0] / cell))
        iy[i] = np.int64(np.floor(points[i, 1] / cell))
    x0, y0 = ix.min(), iy.min()
    span_x, span_y = ix.max() - x0 + 1, iy.max() - y0 + 1
    for i in range(n):
        key[i] = (ix[i] - x0) * span_y + (iy[i] - y0)
    return span_x * span_y


@numba.njit(cache=True)
def _last_of_cells(key: np.ndarray, n_cells: int) -> np.ndarray:  # pragma: no cover - compiled
    """(N,) bool: the last point of each cell (key in [0, n_cells))."""
    owner = np.empty(n_cells, np.int32)  # the grid is large and written sparsely: half its bytes
    for i in range(key.shape[0]):
        owner[key[i]] = i
    keep = np.empty(key.shape[0], np.bool_)
    for i in range(key.shape[0]):
        keep[i] = owner[key[i]] == i
    return keep


def free_space(xyz: np.ndarray, semantic: np.ndarray, is_road: np.ndarray, max_range_m: float) -> np.ndarray:
    """The free road space around a scan's sensor, per azimuth bin.

    ``xyz`` (N, 3) metres in the scan's frame L_k (sensor at the origin), ``semantic`` (N,) raw
    label ids, ``is_road`` (N,) bool. Only returns below the sensor (z < 0: ground, kerbs, car
    bodies, the foot of walls; not crowns) whose label is not unlabeled/outlier
    (:data:`_NO_RETURN_LABELS`) count. Bin b covers azimuths [-pi + b d, -pi + (b + 1) d),
    d = 2 pi / :data:`FREE_SPACE_BINS`; its value is the horizontal range of the bin's nearest
    such return when that return is road and lies within ``max_range_m``, else 0 (the vehicle
    knows nothing beyond its own footprint in that direction). Returns (B,) float32 metres."""
    r2 = xyz[:, 0] ** 2 + xyz[:, 1] ** 2
    keep = (r2 <= max_range_m**2) & (xyz[:, 2] < 0.0) & ~_label_mask(semantic, _NO_RETURN_LABELS)
    # Column by column: gathering rows of a strided (N, 3) view is several times slower.
    return _free_space_of(xyz[keep, 0], xyz[keep, 1], r2[keep], is_road[keep])


def _free_space_of(x: np.ndarray, y: np.ndarray, r2: np.ndarray, road: np.ndarray) -> np.ndarray:
    """:func:`free_space` of the returns that count, given as (n,) columns: ``x``, ``y`` metres,
    ``r2`` their squared horizontal ranges, ``road`` whether each is road."""
    out = np.zeros(FREE_SPACE_BINS, np.float32)
    if len(r2) == 0:
        return out
    r = np.sqrt(r2)
    b = np.floor((np.arctan2(y, x) + np.pi) * (FREE_SPACE_BINS / (2 * np.pi)))
    b = np.clip(b.astype(np.int64), 0, FREE_SPACE_BINS - 1)
    # Each bin's nearest return, in one compiled pass. Where a bin's nearest range is held by
    # returns of both kinds (road and not), which one counts is the sort's choice below.
    if _nearest_per_bin(b, r, road, np.full(FREE_SPACE_BINS, np.inf, r.dtype), out):
        return out
    out[:] = 0.0
    # In order of range, the first return of each bin is its nearest: the smallest position of
    # the bin in that order (a scatter-minimum, not a second sort).
    order = np.argsort(r)
    first = np.full(FREE_SPACE_BINS, len(order), np.int64)
    np.minimum.at(first, b[order], np.arange(len(order)))
    bins = np.flatnonzero(first < len(order))
    nearest = order[first[bins]]
    out[bins] = np.where(road[nearest], r[nearest], 0.0)
    return out


@numba.njit(cache=True)
def _nearest_per_bin(
    b: np.ndarray, r: np.ndarray, road: np.ndarray, best: np.ndarray, out: np.ndarray
) -> bool:  # pragma: no cover - compiled
    """``out[bin]``: the range ``r`` of the bin's nearest return where that return is road, else
    0 (bins ``b`` (N,) in [0, len(out)); ``best`` (len(out),) of ``r``'s dtype, all inf, the
    scratch of the nearest ranges). Returns False, leaving ``out`` unspecified, where a
    bin's nearest range is shared by a road and a non-road return: which of them an unstable
    sort puts first is the sort's business, and the caller asks it."""
    nb = out.shape[0]
    kind = np.zeros(nb, np.int8)  # bit 0: a road return at the nearest range, bit 1: another
    for i in range(b.shape[0]):
        k = b[i]
        if r[i] < best[k]:
            best[k] = r[i]
            kind[k] = 1 if road[i] else 2
        elif r[i] == best[k]:
            kind[k] |= 1 if road[i] else 2
    for k in range(nb):
        if kind[k] == 3:
            return False
        out[k] = best[k] if kind[k] == 1 else 0.0
    return True


def free_space_polygon(free_range: np.ndarray) -> np.ndarray:
    """(B,) free ranges of :func:`free_space` -> (B, 2) float64 polygon vertices (metres, the
    scan's frame): one per bin, at the bin's central azimuth."""
    cos, sin = _bin_directions(len(free_range))
    return np.column_stack((free_range * cos, free_range * sin))


@lru_cache(maxsize=4)
def _bin_directions(n: int) -> tuple[np.ndarray, np.ndarray]:
    """(n,) float64 cosines and sines of the central azimuths of ``n`` bins (read-only: shared)."""
    a = -np.pi + (np.arange(n) + 0.5) * (2 * np.pi / n)
    cos, sin = np.cos(a), np.sin(a)
    cos.flags.writeable = sin.flags.writeable = False
    return cos, sin


def keyframe_points(scan: Scan, cfg: Config) -> KeyframePoints:
    """Road and building points of one scan, in its own frame L_k (see the module docstring for
    the masking, range limit, building height filter, thinning and free space). Points with a
    non-finite coordinate are dropped and counted (``non_finite``; ``finite`` counts the others)."""
    points = scan.points
    lc = cfg.lidar
    lut = _class_lut(
        tuple(lc.road_labels), tuple(lc.building_labels), tuple(lc.veto_labels), _NO_RETURN_LABELS
    )
    # One compiled pass classifies every point (finite, range, label): numpy's masks, label look-
    # ups and index lists over the ~120 000 points took 2 ms a keyframe.
    road_i, building_i, ground_i, free_i, free_road, free_r2, n_finite = _classify(
        points,
        scan.labels,
        lut,
        # In the points' precision, as numpy compares an array with a Python float.
        points.dtype.type(lc.max_range_m**2),
        points.dtype.type(lc.free_space_max_m**2 if lc.fill_footprint else -1.0),
    )
    free = np.zeros(0, np.float32)
    if lc.fill_footprint:
        free = _free_space_of(points[free_i, 0], points[free_i, 1], free_r2, free_road)
    # Whole rows of the contiguous point array, then the x, y, z columns: gathering rows of the
    # strided (N, 3) view directly is six times slower.
    road = np.take(points, road_i, axis=0)[:, :3]
    building = np.take(points, building_i, axis=0)[:, :3]
    if lc.building_min_height_m is not None and len(building):
        plane = ground_plane(road)
        if plane is not None:
            ground = plane[0] * building[:, 0] + plane[1] * building[:, 1] + plane[2]
            building = building[building[:, 2] > ground + lc.building_min_height_m]
        else:
            log.debug("too few road points for a ground plane; keeping all building points")
    cell = cfg.image.resolution * CACHE_CELL_FRACTION
    ground = np.zeros((0, 3), np.float32)
    if lc.veto_labels:
        ground = np.take(points, ground_i, axis=0)[:, :3]
    return KeyframePoints(
        road=thin_to_cells(road, cell),
        building=thin_to_cells(building, cell),
        free_range=free,
        ground=thin_to_cells(ground, cell),
        finite=int(n_finite),
        non_finite=len(scan.points) - int(n_finite),
    )


_ROAD, _BUILDING, _VETO, _NO_RETURN = 1, 2, 4, 8
"""Bits of :func:`_class_lut`."""


@lru_cache(maxsize=32)
def _class_lut(
    road: tuple[int, ...], building: tuple[int, ...], veto: tuple[int, ...], no_return: tuple[int, ...]
) -> np.ndarray:
    """(65536,) uint8 by raw semantic id: bit :data:`_ROAD` where the id is one of ``road``,
    :data:`_BUILDING` of ``building``, :data:`_VETO` of ``veto``, :data:`_NO_RETURN` of
    ``no_return`` (read-only: shared by every scan of a run)."""
    lut = np.zeros(1 << 16, np.uint8)
    for bit, labels in ((_ROAD, road), (_BUILDING, building), (_VETO, veto), (_NO_RETURN, no_return)):
        lut[[int(v) & 0xFFFF for v in labels]] |= bit
    lut.flags.writeable = False
    return lut


@numba.njit(cache=True)
def _classify(points, labels, lut, max_r2, free_r2_max):  # type: ignore[no-untyped-def]  # pragma: no cover
    """The points of a scan that :func:`keyframe_points` keeps, in one pass.

    ``points`` (N, >= 3) float metres, ``labels`` (N,) SemanticKITTI labels (the lower 16 bits
    index ``lut``, :func:`_class_lut`); ``max_r2`` and ``free_r2_max`` squared ranges in the
    points' dtype (``free_r2_max < 0``: no free space). Only points with finite x, y, z count.

    Returns, as (n,) int64 row indices in increasing order, the road, building and vetoing points
    within ``max_r2`` of the sensor (horizontally); the returns of the free space (within
    ``free_r2_max``, below the sensor, not unlabeled or outlier) with, per return, whether it is
    road (bool) and its squared range; and the number of finite points. The squared range is
    ``x * x + y * y`` in the points' dtype, as numpy's ``x**2 + y**2``."""
    n = points.shape[0]
    kept = _ROAD | _BUILDING | _VETO
    free = _NO_RETURN  # a point's bit for "a return of the free space" (the LUT's no-return bit)
    kind = np.zeros(n, np.uint8)
    r2 = np.empty(n, points.dtype)
    n_finite = 0
    n_road = n_building = n_ground = n_free = 0
    for i in range(n):
        x, y, z = points[i, 0], points[i, 1], points[i, 2]
        if not (np.isfinite(x) and np.isfinite(y) and np.isfinite(z)):
            continue
        n_finite += 1
        q = x * x + y * y
        r2[i] = q
        c = lut[labels[i] & 0xFFFF]
        k = c & kept if q <= max_r2 else 0
        if q <= free_r2_max and z < 0.0 and (c & _NO_RETURN) == 0:
            k |= free
        kind[i] = k
        n_road += (k & _ROAD) != 0
        n_building += (k & _BUILDING) != 0
        n_ground += (k & _VETO) != 0
        n_free += (k & free) != 0
    road = np.empty(n_road, np.int64)
    building = np.empty(n_building, np.int64)
    ground = np.empty(n_ground, np.int64)
    free_at = np.empty(n_free, np.int64)
    free_road = np.empty(n_free, np.bool_)
    free_r2 = np.empty(n_free, points.dtype)
    a = b = g = f = 0
    for i in range(n):
        k = kind[i]
        if k & _ROAD:
            road[a] = i
            a += 1
        if k & _BUILDING:
            building[b] = i
            b += 1
        if k & _VETO:
            ground[g] = i
            g += 1
        if k & free:
            free_at[f] = i
            free_road[f] = (lut[labels[i] & 0xFFFF] & _ROAD) != 0
            free_r2[f] = r2[i]
            f += 1
    return road, building, ground, free_at, free_road, free_r2, n_finite


class KeyframeCache:
    """An LRU cache of :class:`KeyframePoints` by (sequence, frame, masking settings).

    Windows overlap by K - 1 keyframes, so with ``maxsize >= K`` each scan is read and masked
    once while windows are processed in order. The cache holds a reference to each sequence it
    has entries for, so that a sequence object's identity cannot be reused by another while an
    entry refers to it. ``hits`` and ``misses`` count lookups; ``finite_points`` and
    ``non_finite_points`` add up those counts of every scan read (each scan once per miss).

    Parameters
    ----------
    seq
        Optionally bind the cache to one sequence: lookups for another then raise ``ValueError``.
    cfg
        Optionally size the cache for ``cfg``'s window: ``maxsize`` defaults to 2 K (else 64).
    maxsize
        The number of keyframes kept."""

    def __init__(
        self, seq: ScanSequence | None = None, cfg: Config | None = None, *, maxsize: int | None = None
    ) -> None:
        if maxsize is None:
            maxsize = 2 * cfg.keyframes.window if cfg is not None else 64
        if maxsize < 1:
            raise ValueError("maxsize must be at least 1")
        self.maxsize = maxsize
        self.bound = seq
        self.hits = 0
        self.misses = 0
        self.finite_points = 0
        self.non_finite_points = 0
        self._entries: OrderedDict[tuple[object, ...], tuple[ScanSequence, KeyframePoints]] = OrderedDict()

    def __len__(self) -> int:
        return len(self._entries)

    def clear(self) -> None:
        self._entries.clear()

    def get(self, seq: ScanSequence, k: int, cfg: Config) -> KeyframePoints:
        """The points of frame ``k`` of ``seq`` (computed on a miss)."""
        if self.bound is not None and seq is not self.bound:
            raise ValueError(
                f"this keyframe cache is bound to sequence {self.bound.name!r}, not {seq.name!r}"
            )
        lc = cfg.lidar
        key = (
            id(seq),
            int(k),
            tuple(lc.road_labels),
            tuple(lc.building_labels),
            tuple(lc.veto_labels),
            lc.max_range_m,
            lc.building_min_height_m,
            lc.fill_footprint,
            lc.free_space_max_m,
            cfg.image.resolution,
        )
        hit = self._entries.get(key)
        if hit is not None:
            self.hits += 1
            self._entries.move_to_end(key)
            return hit[1]
        self.misses += 1
        value = keyframe_points(seq.scan(int(k)), cfg)
        self.finite_points += value.finite
        self.non_finite_points += value.non_finite
        self._entries[key] = (seq, value)
        while len(self._entries) > self.maxsize:
            self._entries.popitem(last=False)
        return value


@intrinsic
def _fma32(typingctx, a, b, c):  # type: ignore[no-untyped-def]
    """``a * b + c`` of three float32 with one rounding (LLVM ``fma``: one VFMADD)."""
    sig = types.float32(types.float32, types.float32, types.float32)

    def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
        f32 = ir.FloatType()
        fn = builder.module.declare_intrinsic("llvm.fma", [f32], ir.FunctionType(f32, [f32, f32, f32]))
        return builder.call(fn, args)

    return sig, codegen


@numba.njit(cache=True)
def _move(pts: np.ndarray, A: np.ndarray, b: np.ndarray, out: np.ndarray) -> None:  # pragma: no cover
    """``out[i] = A @ pts[i] + b`` for (n, 3) float32 points, (2, 3) and (2,) float32, into
    (n, 2) float32 ``out``.

    The sum is the one numpy's ``pts @ A.T`` gives through OpenBLAS (an FMA chain over the three
    coordinates, first to last), then ``+ b`` rounded again: the same bits as the former
    ``np.matmul`` and offset (``tests/test_lidar_accumulate.py`` compares them), in a third of
    the time (three calls per keyframe and strided column additions cost more than the product)."""
    a00, a01, a02 = A[0, 0], A[0, 1], A[0, 2]
    a10, a11, a12 = A[1, 0], A[1, 1], A[1, 2]
    b0, b1 = b[0], b[1]
    for i in range(pts.shape[0]):
        x, y, z = pts[i, 0], pts[i, 1], pts[i, 2]
        out[i, 0] = _fma32(a02, z, _fma32(a01, y, a00 * x)) + b0
        out[i, 1] = _fma32(a12, z, _fma32(a11, y, a10 * x)) + b1


def _moved_into(out: np.ndarray, at: int, pts: np.ndarray, A: np.ndarray, b: np.ndarray) -> int:
    """Write ``pts @ A.T + b`` ((n, 3) float32 points, (2, 3) and (2,) float32) into rows ``at``
    onwards of ``out`` (N, 2) float32 (:func:`_move`); returns the row after them."""
    if len(pts):
        _move(pts, A, b, out[at : at + len(pts)])
    return at + len(pts)


def accumulate(
    seq: ScanSequence, window: Window, cfg: Config, *, cache: KeyframeCache | None = None
) -> Cloud:
    """The road and building points of a window's keyframes in the middle keyframe's frame L_c.

    Each keyframe k's points are moved by ``T_Lc_Lk = T_O_Lc^-1 . T_O_Lk`` (the odometry,
    (4, 4) float64, full 3-D), and their x, y kept. With ``cfg.lidar.fill_footprint`` the cloud
    also carries each keyframe's free-space polygon and the path driven from the first to the
    last keyframe (module docstring). Pass a :class:`KeyframeCache` when processing consecutive
    windows. Raises :class:`~interkey.errors.SequenceError` (from the sequence) when a keyframe
    has no scan."""
    if cache is None:
        cache = KeyframeCache(maxsize=len(window.frames))
    T_O = np.asarray(seq.odometry, dtype=np.float64)
    T_Lc_O = np.linalg.inv(T_O[window.centre])
    kps = [cache.get(seq, k, cfg) for k in window.frames]
    road = np.empty((sum(len(p.road) for p in kps), 2), np.float32)
    building = np.empty((sum(len(p.building) for p in kps), 2), np.float32)
    ground = np.empty((sum(len(p.ground) for p in kps), 2), np.float32)
    n_road = n_building = n_ground = 0
    origins, free = [], []
    for k, pts in zip(window.frames, kps, strict=True):
        T = T_Lc_O @ T_O[k]
        A = T[:2, :3].astype(np.float32)
        b = T[:2, 3].astype(np.float32)
        n_road = _moved_into(road, n_road, pts.road, A, b)
        n_building = _moved_into(building, n_building, pts.building, A, b)
        n_ground = _moved_into(ground, n_ground, pts.ground, A, b)
        origins.append(T[:2, 3])
        if len(pts.free_range):
            free.append(free_space_polygon(pts.free_range) @ T[:2, :2].T + T[:2, 3])
    source = np.repeat(np.arange(len(kps), dtype=np.int16), [len(p.building) for p in kps])
    path = None
    if cfg.lidar.fill_footprint and window.frames:
        span = T_O[window.frames[0] : window.frames[-1] + 1]
        path = np.einsum("ij,njk->nik", T_Lc_O, span)[:, :2, 3]
    return Cloud(
        road=road,
        building=building,
        centre=int(window.centre),
        keyframe_xy=np.asarray(origins, dtype=np.float64).reshape(-1, 2),
        building_source=source,
        free_space=np.asarray(free, dtype=np.float32) if free else None,
        path_xy=path,
        ground=ground if cfg.lidar.veto_labels else None,
    )
