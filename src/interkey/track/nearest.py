"""Exact nearest map sample within a gate, for the registration's small, many queries.

A registration pairs each of a window's ~100 scan points with its nearest map sample within a
gate of 1-3 m, about 14 times (every Gauss-Newton iteration, for roads and buildings), and the
geometric verification runs 4 registrations per query. With scipy's ``cKDTree`` each of those
queries cost ~0.2 ms, nearly all of it fixed per call (argument checks, the result arrays, the
numpy work around them), so a registration took ~4 ms. Here the samples are bucketed into square
cells once (:class:`CellIndex`), and compiled kernels move the points, find each one's nearest
sample by scanning the cells the gate reaches, and sum what the caller needs (the normal
equations, the residuals, a count) in one call: the same pairs (``benchmarks/bench_nearest``
measures both, ``tests/test_nearest.py`` checks them against the tree).

A sample pairs when its squared distance is below the squared gate (strictly), as the tree's
``distance_upper_bound``. Of samples at exactly the same distance (a polyline's vertex is the
end sample of both its segments, with different normals) the one of lowest index pairs: the
tree returns whichever its traversal meets first.

Frames and units are the caller's: samples and points in one metric frame (G), metres.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numba
import numpy as np

CELL_M = 3.0
"""Side of the cells, metres: the registration's widest gate (``register.max_distance_m``, 3 m).
A query scans the cells that the square of half-side gate around its point meets: 2 x 2 to 3 x 3
at that gate, and mostly 1 or 2 at the last, 1 m (smaller cells measured no faster,
``benchmarks/bench_nearest``: more keys to search outweigh the fewer samples)."""


@dataclass(frozen=True)
class CellIndex:
    """The samples (P, 2) float64 metres bucketed into square cells of side ``cell``.

    * ``origin`` (2,) the corner of cell (0, 0); cell (i, j) covers ``origin + [i, i+1) x [j, j+1)``
      times ``cell``; ``shape`` (nx, ny) the cells spanned.
    * ``keys`` (C,) int64 the occupied cells, ``i * ny + j``, increasing; ``starts`` (C + 1,) int64:
      the samples of cell ``keys[k]`` are ``order[starts[k]:starts[k + 1]]``, increasing indices.
    * ``columns`` (nx + 1,) int64: the occupied cells of column i are ``keys[columns[i]:columns[i +
      1]]``, so that a query searches the keys of its few columns, not all of them."""

    xy: np.ndarray
    cell: float
    origin: np.ndarray
    shape: tuple[int, int]
    keys: np.ndarray
    starts: np.ndarray
    order: np.ndarray
    columns: np.ndarray

    @cached_property
    def cell_xy(self) -> np.ndarray:
        """(P, 2) float64: the samples in cell order (``xy[order]``), so that a query reads the
        samples of a cell from consecutive memory."""
        return np.ascontiguousarray(self.xy[self.order])

    @staticmethod
    def build(xy: np.ndarray, cell: float = CELL_M) -> CellIndex:
        """The index of samples ``xy`` (P, 2) metres, all finite; P may be 0."""
        xy = np.ascontiguousarray(np.asarray(xy, dtype=np.float64).reshape(-1, 2))
        if len(xy) == 0:
            empty = np.zeros(0, np.int64)
            one = np.zeros(1, np.int64)
            return CellIndex(xy, cell, np.zeros(2), (0, 0), empty, one, empty, one)
        origin = xy.min(axis=0)
        ij = np.floor((xy - origin) / cell).astype(np.int64)
        nx, ny = int(ij[:, 0].max()) + 1, int(ij[:, 1].max()) + 1
        key = ij[:, 0] * ny + ij[:, 1]
        order = np.argsort(key, kind="stable")  # stable: increasing sample index within a cell
        keys, first = np.unique(key[order], return_index=True)
        starts = np.append(first, len(order)).astype(np.int64)
        columns = np.searchsorted(keys, np.arange(nx + 1, dtype=np.int64) * ny).astype(np.int64)
        return CellIndex(xy, float(cell), origin, (nx, ny), keys, starts, order.astype(np.int64), columns)

    def nearest(self, points: np.ndarray, gate: float) -> np.ndarray:
        """(N,) int64: for each of ``points`` (N, 2) metres, the index of its nearest sample
        within ``gate`` metres (module docstring), -1 where there is none."""
        pts = np.ascontiguousarray(np.asarray(points, dtype=np.float64).reshape(-1, 2))
        out = np.full(len(pts), -1, np.int64)
        if len(self.xy):
            for i in range(len(pts)):
                out[i] = _nearest(pts[i, 0], pts[i, 1], gate * gate, self.arrays)
        return out

    @property
    def arrays(self) -> tuple:
        """The index as the kernels take it (their ``index`` argument)."""
        nx, ny = self.shape
        return (
            self.xy,
            self.cell,
            self.origin[0],
            self.origin[1],
            nx,
            ny,
            self.keys,
            self.starts,
            self.order,
            self.columns,
            self.cell_xy,
        )


@numba.njit(cache=True)
def _nearest(
    px: float,
    py: float,
    gate2: float,
    index: tuple,
    first: bool = False,
) -> int:  # pragma: no cover - compiled
    """The index of the nearest sample to (px, py) with squared distance below ``gate2``, lowest
    index on ties, -1 when none (also for a non-finite point); the cells the gate reaches are
    searched; ``index`` is :attr:`CellIndex.arrays`. With ``first``, the first sample met within
    the gate, whichever it is (for callers that only ask whether there is one)."""
    _, cell, ox, oy, nx, ny, keys, starts, order, columns, cell_xy = index
    if not (math.isfinite(px) and math.isfinite(py)):
        return -1
    # The cells that the square of half-side gate around the point meets (a micrometre wider,
    # so that no rounding of the bounds drops the cell of a sample just inside the gate).
    reach = math.sqrt(gate2) + 1e-6
    fi0 = np.floor((px - reach - ox) / cell)
    fi1 = np.floor((px + reach - ox) / cell)
    fj0 = np.floor((py - reach - oy) / cell)
    fj1 = np.floor((py + reach - oy) / cell)
    # Outside the samples' cells: nothing is within the gate (and the casts stay in range).
    if fi1 < 0 or fi0 >= nx or fj1 < 0 or fj0 >= ny:
        return -1
    i0, i1 = int(max(fi0, 0.0)), int(min(fi1, nx - 1.0))
    j0, j1 = int(max(fj0, 0.0)), int(min(fj1, ny - 1.0))
    best, best_d2 = -1, gate2
    for i in range(i0, i1 + 1):
        # The cells (i, j0..j1) have consecutive keys: one search among column i's finds the
        # first occupied one (or the next column's first, beyond ``last``).
        last = i * ny + j1
        k = _first_at_least(keys, columns[i], columns[i + 1], i * ny + j0)
        while k < keys.shape[0] and keys[k] <= last:
            for t in range(starts[k], starts[k + 1]):
                q = order[t]
                dx = cell_xy[t, 0] - px
                dy = cell_xy[t, 1] - py
                d2 = dx * dx + dy * dy
                if first and d2 < gate2:
                    return q
                if d2 < best_d2 or (d2 == best_d2 and best >= 0 and q < best):
                    best, best_d2 = q, d2
            k += 1
    return best


@numba.njit(cache=True)
def _first_at_least(keys: np.ndarray, lo: int, hi: int, key: int) -> int:  # pragma: no cover
    """The position of the first of the increasing ``keys[lo:hi]`` that is at least ``key``
    (``hi`` when none is)."""
    while lo < hi:
        mid = (lo + hi) // 2
        if keys[mid] < key:
            lo = mid + 1
        else:
            hi = mid
    return lo


@numba.njit(cache=True, inline="always")
def _moved(pts0: np.ndarray, i: int, motion: tuple) -> tuple[float, float]:  # pragma: no cover
    """Point ``i`` of ``pts0`` (n, 2) after ``motion`` = (cos, sin, tx, ty, cx, cy): turned about
    the centre (cx, cy), then shifted by (tx, ty)."""
    c, s, tx, ty, cx, cy = motion
    dx, dy = pts0[i, 0] - cx, pts0[i, 1] - cy
    return c * dx - s * dy + cx + tx, s * dx + c * dy + cy + ty


@numba.njit(cache=True)
def normal_equations(
    pts0: np.ndarray,
    motion: tuple,
    normal: np.ndarray,
    gate2: float,
    robust: float,
    weight: float,
    index: tuple,
) -> tuple[np.ndarray, np.ndarray, int]:  # pragma: no cover - compiled
    """The point-to-line Gauss-Newton terms of points ``pts0`` (n, 2) after ``motion`` (cos, sin,
    tx, ty, cx, cy): ``p = R (pts0 - centre) + centre + t``, each point paired with its nearest
    sample within the gate, residual ``r = normal . (p - sample)``, Jacobian ``J = (n_x, n_y,
    n_y l_x - n_x l_y)`` with lever ``l = p - centre``, Cauchy weight ``weight / (1 + (r /
    robust)^2)``. Returns ``H = sum w J^T J`` (3, 3), ``g = sum w J r`` (3,) and the pairs."""
    xy = index[0]
    cx, cy = motion[4], motion[5]
    H = np.zeros((3, 3))
    g = np.zeros(3)
    k = 0
    J = np.zeros(3)
    for i in range(pts0.shape[0]):
        px, py = _moved(pts0, i, motion)
        q = _nearest(px, py, gate2, index)
        if q < 0:
            continue
        nxq, nyq = normal[q, 0], normal[q, 1]
        r = nxq * (px - xy[q, 0]) + nyq * (py - xy[q, 1])
        J[0], J[1] = nxq, nyq
        J[2] = nyq * (px - cx) - nxq * (py - cy)
        w = weight / (1.0 + (r / robust) ** 2)
        for a in range(3):
            g[a] += w * J[a] * r
            for b in range(3):
                H[a, b] += w * J[a] * J[b]
        k += 1
    return H, g, k


@numba.njit(cache=True)
def residuals(
    pts0: np.ndarray, motion: tuple, normal: np.ndarray, gate2: float, index: tuple
) -> tuple[int, float]:  # pragma: no cover - compiled
    """The points of ``pts0`` (n, 2), moved as in :func:`normal_equations`, that pair with a
    sample within the gate, and the sum of their squared point-to-line residuals (m^2)."""
    xy = index[0]
    k = 0
    ss = 0.0
    for i in range(pts0.shape[0]):
        px, py = _moved(pts0, i, motion)
        q = _nearest(px, py, gate2, index)
        if q >= 0:
            r = normal[q, 0] * (px - xy[q, 0]) + normal[q, 1] * (py - xy[q, 1])
            ss += r * r
            k += 1
    return k, ss


@numba.njit(cache=True)
def near_counts(
    pts: np.ndarray,
    poses: np.ndarray,
    gate2: float,
    index: tuple,
) -> np.ndarray:  # pragma: no cover - compiled
    """(P,) int64: for each pose (x, y, yaw) of ``poses`` (P, 3), how many of ``pts`` (n, 2), moved
    by it (``R(yaw) p + (x, y)``), have a sample within the gate."""
    out = np.zeros(poses.shape[0], np.int64)
    for k in range(poses.shape[0]):
        c, s = math.cos(poses[k, 2]), math.sin(poses[k, 2])
        for i in range(pts.shape[0]):
            px = c * pts[i, 0] - s * pts[i, 1] + poses[k, 0]
            py = s * pts[i, 0] + c * pts[i, 1] + poses[k, 1]
            if _nearest(px, py, gate2, index, True) >= 0:
                out[k] += 1
    return out
