"""The localizer's fast paths give, bit for bit, what their plain formulations give.

Each fast path of the LiDAR stages (a compiled loop, a band instead of the whole image, a scatter
instead of a sort) is compared here with the straightforward numpy / OpenCV code it replaced, on
random inputs that include the awkward cases (points outside the image or not finite, skeletons
touching the image's last row and column, unsorted keyframe sources, ties).
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from interkey.config import Config, with_overrides
from interkey.geo import metric_to_pixel
from interkey.lidar.accumulate import (
    CACHE_CELL_FRACTION,
    FREE_SPACE_BINS,
    KeyframeCache,
    accumulate,
    free_space,
    ground_plane,
    keyframe_points,
    thin_to_cells,
)
from interkey.lidar.detect import harris_corners
from interkey.lidar.imprint import (
    _GUO_HALL,
    _guo_hall,
    crossing_numbers,
    fill_small_holes,
    footprint_mask,
    persistent_pixels,
    pixels,
    prune_spurs,
    rasterize,
    road_surface,
    thin,
)
from interkey.lidar.keyframes import Window
from interkey.lidar.morphology import disk
from interkey.types import Scan


def _plain_rasterize(xy: np.ndarray, m: int, resolution: float) -> np.ndarray:
    img = np.zeros(m * m, dtype=bool)
    if len(xy) == 0:
        return img.reshape(m, m)
    with np.errstate(invalid="ignore"):
        rc = np.floor(metric_to_pixel(xy, m, resolution)).astype(np.int32).T.copy()
    inside = (rc[0].view(np.uint32) < m) & (rc[1].view(np.uint32) < m)
    img[(rc[0] * m + rc[1])[inside]] = True
    return img.reshape(m, m)


def _plain_persistent(xy: np.ndarray, source: np.ndarray, m: int, resolution: float, k: int) -> np.ndarray:
    rc = np.floor(metric_to_pixel(xy, m, resolution)).astype(np.int64)
    inside = (rc[:, 0] >= 0) & (rc[:, 0] < m) & (rc[:, 1] >= 0) & (rc[:, 1] < m)
    idx = (rc[inside, 0] * m + rc[inside, 1]) * (int(source.max()) + 1) + source[inside]
    counts = np.bincount(np.unique(idx) // (int(source.max()) + 1), minlength=m * m)
    return (counts >= k).reshape(m, m)


def _plain_free_space(xyz: np.ndarray, is_road: np.ndarray, max_range_m: float) -> np.ndarray:
    """As free_space with every label counting (a sort by range, then np.unique)."""
    out = np.zeros(FREE_SPACE_BINS, np.float32)
    r2 = xyz[:, 0] ** 2 + xyz[:, 1] ** 2
    keep = (r2 <= max_range_m**2) & (xyz[:, 2] < 0.0)
    pts, road, r = xyz[keep], is_road[keep], np.sqrt(r2[keep])
    b = np.floor((np.arctan2(pts[:, 1], pts[:, 0]) + np.pi) * (FREE_SPACE_BINS / (2 * np.pi)))
    b = np.clip(b.astype(np.int64), 0, FREE_SPACE_BINS - 1)
    order = np.argsort(r)
    bins, first = np.unique(b[order], return_index=True)
    nearest = order[first]
    out[bins] = np.where(road[nearest], r[nearest], 0.0)
    return out


def _plain_harris(skeleton: np.ndarray, cfg: Config, block: int) -> np.ndarray:
    """harris_corners on the whole image."""
    response = cv2.cornerHarris(skeleton.astype(np.float32), block, 3, cfg.lidar.harris_k)
    peak = float(response.max())
    if peak <= 0.0:
        return np.zeros((0, 2))
    strong = (response > cfg.lidar.harris_threshold * peak).astype(np.uint8)
    n, labels = cv2.connectedComponents(strong, connectivity=8)
    rows, cols = pixels(strong)
    lab = labels[rows, cols]
    wgt = response[rows, cols].astype(np.float64)
    total = np.bincount(lab, weights=wgt, minlength=n)[1:]
    r = np.bincount(lab, weights=wgt * (rows + 0.5), minlength=n)[1:] / total
    c = np.bincount(lab, weights=wgt * (cols + 0.5), minlength=n)[1:] / total
    return np.column_stack((r, c))


def _random_skeleton(rng: np.random.Generator, m: int) -> np.ndarray:
    img = np.zeros((m, m), np.uint8)
    for _ in range(int(rng.integers(1, 6))):
        p = rng.integers(0, m, 4)
        cv2.line(img, (int(p[0]), int(p[1])), (int(p[2]), int(p[3])), 1, 1)
    if rng.random() < 0.5:  # a band of rows only, as a straight street gives
        top = int(rng.integers(0, m - 10))
        img[:top] = 0
        img[top + int(rng.integers(1, m // 3)) :] = 0
    if rng.random() < 0.3:  # the last row and column (OpenCV's scalar tail)
        img[-int(rng.integers(1, 30)) :] = 0
        img[-1, -int(rng.integers(1, 40)) :] = 1
    if rng.random() < 0.3:
        img[:, -1] = 1
    return img.astype(bool)


@pytest.mark.parametrize("m", [750, 751, 300])
def test_harris_corners_in_a_band_are_those_of_the_whole_image(m: int) -> None:
    cfg = Config()
    rng = np.random.default_rng(m)
    block = max(3, round(cfg.lidar.harris_block_m / cfg.image.resolution) | 1)
    for _ in range(40):
        sk = _random_skeleton(rng, m)
        got, want = harris_corners(sk, cfg), _plain_harris(sk, cfg, block)
        assert got.shape == want.shape
        assert np.array_equal(got.view(np.uint64), want.view(np.uint64))


@pytest.mark.parametrize("dtype", [np.float32, np.float64, np.int64])
def test_rasterize_is_the_floor_of_metric_to_pixel(dtype: type) -> None:
    rng = np.random.default_rng(0)
    m, res = 101, 0.16
    xy = rng.uniform(-10.0, 10.0, (5000, 2))
    if dtype is np.int64:
        xy = np.round(xy)
    else:
        # Points on pixel boundaries, outside the image, far away and not finite.
        xy[:200] = np.round(xy[:200] / res) * res
        xy[200:210] = [[1e30, 0.0], [0.0, -1e30], [np.nan, 0.0], [0.0, np.inf], [-np.inf, 1.0]] * 2
    xy = xy.astype(dtype)
    assert np.array_equal(rasterize(xy, m, res), _plain_rasterize(xy, m, res))
    assert np.array_equal(rasterize(xy[:, ::-1], m, res), _plain_rasterize(xy[:, ::-1], m, res))
    assert not rasterize(np.zeros((0, 2), dtype), m, res).any()


def test_persistent_pixels_without_a_sort_count_as_the_sort_does() -> None:
    rng = np.random.default_rng(1)
    m, res = 64, 0.5
    xy = rng.uniform(-17.0, 17.0, (20000, 2)).astype(np.float32)
    source = np.sort(rng.integers(0, 21, len(xy))).astype(np.int16)
    for k in (2, 3, 5):
        want = _plain_persistent(xy, source, m, res, k)
        assert np.array_equal(persistent_pixels(xy, source, m, res, k), want)
        # Unsorted sources take the sorting path: the same pixels.
        perm = rng.permutation(len(xy))
        assert np.array_equal(persistent_pixels(xy[perm], source[perm], m, res, k), want)


def test_free_space_without_a_second_sort_is_unchanged() -> None:
    rng = np.random.default_rng(2)
    xyz = rng.normal(0.0, 15.0, (30000, 3)).astype(np.float32)
    # Ties of range within a bin: the first in argsort's order still wins.
    xyz[:100] = xyz[100:200] * np.float32(1.0)
    is_road = rng.random(len(xyz)) < 0.6
    semantic = np.full(len(xyz), 40, np.int64)
    for max_range in (5.0, 30.0):
        got = free_space(xyz, semantic, is_road, max_range)
        assert np.array_equal(got, _plain_free_space(xyz, is_road, max_range))


def test_footprint_band_is_drawn_as_before() -> None:
    """The path's rectangles converted in one call: the pixels of one call per rectangle."""
    m, res, half = 300, 0.16, 1.0
    rng = np.random.default_rng(3)
    path = np.cumsum(rng.normal(0.0, 0.7, (80, 2)), axis=0)
    path[10] = path[9]  # a standstill
    img = np.zeros((m, m), np.uint8)

    def to_cv(xy: np.ndarray) -> np.ndarray:
        rc = metric_to_pixel(np.asarray(xy, dtype=np.float64).reshape(-1, 2), m, res) - 0.5
        return np.round(rc[:, ::-1] * 16.0).astype(np.int32)

    r16 = round(half / res * 16.0)
    for p in to_cv(path):
        cv2.circle(img, (int(p[0]), int(p[1])), r16, 1, thickness=-1, lineType=cv2.LINE_8, shift=4)
    for a, d in zip(path[:-1], np.diff(path, axis=0), strict=True):
        n = np.linalg.norm(d)
        if n > 0:
            side = np.array([-d[1], d[0]]) / n * half
            quad = np.array([a + side, a + d + side, a + d - side, a - side])
            cv2.fillConvexPoly(img, to_cv(quad), 1, lineType=cv2.LINE_8, shift=4)
    assert np.array_equal(footprint_mask(None, path, m, res, half), img.astype(bool))


def _plain_prune_once(sk: np.ndarray, max_length_px: float) -> bool:
    """One pruning pass as a pure-Python walk (the code the compiled walk replaced)."""
    ring = ((-1, 0), (-1, 1), (0, 1), (1, 1), (1, 0), (1, -1), (0, -1), (-1, -1))
    rows, cols = pixels(sk)
    if len(rows) == 0:
        return False
    cn = crossing_numbers(sk, rows, cols)
    branch = np.zeros(sk.shape, dtype=bool)
    branch[rows[cn >= 3], cols[cn >= 3]] = True
    h, w = sk.shape

    def open_neighbours(q: tuple[int, int], seen: set[tuple[int, int]]) -> int:
        return sum(
            1
            for dr, dc in ring
            if 0 <= q[0] + dr < h
            and 0 <= q[1] + dc < w
            and sk[q[0] + dr, q[1] + dc]
            and (q[0] + dr, q[1] + dc) not in seen
        )

    removed = False
    for r0, c0 in zip(rows[cn <= 1].tolist(), cols[cn <= 1].tolist(), strict=True):
        if not sk[r0, c0]:
            continue
        path, seen = [(r0, c0)], {(r0, c0)}
        r, c, length, remove = r0, c0, 0.0, False
        while True:
            nbrs, hit = [], False
            for dr, dc in ring:
                q = (r + dr, c + dc)
                if 0 <= q[0] < h and 0 <= q[1] < w and sk[q] and q not in seen:
                    if branch[q]:
                        hit = True
                        break
                    nbrs.append(q)
            if hit or not nbrs:
                remove = True
                break
            seen.update(nbrs)
            path.extend(nbrs)
            nxt = nbrs[int(np.argmax([open_neighbours(q, seen) for q in nbrs]))] if len(nbrs) > 1 else nbrs[0]
            length += math.hypot(nxt[0] - r, nxt[1] - c)
            if length >= max_length_px:
                break
            r, c = nxt
        if remove:
            pr, pc = zip(*path, strict=True)
            sk[list(pr), list(pc)] = False
            removed = True
    return removed


def test_compiled_spur_pruning_walks_as_the_python_walk_did() -> None:
    rng = np.random.default_rng(4)
    for trial in range(30):
        # Random road surfaces (thick lines, blobs, holes) thinned: spurs, forks, staircases.
        img = np.zeros((160, 160), np.uint8)
        for _ in range(int(rng.integers(2, 7))):
            p = rng.integers(0, 160, 4)
            cv2.line(img, (int(p[0]), int(p[1])), (int(p[2]), int(p[3])), 1, int(rng.integers(1, 12)))
        for _ in range(int(rng.integers(0, 4))):
            cv2.circle(img, tuple(int(v) for v in rng.integers(0, 160, 2)), int(rng.integers(3, 15)), 0, -1)
        sk = thin(img.astype(bool))
        for limit in (3.0, 10.0, 62.5):
            want = sk.copy()
            for _ in range(4):
                if not _plain_prune_once(want, limit):
                    break
            assert np.array_equal(prune_spurs(sk, limit), want), (trial, limit)


def test_accumulate_writes_each_keyframe_as_the_plain_product() -> None:
    """The keyframes moved into one preallocated array: each row is ``p @ A.T + b`` as numpy
    computes it for that keyframe alone."""
    rng = np.random.default_rng(5)

    class Seq:
        name = "exact"

        def __init__(self) -> None:
            yaw = np.cumsum(rng.normal(0.0, 0.05, 5))
            self.odometry = np.stack([np.eye(4)] * 5)
            self.odometry[:, 0, 0] = self.odometry[:, 1, 1] = np.cos(yaw)
            self.odometry[:, 1, 0] = np.sin(yaw)
            self.odometry[:, 0, 1] = -np.sin(yaw)
            self.odometry[:, :3, 3] = np.cumsum(rng.normal(0.0, 3.0, (5, 3)), axis=0)

        def __len__(self) -> int:
            return 5

        def scan(self, k: int) -> Scan:
            n = 3000
            pts = np.c_[rng.uniform(-40, 40, (n, 2)), rng.uniform(-2, 6, n), np.zeros(n)].astype(np.float32)
            return Scan(points=pts, labels=rng.choice(np.array([40, 50, 48], np.uint32), n))

    seq, cfg = Seq(), Config()
    cache = KeyframeCache(seq, cfg)
    cloud = accumulate(seq, Window(centre=2, frames=(0, 1, 2, 3, 4), index=2), cfg, cache=cache)
    T_Lc_O = np.linalg.inv(seq.odometry[2])
    roads, buildings = [], []
    for k in range(5):
        pts = cache.get(seq, k, cfg)
        T = T_Lc_O @ seq.odometry[k]
        A, b = T[:2, :3].astype(np.float32), T[:2, 3].astype(np.float32)
        roads.append(pts.road @ A.T + b)
        buildings.append(pts.building @ A.T + b)
    assert np.array_equal(cloud.road, np.concatenate(roads))
    assert np.array_equal(cloud.building, np.concatenate(buildings))
    assert np.array_equal(cloud.building_source, np.repeat(np.arange(5), [len(b) for b in buildings]))


def _plain_road_surface(raw: np.ndarray, cfg: Config) -> np.ndarray:
    res = cfg.image.resolution
    img = raw.astype(np.uint8)
    img = cv2.morphologyEx(img, cv2.MORPH_CLOSE, disk(round(cfg.lidar.closing_radius_m / res)))
    img = fill_small_holes(img, cfg.lidar.hole_area_m2 / res**2)
    img = cv2.morphologyEx(img, cv2.MORPH_OPEN, disk(round(cfg.lidar.opening_radius_m / res)))
    return img.astype(bool)


def _plain_thin(mask: np.ndarray) -> np.ndarray:
    padded = np.zeros((mask.shape[0] + 2, mask.shape[1] + 2), dtype=np.uint8)
    padded[1:-1, 1:-1] = mask
    _guo_hall(padded, _GUO_HALL)
    return padded[1:-1, 1:-1].astype(bool)


def _random_roads(rng: np.random.Generator, m: int) -> np.ndarray:
    """Thick roads with gaps, holes and speckle, some touching the image's edges."""
    img = np.zeros((m, m), np.uint8)
    for _ in range(int(rng.integers(1, 5))):
        p = rng.integers(-20, m + 20, 4)
        cv2.line(img, (int(p[0]), int(p[1])), (int(p[2]), int(p[3])), 1, int(rng.integers(3, 40)))
    for _ in range(int(rng.integers(0, 6))):
        cv2.circle(img, tuple(int(v) for v in rng.integers(0, m, 2)), int(rng.integers(1, 9)), 0, -1)
    img[rng.random((m, m)) < 0.05] = 0
    if rng.random() < 0.3:
        img[rng.integers(0, m, 30), rng.integers(0, m, 30)] = 1
    return img.astype(bool)


def test_road_surface_and_thinning_of_the_bounding_box_are_those_of_the_whole_image() -> None:
    cfg = Config()
    rng = np.random.default_rng(6)
    for _ in range(25):
        raw = _random_roads(rng, 300)
        surface = road_surface(raw, cfg)
        assert np.array_equal(surface, _plain_road_surface(raw, cfg))
        assert np.array_equal(thin(surface), _plain_thin(surface))
    empty = np.zeros((50, 50), bool)
    assert not road_surface(empty, cfg).any() and not thin(empty).any()


def test_keyframe_points_gathered_by_rows_are_the_masked_points() -> None:
    """keyframe_points against its plain formulation (boolean row masks of the (N, 3) view, the
    range computed twice), on a scan with non-finite and far points."""
    rng = np.random.default_rng(9)
    cfg = with_overrides(Config(), {"lidar": {"veto_labels": (44, 48)}})
    lc = cfg.lidar
    n = 20000
    pts = np.c_[rng.normal(0, 30, (n, 2)), rng.uniform(-2.5, 8.0, n), rng.random(n)].astype(np.float32)
    pts[:5, 0] = [np.nan, np.inf, -np.inf, 1e30, -1e30]
    labels = rng.choice(np.array([40, 44, 48, 50, 0, 1, 70], np.uint32), n) | np.uint32(3 << 16)
    got = keyframe_points(Scan(points=pts, labels=labels), cfg)
    xyz = pts[:, :3]
    semantic = (labels & 0xFFFF).astype(np.int64)
    finite = np.isfinite(xyz).all(axis=1)
    xyz, semantic = xyz[finite], semantic[finite]
    road_mask = np.isin(semantic, lc.road_labels)
    with np.errstate(over="ignore", invalid="ignore"):
        free = free_space(xyz, semantic, road_mask, lc.free_space_max_m)
        near = (xyz[:, 0] ** 2 + xyz[:, 1] ** 2) <= lc.max_range_m**2
    road = xyz[near & road_mask]
    building = xyz[near & np.isin(semantic, lc.building_labels)]
    plane = ground_plane(road)
    building = building[
        building[:, 2]
        > plane[0] * building[:, 0] + plane[1] * building[:, 1] + plane[2] + lc.building_min_height_m
    ]
    cell = cfg.image.resolution * CACHE_CELL_FRACTION
    assert np.array_equal(got.road, thin_to_cells(road, cell))
    assert np.array_equal(got.building, thin_to_cells(building, cell))
    assert np.array_equal(got.ground, thin_to_cells(xyz[near & np.isin(semantic, lc.veto_labels)], cell))
    assert np.array_equal(got.free_range, free)
    assert (got.finite, got.non_finite) == (n - 3, 3)


def test_compiled_crossing_numbers_are_the_numpy_ones() -> None:
    """The compiled crossing numbers against the eight numpy gathers they replaced, on random
    sparse images, every pixel (set or not, at the image's edge too)."""
    rng = np.random.default_rng(3)
    for density in (0.05, 0.3, 0.7):
        img = rng.random((37, 23)) < density
        rows, cols = np.indices(img.shape).reshape(2, -1)
        m_rows, m_cols = img.shape
        ring = []
        for dr, dc in ((-1, 0), (-1, 1), (0, 1), (1, 1), (1, 0), (1, -1), (0, -1), (-1, -1)):
            r, c = rows + dr, cols + dc
            inside = (r >= 0) & (r < m_rows) & (c >= 0) & (c < m_cols)
            ring.append(np.where(inside, img[np.clip(r, 0, m_rows - 1), np.clip(c, 0, m_cols - 1)], False))
        want = sum((~ring[i] & ring[(i + 1) % 8]).astype(np.int64) for i in range(8))
        np.testing.assert_array_equal(crossing_numbers(img, rows, cols), want)
        np.testing.assert_array_equal(crossing_numbers(img.astype(np.uint8), rows, cols), want)


def test_compiled_thinning_to_cells_keeps_numpys_points() -> None:
    """thin_to_cells' compiled cell keys against numpy's (the division in the points' own
    precision, the last point of a cell kept), float32 and float64, points on cell edges too."""
    rng = np.random.default_rng(4)
    for dtype in (np.float32, np.float64):
        pts = rng.uniform(-60.0, 60.0, (20000, 3)).astype(dtype)
        pts[:500, :2] = np.round(pts[:500, :2] / 0.08) * 0.08  # on the cell edges
        ix = np.floor(pts[:, 0] / 0.08).astype(np.int64)
        iy = np.floor(pts[:, 1] / 0.08).astype(np.int64)
        ix -= ix.min()
        iy -= iy.min()
        key = ix * (iy.max() + 1) + iy
        owner = np.empty(int(key.max()) + 1, np.int64)
        owner[key] = np.arange(len(key))
        want = pts[owner[key] == np.arange(len(key))].astype(np.float32)
        assert np.array_equal(thin_to_cells(pts, 0.08), want)


@pytest.mark.parametrize("fill", [True, False])
def test_keyframe_points_of_a_float64_scan_without_footprint_are_the_masked_points(fill: bool) -> None:
    """The compiled classification compares ranges in the points' own precision, as numpy does
    with a Python float, and keeps no free space where the footprint is not filled."""
    rng = np.random.default_rng(17)
    cfg = with_overrides(Config(), {"lidar": {"fill_footprint": fill}})
    lc = cfg.lidar
    n = 5000
    # Ranges straddling the limit by less than float32's spacing there.
    r = lc.max_range_m + rng.choice([-1e-6, 0.0, 1e-6, -3.0, 3.0], n)
    a = rng.uniform(-np.pi, np.pi, n)
    pts = np.c_[r * np.cos(a), r * np.sin(a), rng.uniform(-2.0, 6.0, n), rng.random(n)]
    labels = rng.choice(np.array([40, 50], np.uint32), n)
    got = keyframe_points(Scan(points=pts, labels=labels), cfg)
    near = (pts[:, 0] ** 2 + pts[:, 1] ** 2) <= lc.max_range_m**2
    road = pts[near & (labels == 40), :3]
    cell = cfg.image.resolution * CACHE_CELL_FRACTION
    assert np.array_equal(got.road, thin_to_cells(road, cell))
    assert len(got.free_range) == (FREE_SPACE_BINS if fill else 0)
