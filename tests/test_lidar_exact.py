"""The localizer's fast paths give, bit for bit, what their plain formulations give.

Each fast path of the LiDAR stages (a compiled loop, a band instead of the whole image, a scatter
instead of a sort) is compared here with the straightforward numpy / OpenCV code it replaced, on
random inputs that include the awkward cases (points outside the image or not finite, skeletons
touching the image's last row and column, unsorted keyframe sources, ties).
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from interkey.config import Config
from interkey.geo import metric_to_pixel
from interkey.lidar.accumulate import FREE_SPACE_BINS, free_space
from interkey.lidar.detect import harris_corners
from interkey.lidar.imprint import footprint_mask, persistent_pixels, pixels, rasterize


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
