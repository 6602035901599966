"""Top-view road and building imprints of an accumulated cloud (Sec. III-B1, III-B3).

Road: the accumulated road points are rasterised, the road surface inferred by a morphological
closing, filling of small enclosed holes, and an opening, then thinned to a one-pixel centreline
whose short spurs are pruned. Building: the accumulated building points rasterised as they are.
Every imprint is M x M, centred on and aligned with L_c, laid out by
:func:`interkey.geo.metric_to_pixel` (the only metric <-> pixel mapping).

Choices where the paper is silent (see ``docs/lidar.md``):

* The vehicle's own footprint is road (``cfg.lidar.fill_footprint``, beyond the paper): the
  free-space polygons of the keyframes and a band of ``vehicle_half_width_m`` along the path
  driven within the window (:func:`footprint_mask`) are added to the raw road raster before the
  surface is inferred, so that the sensor's blind ring does not split a junction's surface.

* Ground the sensor saw as another class is not paved (``cfg.lidar.veto_labels``, beyond the
  paper): after the closing, a pixel around which the points of those labels (parking, sidewalk,
  other ground, terrain) outnumber the road points leaves the surface (:func:`ground_veto`). The
  closing and the hole filling are for ground nobody saw; between the blobs of a forecourt that
  the segmentation reads as road they would pave an apron the opening cannot remove, whose
  centreline is a side road OSM does not have.
* Holes of the closed surface smaller than ``cfg.lidar.hole_area_m2`` (cars, occlusion shadows)
  are filled before the opening: the centreline would otherwise loop around each one, and each
  loop makes two false branch points.
* Thinning is Guo-Hall's two-subiteration algorithm (8-connected, one pixel wide), implemented
  with a work list in numba: skimage's ``skeletonize`` rescans the whole image once per peeled
  layer, ~50 ms for a 750 x 750 imprint with 7 m wide roads, most of the per-keyframe budget.
* Spurs -- centreline pieces from an end point to a branch point shorter than
  ``cfg.lidar.spur_length_m`` (10 m) -- are pruned, repeatedly, since pruning both tines of a
  fork leaves its stem as a new spur. Thinning sends a spur from the centreline to every bump
  and corner of the surface outline and forks it at the square end of the accumulated road;
  each spur makes a false branch point. Such spurs reach about half the surface width, which
  with parking lanes is 6-8 m, so the limit is R^i: a side road seen over less than that could
  not make a branch of the descriptor (Sec. III-C1) anyway.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numba
import numpy as np

from ..config import Config
from ..geo import metric_to_pixel, pixels
from . import morphology
from .accumulate import Cloud

# Neighbour offsets in cyclic order N, NE, E, SE, S, SW, W, NW (row, col).
_RING = ((-1, 0), (-1, 1), (0, 1), (1, 1), (1, 0), (1, -1), (0, -1), (-1, -1))


@dataclass(frozen=True)
class LidarImprints:
    """The images of one window, (M, M) bool each, frame L_c (see the module docstring).

    * ``raw_road`` -- pixels holding at least one road point.
    * ``surface`` -- the inferred road surface (from ``raw_road`` and ``footprint``).
    * ``skeleton`` -- the pruned one-pixel centreline: the road imprint I^pr_c.
    * ``building`` -- the building imprint I^pb_c.
    * ``resolution`` -- metres per pixel.
    * ``footprint`` -- the vehicle's footprint added as road (:func:`footprint_mask`); ``None``
      when the footprint is not filled.
    """

    raw_road: np.ndarray
    surface: np.ndarray
    skeleton: np.ndarray
    building: np.ndarray
    resolution: float
    footprint: np.ndarray | None = None

    @property
    def size(self) -> int:
        return int(self.skeleton.shape[0])


def _as_points(xy: np.ndarray) -> np.ndarray:
    """(N, 2) points as a C-contiguous float32 or float64 array (other dtypes become float64, as
    :func:`~interkey.geo.metric_to_pixel` converts them), so the kernels compile twice at most."""
    xy = np.asarray(xy).reshape(-1, 2)
    if xy.dtype not in (np.float32, np.float64):
        xy = xy.astype(np.float64)
    return np.ascontiguousarray(xy)


@numba.njit(cache=True)
def _pixel_index(x: float, y: float, m: int, resolution: float) -> int:  # pragma: no cover - compiled
    """Flat index row * m + col of the pixel holding metric point (x, y), -1 outside the image:
    the floor of :func:`~interkey.geo.metric_to_pixel`'s (row, col), computed with the same
    float64 operations in the same order (so the same pixel to the last bit)."""
    half = m / 2.0
    r = np.floor(half - np.float64(y) / resolution)
    c = np.floor(half + np.float64(x) / resolution)
    # NaN fails both comparisons: outside, as its integer cast was before.
    if 0.0 <= r < m and 0.0 <= c < m:
        return int(r) * m + int(c)
    return -1


@numba.njit(cache=True)
def _rasterize(xy: np.ndarray, m: int, resolution: float, img: np.ndarray) -> None:  # pragma: no cover
    """Set the flat (M * M,) bool ``img`` at the pixel of every point of ``xy`` (N, 2) metres."""
    for i in range(xy.shape[0]):
        k = _pixel_index(xy[i, 0], xy[i, 1], m, resolution)
        if k >= 0:
            img[k] = True


def rasterize(xy: np.ndarray, m: int, resolution: float) -> np.ndarray:
    """(N, 2) metric points (x, y) of an imprint's frame -> (M, M) bool, True where a pixel holds
    a point; points outside the image are dropped."""
    img = np.zeros(m * m, dtype=bool)
    if len(xy) == 0:
        return img.reshape(m, m)
    # One compiled pass: the numpy version's float64 copies and index arrays of a window's
    # ~400 000 road points took 5 ms.
    _rasterize(_as_points(xy), m, resolution, img)
    return img.reshape(m, m)


@numba.njit(cache=True)
def _count(xy: np.ndarray, m: int, resolution: float, counts: np.ndarray) -> None:  # pragma: no cover
    """Add 1 to the flat (M * M,) int32 ``counts`` at the pixel of every point of ``xy`` (N, 2)."""
    for i in range(xy.shape[0]):
        k = _pixel_index(xy[i, 0], xy[i, 1], m, resolution)
        if k >= 0:
            counts[k] += 1


def point_counts(xy: np.ndarray, m: int, resolution: float) -> np.ndarray:
    """(N, 2) metric points of an imprint's frame -> (M, M) int32: the points on each pixel."""
    counts = np.zeros(m * m, dtype=np.int32)
    if len(xy):
        _count(_as_points(xy), m, resolution, counts)
    return counts.reshape(m, m)


VETO_BOX_M = 0.5
"""The road and the vetoing points are counted over a box of about this side around each pixel
(3 pixels at 0.16 m): a single pixel holds a handful of points of one keyframe, too few to outvote."""


def ground_veto(road_counts: np.ndarray, ground_counts: np.ndarray, resolution: float) -> np.ndarray:
    """(M, M) bool: the pixels around which the points of the ground of another class than road
    (``ground_counts``, (M, M) int32 per pixel, :func:`point_counts`) outnumber the road points
    (``road_counts``), both summed over a box of :data:`VETO_BOX_M`. A driveway or forecourt is
    parking, which the segmentation takes for road in blobs: the closing paves the ground between
    the blobs, which the sensor saw as parking."""
    side = max(1, metres_to_pixels(VETO_BOX_M, resolution) | 1)
    # One box sum of the difference, not two sums compared: the counts are small integers, which
    # float32 sums exactly, so the sign is the same.
    margin = cv2.boxFilter(ground_counts - road_counts, cv2.CV_32F, (side, side), normalize=False)
    return margin > 0


def metres_to_pixels(metres: float, resolution: float) -> int:
    return round(metres / resolution)


def fill_small_holes(mask: np.ndarray, max_area_px: float) -> np.ndarray:
    """(M, M) uint8 0/1 -> a copy with every hole (4-connected background region enclosed by the
    8-connected foreground) of area below ``max_area_px`` pixels filled with 1."""
    if max_area_px <= 0:
        return mask
    contours, hierarchy = cv2.findContours(mask, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_SIMPLE)
    if hierarchy is None:
        return mask
    # With RETR_CCOMP, contours that have a parent are hole boundaries. Their polygon runs
    # through the centres of the bordering foreground pixels, so it slightly under-measures the
    # hole; its area is compared with the limit as it is.
    small = [
        c
        for c, h in zip(contours, hierarchy[0], strict=True)
        if h[3] >= 0 and cv2.contourArea(c) < max_area_px
    ]
    out = mask.copy()
    if small:
        cv2.drawContours(out, small, -1, 1, thickness=cv2.FILLED)
    return out


def road_surface(raw_road: np.ndarray, cfg: Config, veto: np.ndarray | None = None) -> np.ndarray:
    """The road surface from the raw road raster: closing, the ``veto`` (M, M) bool pixels taken
    out (:func:`ground_veto`; ``None``: none), small-hole filling, opening (disk radii
    ``cfg.lidar.closing_radius_m`` / ``opening_radius_m`` in metres). (M, M) bool.

    The veto comes before the hole filling, so that a vetoed blob inside the road (road the
    segmentation took for sidewalk) is filled again like any small hole, while vetoed ground
    open to the outside (a driveway between blobs of misread road) stays out."""
    res = cfg.image.resolution
    rc = metres_to_pixels(cfg.lidar.closing_radius_m, res)
    ro = metres_to_pixels(cfg.lidar.opening_radius_m, res)
    out = np.zeros(raw_road.shape, dtype=bool)
    # Only the road's bounding box and a margin are processed: the closing can grow the road by
    # rc, and where the box ends inside the image, the pixels within a disk of its edge are
    # background in the whole image and in the box alike (OpenCV's morphology ignores the
    # border, so the box's edge acts as no pixel at all). Every step is exact (binary), so the
    # box gives the pixels of the whole image.
    box = bounding_box(raw_road, 2 * max(rc, ro, 0) + 2)
    if box is None:
        return out
    img = raw_road[box].astype(np.uint8)
    # Bit-packed, OpenCV's closing and opening to the pixel at a fifth of the time (morphology).
    if rc > 0:
        img = morphology.close(img, rc)
    if veto is not None:
        img[veto[box]] = 0
    img = fill_small_holes(img, cfg.lidar.hole_area_m2 / res**2)
    if ro > 0:
        img = morphology.open_(img, ro)
    out[box] = img.astype(bool)
    return out


def bounding_box(mask: np.ndarray, margin: int) -> tuple[slice, slice] | None:
    """(rows, cols) slices of the bounding box of the set pixels of an (H, W) image, grown by
    ``margin`` pixels on every side and clipped to the image; ``None`` when no pixel is set."""
    rows = np.flatnonzero(mask.any(axis=1))
    if len(rows) == 0:
        return None
    cols = np.flatnonzero(mask.any(axis=0))
    h, w = mask.shape
    return (
        slice(max(int(rows[0]) - margin, 0), min(int(rows[-1]) + margin + 1, h)),
        slice(max(int(cols[0]) - margin, 0), min(int(cols[-1]) + margin + 1, w)),
    )


# ---------------------------------------------------------------------------------------------
# Thinning
# ---------------------------------------------------------------------------------------------


def _guo_hall_table() -> np.ndarray:
    """(2, 256) uint8: whether Guo-Hall deletes a pixel in subiteration 0 / 1, indexed by its
    neighbourhood code (bit k set when neighbour k of N, NE, E, SE, S, SW, W, NW is set)."""
    table = np.zeros((2, 256), dtype=np.uint8)
    for code in range(256):
        p2, p3, p4, p5, p6, p7, p8, p9 = ((code >> k) & 1 for k in range(8))
        c = ((1 - p2) & (p3 | p4)) + ((1 - p4) & (p5 | p6)) + ((1 - p6) & (p7 | p8)) + ((1 - p8) & (p9 | p2))
        n1 = (p9 | p2) + (p3 | p4) + (p5 | p6) + (p7 | p8)
        n2 = (p2 | p3) + (p4 | p5) + (p6 | p7) + (p8 | p9)
        if c != 1 or not 2 <= min(n1, n2) <= 3:
            continue
        table[0, code] = ((p6 | p7 | (1 - p9)) & p8) == 0
        table[1, code] = ((p2 | p3 | (1 - p5)) & p4) == 0
    return table


_GUO_HALL = _guo_hall_table()


@numba.njit(cache=True)
def _guo_hall(img: np.ndarray, table: np.ndarray) -> None:  # pragma: no cover - compiled
    """Guo-Hall thinning in place on a (H, W) uint8 0/1 image whose border rows and columns are 0;
    ``table`` from :func:`_guo_hall_table`.

    A work list keeps the cost proportional to the foreground area rather than to (image size x
    number of peeled layers): a pixel is examined only in the two subiterations (one of each
    parity) after its neighbourhood last changed, since with an unchanged neighbourhood the
    outcome cannot change either."""
    w = img.shape[1]
    flat = img.ravel()
    off = np.array([-w, -w + 1, 1, w + 1, w, w - 1, -1, -w - 1])  # N NE E SE S SW W NW
    fg = np.flatnonzero(flat)
    n_fg = fg.size
    cand = np.empty(n_fg, np.int64)
    nxt = np.empty(n_fg, np.int64)
    marked = np.empty(n_fg, np.int64)
    # The subiteration after which a pixel's neighbourhood last changed (int32: the image is
    # large and touched sparsely; its size is what costs).
    changed = np.full(flat.size, -1, np.int32)
    queued = np.zeros(flat.size, np.uint8)
    n_cand = 0
    for i in range(n_fg):
        p = fg[i]
        for k in range(8):
            if flat[p + off[k]] == 0:
                cand[n_cand] = p
                n_cand += 1
                break
    it = 0
    while n_cand > 0:
        sub = it & 1
        n_mark = 0
        for ci in range(n_cand):
            p = cand[ci]
            code = 0
            for k in range(8):
                code |= flat[p + off[k]] << k
            if table[sub, code]:
                marked[n_mark] = p
                n_mark += 1
        for mi in range(n_mark):
            flat[marked[mi]] = 0
        n_next = 0
        # Survivors examined only once since their last change get their other-parity turn.
        for ci in range(n_cand):
            p = cand[ci]
            if flat[p] and it - changed[p] < 2 and not queued[p]:
                queued[p] = 1
                nxt[n_next] = p
                n_next += 1
        for mi in range(n_mark):
            p = marked[mi]
            for k in range(8):
                q = p + off[k]
                if flat[q]:
                    changed[q] = it
                    if not queued[q]:
                        queued[q] = 1
                        nxt[n_next] = q
                        n_next += 1
        for ci in range(n_next):
            cand[ci] = nxt[ci]
            queued[nxt[ci]] = 0
        n_cand = n_next
        it += 1


def thin(mask: np.ndarray) -> np.ndarray:
    """One-pixel-wide, 8-connected centreline of an (M, M) bool mask (Guo-Hall thinning).
    Connected components are preserved. Returns (M, M) bool."""
    out = np.zeros(mask.shape, dtype=bool)
    # Thinning looks at 3 x 3 neighbourhoods only: the bounding box of the mask, padded with a
    # ring of background, gives the whole image's centreline.
    box = bounding_box(mask, 0)
    if box is None:
        return out
    crop = mask[box]
    padded = np.zeros((crop.shape[0] + 2, crop.shape[1] + 2), dtype=np.uint8)
    padded[1:-1, 1:-1] = crop
    _guo_hall(padded, _GUO_HALL)
    out[box] = padded[1:-1, 1:-1].astype(bool)
    return out


# ---------------------------------------------------------------------------------------------
# Centreline topology
# ---------------------------------------------------------------------------------------------


def crossing_numbers(skeleton: np.ndarray, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """Crossing number of skeleton pixels: the number of 0 -> 1 transitions around their eight
    neighbours in cyclic order. 0: isolated, 1: end point, 2: on a line, >= 3: branch point.
    Unlike a plain neighbour count, it does not take a staircase step of an 8-connected line for
    a branch. ``rows``, ``cols`` (n,) int; returns (n,) int64."""
    out = np.zeros(len(rows), dtype=np.int64)
    if len(rows):
        # One compiled pass: eight gathers of (n,) neighbour arrays and their sums in numpy took
        # longer than the pruning walks themselves.
        img = np.ascontiguousarray(skeleton).view(np.uint8) if skeleton.dtype == bool else skeleton
        _crossings(img, np.asarray(rows, dtype=np.int64), np.asarray(cols, dtype=np.int64), out)
    return out


@numba.njit(cache=True)
def _crossings(
    img: np.ndarray, rows: np.ndarray, cols: np.ndarray, out: np.ndarray
) -> None:  # pragma: no cover
    """``out[j]``: the 0 -> 1 transitions around pixel (rows[j], cols[j]) of the (M, M) 0/1
    ``img``, its eight neighbours in the cyclic order of :data:`_RING`, outside the image 0."""
    m_rows, m_cols = img.shape
    ring_r = (-1, -1, 0, 1, 1, 1, 0, -1)
    ring_c = (0, 1, 1, 1, 0, -1, -1, -1)
    for j in range(rows.shape[0]):
        prev = False
        first = False
        n = 0
        for k in range(8):
            r, c = rows[j] + ring_r[k], cols[j] + ring_c[k]
            on = 0 <= r < m_rows and 0 <= c < m_cols and img[r, c] != 0
            if k == 0:
                first = on
            elif on and not prev:
                n += 1
            prev = on
        if first and not prev:  # the step from NW back to N
            n += 1
        out[j] = n


def branch_points(skeleton: np.ndarray) -> np.ndarray:
    """(B, 2) int64 (row, col) of the skeleton pixels with a crossing number of 3 or more."""
    rows, cols = pixels(skeleton)
    cn = crossing_numbers(skeleton, rows, cols)
    keep = cn >= 3
    return np.column_stack((rows[keep], cols[keep])).astype(np.int64)


def prune_spurs(skeleton: np.ndarray, max_length_px: float, *, max_passes: int = 4) -> np.ndarray:
    """Remove every centreline piece that runs from an end point to a branch point (or to another
    end point) over less than ``max_length_px`` pixels (diagonal steps count sqrt 2). The branch
    point itself stays.

    Pruning repeats (up to ``max_passes`` times) while it removes anything: when both tines of a
    fork are pruned, the stem they hung from becomes a spur of its own. A road longer than the
    limit is never touched. (M, M) bool in, (M, M) bool out (a copy)."""
    sk = skeleton.copy()
    if max_length_px <= 0:
        return sk
    for _ in range(max_passes):
        if not _prune_once(sk, max_length_px):
            break
    return sk


def _prune_once(sk: np.ndarray, max_length_px: float) -> bool:
    """One pruning pass of :func:`prune_spurs`, in place; whether anything was removed."""
    rows, cols = pixels(sk)
    if len(rows) == 0:
        return False
    cn = crossing_numbers(sk, rows, cols)
    branch = np.zeros(sk.shape, dtype=bool)
    branch[rows[cn >= 3], cols[cn >= 3]] = True
    ends = cn <= 1
    return bool(_prune_walks(sk, branch, rows[ends], cols[ends], float(max_length_px), _DIAGONAL_STEP))


_DIAGONAL_STEP = math.hypot(1.0, 1.0)
"""The length of a diagonal step, as Python's ``math.hypot`` gives it (the walks' lengths add up
exactly the steps the former pure-Python walk added)."""


@numba.njit(cache=True)
def _prune_walks(
    sk: np.ndarray,
    branch: np.ndarray,
    end_rows: np.ndarray,
    end_cols: np.ndarray,
    max_length_px: float,
    diag: float,
) -> bool:  # pragma: no cover - compiled
    """The walks of one pruning pass, from each end point in turn (raster order), on the (M, M)
    bool skeleton ``sk`` (changed in place) with the pass's branch points ``branch``.

    A walk follows the centreline from its end point, taking into the spur every not yet seen
    neighbour (in the ring order N, NE, E, SE, S, SW, W, NW) and going on from the one with the
    most open neighbours (the first of them on a tie), until it meets a branch point or a dead
    end (the spur is removed) or has gone ``max_length_px`` (it stays). Returns whether anything
    was removed."""
    m_rows, m_cols = sk.shape
    ring_r = np.array([-1, -1, 0, 1, 1, 1, 0, -1])
    ring_c = np.array([0, 1, 1, 1, 0, -1, -1, -1])
    seen = np.zeros((m_rows, m_cols), np.int32)  # the walk (counted from 1) that last saw a pixel
    cap = 8 * (int(max_length_px) + 2) + 1
    path_r = np.empty(cap, np.int64)
    path_c = np.empty(cap, np.int64)
    nb_r = np.empty(8, np.int64)
    nb_c = np.empty(8, np.int64)
    removed = False
    for e in range(end_rows.shape[0]):
        r0, c0 = end_rows[e], end_cols[e]
        if not sk[r0, c0]:
            continue  # removed already, as the far end of a short isolated piece
        walk = e + 1
        seen[r0, c0] = walk
        path_r[0], path_c[0] = r0, c0
        n_path = 1
        r, c = r0, c0
        length = 0.0
        remove = False
        while True:
            n_nb = 0
            hit_branch = False
            for k in range(8):
                qr, qc = r + ring_r[k], c + ring_c[k]
                if 0 <= qr < m_rows and 0 <= qc < m_cols and sk[qr, qc] and seen[qr, qc] != walk:
                    if branch[qr, qc]:
                        hit_branch = True
                        break
                    nb_r[n_nb], nb_c[n_nb] = qr, qc
                    n_nb += 1
            if hit_branch or n_nb == 0:
                remove = True
                break
            # A staircase step of an 8-connected line offers two neighbours at once: take both
            # into the spur, go on from the one that leads further.
            if n_path + n_nb > path_r.shape[0]:
                grown_r = np.empty(2 * path_r.shape[0] + n_nb, np.int64)
                grown_c = np.empty(2 * path_r.shape[0] + n_nb, np.int64)
                grown_r[:n_path], grown_c[:n_path] = path_r[:n_path], path_c[:n_path]
                path_r, path_c = grown_r, grown_c
            for j in range(n_nb):
                seen[nb_r[j], nb_c[j]] = walk
                path_r[n_path], path_c[n_path] = nb_r[j], nb_c[j]
                n_path += 1
            best = 0
            if n_nb > 1:
                most = -1
                for j in range(n_nb):
                    n_open = 0
                    for k in range(8):
                        tr, tc = nb_r[j] + ring_r[k], nb_c[j] + ring_c[k]
                        if 0 <= tr < m_rows and 0 <= tc < m_cols and sk[tr, tc] and seen[tr, tc] != walk:
                            n_open += 1
                    if n_open > most:
                        most, best = n_open, j
            nr, nc = nb_r[best], nb_c[best]
            length += diag if (nr != r and nc != c) else 1.0
            if length >= max_length_px:
                break
            r, c = nr, nc
        if remove:
            for j in range(n_path):
                sk[path_r[j], path_c[j]] = False
            removed = True
    return removed


def centreline(surface: np.ndarray, cfg: Config) -> np.ndarray:
    """The road imprint I^pr_c: the thinned surface with spurs shorter than
    ``cfg.lidar.spur_length_m`` pruned. (M, M) bool."""
    return prune_spurs(thin(surface), cfg.lidar.spur_length_m / cfg.image.resolution)


def footprint_mask(
    free_space: np.ndarray | None,
    path_xy: np.ndarray | None,
    m: int,
    resolution: float,
    half_width_m: float,
) -> np.ndarray:
    """(M, M) bool: the road the vehicle's own footprint shows.

    ``free_space`` (K, B, 2) metres in the imprint's frame: each keyframe's free-space polygon
    (:func:`interkey.lidar.accumulate.free_space`), filled; ``path_xy`` (P, 2) metres: the path
    driven, drawn as a band of half width ``half_width_m`` (a disk at every position, joined).
    Either may be ``None``."""
    img = np.zeros((m, m), np.uint8)

    def to_cv(xy: np.ndarray) -> np.ndarray:
        # OpenCV points are (x = col, y = row) with pixel centres at integers, here in 1/16 px
        # fixed point (shift 4); our continuous pixel coordinates have centres at +0.5.
        rc = metric_to_pixel(np.asarray(xy, dtype=np.float64).reshape(-1, 2), m, resolution) - 0.5
        return np.round(rc[:, ::-1] * 16.0).astype(np.int32)

    if free_space is not None and len(free_space):
        # Every polygon's vertices converted in one call (the conversion is per vertex).
        polygons = to_cv(free_space).reshape(len(free_space), -1, 2)
        cv2.fillPoly(img, list(polygons), 1, lineType=cv2.LINE_8, shift=4)
    if path_xy is not None and len(path_xy) and half_width_m > 0:
        xy = np.asarray(path_xy, dtype=np.float64).reshape(-1, 2)
        r16 = round(half_width_m / resolution * 16.0)
        # Python ints for OpenCV: a list, not numpy scalars taken one by one.
        for col, row in to_cv(xy).tolist():
            cv2.circle(img, (col, row), r16, 1, thickness=-1, lineType=cv2.LINE_8, shift=4)
        # OpenCV's thick lines come out a pixel or two wider than asked: each step of the path is
        # its own rectangle instead.
        step = np.diff(xy, axis=0)
        length = np.linalg.norm(step, axis=1)
        moved = length > 0
        a, d, n = xy[:-1][moved], step[moved], length[moved, None]
        side = np.column_stack((-d[:, 1], d[:, 0])) / n * half_width_m
        # (S, 4, 2) corners of every step's rectangle, converted in one call.
        quads = to_cv(np.stack((a + side, a + d + side, a + d - side, a - side), axis=1)).reshape(-1, 4, 2)
        for quad in quads:
            cv2.fillConvexPoly(img, quad, 1, lineType=cv2.LINE_8, shift=4)
    return img.view(bool)


def make_imprints(cloud: Cloud, cfg: Config) -> LidarImprints:
    """All imprints of an accumulated cloud (Sec. III-B1, III-B3)."""
    m, res = cfg.image.pixels, cfg.image.resolution
    veto = None
    if cfg.lidar.veto_labels and cloud.ground is not None and len(cloud.ground):
        road_counts = point_counts(cloud.road, m, res)
        raw = road_counts > 0  # rasterize's image, from the counts the veto needs anyway
        veto = ground_veto(road_counts, point_counts(cloud.ground, m, res), res)
    else:
        raw = rasterize(cloud.road, m, res)
    footprint = None
    if cfg.lidar.fill_footprint and (cloud.free_space is not None or cloud.path_xy is not None):
        footprint = footprint_mask(cloud.free_space, cloud.path_xy, m, res, cfg.lidar.vehicle_half_width_m)
    surface = road_surface(raw if footprint is None else raw | footprint, cfg, veto)
    return LidarImprints(
        raw_road=raw,
        surface=surface,
        skeleton=centreline(surface, cfg),
        building=persistent_pixels(
            cloud.building, cloud.building_source, m, res, cfg.lidar.building_min_keyframes
        ),
        resolution=res,
        footprint=footprint,
    )


def persistent_pixels(
    xy: np.ndarray, source: np.ndarray | None, m: int, resolution: float, min_keyframes: int
) -> np.ndarray:
    """(M, M) bool: pixels holding points of at least ``min_keyframes`` different keyframes.

    ``xy`` (N, 2) metres in the imprint's frame, ``source`` (N,) the keyframe of each point.
    A segmentation network's errors (a tree crown or a parked car called "building") come and go
    from scan to scan, while a wall is labelled building from every keyframe that sees it; so a
    building pixel seen by one keyframe only is most likely such an error. This filter goes
    beyond the paper, which projects every building point; ``min_keyframes = 1`` restores that."""
    if min_keyframes <= 1 or source is None or len(xy) == 0:
        return rasterize(xy, m, resolution)
    source = np.asarray(source)
    if source.ndim == 1 and len(source) == len(xy) and source.min() >= 0 and (np.diff(source) >= 0).all():
        # The points come keyframe by keyframe (as accumulate gives them): a pixel's count goes up
        # whenever a point of a keyframe it has not seen yet lands on it. No sort.
        counts = np.zeros(m * m, np.int32)
        _count_sources(_as_points(xy), source.astype(np.int64), m, resolution, counts)
        return (counts >= min_keyframes).reshape(m, m)
    rc = np.floor(metric_to_pixel(xy, m, resolution)).astype(np.int64)
    inside = (rc[:, 0] >= 0) & (rc[:, 0] < m) & (rc[:, 1] >= 0) & (rc[:, 1] < m)
    idx = (rc[inside, 0] * m + rc[inside, 1]) * (int(source.max()) + 1) + source[inside]
    pixel = np.unique(idx) // (int(source.max()) + 1)
    counts = np.bincount(pixel, minlength=m * m)
    return (counts >= min_keyframes).reshape(m, m)


@numba.njit(cache=True)
def _count_sources(
    xy: np.ndarray, source: np.ndarray, m: int, resolution: float, counts: np.ndarray
) -> None:  # pragma: no cover - compiled
    """Per pixel of the flat (M * M,) ``counts``, the number of different ``source`` values among
    the points (N, 2) metres landing on it; ``source`` (N,) non-decreasing and >= 0."""
    last = np.full(counts.shape[0], -1, np.int32)
    for i in range(xy.shape[0]):
        k = _pixel_index(xy[i, 0], xy[i, 1], m, resolution)
        if k >= 0 and last[k] != source[i]:
            last[k] = source[i]
            counts[k] += 1
