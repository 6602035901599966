"""OSM Context (Cho, Kim, Lee and Ryu, RA-L 2022): global localization of single LiDAR scans on
OpenStreetMap buildings, without a prior LiDAR map -- the localization baseline of Table IV.

The method, as its paper and its authors' released code define it:

* **Descriptor** -- ``bins`` (360) one-degree directions around a position. Direction ``j`` points
  at ``j * 360 / bins`` degrees, counter-clockwise from the x axis of the frame: east in the map
  frame G, forward in the vehicle frame L (``atan2(y, x)``). The value is the range (metres) to
  the nearest building in that direction, 0 when there is none within ``max_range_m`` (50 m).

  * OSM side (:func:`osm_descriptors`): a ray from the grid pose along direction j, cut with every
    edge of every building polygon ring; the nearest crossing counts.
  * LiDAR side (:func:`lidar_descriptor`): the building points of a scan (semantic labels), binned
    by azimuth into bins centred on the directions (bin j covers ``[j - 1/2, j + 1/2)`` degrees);
    a bin holds the smallest horizontal range of its points.
* **Rotation-invariant descriptor** (:func:`rotation_invariant`) -- the histogram of the ranges
  in ``histogram_bin_m`` (5 m) bins: a range r > 0 falls in bin ``ceil(r / 5)`` (1-based), so
  10 bins (0, 5], (5, 10], ... (45, 50]; empty directions are not counted.
* **OSM poses** (:func:`road_grid`) -- positions every ``grid_step_m`` (1 m) along the road
  centrelines. The authors' release samples *every* line of its roads file whatever its highway
  type (their KITTI 02 grid runs along steps and footpaths too); ``grid_roads = "all"`` (every
  highway way of the map) is that rule and the default; ``drive`` and ``paper`` restrict the grid
  to the road presets of :mod:`interkey.osm.graph`.
* **Localization of one scan** (:func:`localize`) -- stage 1 ranks every OSM pose by the L1
  distance of the rotation-invariant descriptors and keeps the best ``candidates`` (200); stage 2
  compares the full descriptors under every circular shift with the L1 distance (sum of absolute
  range differences, metres; the distance of the released code) and returns the candidate and
  shift with the smallest distance. Ties go to the better stage-1 rank, then to the smaller
  shift; stage-1 ties go to the lower pose index (a stable sort, as in the release).
* **Pose** -- the best candidate's position, and the yaw of the best shift: a query descriptor
  ``q`` matches ``m`` shifted by ``s`` when ``q[j] ~ m[(j + s) mod bins]``, so the sensor's x axis
  points at ``s * 360 / bins`` degrees in G.

* **A sequence** (:func:`localize_sequence`) -- every keyframe (the keyframes every method of the
  library takes) by its own scan, the pose carried by odometry to the frames in between.

The search is exact. Stage 2 skips candidates that cannot win: the L1 distance of the sorted
range vectors is a lower bound of the L1 distance under any permutation of the bins, shifts
included, so a candidate whose bound exceeds the best distance found is never shifted; within a
candidate, a shift whose block sums already differ by more than the best distance is skipped.

The configuration is :class:`interkey.config.OsmContextConfig` (section ``osm_context``). See
``docs/osm_context.md`` for the reproduction from the authors' released real-scan descriptors.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numba
import numpy as np
import shapely

from ..config import Config, OsmContextConfig, RoadsConfig
from ..errors import MapError
from ..geo import SE2
from ..lidar.keyframes import sequence_keyframes
from ..osm.graph import keeps
from ..pose import Fix, track
from ..progress import ProgressFn
from ..types import MapData, RoadGraph, Scan, ScanSequence

# ---------------------------------------------------------------------------------------------
# The OSM poses
# ---------------------------------------------------------------------------------------------


def road_grid(roads: RoadGraph, cfg: OsmContextConfig) -> np.ndarray:
    """(P, 2) float64 positions in G (metres) every ``grid_step_m`` along the roads of
    ``cfg.grid_roads``: every node of those roads once, and each segment split into
    ``ceil(length / step)`` equal parts. Order: segment by segment, as the graph stores them.

    Raises :class:`MapError` when the rule keeps no road."""
    if cfg.grid_roads == "all":
        way_ok = np.ones(len(roads.ways), dtype=bool)
    else:
        preset = RoadsConfig(preset=cfg.grid_roads)
        way_ok = np.array([keeps(w, preset) for w in roads.ways], dtype=bool)
    edges = roads.edges[way_ok[roads.edge_way]] if roads.n_edges else roads.edges
    if len(edges) == 0:
        raise MapError(f"the map has no roads for an OSM Context pose grid ('{cfg.grid_roads}' roads)")
    a, b = roads.xy[edges[:, 0]], roads.xy[edges[:, 1]]
    parts = np.maximum(1, np.ceil(np.hypot(*(b - a).T) / cfg.grid_step_m - 1e-9)).astype(np.int64)
    seg = np.repeat(np.arange(len(edges)), parts + 1)
    first = np.cumsum(parts + 1) - (parts + 1)
    t = (np.arange(len(seg)) - first[seg]) / parts[seg]
    xy = a[seg] + (b - a)[seg] * t[:, None]
    # Shared nodes appear once per segment with bit-identical coordinates: keep the first.
    _, keep = np.unique(xy, axis=0, return_index=True)
    return xy[np.sort(keep)]


# ---------------------------------------------------------------------------------------------
# Descriptors
# ---------------------------------------------------------------------------------------------


def building_edges(data: MapData) -> np.ndarray:
    """(E, 4) float64 ``ax, ay, bx, by``: every edge of every ring (outer and inner) of the map's
    building polygons, metres in G."""
    polys = [b.polygon for b in data.buildings]
    if not polys:
        return np.zeros((0, 4))
    parts = shapely.get_parts(np.asarray(polys, dtype=object))
    rings = np.concatenate(
        [shapely.get_exterior_ring(parts)]
        + [
            shapely.get_interior_ring(parts, i)
            for i in range(int(shapely.get_num_interior_rings(parts).max()))
        ]
    )
    rings = rings[~shapely.is_missing(rings)]
    coords, ring = shapely.get_coordinates(rings, return_index=True)
    same = ring[1:] == ring[:-1]
    seg = np.column_stack((coords[:-1][same], coords[1:][same]))
    return seg[np.any(seg[:, :2] != seg[:, 2:], axis=1)]


def osm_descriptors(edges: np.ndarray, poses_xy: np.ndarray, cfg: OsmContextConfig) -> np.ndarray:
    """Full OSM descriptors of the poses: (P, bins) float32 ranges in metres, 0 where no edge of
    ``edges`` ((E, 4) from :func:`building_edges`, metres in G) lies within ``max_range_m`` along
    that direction. ``poses_xy`` is (P, 2) metres in G; directions are counter-clockwise from east.

    Edges are binned into a grid of ``max_range_m`` cells, so each pose visits only the 3 x 3
    cells around it, and each edge is cut only with the rays of its angular span."""
    poses = np.ascontiguousarray(np.asarray(poses_xy, dtype=np.float64).reshape(-1, 2))
    out = np.zeros((len(poses), cfg.bins), dtype=np.float32)
    edges = np.asarray(edges, dtype=np.float64).reshape(-1, 4)
    edges = np.ascontiguousarray(edges[np.any(edges[:, :2] != edges[:, 2:], axis=1)])
    if len(poses) == 0 or len(edges) == 0:
        return out
    cell = float(cfg.max_range_m)
    lo = np.minimum(edges[:, :2], edges[:, 2:]).min(axis=0) - cell
    hi = np.maximum(edges[:, :2], edges[:, 2:]).max(axis=0) + cell
    shape = np.maximum(1, np.ceil((hi - lo) / cell).astype(np.int64))
    start, items = _edge_grid(edges, lo, cell, shape)
    angles = np.arange(cfg.bins) * cfg.step_rad
    _cast_rays(
        poses, edges, start, items, lo, cell, shape,
        np.cos(angles), np.sin(angles), float(cfg.max_range_m), out,
    )  # fmt: skip
    return out


def _edge_grid(
    edges: np.ndarray, lo: np.ndarray, cell: float, shape: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """CSR lists of the edges whose bounding box touches each grid cell (row-major over x, y):
    cell c holds ``items[start[c]:start[c + 1]]``."""
    i0 = np.floor((np.minimum(edges[:, 0], edges[:, 2]) - lo[0]) / cell).astype(np.int64)
    i1 = np.floor((np.maximum(edges[:, 0], edges[:, 2]) - lo[0]) / cell).astype(np.int64)
    j0 = np.floor((np.minimum(edges[:, 1], edges[:, 3]) - lo[1]) / cell).astype(np.int64)
    j1 = np.floor((np.maximum(edges[:, 1], edges[:, 3]) - lo[1]) / cell).astype(np.int64)
    ni, nj = i1 - i0 + 1, j1 - j0 + 1
    count = ni * nj
    e = np.repeat(np.arange(len(edges)), count)
    k = np.arange(len(e)) - np.repeat(np.cumsum(count) - count, count)
    cells = (i0[e] + k // nj[e]) * shape[1] + (j0[e] + k % nj[e])
    order = np.argsort(cells, kind="stable")
    start = np.searchsorted(cells[order], np.arange(int(shape[0] * shape[1]) + 1))
    return start.astype(np.int64), e[order].astype(np.int64)


@numba.njit(cache=True, parallel=True)
def _cast_rays(poses, edges, start, items, lo, cell, shape, cos_t, sin_t, rmax, out):  # pragma: no cover
    n_bins = cos_t.shape[0]
    step = 2.0 * math.pi / n_bins
    for p in numba.prange(poses.shape[0]):
        x, y = poses[p, 0], poses[p, 1]
        best = np.full(n_bins, np.inf)
        ci = int((x - lo[0]) // cell)
        cj = int((y - lo[1]) // cell)
        for i in range(max(ci - 1, 0), min(ci + 2, shape[0])):
            for j in range(max(cj - 1, 0), min(cj + 2, shape[1])):
                c = i * shape[1] + j
                for k in range(start[c], start[c + 1]):
                    e = items[k]
                    ax, ay = edges[e, 0] - x, edges[e, 1] - y
                    bx, by = edges[e, 2] - x, edges[e, 3] - y
                    ex, ey = bx - ax, by - ay
                    # Nearest point of the segment to the pose: skip edges out of range.
                    t = min(1.0, max(0.0, -(ax * ex + ay * ey) / (ex * ex + ey * ey)))
                    if (ax + t * ex) ** 2 + (ay + t * ey) ** 2 >= rmax * rmax:
                        continue
                    ta = math.atan2(ay, ax)
                    span = math.atan2(by, bx) - ta
                    if span > math.pi:
                        span -= 2.0 * math.pi
                    elif span < -math.pi:
                        span += 2.0 * math.pi
                    if span < 0.0:
                        ta += span
                        span = -span
                    # Rays whose direction lies in the edge's (shorter) angular span hit its line
                    # between the end points, in front of the pose.
                    num = ax * ey - ay * ex
                    for r in range(math.ceil(ta / step), math.floor((ta + span) / step) + 1):
                        b = r % n_bins
                        den = cos_t[b] * ey - sin_t[b] * ex
                        if den != 0.0:
                            d = num / den
                            if 0.0 < d < best[b]:
                                best[b] = d
        for b in range(n_bins):
            if best[b] < rmax:
                out[p, b] = best[b]


def lidar_descriptor(points: np.ndarray, cfg: OsmContextConfig) -> np.ndarray:
    """Full LiDAR descriptor of one scan's (or one accumulated cloud's) building points.

    ``points`` is (N, >= 2) in the vehicle frame L (x forward, y left; only x and y are read),
    metres: the caller keeps the points labelled building. Returns (bins,) float32: per direction
    the smallest horizontal range of a point in its bin, 0 when none lies within ``max_range_m``."""
    p = np.asarray(points, dtype=np.float64)
    out = np.full(cfg.bins, np.inf)
    if p.size:
        p = p.reshape(len(p), -1)
        p = p[np.isfinite(p[:, :2]).all(axis=1)]  # a NaN would be cast to a bin index
        r = np.hypot(p[:, 0], p[:, 1])
        b = np.floor(np.mod(np.arctan2(p[:, 1], p[:, 0]) / cfg.step_rad + 0.5, cfg.bins)).astype(np.int64)
        ok = (r > 0) & (r <= cfg.max_range_m)
        np.minimum.at(out, b[ok] % cfg.bins, r[ok])
    return np.where(np.isfinite(out), out, 0.0).astype(np.float32)


def rotation_invariant(descriptors: np.ndarray, cfg: OsmContextConfig) -> np.ndarray:
    """(P, bins) ranges -> (P, histogram_bins) int32 counts: range r > 0 falls in the 0-based bin
    ``ceil(r / histogram_bin_m) - 1`` (ranges beyond the last bin go to the last bin)."""
    d = np.asarray(descriptors, dtype=np.float64)
    d = d.reshape(-1, d.shape[-1])
    n = cfg.histogram_bins
    rows, cols = np.nonzero(d > 0)
    k = np.clip(np.ceil(d[rows, cols] / cfg.histogram_bin_m).astype(np.int64) - 1, 0, n - 1)
    return np.bincount(rows * n + k, minlength=len(d) * n).reshape(len(d), n).astype(np.int32)


# ---------------------------------------------------------------------------------------------
# The map of OSM poses and the two-stage search
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class OsmContextMap:
    """The OSM side, built once per map.

    * ``xy`` (P, 2) float64 -- the OSM poses, metres in G.
    * ``descriptors`` (P, bins) float32 -- full OSM descriptors (metres, 0 = no building).
    * ``histograms`` (P, histogram_bins) int32 -- their rotation-invariant descriptors.
    * ``sorted_rows`` (P, bins) float32 -- each descriptor sorted ascending (stage 2's bound).
    """

    xy: np.ndarray
    descriptors: np.ndarray
    histograms: np.ndarray
    sorted_rows: np.ndarray
    config: OsmContextConfig

    def __len__(self) -> int:
        return len(self.xy)

    @staticmethod
    def from_descriptors(xy: np.ndarray, descriptors: np.ndarray, cfg: OsmContextConfig) -> OsmContextMap:
        """The map of given (P, 2) poses (metres, G) and their (P, bins) descriptors."""
        d = np.ascontiguousarray(descriptors, dtype=np.float32).reshape(-1, cfg.bins)
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        return OsmContextMap(xy, d, rotation_invariant(d, cfg), np.sort(d, axis=1), cfg)


def build_map(data: MapData, cfg: OsmContextConfig, *, poses_xy: np.ndarray | None = None) -> OsmContextMap:
    """OSM descriptors of ``data``'s buildings at the poses of :func:`road_grid` (or at the given
    (P, 2) ``poses_xy``, metres in G)."""
    xy = road_grid(data.roads, cfg) if poses_xy is None else np.asarray(poses_xy, dtype=np.float64)
    return OsmContextMap.from_descriptors(xy, osm_descriptors(building_edges(data), xy, cfg), cfg)


@dataclass(frozen=True)
class OsmContextResult:
    """The two-stage search for Q query descriptors.

    * ``index`` (Q,) int64 -- the best OSM pose (row of the map).
    * ``shift`` (Q,) int64 -- its best circular shift s; ``yaw`` = s * 2 pi / bins.
    * ``distance`` (Q,) float64 -- its stage-2 L1 distance, metres.
    * ``candidates`` (Q, K) int64 -- stage 1's ranking (best first).
    * ``xy`` (Q, 2), ``yaw`` (Q,) -- the estimated poses in G (metres, radians in [-pi, pi)).
    """

    index: np.ndarray
    shift: np.ndarray
    distance: np.ndarray
    candidates: np.ndarray
    xy: np.ndarray
    yaw: np.ndarray


def stage1(query_hist: np.ndarray, map_hist: np.ndarray, k: int) -> np.ndarray:
    """(Q, h) and (P, h) integer histograms -> (Q, min(k, P)) int64 indices of the k poses of
    smallest L1 distance, best first, ties in index order."""
    q = np.ascontiguousarray(np.asarray(query_hist, dtype=np.int32).reshape(-1, map_hist.shape[1]))
    m = np.ascontiguousarray(np.asarray(map_hist, dtype=np.int32))
    out = np.empty((len(q), min(int(k), len(m))), dtype=np.int64)
    if len(q) and len(m):
        _stage1(q, m, out)
    return out


@numba.njit(cache=True, inline="always")
def _l1(a, b):  # pragma: no cover
    """sum_j |a[j] - b[j]| of two equally long vectors, in a's type."""
    s = a.dtype.type(0)
    for j in range(a.shape[0]):
        s += abs(a[j] - b[j])
    return s


@numba.njit(cache=True, parallel=True)
def _stage1(q, m, out):  # pragma: no cover
    n_map = m.shape[0]
    k = out.shape[1]
    for i in numba.prange(q.shape[0]):
        d = np.zeros(n_map, dtype=np.int64)
        for j in range(n_map):
            d[j] = _l1(q[i], m[j])
        # Distances are small integers: a counting pass finds the k-th smallest, so the top k
        # come out in (distance, index) order without sorting every pose.
        counts = np.zeros(d.max() + 2, dtype=np.int64)
        for j in range(n_map):
            counts[d[j] + 1] += 1
        offset = np.cumsum(counts)
        for j in range(n_map):
            pos = offset[d[j]]
            if pos < k:
                out[i, pos] = j
            offset[d[j]] = pos + 1


def stage2(
    query: np.ndarray, map_desc: np.ndarray, candidates: np.ndarray, *, map_sorted: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Full-descriptor search over the stage-1 candidates.

    ``query`` (Q, bins), ``map_desc`` (P, bins) float32 ranges, ``candidates`` (Q, K) int64 rows of
    ``map_desc`` in stage-1 order; ``map_sorted`` optionally the rows of ``map_desc`` sorted
    ascending (reused across calls). Returns the best candidate row (Q,) int64, its shift (Q,)
    int64 and its distance (Q,) float64 (``min_s sum_j |q[j] - m[(j + s) mod bins]|``)."""
    q = np.ascontiguousarray(np.asarray(query, dtype=np.float32).reshape(-1, map_desc.shape[1]))
    m = np.ascontiguousarray(map_desc, dtype=np.float32)
    ms = np.sort(m, axis=1) if map_sorted is None else map_sorted
    cand = np.ascontiguousarray(candidates, dtype=np.int64).reshape(len(q), -1)
    index = np.full(len(q), -1, dtype=np.int64)
    shift = np.zeros(len(q), dtype=np.int64)
    dist = np.full(len(q), np.inf)
    if len(q) and cand.shape[1]:
        _stage2(q, np.sort(q, axis=1), m, ms, cand, index, shift, dist)
    return index, shift, dist


_BLOCKS = (60, 12)
"""Bins per block of stage 2's per-shift lower bounds, coarse to fine."""
_SLACK = 1e-9
"""Relative margin by which a lower bound must exceed the best distance before a candidate or a
shift is skipped (rounding of the float64 sums cannot then skip a winner)."""


@numba.njit(cache=True, parallel=True)
def _stage2(q, qs, m, ms, cand, index, shift, dist):  # pragma: no cover
    n = q.shape[1]
    k = cand.shape[1]
    for i in numba.prange(q.shape[0]):
        # Candidate bound: L1 of the sorted vectors (no permutation of the bins does better).
        bound = np.empty(k, dtype=np.float64)
        for c in range(k):
            bound[c] = _l1(qs[i].astype(np.float64), ms[cand[i, c]])
        order = np.argsort(bound, kind="mergesort")
        # Shift bounds: sum over blocks of |block sum of q - block sum of the shifted m|.
        q_prefix = np.zeros(n + 1)
        for j in range(n):
            q_prefix[j + 1] = q_prefix[j] + q[i, j]
        ring = np.empty(2 * n, dtype=np.float64)
        prefix = np.zeros(2 * n + 1)
        best, best_rank, best_shift = np.inf, k, 0
        for o in range(k):
            rank = order[o]
            if bound[rank] > best * (1.0 + _SLACK):
                break  # bounds ascend: no later candidate can win either
            row = cand[i, rank]
            for j in range(n):
                ring[j] = m[row, j]
                ring[j + n] = m[row, j]
            for j in range(2 * n):
                prefix[j + 1] = prefix[j] + ring[j]
            for s in range(n):
                if _block_bound(q_prefix, prefix, s, _BLOCKS[0]) > best * (1.0 + _SLACK):
                    continue
                if _block_bound(q_prefix, prefix, s, _BLOCKS[1]) > best * (1.0 + _SLACK):
                    continue
                acc = 0.0
                for j in range(n):
                    acc += abs(np.float64(q[i, j]) - ring[j + s])
                if acc < best or (acc == best and rank < best_rank):
                    best, best_rank, best_shift = acc, rank, s
        index[i] = cand[i, best_rank]
        shift[i] = best_shift
        dist[i] = best


@numba.njit(cache=True, inline="always")
def _block_bound(q_prefix, m_prefix, s, block):  # pragma: no cover
    """Lower bound of sum_j |q[j] - m[j + s]| from block sums (prefix sums of q and of m twice)."""
    n = q_prefix.shape[0] - 1
    lb = 0.0
    for lo in range(0, n, block):
        hi = min(lo + block, n)
        lb += abs((q_prefix[hi] - q_prefix[lo]) - (m_prefix[s + hi] - m_prefix[s + lo]))
    return lb


def localize(osm_map: OsmContextMap, query: np.ndarray) -> OsmContextResult:
    """Localize Q scans by their full LiDAR descriptors ``query`` (Q, bins) (or one (bins,)) on
    ``osm_map``: stage 1 on the rotation-invariant descriptors, stage 2 on the full ones."""
    cfg = osm_map.config
    q = np.asarray(query, dtype=np.float32).reshape(-1, cfg.bins)
    cand = stage1(rotation_invariant(q, cfg), osm_map.histograms, cfg.candidates)
    index, shift, dist = stage2(q, osm_map.descriptors, cand, map_sorted=osm_map.sorted_rows)
    yaw = np.mod(shift * cfg.step_rad + math.pi, 2.0 * math.pi) - math.pi
    return OsmContextResult(index, shift, dist, cand, osm_map.xy[index], yaw)


# ---------------------------------------------------------------------------------------------
# A LiDAR sequence
# ---------------------------------------------------------------------------------------------


def scan_descriptor(scan: Scan, building_labels: Sequence[int], cfg: OsmContextConfig) -> np.ndarray:
    """(bins,) float32 LiDAR descriptor of one scan's points whose semantic label is one of
    ``building_labels`` (the raw SemanticKITTI ids of ``cfg.lidar.building_labels``; predicted
    labels, as the authors used RangeNet++'s)."""
    keep = np.isin(scan.semantic, np.asarray(building_labels, dtype=np.int64))
    return lidar_descriptor(scan.points[keep, :2], cfg)


@dataclass(frozen=True)
class OsmContextRun:
    """OSM Context on one sequence.

    * ``keyframes`` (F,) int64 -- the localized frames (the sequence's keyframes).
    * ``search`` -- the two-stage search of their descriptors (:class:`OsmContextResult`).
    * ``poses`` (N, 3) float64 -- x, y (metres, G), yaw (radians) of every frame: the estimate
      of its latest keyframe carried by odometry (NaN before the first keyframe).
    * ``source`` (N,) int64 -- the keyframe (index into ``keyframes``) behind each pose; -1: none.
    """

    keyframes: np.ndarray
    search: OsmContextResult
    poses: np.ndarray
    source: np.ndarray


def localize_sequence(
    seq: ScanSequence,
    osm_map: OsmContextMap,
    cfg: Config,
    *,
    known: Mapping[int, np.ndarray] | None = None,
    progress: ProgressFn | None = None,
) -> OsmContextRun:
    """Localize every keyframe of ``seq`` on its own, by its scan alone, as OSM Context localizes
    every frame; between keyframes the pose is carried by odometry from the latest keyframe's
    estimate (:func:`interkey.pose.track`), so each frame's estimate rests on one scan and at
    most ``cfg.keyframes.distance_m`` of odometry.

    Reads ``cfg.keyframes`` (the keyframes every method takes: :func:`sequence_keyframes`),
    ``cfg.lidar.building_labels`` and ``cfg.osm_context``. ``known`` maps frames to descriptors
    already computed (from scans read by another method); the other keyframes' scans are read."""
    keyframes = sequence_keyframes(seq, cfg.keyframes)
    known = known or {}
    desc = np.zeros((len(keyframes), cfg.osm_context.bins), dtype=np.float32)
    for i, k in enumerate(keyframes):
        d = known.get(int(k))
        if d is None:
            d = scan_descriptor(seq.scan(int(k)), cfg.lidar.building_labels, cfg.osm_context)
        desc[i] = d
        if progress is not None:
            progress(i + 1, len(keyframes))
    search = localize(osm_map, desc)
    fixes = [
        Fix(query=i, centre=int(k), available=int(k), T_G_Lc=SE2(float(x), float(y), float(yaw)))
        for i, (k, (x, y), yaw) in enumerate(zip(keyframes, search.xy, search.yaw, strict=True))
    ]
    poses, source = track(fixes, seq.odometry, causal=True)
    return OsmContextRun(keyframes=keyframes, search=search, poses=poses, source=source)
