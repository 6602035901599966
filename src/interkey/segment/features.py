"""Per-point features of one LiDAR scan, from its geometry and remission alone.

Every feature is computed in the scan's own frame L (x forward, y left, z up, metres) from grids
and voxels that numba kernels fill in one pass over the points; no neighbour search, so a scan of
120 k points costs a few milliseconds. The features (:data:`FEATURE_NAMES`, in column order):

* ``z``, ``range`` -- the point itself: height in L and horizontal range (the lateral offset and
  the beam's elevation were tried and dropped: they learn the layout of the training streets,
  leave-one-sequence-out building IoU 10 -> 28 on 00 without them).
* ``remission`` and its mean over the point's fine voxel.
* ``h`` -- height above a local ground model: the lowest point of every 1 m cell, opened (erosion
  then dilation over :data:`GROUND_WINDOW` cells) so that cars, walls and bushes do not lift it,
  empty cells filled from their neighbours, else from the sensor height.
* ``ground_rel`` -- that ground's height above the ground under the sensor (sidewalks and terraces
  are raised, ditches lowered), ``ground_step`` -- the largest ground step to a neighbouring
  cell (curbs), ``ground_count`` -- log of the points of the point's 1 m cell.
* column features of the point's 0.4 m column: its height range, its highest and lowest point
  above ground, and the point's height above that lowest point.
* ``col_max_h_2m`` -- the highest point above ground within 1 m (3 x 3 ground cells).
* per voxel (0.5 m, 1.5 m and 3 m): log point count, linearity, planarity, scatter (eigenvalue shares
  of the covariance), verticality (1 - |n_z| of the normal: 0 on flat ground, 1 on a wall) and
  the principal direction's |z| (1 along a pole or trunk).

Bad input does not crash: a scan without a remission column gets zeros, a scan of a few points or
with no ground visible still gets features (with a ``logging`` warning); non-finite points get
features of zero and are labelled by the model like any other point.
"""

from __future__ import annotations

import logging

import numba as nb
import numpy as np

log = logging.getLogger(__name__)

SENSOR_HEIGHT_M = 1.73
"""Height of the sensor above the road (KITTI's Velodyne): the ground where no cell has a point."""

GROUND_CELL_M = 1.0
"""Cell of the ground model, metres."""

GROUND_WINDOW = 5
"""Cells (odd) of the opening of the ground model: objects narrower than about 4 m do not lift it."""

COLUMN_CELL_M = 0.4
"""Cell of the column features, metres."""

VOXELS_M = (0.5, 1.5, 3.0)
"""Voxel edges of the local shape features, metres."""

EXTENT_M = 102.4
"""Half the side of the grids, metres; points beyond are put in the border cells."""

REPRESENTATIVE_M = 0.2
"""Voxel edge of :func:`representatives`: the classifier labels one point per voxel of this size
and its label goes to every point of the voxel (a third to a quarter of the points of a KITTI scan
get classified; the classes of a 0.2 m voxel rarely differ)."""

MIN_POINTS = 1000
"""Fewer points than this: features are computed but warned about (not a LiDAR sweep)."""

FEATURE_NAMES: tuple[str, ...] = (
    "z",
    "range",
    "remission",
    "remission_voxel",
    "h",
    "ground_rel",
    "ground_step",
    "ground_count",
    "col_range",
    "col_max_h",
    "col_min_h",
    "h_above_col_min",
    "col_max_h_2m",
    *(f"{name}_{int(v * 10):02d}" for v in VOXELS_M for name in
      ("count", "linearity", "planarity", "scatter", "verticality", "principal_z")),
)  # fmt: skip
"""Names of the columns of :func:`scan_features`; the model file stores them and refuses others."""

_POINT_COLUMNS = 13
"""Columns before the voxel features."""


def scan_features(points: np.ndarray) -> np.ndarray:
    """(N, F) float32 features (:data:`FEATURE_NAMES`) of one scan's (N, 4) float32 points (x, y, z
    in metres, frame L; remission in [0, 1]). An (N, 3) array is taken as a scan without
    remission (warned about). Rows that are not finite get zero features."""
    pts = _checked(points)
    n = len(pts)
    if n == 0:
        return np.zeros((0, len(FEATURE_NAMES)), dtype=np.float32)
    return _features(pts, GROUND_CELL_M, GROUND_WINDOW, COLUMN_CELL_M, np.array(VOXELS_M), EXTENT_M)


def representatives(points: np.ndarray, size: float = REPRESENTATIVE_M) -> tuple[np.ndarray, np.ndarray]:
    """``(first, inverse)``: (V,) int64 index of the first point of each occupied voxel of edge
    ``size`` metres (frame L) and (N,) int64 voxel of each point, so that
    ``labels[first][inverse]`` spreads one label per voxel to its points."""
    pts = np.ascontiguousarray(np.asarray(points)[:, :3], dtype=np.float32)
    pts = np.where(np.isfinite(pts), pts, 0.0).astype(np.float32)
    return _representatives(pts, float(size), EXTENT_M)


@nb.njit(cache=True)
def _representatives(pts, size, extent):  # pragma: no cover - numba
    n = len(pts)
    slot, tsize = _voxel_slots(pts, size, extent)
    voxel_of_slot = np.full(tsize, -1, dtype=np.int64)
    first = np.empty(n, dtype=np.int64)
    inverse = np.empty(n, dtype=np.int64)
    v = 0
    for k in range(n):
        s = slot[k]
        if voxel_of_slot[s] < 0:
            voxel_of_slot[s] = v
            first[v] = k
            v += 1
        inverse[k] = voxel_of_slot[s]
    return first[:v].copy(), inverse


def _checked(points: np.ndarray) -> np.ndarray:
    """(N, 4) float32 finite points (non-finite rows zeroed), warning about what is unusual."""
    pts = np.asarray(points)
    if pts.ndim != 2 or pts.shape[1] not in (3, 4):
        raise ValueError(f"points must be (N, 3) or (N, 4), got shape {pts.shape}")
    if pts.shape[1] == 3:
        log.warning("scan has no remission column: segmenting from geometry alone (remission 0)")
        pts = np.column_stack([pts, np.zeros(len(pts))])
    pts = np.ascontiguousarray(pts, dtype=np.float32)
    bad = ~np.isfinite(pts).all(axis=1)
    if bad.any():
        pts = pts.copy()
        pts[bad] = 0.0
    if len(pts) < MIN_POINTS:
        log.warning("scan has %d points (a LiDAR sweep has ~10^5): its labels will be poor", len(pts))
    elif np.ptp(pts[:, 2]) < 0.05:
        log.warning(
            "scan is flat (z spread %.3f m): not a LiDAR sweep, labelled as ground", np.ptp(pts[:, 2])
        )
    if len(pts) and pts.shape[1] == 4 and np.ptp(pts[:, 3]) == 0.0 and np.any(pts[:, 3] != 0.0):
        log.warning("scan has a constant remission: the model's remission features carry nothing")
    return pts


@nb.njit(cache=True)
def _cell(v: float, size: float, extent: float, n: int) -> int:
    i = int(np.floor((v + extent) / size))
    return min(max(i, 0), n - 1)


@nb.njit(cache=True)
def _ground(pts, cell, window, extent):  # pragma: no cover - numba
    """(G, G) float32 ground heights and (G, G) int32 counts of the ground grid."""
    g = int(2 * extent / cell + 0.5)
    low = np.full((g, g), np.inf, dtype=np.float32)
    count = np.zeros((g, g), dtype=np.int32)
    for k in range(len(pts)):
        i = _cell(pts[k, 0], cell, extent, g)
        j = _cell(pts[k, 1], cell, extent, g)
        count[i, j] += 1
        if pts[k, 2] < low[i, j]:
            low[i, j] = pts[k, 2]
    half = window // 2
    # Erosion (minimum over the window) then dilation (maximum over the window among cells that
    # had a value): an opening, which removes bumps narrower than the window.
    ero = np.full((g, g), np.inf, dtype=np.float32)
    for i in range(g):
        for j in range(g):
            if count[i, j] == 0:
                continue
            m = np.inf
            for a in range(max(i - half, 0), min(i + half + 1, g)):
                for b in range(max(j - half, 0), min(j + half + 1, g)):
                    m = min(m, low[a, b])
            ero[i, j] = m
    ground = np.full((g, g), np.nan, dtype=np.float32)
    for i in range(g):
        for j in range(g):
            if count[i, j] == 0:
                continue
            m = -np.inf
            for a in range(max(i - half, 0), min(i + half + 1, g)):
                for b in range(max(j - half, 0), min(j + half + 1, g)):
                    if count[a, b] > 0 and ero[a, b] > m:
                        m = ero[a, b]
            ground[i, j] = min(m, low[i, j])
    return ground, count


@nb.njit(cache=True)
def _fill(ground, default):  # pragma: no cover - numba
    """Empty cells (NaN) of ``ground`` filled by repeated 3 x 3 means of filled neighbours (a
    few rounds), the rest with ``default``."""
    g = ground.shape[0]
    out = ground.copy()
    for _ in range(4):
        prev = out.copy()
        for i in range(g):
            for j in range(g):
                if not np.isnan(prev[i, j]):
                    continue
                s = 0.0
                c = 0
                for a in range(max(i - 1, 0), min(i + 2, g)):
                    for b in range(max(j - 1, 0), min(j + 2, g)):
                        if not np.isnan(prev[a, b]):
                            s += prev[a, b]
                            c += 1
                if c:
                    out[i, j] = s / c
    for i in range(g):
        for j in range(g):
            if np.isnan(out[i, j]):
                out[i, j] = default
    return out


@nb.njit(cache=True)
def _eig_shape(c):  # pragma: no cover - numba
    """(linearity, planarity, scatter, verticality, principal |z|) of a 3 x 3 covariance."""
    w, v = np.linalg.eigh(c)
    l3 = max(w[0], 0.0)
    l2 = max(w[1], 0.0)
    l1 = max(w[2], 1e-12)
    return (l1 - l2) / l1, (l2 - l3) / l1, l3 / l1, 1.0 - abs(v[2, 0]), abs(v[2, 2])


@nb.njit(cache=True)
def _hash_slots(keys, size):  # pragma: no cover - numba
    """Slot of every key in an open-addressing table of ``size`` (a power of two)."""
    table = np.full(size, -1, dtype=np.int64)
    slot = np.empty(len(keys), dtype=np.int64)
    mask = size - 1
    for k in range(len(keys)):
        key = keys[k]
        h = (key * 0x9E3779B97F4A7C15) & mask
        while table[h] != -1 and table[h] != key:
            h = (h + 1) & mask
        table[h] = key
        slot[k] = h
    return slot


@nb.njit(cache=True)
def _voxel_slots(pts, size, extent):  # pragma: no cover - numba
    """(N,) slot of each point's voxel of edge ``size`` in a hash table, and the table's size."""
    n = len(pts)
    g = int(2 * extent / size + 0.5) + 1
    keys = np.empty(n, dtype=np.int64)
    for k in range(n):
        i = _cell(pts[k, 0], size, extent, g)
        j = _cell(pts[k, 1], size, extent, g)
        m = _cell(pts[k, 2], size, extent, g)
        keys[k] = (i * g + j) * g + m
    tsize = 1
    while tsize < 2 * n + 2:
        tsize *= 2
    return _hash_slots(keys, tsize), tsize


@nb.njit(cache=True)
def _voxel_features(pts, size, extent, out, col):  # pragma: no cover - numba
    """Fill out[:, col:col+6] with the voxel features of edge ``size``; returns the (N,) mean
    remission of each point's voxel."""
    n = len(pts)
    slot, tsize = _voxel_slots(pts, size, extent)
    mom = np.zeros((tsize, 11))
    for k in range(n):
        s = slot[k]
        x, y, z = pts[k, 0], pts[k, 1], pts[k, 2]
        mom[s, 0] += 1.0
        mom[s, 1] += x
        mom[s, 2] += y
        mom[s, 3] += z
        mom[s, 4] += x * x
        mom[s, 5] += x * y
        mom[s, 6] += x * z
        mom[s, 7] += y * y
        mom[s, 8] += y * z
        mom[s, 9] += z * z
        mom[s, 10] += pts[k, 3]
    shape = np.full((tsize, 5), -1.0)
    c = np.empty((3, 3))
    for s in range(tsize):
        cnt = mom[s, 0]
        if cnt < 3:
            continue
        mx, my, mz = mom[s, 1] / cnt, mom[s, 2] / cnt, mom[s, 3] / cnt
        c[0, 0] = mom[s, 4] / cnt - mx * mx
        c[0, 1] = mom[s, 5] / cnt - mx * my
        c[0, 2] = mom[s, 6] / cnt - mx * mz
        c[1, 1] = mom[s, 7] / cnt - my * my
        c[1, 2] = mom[s, 8] / cnt - my * mz
        c[2, 2] = mom[s, 9] / cnt - mz * mz
        c[1, 0] = c[0, 1]
        c[2, 0] = c[0, 2]
        c[2, 1] = c[1, 2]
        a, b, d, e, f = _eig_shape(c)
        shape[s, 0] = a
        shape[s, 1] = b
        shape[s, 2] = d
        shape[s, 3] = e
        shape[s, 4] = f
    rem = np.empty(n, dtype=np.float32)
    for k in range(n):
        s = slot[k]
        out[k, col] = np.log1p(mom[s, 0])
        for q in range(5):
            out[k, col + 1 + q] = shape[s, q]
        rem[k] = mom[s, 10] / mom[s, 0]
    return rem


@nb.njit(cache=True)
def _features(pts, gcell, window, ccell, voxels, extent):  # pragma: no cover - numba
    n = len(pts)
    out = np.zeros((n, _POINT_COLUMNS + 6 * len(voxels)), dtype=np.float32)
    ground, count = _ground(pts, gcell, window, extent)
    g = ground.shape[0]
    i0 = _cell(0.0, gcell, extent, g)
    under = ground[i0, i0]
    default = -SENSOR_HEIGHT_M if np.isnan(under) else under
    ground = _fill(ground, default)
    under = ground[i0, i0]
    # The largest step to a 4-neighbour: curbs, terraces.
    step = np.zeros((g, g), dtype=np.float32)
    for i in range(1, g - 1):
        for j in range(1, g - 1):
            c = ground[i, j]
            step[i, j] = max(
                abs(c - ground[i - 1, j]), abs(c - ground[i + 1, j]),
                abs(c - ground[i, j - 1]), abs(c - ground[i, j + 1]),
            )  # fmt: skip
    h = np.empty(n, dtype=np.float32)
    gi = np.empty(n, dtype=np.int64)
    gj = np.empty(n, dtype=np.int64)
    for k in range(n):
        i = _cell(pts[k, 0], gcell, extent, g)
        j = _cell(pts[k, 1], gcell, extent, g)
        gi[k] = i
        gj[k] = j
        h[k] = pts[k, 2] - ground[i, j]
    # Highest point above ground per ground cell, then over 3 x 3 cells.
    cmax = np.full((g, g), -10.0, dtype=np.float32)
    for k in range(n):
        if h[k] > cmax[gi[k], gj[k]]:
            cmax[gi[k], gj[k]] = h[k]
    # Columns.
    cg = int(2 * extent / ccell + 0.5)
    zmin = np.full((cg, cg), np.inf, dtype=np.float32)
    zmax = np.full((cg, cg), -np.inf, dtype=np.float32)
    hmin = np.full((cg, cg), np.inf, dtype=np.float32)
    ci = np.empty(n, dtype=np.int64)
    cj = np.empty(n, dtype=np.int64)
    for k in range(n):
        i = _cell(pts[k, 0], ccell, extent, cg)
        j = _cell(pts[k, 1], ccell, extent, cg)
        ci[k] = i
        cj[k] = j
        zmin[i, j] = min(zmin[i, j], pts[k, 2])
        zmax[i, j] = max(zmax[i, j], pts[k, 2])
        hmin[i, j] = min(hmin[i, j], h[k])
    for k in range(n):
        x, y, z = pts[k, 0], pts[k, 1], pts[k, 2]
        r = np.sqrt(x * x + y * y)
        i, j = gi[k], gj[k]
        out[k, 0] = z
        out[k, 1] = r
        out[k, 2] = pts[k, 3]
        out[k, 4] = h[k]
        out[k, 5] = ground[i, j] - under
        out[k, 6] = step[i, j]
        out[k, 7] = np.log1p(count[i, j])
        a, b = ci[k], cj[k]
        out[k, 8] = zmax[a, b] - zmin[a, b]
        out[k, 9] = zmax[a, b] - ground[i, j]
        out[k, 10] = hmin[a, b]
        out[k, 11] = h[k] - hmin[a, b]
        m = -10.0
        for p in range(max(i - 1, 0), min(i + 2, g)):
            for q in range(max(j - 1, 0), min(j + 2, g)):
                m = max(m, cmax[p, q])
        out[k, 12] = m
    rem = _voxel_features(pts, voxels[0], extent, out, _POINT_COLUMNS)
    for k in range(n):
        out[k, 3] = rem[k]
    for v in range(1, len(voxels)):
        _voxel_features(pts, voxels[v], extent, out, _POINT_COLUMNS + 6 * v)
    return out
