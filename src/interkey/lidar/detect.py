"""Intersection point detection on the LiDAR road imprint (Sec. III-B2).

Harris corners of the one-pixel centreline are the candidates; the one nearest the vehicle (the
origin of L_c) is the detection.

A corner of the centreline is only a candidate: a bend of the road, the end of the accumulated
road and the elbow of a spur give corner responses as well as a junction does. With
``cfg.lidar.junction_radius_m`` set (the default), a corner is kept only when a branch point of
the centreline (a pixel with crossing number >= 3, i.e. where three or more centreline pieces
meet) lies within that distance: a bend or an end has no branch point, a junction always has one.
``junction_radius_m: null`` gives the paper's plain detector.

Thinning displaces the centreline's branch point of a T by about a third of the road width, and
splits a wide or skewed crossing into two branch points joined by a short bridge, each with its
own corner; the corner nearest the vehicle can lie 2-3 m off the crossing. So the detection is
moved to the least-squares meeting point of the centreline branches a little away from it
(:func:`refine_junction`, the argmin of eq. 3, Sec. III-C1, at a smaller scale), started from the mean of
the candidate corners within ``refine_inner_m`` of the nearest one; the description stage refines it
further.
``refine_outer_m: null`` keeps the Harris corner.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import cv2
import numpy as np

from ..config import Config
from ..geo import RIM_PX, SE2, metric_to_pixel, pixel_centres_to_metric, pixel_to_metric
from ..types import Site
from .accumulate import Cloud
from .imprint import LidarImprints, branch_points, crossing_numbers, make_imprints, metres_to_pixels, pixels


@dataclass(frozen=True)
class Detection:
    """Everything the detector found in one window, for plots and diagnostics.

    * ``imprints`` -- the images it worked on.
    * ``corners`` -- (C, 2) float64 metres, frame L_c: every Harris corner (blob centroid).
    * ``junctions`` -- (B, 2) float64 metres, frame L_c: branch points of the centreline.
    * ``candidates`` -- (n,) int64 indices into ``corners`` that passed the junction test and
      the distance limit.
    * ``corner`` -- (2,) float64 metres, frame L_c: the candidate corner nearest the vehicle, or
      ``None`` when there is none.
    * ``position`` -- (2,) float64 metres, frame L_c: the detection, ``corner`` moved by
      :func:`refine_junction` where that succeeds; ``None`` when there is no candidate.
    """

    imprints: LidarImprints
    corners: np.ndarray
    junctions: np.ndarray
    candidates: np.ndarray
    corner: np.ndarray | None
    position: np.ndarray | None


HARRIS_ROW_ALIGN = 64
"""The first row of the band :func:`harris_corners` computes is a multiple of this (see
:func:`harris_rows`)."""


def harris_rows(first: int, last: int, block: int, m: int) -> tuple[int, int]:
    """The band of rows ``[r0, r1)`` of an image of ``m`` rows whose skeleton pixels all lie in
    rows ``first..last`` outside which the Harris response is exactly 0, computed in the band
    exactly as in the whole image.

    The response of a pixel depends on the rows within ``block // 2 + 1`` of it (Sobel aperture
    3, then the block sum), so the band keeps ``block + 3`` rows beyond the skeleton: in the
    whole image the rows outside respond exactly 0 (the block sums are of small multiples of one
    float32 value, exact in double in any order), and inside the band the border reflection of
    OpenCV only ever mirrors zero rows. The band keeps the image's full width, and its first row
    is a multiple of :data:`HARRIS_ROW_ALIGN`: OpenCV runs its last step over a continuous image
    as one long row whose last few pixels its scalar tail computes (in double, so they differ
    from the vector lanes' float32 in the last bit); a band that starts at a multiple of the
    vector width ends its long row with those same pixels."""
    r0 = max(first - block - 3, 0) // HARRIS_ROW_ALIGN * HARRIS_ROW_ALIGN
    return r0, min(last + block + 4, m)


def harris_corners(skeleton: np.ndarray, cfg: Config) -> np.ndarray:
    """Harris corners of an (M, M) bool centreline.

    ``cv2.cornerHarris`` with a block of ``cfg.lidar.harris_block_m`` (metres -> odd pixel
    count), Sobel aperture 3 and ``k = cfg.lidar.harris_k``; the response is thresholded at
    ``cfg.lidar.harris_threshold`` times its maximum, and each 8-connected blob of the thresholded
    response gives one corner at its response-weighted centroid. Returns (C, 2) float64
    continuous (row, col) pixel coordinates (pixel centres at integer + 0.5)."""
    used = np.flatnonzero(skeleton.any(axis=1))
    if len(used) == 0:
        return np.zeros((0, 2))
    block = max(3, metres_to_pixels(cfg.lidar.harris_block_m, cfg.image.resolution) | 1)
    r0, r1 = harris_rows(used[0], used[-1], block, skeleton.shape[0])
    response = cv2.cornerHarris(skeleton[r0:r1].astype(np.float32), block, 3, cfg.lidar.harris_k)
    peak = float(response.max())
    if r1 - r0 < skeleton.shape[0]:
        peak = max(peak, 0.0)  # the rows left out respond 0
    if peak <= 0.0:
        return np.zeros((0, 2))
    strong = (response > cfg.lidar.harris_threshold * peak).astype(np.uint8)
    n, labels = cv2.connectedComponents(strong, connectivity=8)
    rows, cols = pixels(strong)
    lab = labels[rows, cols]
    wgt = response[rows, cols].astype(np.float64)
    rows = rows + r0
    total = np.bincount(lab, weights=wgt, minlength=n)[1:]
    r = np.bincount(lab, weights=wgt * (rows + 0.5), minlength=n)[1:] / total
    c = np.bincount(lab, weights=wgt * (cols + 0.5), minlength=n)[1:] / total
    return np.column_stack((r, c))


def _cut_at_branch_points(ring: np.ndarray, skeleton: np.ndarray, r0: int, c0: int) -> None:
    """Remove from ``ring`` (a uint8 0/1 crop of ``skeleton`` whose first pixel is (``r0``,
    ``c0``)) every branch point of the skeleton and its 8 neighbours, in place: another junction
    in the annulus (a dual carriageway's other crossing, 13-15 m away) would join its arms into
    one piece whose principal axis is none of this junction's branches (eq. 3's branches are cut
    at junctions too)."""
    rows, cols = pixels(ring)
    at = crossing_numbers(skeleton, rows + r0, cols + c0) >= 3
    if not at.any():
        return
    mark = np.zeros_like(ring)
    mark[rows[at], cols[at]] = 1
    ring[cv2.dilate(mark, np.ones((3, 3), np.uint8)).astype(bool)] = 0


def refine_junction(skeleton: np.ndarray, point: np.ndarray, cfg: Config) -> np.ndarray | None:
    """Move a junction candidate to the least-squares meeting point of its branches.

    Thinning bends the centreline near a junction: at a T the straight road's centreline kinks
    into the side road and meets it a few metres off the true crossing (by about a third of the
    road width). Away from the junction the centrelines are straight again, so the branches are
    taken as the 8-connected pieces of the centreline in the annulus ``cfg.lidar.refine_inner_m``
    .. ``refine_outer_m`` around the candidate, cut at every other junction in it and reaching
    its inner circle (as eq. 3's branches; the other carriageway of a dual road 13-15 m away
    passes by, and as a line would pull the point half-way to it), each is fitted with a line
    (principal axis of its pixels), and the point minimising the summed squared distances to
    the lines is returned
    -- the argmin of eq. 3 (Sec. III-C1) on a smaller scale. ``point`` (2,) metres in the imprint's
    frame. Returns (2,) float64 metres, or ``None`` when fewer than two non-parallel branches
    are found or the result lies farther than ``refine_inner_m`` from ``point``."""
    lc = cfg.lidar
    if lc.refine_outer_m is None or lc.refine_outer_m <= lc.refine_inner_m:
        return None
    m, res = skeleton.shape[0], cfg.image.resolution
    centre = metric_to_pixel(point, m, res)[0]
    r_out = lc.refine_outer_m / res
    r_in = lc.refine_inner_m / res
    r0, r1 = max(0, int(centre[0] - r_out)), min(m, int(centre[0] + r_out) + 2)
    c0, c1 = max(0, int(centre[1] - r_out)), min(m, int(centre[1] + r_out) + 2)
    rr, cc = np.mgrid[r0:r1, c0:c1]
    d2 = (rr + 0.5 - centre[0]) ** 2 + (cc + 0.5 - centre[1]) ** 2
    ring = (skeleton[r0:r1, c0:c1] & (d2 >= r_in**2) & (d2 <= r_out**2)).astype(np.uint8)
    _cut_at_branch_points(ring, skeleton, r0, c0)
    n, labels = cv2.connectedComponents(ring, connectivity=8)
    rows, cols = pixels(ring)
    lab = labels[rows, cols]
    xy = pixel_centres_to_metric(rows + r0, cols + c0, m, res)
    # A branch of this junction leaves it: its piece reaches the annulus' inner circle. The
    # pieces that do not (the other carriageway of a dual road beyond the cut) pass by.
    nearest = np.full(n, np.inf)
    np.minimum.at(nearest, lab, np.sqrt(d2[rows, cols]))
    leaves = nearest <= r_in + RIM_PX
    # Per-branch sums of 1, x, y, xx, xy, yy give each branch's centroid and covariance.
    sums = [np.bincount(lab, weights=w, minlength=n) for w in (None, xy[:, 0], xy[:, 1])]
    moments = [
        np.bincount(lab, weights=w, minlength=n) for w in (xy[:, 0] ** 2, xy[:, 0] * xy[:, 1], xy[:, 1] ** 2)
    ]
    A = np.zeros((2, 2))
    b = np.zeros(2)
    lines = 0
    min_pixels = 0.5 * (r_out - r_in)
    for k in range(1, n):
        count = sums[0][k]
        if count < min_pixels or not leaves[k]:
            continue  # a stray piece or one passing by, not a branch crossing the annulus
        c = np.array([sums[1][k], sums[2][k]]) / count
        sxx = moments[0][k] / count - c[0] ** 2
        sxy = moments[1][k] / count - c[0] * c[1]
        syy = moments[2][k] / count - c[1] ** 2
        _, vecs = np.linalg.eigh(np.array([[sxx, sxy], [sxy, syy]]))
        d = vecs[:, -1]
        P = np.eye(2) - np.outer(d, d)
        A += P
        b += P @ c
        lines += 1
    if lines < 2 or np.linalg.cond(A) > 1e3:
        return None
    refined = np.linalg.solve(A, b)
    if np.linalg.norm(refined - point) > lc.refine_inner_m:
        return None
    return refined


def detect(imprints: LidarImprints, cfg: Config) -> Detection:
    """Detect the intersection point nearest the vehicle on the imprints of a window."""
    m, res = imprints.size, imprints.resolution
    corners_rc = harris_corners(imprints.skeleton, cfg)
    corners = pixel_to_metric(corners_rc, m, res) if len(corners_rc) else np.zeros((0, 2))
    junc_rc = branch_points(imprints.skeleton)
    junctions = pixel_to_metric(junc_rc + 0.5, m, res) if len(junc_rc) else np.zeros((0, 2))
    keep = np.ones(len(corners), dtype=bool)
    lc = cfg.lidar
    if lc.junction_radius_m is not None:
        if len(junctions) == 0:
            keep[:] = False
        else:
            d = np.linalg.norm(corners[:, None, :] - junctions[None, :, :], axis=2).min(axis=1)
            keep &= d <= lc.junction_radius_m
    dist = np.linalg.norm(corners, axis=1)
    if lc.detect_max_distance_m is not None:
        keep &= dist <= lc.detect_max_distance_m
    candidates = np.flatnonzero(keep).astype(np.int64)
    position = corner = None
    if len(candidates):
        corner = corners[candidates[int(np.argmin(dist[candidates]))]].copy()
        # A wide or skewed crossing thins into two branch points joined by a short bridge, each
        # with its own corner: refine from the middle of the corners within refine_inner_m of
        # the nearest one. Not farther: a dual carriageway's two crossings, 13-15 m apart, are
        # two junctions in OSM (one node per carriageway), and their mean lies on neither.
        near = corners[candidates]
        near = near[np.linalg.norm(near - corner, axis=1) <= lc.refine_inner_m]
        refined = refine_junction(imprints.skeleton, near.mean(axis=0), cfg)
        position = corner if refined is None else refined
    return Detection(
        imprints=imprints,
        corners=corners,
        junctions=junctions,
        candidates=candidates,
        corner=corner,
        position=position,
    )


def site_from(detection: Detection) -> Site | None:
    """The :class:`~interkey.types.Site` of a detection (``None`` when nothing was detected):
    road = centreline, building = building imprint, frame S = the imprints' frame, taken as L_c
    (``T_ref_S`` identity; :func:`recentred_site` gives the translation of re-made imprints)."""
    if detection.position is None:
        return None
    im = detection.imprints
    return Site(
        road=im.skeleton,
        building=im.building,
        resolution=im.resolution,
        position=np.asarray(detection.position, dtype=np.float64),
        T_ref_S=SE2.identity(),
        modality="lidar",
    )


def translated(cloud: Cloud, offset: np.ndarray) -> Cloud:
    """``cloud`` in the frame with L_c's axes whose origin is ``offset`` ((2,) metres in L_c):
    every coordinate minus ``offset``, each array keeping its dtype."""
    offset = np.asarray(offset, dtype=np.float64).reshape(2)

    def move(xy: np.ndarray | None) -> np.ndarray | None:
        return None if xy is None else (xy - offset).astype(xy.dtype, copy=False)

    return dataclasses.replace(
        cloud,
        road=move(cloud.road),
        building=move(cloud.building),
        keyframe_xy=move(cloud.keyframe_xy),
        free_space=move(cloud.free_space),
        path_xy=move(cloud.path_xy),
        ground=move(cloud.ground),
    )


def recentred_site(cloud: Cloud, detection: Detection, cfg: Config) -> Site | None:
    """The site of ``detection`` (made from ``cloud``), on imprints re-made around the detected
    point where it lies farther than ``cfg.lidar.recentre_beyond_m`` from the vehicle.

    The imprints of a window are centred on the vehicle (S metres square, 120 by default), while
    the descriptor samples a disk of R^o (40 m) around the intersection: a detection more than
    S/2 - R^o (20 m) away has part of its disk outside the image, where the sensor saw road and
    buildings that the descriptor reads as empty. The default, 40 m, re-makes the imprints
    where half the radius or more is cut (from 20 m on it gained no more in the benchmark and
    cost more, ``docs/lidar.md``).

    The accumulated points reach farther than the image (every keyframe sees
    ``lidar.max_range_m``), so the imprints are made again, in the frame S with L_c's axes and
    its origin at the detection, and the intersection is detected again there (the candidate
    nearest S's origin, refined on the whole of its branches). ``T_ref_S`` is that translation.
    The first site is kept where the second detection finds nothing within
    ``lidar.refine_inner_m`` of the origin (another junction, not this one)."""
    site = site_from(detection)
    beyond = cfg.lidar.recentre_beyond_m
    if site is None or beyond is None or float(np.hypot(*site.position)) <= beyond:
        return site
    offset = site.position
    again = detect(make_imprints(translated(cloud, offset), cfg), cfg)
    if again.position is None or float(np.hypot(*again.position)) > cfg.lidar.refine_inner_m:
        return site
    return Site(
        road=again.imprints.skeleton,
        building=again.imprints.building,
        resolution=again.imprints.resolution,
        position=np.asarray(again.position, dtype=np.float64),
        T_ref_S=SE2(float(offset[0]), float(offset[1]), 0.0),
        modality="lidar",
    )


def window_site(cloud: Cloud, cfg: Config) -> tuple[LidarImprints, Site | None]:
    """The imprints of a window's accumulated ``cloud`` (frame L_c) and the site detected on them
    (Sec. III-B; re-made around a far detection, :func:`recentred_site`); the site is ``None``
    when the window shows no intersection."""
    imprints = make_imprints(cloud, cfg)
    return imprints, recentred_site(cloud, detect(imprints, cfg), cfg)


def detect_site(cloud: Cloud, cfg: Config) -> Site | None:
    """The site of :func:`window_site` alone, for callers that do not need the imprints."""
    return window_site(cloud, cfg)[1]
