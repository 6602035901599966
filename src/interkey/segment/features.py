"""Per-point features of one LiDAR scan, from its geometry and remission alone.

Every feature is computed in the scan's own frame L (x forward, y left, z up, metres) from grids
and voxels that numba kernels fill in a few passes over the points; no neighbour search. The
points are hashed once, into 0.25 m voxels (:data:`REPRESENTATIVE_M`) whose moments are summed
into the shape voxels, the covariance shapes come in closed form, and only the rows asked for are
written (:func:`representative_features`: one point per 0.25 m voxel), so a scan of 120 k points
costs about 15 ms on one core. The features (:data:`FEATURE_NAMES`, in column order):

* ``z``, ``range`` -- the point itself: height in L and horizontal range (the lateral offset and
  the beam's elevation were tried and dropped: they learn the layout of the training streets,
  leave-one-sequence-out building IoU 10 -> 28 on 00 without them).
* ``remission`` and its mean over the point's 0.5 m voxel.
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
* ``remission_sd_05``, ``remission_sd_15`` -- the remission's standard deviation over the point's
  0.5 m and 1.5 m voxels (leaves and bark scatter it, a painted wall or asphalt much less).
* ``beam_*`` -- the point among its neighbours in the scan's range image (:func:`beam_features`;
  rows of :data:`BEAM_ROW_DEG` elevation, :data:`BEAM_COLUMNS` azimuth bins, each pixel holding
  its nearest point): what a wall and a tree look like to the beams. A wall is opaque and smooth,
  a crown lets beams through and scatters their ranges. The share of the 24 neighbouring
  pixels that have a return, the shares of those returns more than 0.3 m + 3 % beyond and before
  the point, the median relative range difference to them, the relative second difference of
  range along the beam's row at 1 and 3 pixels, and the change of horizontal range to the beams
  above and below (0 on a wall, growing with range on the ground).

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

REPRESENTATIVE_M = 0.25
"""Edge of the fine voxels, metres: the classifier labels one point per fine voxel (its first) and
its label goes to every point of the voxel (about a fifth to a quarter of the points of a KITTI
scan get classified; the classes of a 0.25 m voxel rarely differ). The shape voxels
(:data:`VOXELS_M`) are unions of fine voxels, so their moments are sums of the fine voxels' and
the points are hashed once."""

_LEVELS = tuple(round(v / REPRESENTATIVE_M) for v in VOXELS_M)
"""Fine voxels per edge of each shape voxel (2, 6, 12)."""
assert all(abs(f * REPRESENTATIVE_M - v) < 1e-9 for f, v in zip(_LEVELS, VOXELS_M, strict=True))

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
    *(f"remission_sd_{int(v * 10):02d}" for v in VOXELS_M[:2]),
    "beam_valid", "beam_behind", "beam_front", "beam_roughness",
    "beam_curvature_1", "beam_curvature_3", "beam_rho_up", "beam_rho_down",
)  # fmt: skip
"""Names of the columns of :func:`scan_features`; the model file stores them and refuses others."""

_POINT_COLUMNS = 13
"""Columns before the voxel features."""

_REMISSION_SD_LEVELS = 2
"""Shape voxels (the first ones of :data:`VOXELS_M`) whose remission spread is a feature."""

BEAM_ROW_DEG = 0.4
"""Elevation bin of the range image, degrees: about the spacing of a Velodyne HDL-64E's beams
(0.33-0.5 degrees), so that neighbouring rows are neighbouring beams."""

BEAM_TOP_DEG = 3.0
"""Elevation of the range image's first row, degrees (the HDL-64E's top beam is at +2)."""

BEAM_ROWS = 75
"""Rows of the range image (+3 to -27 degrees); lower beams go to the last row."""

BEAM_COLUMNS = 2048
"""Azimuth bins of the range image (0.18 degrees; an HDL-64E at 10 Hz fires about 2000 times
per turn and beam)."""

BEAM_WINDOW = 2
"""Half side of the range-image neighbourhood, pixels (5 x 5, the point's own pixel left out)."""

BEAM_NAMES = 8
"""Columns of the range-image features (the last of :data:`FEATURE_NAMES`)."""


def scan_features(points: np.ndarray, rows: np.ndarray | None = None) -> np.ndarray:
    """(R, F) float32 features (:data:`FEATURE_NAMES`) of the points ``rows`` ((R,) int indices;
    default every point, R = N) of one scan's (N, 4) float32 points (x, y, z in metres, frame L;
    remission in [0, 1]). The grids and voxels are filled from every point; only the rows asked
    for are written. An (N, 3) array is taken as a scan without remission (warned about). Rows
    that are not finite get zero features."""
    pts = _checked(points)
    n = len(pts)
    if n == 0:
        return np.zeros((0, len(FEATURE_NAMES)), dtype=np.float32)
    _, inverse, mom, cells, g0 = _fine_voxels(pts, EXTENT_M)
    rows = np.arange(n, dtype=np.int64) if rows is None else np.asarray(rows, dtype=np.int64)
    return _features(pts, rows, inverse[rows], mom, cells, g0, *_grid_args())


def representative_features(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(X, first, inverse)`` of one scan's (N, 4) float32 points: (V, F) float32 features of
    the first point of each occupied fine voxel (:data:`REPRESENTATIVE_M`), its (V,) int64 index
    and the (N,) int64 voxel of each point, so that ``labels[inverse]`` spreads one label per voxel
    to its points. What :meth:`~interkey.segment.model.Segmenter.label_scan` classifies."""
    pts = _checked(points)
    if len(pts) == 0:
        empty = np.zeros(0, dtype=np.int64)
        return np.zeros((0, len(FEATURE_NAMES)), dtype=np.float32), empty, empty
    first, inverse, mom, cells, g0 = _fine_voxels(pts, EXTENT_M)
    idx = np.arange(len(first), dtype=np.int64)
    return _features(pts, first, idx, mom, cells, g0, *_grid_args()), first, inverse


def representatives(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(first, inverse)``: (V,) int64 index of the first point of each occupied fine voxel
    (:data:`REPRESENTATIVE_M`, frame L) and (N,) int64 voxel of each point, so that
    ``labels[first][inverse]`` spreads one label per voxel to its points."""
    pts = np.ascontiguousarray(np.asarray(points)[:, :3], dtype=np.float32)
    pts = np.where(np.isfinite(pts), pts, 0.0).astype(np.float32)
    if len(pts) == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    pts = np.column_stack([pts, np.zeros(len(pts), np.float32)])
    first, inverse, _, _, _ = _fine_voxels(pts, EXTENT_M)
    return first, inverse


def context_ids(xyz: np.ndarray, edge: float) -> tuple[np.ndarray, int]:
    """``(ids, n)``: (M,) int64 id (0..n-1) of the ``edge`` voxel (metres, frame L, grid from
    -:data:`EXTENT_M`) of each of (M, 3) points; non-finite points go to voxel of the origin."""
    pts = np.where(np.isfinite(xyz), xyz, 0.0).astype(np.float32)
    return _voxel_ids(np.ascontiguousarray(pts), edge, EXTENT_M)


@nb.njit(cache=True)
def _voxel_ids(pts, edge, extent):  # pragma: no cover - numba
    keys, _ = _voxel_keys(pts, edge, extent)
    return _dense_ids(keys)


@nb.njit(cache=True)
def _voxel_keys(pts, edge, extent):  # pragma: no cover - numba
    """(N,) int64 key of the ``edge`` voxel of each of (N, 3+) points (grid from -``extent``,
    points beyond in the border voxels) and the voxels per axis."""
    g = int(2 * extent / edge + 0.5) + 1
    keys = np.empty(len(pts), dtype=np.int64)
    for k in range(len(pts)):
        i = _cell(pts[k, 0], edge, extent, g)
        j = _cell(pts[k, 1], edge, extent, g)
        m = _cell(pts[k, 2], edge, extent, g)
        keys[k] = (i * g + j) * g + m
    return keys, g


def _grid_args() -> tuple[float, int, float, np.ndarray, float]:
    return GROUND_CELL_M, GROUND_WINDOW, COLUMN_CELL_M, np.array(_LEVELS, dtype=np.int64), EXTENT_M


def _checked(points: np.ndarray) -> np.ndarray:
    """(N, 4) float32 finite points (non-finite rows zeroed), warning about what is unusual."""
    pts = np.asarray(points)
    if pts.ndim != 2 or pts.shape[1] not in (3, 4):
        raise ValueError(f"points must be (N, 3) or (N, 4), got shape {pts.shape}")
    if pts.shape[1] == 3:
        log.warning("scan has no remission column: segmenting from geometry alone (remission 0)")
        pts = np.column_stack([pts, np.zeros(len(pts))])
    pts = np.ascontiguousarray(pts, dtype=np.float32)
    if len(pts) == 0:
        return pts
    n_bad, z_spread, rem_lo, rem_hi = _stats(pts)
    if n_bad:
        pts = pts.copy()
        pts[~np.isfinite(pts).all(axis=1)] = 0.0
        n_bad, z_spread, rem_lo, rem_hi = _stats(pts)
    if len(pts) < MIN_POINTS:
        log.warning("scan has %d points (a LiDAR sweep has ~10^5): its labels will be poor", len(pts))
    elif z_spread < 0.05:
        log.warning("scan is flat (z spread %.3f m): not a LiDAR sweep, labelled as ground", z_spread)
    if rem_lo == rem_hi and rem_lo != 0.0:
        log.warning("scan has a constant remission: the model's remission features carry nothing")
    return pts


@nb.njit(cache=True)
def _stats(pts):  # pragma: no cover - numba
    """(rows with a non-finite value, z spread, lowest and highest remission) of (N, 4) points,
    in one pass (the numpy equivalents cost a few milliseconds per scan)."""
    bad = 0
    zlo, zhi, rlo, rhi = np.inf, -np.inf, np.inf, -np.inf
    for k in range(len(pts)):
        x, y, z, r = pts[k, 0], pts[k, 1], pts[k, 2], pts[k, 3]
        if not (np.isfinite(x) and np.isfinite(y) and np.isfinite(z) and np.isfinite(r)):
            bad += 1
            continue
        zlo, zhi = min(zlo, z), max(zhi, z)
        rlo, rhi = min(rlo, r), max(rhi, r)
    return bad, zhi - zlo, rlo, rhi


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
def _dense_ids(keys):  # pragma: no cover - numba
    """(M,) int64 dense id (0..V-1, in order of first appearance) of each of (M,) int64 keys, and V."""
    m = len(keys)
    tsize = 1
    while tsize < 2 * m + 2:
        tsize *= 2
    slot = _hash_slots(keys, tsize)
    id_of_slot = np.full(tsize, -1, dtype=np.int64)
    ids = np.empty(m, dtype=np.int64)
    v = 0
    for k in range(m):
        s = slot[k]
        if id_of_slot[s] < 0:
            id_of_slot[s] = v
            v += 1
        ids[k] = id_of_slot[s]
    return ids, v


@nb.njit(cache=True)
def _fine_voxels(pts, extent):  # pragma: no cover - numba
    """The fine voxels (edge :data:`REPRESENTATIVE_M`) of (N, 4) points: (V,) first point of each,
    (N,) voxel of each point, (V, 12) float64 moments (count; sums of x, y, z; of xx, xy, xz, yy,
    yz, zz; of remission and of its square), (V, 3) int64 cell of each, and the cells per axis."""
    n = len(pts)
    keys, g = _voxel_keys(pts, REPRESENTATIVE_M, extent)
    inverse, v = _dense_ids(keys)
    first = np.full(v, -1, dtype=np.int64)
    mom = np.zeros((v, 12))
    for k in range(n):
        s = inverse[k]
        if first[s] < 0:
            first[s] = k
        x, y, z = float(pts[k, 0]), float(pts[k, 1]), float(pts[k, 2])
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
        rem = np.float64(pts[k, 3])  # float() of a float32 stays float32 in numba
        mom[s, 11] += rem * rem
    cells = np.empty((v, 3), dtype=np.int64)
    for s in range(v):
        key = keys[first[s]]
        cells[s, 2] = key % g
        cells[s, 1] = (key // g) % g
        cells[s, 0] = key // (g * g)
    return first, inverse, mom, cells, g


@nb.njit(cache=True)
def _eigen_z(c00, c01, c02, c11, c12, c22, lam):  # pragma: no cover - numba
    """|z| of the unit eigenvector of eigenvalue ``lam`` of a symmetric 3 x 3 matrix: the longest
    cross product of two rows of C - lam I (1 where every product vanishes: a repeated eigenvalue,
    whose direction is arbitrary)."""
    best = 0.0
    z = 1.0
    for pair in range(3):
        if pair == 0:
            u0, u1, u2, w0, w1, w2 = c00 - lam, c01, c02, c01, c11 - lam, c12
        elif pair == 1:
            u0, u1, u2, w0, w1, w2 = c00 - lam, c01, c02, c02, c12, c22 - lam
        else:
            u0, u1, u2, w0, w1, w2 = c01, c11 - lam, c12, c02, c12, c22 - lam
        x = u1 * w2 - u2 * w1
        y = u2 * w0 - u0 * w2
        zz = u0 * w1 - u1 * w0
        norm2 = x * x + y * y + zz * zz
        if norm2 > best:
            best = norm2
            z = abs(zz) / np.sqrt(norm2)
    return z


@nb.njit(cache=True)
def _shape(c00, c01, c02, c11, c12, c22):  # pragma: no cover - numba
    """(linearity, planarity, scatter, verticality, principal |z|) of a 3 x 3 covariance, from its
    eigenvalues in closed form (trigonometric solution of the characteristic cubic) and the
    eigenvectors of the smallest (the normal) and largest (the principal direction)."""
    q = (c00 + c11 + c22) / 3.0
    off = c01 * c01 + c02 * c02 + c12 * c12
    p2 = (c00 - q) ** 2 + (c11 - q) ** 2 + (c22 - q) ** 2 + 2.0 * off
    if p2 <= 1e-24 * max(q * q, 1e-30):  # isotropic (or every point the same): any direction
        return 0.0, 0.0, (1.0 if q > 1e-12 else 0.0), 1.0, 1.0
    p = np.sqrt(p2 / 6.0)
    b00, b11, b22 = (c00 - q) / p, (c11 - q) / p, (c22 - q) / p
    b01, b02, b12 = c01 / p, c02 / p, c12 / p
    det = b00 * (b11 * b22 - b12 * b12) - b01 * (b01 * b22 - b12 * b02) + b02 * (b01 * b12 - b11 * b02)
    phi = np.arccos(min(max(0.5 * det, -1.0), 1.0)) / 3.0
    e1 = q + 2.0 * p * np.cos(phi)
    e3 = q + 2.0 * p * np.cos(phi + 2.0 * np.pi / 3.0)
    e2 = 3.0 * q - e1 - e3
    normal_z = _eigen_z(c00, c01, c02, c11, c12, c22, e3)
    principal_z = _eigen_z(c00, c01, c02, c11, c12, c22, e1)
    l1, l2, l3 = max(e1, 1e-12), max(e2, 0.0), max(e3, 0.0)
    return (l1 - l2) / l1, (l2 - l3) / l1, l3 / l1, 1.0 - normal_z, principal_z


@nb.njit(cache=True)
def _shape_voxels(fine_mom, fine_cells, g, f):  # pragma: no cover - numba
    """Voxels of ``f`` fine voxels per edge: (V0,) voxel of each fine voxel, (W, 6) float32 [log
    point count, the five :func:`_shape` values; -1 under 3 points], (W,) mean remission and (W,)
    its standard deviation."""
    v0 = len(fine_mom)
    keys = np.empty(v0, dtype=np.int64)
    for s in range(v0):
        keys[s] = ((fine_cells[s, 0] // f) * g + fine_cells[s, 1] // f) * g + fine_cells[s, 2] // f
    ids, w = _dense_ids(keys)
    mom = np.zeros((w, 12))
    for s in range(v0):
        for q in range(12):
            mom[ids[s], q] += fine_mom[s, q]
    feat = np.full((w, 6), -1.0, dtype=np.float32)
    rem = np.empty(w, dtype=np.float32)
    rem_sd = np.empty(w, dtype=np.float32)
    for s in range(w):
        cnt = mom[s, 0]
        feat[s, 0] = np.log1p(cnt)
        rem[s] = mom[s, 10] / cnt
        rem_sd[s] = np.sqrt(max(mom[s, 11] / cnt - (mom[s, 10] / cnt) ** 2, 0.0))
        if cnt < 3:
            continue
        mx, my, mz = mom[s, 1] / cnt, mom[s, 2] / cnt, mom[s, 3] / cnt
        shape = _shape(
            mom[s, 4] / cnt - mx * mx, mom[s, 5] / cnt - mx * my, mom[s, 6] / cnt - mx * mz,
            mom[s, 7] / cnt - my * my, mom[s, 8] / cnt - my * mz, mom[s, 9] / cnt - mz * mz,
        )  # fmt: skip
        for q in range(5):
            feat[s, 1 + q] = shape[q]
    return ids, feat, rem, rem_sd


@nb.njit(cache=True)
def _features(
    pts, rows, fine_of_row, fine_mom, fine_cells, g0, gcell, window, ccell, levels, extent
):  # pragma: no cover - numba
    n = len(pts)
    n_voxel = _POINT_COLUMNS + 6 * len(levels)
    out = np.zeros((len(rows), n_voxel + _REMISSION_SD_LEVELS + BEAM_NAMES), dtype=np.float32)
    ground, count = _ground(pts, gcell, window, extent)
    g = ground.shape[0]
    i0 = _cell(0.0, gcell, extent, g)
    under = ground[i0, i0]
    default = -SENSOR_HEIGHT_M if np.isnan(under) else under
    ground = _fill(ground, default)
    under = ground[i0, i0]
    # Highest point above ground per ground cell; lowest and highest z, lowest height above
    # ground per column.
    cmax = np.full((g, g), -10.0, dtype=np.float32)
    cg = int(2 * extent / ccell + 0.5)
    zmin = np.full((cg, cg), np.inf, dtype=np.float32)
    zmax = np.full((cg, cg), -np.inf, dtype=np.float32)
    hmin = np.full((cg, cg), np.inf, dtype=np.float32)
    for k in range(n):
        i = _cell(pts[k, 0], gcell, extent, g)
        j = _cell(pts[k, 1], gcell, extent, g)
        h = pts[k, 2] - ground[i, j]
        cmax[i, j] = max(cmax[i, j], h)
        a = _cell(pts[k, 0], ccell, extent, cg)
        b = _cell(pts[k, 1], ccell, extent, cg)
        zmin[a, b] = min(zmin[a, b], pts[k, 2])
        zmax[a, b] = max(zmax[a, b], pts[k, 2])
        hmin[a, b] = min(hmin[a, b], h)
    for r in range(len(rows)):
        k = rows[r]
        x, y, z = pts[k, 0], pts[k, 1], pts[k, 2]
        i = _cell(x, gcell, extent, g)
        j = _cell(y, gcell, extent, g)
        c = ground[i, j]
        h = z - c
        out[r, 0] = z
        out[r, 1] = np.sqrt(x * x + y * y)
        out[r, 2] = pts[k, 3]
        out[r, 4] = h
        out[r, 5] = c - under
        # The largest step to a 4-neighbour: curbs, terraces (0 on the border cells).
        if 0 < i < g - 1 and 0 < j < g - 1:
            out[r, 6] = max(
                abs(c - ground[i - 1, j]), abs(c - ground[i + 1, j]),
                abs(c - ground[i, j - 1]), abs(c - ground[i, j + 1]),
            )  # fmt: skip
        out[r, 7] = np.log1p(count[i, j])
        a = _cell(x, ccell, extent, cg)
        b = _cell(y, ccell, extent, cg)
        out[r, 8] = zmax[a, b] - zmin[a, b]
        out[r, 9] = zmax[a, b] - c
        out[r, 10] = hmin[a, b]
        out[r, 11] = h - hmin[a, b]
        m = -10.0
        for p in range(max(i - 1, 0), min(i + 2, g)):
            for q in range(max(j - 1, 0), min(j + 2, g)):
                m = max(m, cmax[p, q])
        out[r, 12] = m
    for v in range(len(levels)):
        ids, feat, rem, rem_sd = _shape_voxels(fine_mom, fine_cells, g0, levels[v])
        col = _POINT_COLUMNS + 6 * v
        for r in range(len(rows)):
            s = ids[fine_of_row[r]]
            for q in range(6):
                out[r, col + q] = feat[s, q]
            if v == 0:
                out[r, 3] = rem[s]
            if v < _REMISSION_SD_LEVELS:
                out[r, n_voxel + v] = rem_sd[s]
    _beam_features(pts, rows, out[:, n_voxel + _REMISSION_SD_LEVELS :])
    return out


def beam_features(points: np.ndarray, rows: np.ndarray | None = None) -> np.ndarray:
    """(R, 8) float32 range-image features (the ``beam_*`` names of :data:`FEATURE_NAMES`) of the
    points ``rows`` of one scan's (N, 3+) points (frame L, metres; default every point)."""
    pts = np.ascontiguousarray(np.asarray(points)[:, :3], dtype=np.float32)
    rows = np.arange(len(pts), dtype=np.int64) if rows is None else np.asarray(rows, dtype=np.int64)
    out = np.zeros((len(rows), BEAM_NAMES), dtype=np.float32)
    if len(pts):
        _beam_features(pts, rows, out)
    return out


@nb.njit(cache=True)
def _beam_pixel(x, y, z):  # pragma: no cover - numba
    """(row, column, range, horizontal range) of a point in the range image; row -1 at the
    sensor's origin."""
    rho = np.sqrt(x * x + y * y)
    r = np.sqrt(rho * rho + z * z)
    if not r > 1e-6:
        return -1, 0, 0.0, 0.0
    el = np.degrees(np.arctan2(z, rho))
    i = min(max(int(np.floor((BEAM_TOP_DEG - el) / BEAM_ROW_DEG)), 0), BEAM_ROWS - 1)
    j = int(np.floor((np.arctan2(y, x) + np.pi) / (2.0 * np.pi) * BEAM_COLUMNS)) % BEAM_COLUMNS
    return i, j, r, rho


@nb.njit(cache=True)
def _beam_features(pts, rows, out):  # pragma: no cover - numba
    """Fill (R, 8) ``out`` for the points ``rows`` of (N, 3+) points; see :func:`beam_features`.
    Each pixel holds its nearest return: its range and horizontal range (NaN where empty)."""
    rng = np.full((BEAM_ROWS, BEAM_COLUMNS), np.nan)
    rho_img = np.full((BEAM_ROWS, BEAM_COLUMNS), np.nan)
    for k in range(len(pts)):
        i, j, r, rho = _beam_pixel(float(pts[k, 0]), float(pts[k, 1]), float(pts[k, 2]))
        if i >= 0 and not rng[i, j] <= r:  # NaN (empty) or farther: this return is nearer
            rng[i, j] = r
            rho_img[i, j] = rho
    w = BEAM_WINDOW
    diff = np.empty((2 * w + 1) ** 2)
    for q in range(len(rows)):
        k = rows[q]
        i, j, r, rho = _beam_pixel(float(pts[k, 0]), float(pts[k, 1]), float(pts[k, 2]))
        if i < 0:
            out[q, 3:6] = 1.0
            out[q, 6:8] = 5.0
            continue
        tol = 0.3 + 0.03 * r
        scale = max(r, 1.0)
        valid = behind = front = 0
        for a in range(i - w, i + w + 1):
            if a < 0 or a >= BEAM_ROWS:
                continue
            for b in range(j - w, j + w + 1):
                s = rng[a, b % BEAM_COLUMNS]
                if (a == i and b == j) or np.isnan(s):
                    continue
                diff[valid] = abs(s - r) / scale
                valid += 1
                behind += s > r + tol
                front += s < r - tol
        out[q, 0] = valid / ((2 * w + 1) ** 2 - 1)
        if valid:
            out[q, 1] = behind / valid
            out[q, 2] = front / valid
            out[q, 3] = np.median(diff[:valid])
        else:
            out[q, 3] = 1.0
        for col, d in ((4, 1), (5, 3)):
            s = rng[i, (j - d) % BEAM_COLUMNS] + rng[i, (j + d) % BEAM_COLUMNS] - 2.0 * r
            out[q, col] = 1.0 if np.isnan(s) else min(abs(s) / scale, 1.0)
        out[q, 6] = _rho_change(rho_img, i, j, -1, rho, 1.0)
        out[q, 7] = _rho_change(rho_img, i, j, 1, rho, -1.0)
    return out


@nb.njit(cache=True)
def _rho_change(rho_img, i, j, step, rho, sign):  # pragma: no cover - numba
    """``sign`` x (horizontal range of the beam ``step`` rows away, or twice that where it is
    empty, minus ``rho``), clipped to +-5 m; 5 where both are empty."""
    for d in (step, 2 * step):
        a = i + d
        if 0 <= a < BEAM_ROWS and not np.isnan(rho_img[a, j]):
            return min(max(sign * (rho_img[a, j] - rho), -5.0), 5.0)
    return 5.0
