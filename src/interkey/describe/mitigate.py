"""Cross-modal discrepancy mitigation (Sec. III-C1, eqs. 3-5).

Both modalities hand in a :class:`~interkey.types.Site`; this step makes them comparable:

1. **Branches.** The consistent region A^o is the annulus R^i <= |rho - rho_I| <= R^o around the
   preprocessed point rho_I (``site.position``; the image centre for a map site, anywhere for a
   LiDAR site). A branch is an 8-connected component of the road imprint inside the annulus that
   touches its inner circle. A branch ends "before meeting another intersection": the annulus
   pixels with three or more 8-neighbours are grown by one pixel into *junction clusters*;
   clusters joined by pieces shorter than ``min_branch_length_m`` are one junction; a junction
   with at least three long arms (an arm is long when it has ``min_branch_length_m`` of pixels
   or reaches the annulus boundary) is real and removed, which cuts the branches there. Junctions
   with fewer long arms are skeleton spurs or staircase corners where a polyline bends: they stay,
   minus their dead-end spurs. Components shorter than ``min_branch_length_m`` are dropped. The
   road imprint is expected 1 px wide (the map draws it so, the LiDAR side skeletonises it); a
   thicker imprint is not cut anywhere, which is harmless. Beyond the paper
   (``branch_max_angle_deg``, default 60; null: the paper), a branch must also run away from
   rho_I: its direction (start point to centroid) within that angle of the outward radial through
   its start. A road that passes by and touches the inner circle side-on (the other carriageway
   of a dual road, 13-15 m from a LiDAR detection that lies a few metres off the node) runs
   across the radial; as a branch it pulls the refined point half-way to it.
2. **Refined point (eq. 3).** Each branch gives a line through its start point (its pixel nearest
   the inner circle) and its centroid (the mean of its pixel centres). Beyond the paper
   (``map_line_reach_m``, default 25 m; null: the paper), a map branch's line runs through the
   mean of its pixels within that distance of rho_I instead: the map draws a side road out to
   R^o, and where it curves away the whole branch's centroid turns the line off the junction.
   The refined point is the minimiser of the summed squared perpendicular distances to these
   lines over the disk A^i (radius R^i around rho_I). When the unconstrained minimiser lies
   outside the disk, the exact constrained minimiser on its boundary is found (the trust-region condition
   (A + lambda I) q = g, |q| = R^i, solved for lambda >= 0 by bisection); when the lines are all
   parallel the minimiser nearest rho_I is taken.
3. **Refined road imprint (eq. 4).** The road imprint outside the disk is copied, the disk is
   cleared, and a 1-px line is drawn from the refined point to every branch start point.
4. **Refined building imprint (eq. 5).** Rays are cast from the refined point; every ray keeps
   only the first building pixel it meets (what a sensor standing at the intersection could see).
   Each building pixel covers an interval of ray angles (from its four corners); a ray's first
   pixel is the one with the nearest centre among the pixels whose interval contains the ray.
   Rays are spaced so that neighbours are at most 0.5 px apart at the reach, so no pixel is
   missed and none is seen through a diagonal gap. Pixels beyond the reach are dropped.

Every array in frame S is in metres; pixels are laid out by :func:`interkey.geo.metric_to_pixel`
(pixel centres at integer + 0.5).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import cv2
import numpy as np

from ..config import DescribeConfig
from ..geo import RIM_PX, metric_to_pixel, pixel_centres_to_metric, pixels
from ..types import Site

REASON_EMPTY = "empty road imprint"
REASON_FEW_BRANCHES = "fewer than two branches"

_EIGHT = np.ones((3, 3), dtype=bool)
_EIGHT_U8 = _EIGHT.astype(np.uint8)
_LINE_SHIFT = 4  # sub-pixel bits of cv2 drawing


@dataclass(frozen=True, eq=False)
class Branch:
    """One intersection branch in the consistent region.

    * ``start`` -- (2,) float64, metres, frame S: the branch pixel nearest the inner circle.
    * ``centroid`` -- (2,) float64, metres, frame S: the mean of the branch's pixel centres.
    * ``pixels`` -- (P, 2) int64 (row, col) of the branch's pixels in the imprint.
    * ``line_point`` -- (2,) float64, metres, frame S: the second point of the branch's line in
      eq. 3, the mean of its pixel centres within ``line_reach_m`` of rho_I
      (:func:`find_branches`); ``None``: the centroid, as in the paper.
    """

    start: np.ndarray
    centroid: np.ndarray
    pixels: np.ndarray
    line_point: np.ndarray | None = None

    @property
    def through(self) -> np.ndarray:
        """(2,) float64 metres, frame S: where eq. 3's line through ``start`` goes."""
        return self.centroid if self.line_point is None else self.line_point


@dataclass(frozen=True, eq=False)
class Mitigation:
    """The result of discrepancy mitigation of one site (eqs. 3-5).

    * ``position`` -- (2,) float64, metres, frame S: the preprocessed point rho_I.
    * ``branches`` -- the branches found (sorted by the angle of their start point about rho_I).
    * ``refined`` -- (2,) float64, metres, frame S: rho_hat_I; ``None`` when ``reason`` is set.
    * ``road``, ``building`` -- (M, M) bool refined imprints; ``None`` when ``reason`` is set.
    * ``reason`` -- ``None``, or why the site gives no keypoint (:data:`REASON_EMPTY`,
      :data:`REASON_FEW_BRANCHES`).
    """

    position: np.ndarray
    resolution: float
    branches: tuple[Branch, ...]
    refined: np.ndarray | None
    road: np.ndarray | None
    building: np.ndarray | None
    reason: str | None

    @property
    def ok(self) -> bool:
        return self.reason is None

    @property
    def combined(self) -> np.ndarray:
        """(M, M) bool: the refined combined imprint I^c = I^r OR I^b (Sec. III-C3)."""
        if self.road is None or self.building is None:
            raise ValueError(f"no refined imprint: {self.reason}")
        return self.road | self.building

    @property
    def starts(self) -> np.ndarray:
        """(B, 2) float64 branch start points, metres, frame S."""
        return np.array([b.start for b in self.branches], dtype=float).reshape(-1, 2)

    @property
    def centroids(self) -> np.ndarray:
        """(B, 2) float64 branch centroids, metres, frame S."""
        return np.array([b.centroid for b in self.branches], dtype=float).reshape(-1, 2)


def mitigate_site(site: Site, cfg: DescribeConfig, *, reach_m: float | None = None) -> Mitigation:
    """Discrepancy mitigation of one site (Sec. III-C1, eqs. 3-5).

    ``reach_m`` is how far from the refined point buildings are ray cast (default R^o: nothing
    farther is sampled by a pattern of radius R^o centred there)."""
    position = np.asarray(site.position, dtype=float).reshape(2)
    reach = cfg.outer_radius_m if reach_m is None else float(reach_m)
    road = np.asarray(site.road, dtype=bool)
    if road.ndim != 2 or road.shape[0] != road.shape[1] or road.shape != np.shape(site.building):
        shapes = f"{road.shape} and {np.shape(site.building)}"
        raise ValueError(f"imprints must be two equal square images, got {shapes}")
    if not road.any():
        return Mitigation(position, site.resolution, (), None, None, None, REASON_EMPTY)
    branches = find_branches(
        road,
        position,
        site.resolution,
        inner_radius_m=cfg.inner_radius_m,
        outer_radius_m=cfg.outer_radius_m,
        min_length_m=cfg.min_branch_length_m,
        max_angle_deg=cfg.branch_max_angle_deg,
        line_reach_m=cfg.map_line_reach_m if site.modality == "map" else None,
    )
    if len(branches) < 2:
        return Mitigation(position, site.resolution, branches, None, None, None, REASON_FEW_BRANCHES)
    starts = np.array([b.start for b in branches])
    throughs = np.array([b.through for b in branches])
    refined = refine_point(
        starts, throughs, position, cfg.inner_radius_m, min_angle_deg=cfg.min_crossing_angle_deg
    )
    refined_road = refine_road(road, position, site.resolution, cfg.inner_radius_m, refined, starts)
    building = cast_rays(np.asarray(site.building, dtype=bool), refined, site.resolution, reach)
    if cfg.road_reach_m is not None:
        refined_road = road_within(refined_road, refined, site.resolution, cfg.road_reach_m)
    return Mitigation(position, site.resolution, branches, refined, refined_road, building, None)


NO_SHIFT: tuple[tuple[float, float], ...] = ((0.0, 0.0),)
"""The shifts of a description without the offset search: the imprints as mitigated."""


def pixel_shift(shift_m: tuple[float, float], resolution: float) -> tuple[int, int]:
    """(rows, cols) of an imprint shift of ``shift_m`` (dx, dy) metres, frame S, rounded to whole
    pixels of ``resolution`` metres (+y is up, rows run down)."""
    return -round(float(shift_m[1]) / resolution), round(float(shift_m[0]) / resolution)


def shift_buildings(mit: Mitigation, shift_m: tuple[float, float]) -> Mitigation:
    """``mit`` with its refined building imprint translated by ``shift_m`` (dx, dy) metres in
    frame S against the road imprint, rounded to whole pixels; pixels shifted in from outside
    are empty. Everything else is shared with ``mit``. A mitigation without imprints, or a shift
    that rounds to no pixel, is returned as it is.

    Used by the query's offset search (:func:`interkey.matching.match.building_shifts`): OSM traces roads
    and buildings apart, so at a junction the map's road can sit a few metres off the buildings
    where the LiDAR sees it, and the pattern then reads the buildings displaced."""
    if mit.building is None:
        return mit
    dr, dc = pixel_shift(shift_m, mit.resolution)
    if dr == 0 and dc == 0:
        return mit
    h, w = mit.building.shape
    out = np.zeros_like(mit.building)
    if abs(dr) < h and abs(dc) < w:
        out[max(dr, 0) : h + min(dr, 0), max(dc, 0) : w + min(dc, 0)] = mit.building[
            max(-dr, 0) : h + min(-dr, 0), max(-dc, 0) : w + min(-dc, 0)
        ]
    return dataclasses.replace(mit, building=out)


# ---------------------------------------------------------------------------------------------
# Branches
# ---------------------------------------------------------------------------------------------


def find_branches(
    road: np.ndarray,
    position: np.ndarray,
    resolution: float,
    *,
    inner_radius_m: float,
    outer_radius_m: float,
    min_length_m: float,
    max_angle_deg: float | None = None,
    line_reach_m: float | None = None,
) -> tuple[Branch, ...]:
    """The branches of a road imprint around ``position`` (see the module docstring).

    ``road`` (M, M) bool, 1 px wide; ``position`` (2,) metres, frame S. Lengths are measured as
    pixel counts times the resolution (a diagonal line reads up to sqrt(2) short).
    ``max_angle_deg``: a branch runs within this angle of the outward radial (:func:`runs_outward`;
    ``None``: any direction, the paper). ``line_reach_m``: each branch's
    :attr:`Branch.line_point` is the mean of its pixels within this distance of ``position``
    (``None``, or a reach at or beyond ``outer_radius_m``: no line point, eq. 3 uses the
    centroid)."""
    m = road.shape[0]
    centre = metric_to_pixel(position, m, resolution)[0]  # continuous (row, col)
    half = math.ceil(outer_radius_m / resolution) + 2
    r0, c0 = max(int(centre[0]) - half, 0), max(int(centre[1]) - half, 0)
    r1, c1 = min(int(centre[0]) + half + 1, m), min(int(centre[1]) + half + 1, m)
    if r0 >= r1 or c0 >= c1:
        return ()
    ri, ro = inner_radius_m / resolution, outer_radius_m / resolution

    def dist2(rr: np.ndarray, cc: np.ndarray) -> np.ndarray:
        """Squared pixel distances to rho_I of the pixel centres (rows, cols of the crop)."""
        return ((rr + r0) + 0.5 - centre[0]) ** 2 + ((cc + c0) + 0.5 - centre[1]) ** 2

    # The imprint is a 1-px line: its few thousand pixels, not the crop's quarter million, are
    # measured and tested.
    rows, cols = pixels(road[r0:r1, c0:c1])
    d2 = dist2(rows, cols)
    inside = (d2 >= ri * ri) & (d2 <= ro * ro)
    if not inside.any():
        return ()
    rows, cols, d2 = rows[inside], cols[inside], d2[inside]
    ann = np.zeros((r1 - r0, c1 - c0), dtype=bool)
    ann[rows, cols] = True
    min_px = max(min_length_m / resolution, 1.0)
    ann = _cut_at_junctions(ann, rows, cols, d2, ri, ro, min_px)

    labels, n = _components(np.ascontiguousarray(ann).view(np.uint8))
    if n == 0:
        return ()
    rows, cols = pixels(ann)
    # Numbered as scipy's ndimage.label numbers them (which the branches' order on equal start
    # angles follows), in a fifth of its time.
    lab = raster_numbered(labels[rows, cols], n)
    order = np.argsort(lab, kind="stable")
    rows, cols, lab = rows[order], cols[order], lab[order]
    d2 = dist2(rows, cols)
    bounds = np.searchsorted(lab, np.arange(1, n + 2))  # every label 1..n has a pixel
    sizes = np.diff(bounds)
    near = np.minimum.reduceat(d2, bounds[:-1])
    keep = (sizes >= min_px) & (near < (ri + RIM_PX) ** 2)
    out = []
    for k in np.flatnonzero(keep):
        rr = rows[bounds[k] : bounds[k + 1]]
        cc = cols[bounds[k] : bounds[k + 1]]
        first = int(np.argmin(d2[bounds[k] : bounds[k + 1]]))
        pix = np.column_stack((rr + r0, cc + c0)).astype(np.int64)
        metric = pixel_centres_to_metric(pix[:, 0], pix[:, 1], m, resolution)
        start, centroid = metric[first].copy(), metric.mean(axis=0)
        if max_angle_deg is not None and not runs_outward(start, centroid, position, max_angle_deg):
            continue
        line_point = None
        if line_reach_m is not None and line_reach_m < outer_radius_m:
            # The configuration keeps the reach beyond R^i, so the start (within RIM_PX of the
            # inner circle) and its neighbours are always among these pixels.
            close = d2[bounds[k] : bounds[k + 1]] <= (line_reach_m / resolution) ** 2
            line_point = metric[close].mean(axis=0)
        out.append(Branch(start=start, centroid=centroid, pixels=pix, line_point=line_point))
    out.sort(key=lambda b: math.atan2(b.start[1] - position[1], b.start[0] - position[0]))
    return tuple(out)


def runs_outward(start: np.ndarray, centroid: np.ndarray, position: np.ndarray, max_angle_deg: float) -> bool:
    """Whether a branch runs away from ``position`` (rho_I): the direction ``start`` ->
    ``centroid`` lies within ``max_angle_deg`` of the outward radial ``start - position``. All
    (2,) metres, one frame. A branch whose centroid is its start (no direction) counts as
    outward."""
    radial = np.asarray(start, dtype=float) - np.asarray(position, dtype=float)
    run = np.asarray(centroid, dtype=float) - np.asarray(start, dtype=float)
    limit = math.cos(math.radians(max_angle_deg)) * float(np.linalg.norm(radial) * np.linalg.norm(run))
    return float(radial @ run) >= limit


def _components(mask: np.ndarray) -> tuple[np.ndarray, int]:
    """8-connected components of an (H, W) uint8 0/1 image: (H, W) int32 labels (0: background)
    and their number. Only the partition is used (OpenCV's numbering may differ from scipy's)."""
    n, labels = cv2.connectedComponents(mask, connectivity=8, ltype=cv2.CV_32S)
    return labels, n - 1


def raster_numbered(labels: np.ndarray, n: int) -> np.ndarray:
    """Component labels (P,) int, 1..n, of the set pixels of an image in raster order,
    renumbered so that the components are numbered 1..n in the raster order of their first
    pixels, as ``scipy.ndimage.label`` numbers them (OpenCV numbers them otherwise). Returns
    (P,) int64."""
    labels = np.asarray(labels, dtype=np.int64)
    first = np.full(n + 1, len(labels), np.int64)
    np.minimum.at(first, labels, np.arange(len(labels)))
    new = np.zeros(n + 1, np.int64)
    new[1 + np.argsort(first[1:], kind="stable")] = np.arange(1, n + 1)
    return new[labels]


def _cut_at_junctions(
    ann: np.ndarray, rows: np.ndarray, cols: np.ndarray, d2: np.ndarray, ri: float, ro: float, min_px: float
) -> np.ndarray:
    """``ann`` with every real junction of the annulus removed and the dead-end spurs of the
    other junctions trimmed (module docstring, step 1). ``rows``, ``cols`` (n,) the pixels of
    ``ann`` in raster order, ``d2`` (n,) their squared distances to rho_I. Pixel units
    throughout. Depends on the components only through their partition, so OpenCV labels them."""
    h, w = ann.shape
    # Junction pixels: three or more 8-neighbours in the annulus.
    count = np.zeros(len(rows), np.int64)
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            if dy or dx:
                rr, cc = rows + dy, cols + dx
                ok = (rr >= 0) & (rr < h) & (cc >= 0) & (cc < w)
                count += ok & ann[np.clip(rr, 0, h - 1), np.clip(cc, 0, w - 1)]
    is_junction = count >= 3
    if not is_junction.any():
        return ann
    u8 = ann.view(np.uint8)
    junction = np.zeros((h, w), np.uint8)
    junction[rows[is_junction], cols[is_junction]] = 1
    grown = cv2.dilate(junction, _EIGHT_U8, borderType=cv2.BORDER_CONSTANT, borderValue=0) & u8
    in_grown = grown[rows, cols].astype(bool)
    seg_lab, n_seg = _components(u8 ^ grown)
    seg = seg_lab[rows, cols]  # 0 on the grown pixels
    rim = (d2 < (ri + RIM_PX) ** 2) | (d2 > (ro - RIM_PX) ** 2)
    seg_size = np.bincount(seg, minlength=n_seg + 1)
    seg_rim = np.zeros(n_seg + 1, bool)
    seg_rim[np.unique(seg[rim])] = True
    long_seg = (seg_size >= min_px) | seg_rim
    long_seg[0] = False

    # Junction clusters joined by short pieces make one junction.
    cl_lab, _ = _components(grown)
    short = ~long_seg[seg] & (seg > 0)
    joined = grown.copy()
    joined[rows[short], cols[short]] = 1
    jun_lab, n_jun = _components(joined)
    # Arms: long segments touching a junction; spurs: short segments touching one cluster only.
    jr, jc = rows[in_grown], cols[in_grown]
    pairs_j, pairs_s, pairs_c = [], [], []
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            if dy == 0 and dx == 0:
                continue
            rr, cc = jr + dy, jc + dx
            ok = (rr >= 0) & (rr < h) & (cc >= 0) & (cc < w)
            s = seg_lab[rr[ok], cc[ok]]
            hit = s > 0
            pairs_s.append(s[hit])
            pairs_j.append(jun_lab[jr[ok][hit], jc[ok][hit]])
            pairs_c.append(cl_lab[jr[ok][hit], jc[ok][hit]])
    ps, pj, pc = np.concatenate(pairs_s), np.concatenate(pairs_j), np.concatenate(pairs_c)
    arms = np.unique(np.column_stack((pj, ps))[long_seg[ps]], axis=0)
    n_arms = np.bincount(arms[:, 0], minlength=n_jun + 1) if len(arms) else np.zeros(n_jun + 1, int)
    real = n_arms >= 3
    real[0] = False
    seg_clusters = np.unique(np.column_stack((ps, pc)), axis=0)
    touches = np.bincount(seg_clusters[:, 0], minlength=n_seg + 1)
    spur = ~long_seg & (touches <= 1)
    spur[0] = False
    drop = real[jun_lab[rows, cols]] | spur[seg]
    out = ann.copy()
    out[rows[drop], cols[drop]] = False
    return out


# ---------------------------------------------------------------------------------------------
# Refined point, eq. 3
# ---------------------------------------------------------------------------------------------


def refine_point(
    starts: np.ndarray,
    centroids: np.ndarray,
    centre: np.ndarray,
    radius: float,
    *,
    min_angle_deg: float = 0.0,
) -> np.ndarray:
    """Eq. 3: the point of the disk |p - centre| <= radius minimising the sum of squared
    perpendicular distances to the lines through ``starts[b]`` and ``centroids[b]``.

    ``starts``, ``centroids`` (B, 2) and ``centre`` (2,) in metres (any one frame); returns (2,)
    float64 in the same frame. With f(p) = sum_b |P_b (p - s_b)|^2, P_b = I - u_b u_b^T, and
    q = p - centre: minimise q^T A q - 2 g^T q with A = sum P_b, g = sum P_b (s_b - centre).

    ``min_angle_deg`` (beyond the paper): an eigen-direction of A whose curvature is below what
    two lines crossing at that angle give (eigenvalue ratio tan^2(angle / 2)) takes no step, as an
    exactly flat one does. Two branches of one straight road are nearly parallel; their lines
    cross far off, so the paper's minimiser runs along the road to the disk's rim (R^i from
    centre) where it should stay at centre. 0: only exactly flat directions (the paper)."""
    starts = np.asarray(starts, dtype=float).reshape(-1, 2)
    centroids = np.asarray(centroids, dtype=float).reshape(-1, 2)
    centre = np.asarray(centre, dtype=float).reshape(2)
    u = centroids - starts
    norm = np.linalg.norm(u, axis=1, keepdims=True)
    u = np.divide(u, norm, out=np.zeros_like(u), where=norm > 0)
    proj = np.eye(2)[None] - u[:, :, None] * u[:, None, :]  # (B, 2, 2)
    a = proj.sum(axis=0)
    g = np.einsum("bij,bj->i", proj, starts - centre)
    evals, evecs = np.linalg.eigh(a)
    gp = evecs.T @ g
    flat = math.tan(math.radians(min(max(min_angle_deg, 0.0), 90.0)) / 2.0) ** 2
    tol = max(1e-9 * max(float(evals.max()), 1.0), flat * float(evals.max()))

    def solve(lam: float) -> np.ndarray:
        den = evals + lam
        # Directions of (nearly) zero curvature (parallel lines) take no step: the minimiser nearest
        # centre.
        return np.divide(gp, den, out=np.zeros(2), where=evals > tol)

    q = solve(0.0)
    if np.linalg.norm(q) > radius:
        lo, hi = 0.0, float(np.linalg.norm(g)) / radius + 1.0
        for _ in range(100):
            mid = 0.5 * (lo + hi)
            if np.linalg.norm(solve(mid)) > radius:
                lo = mid
            else:
                hi = mid
        q = solve(hi)
    return centre + evecs @ q


# ---------------------------------------------------------------------------------------------
# Refined imprints, eqs. 4 and 5
# ---------------------------------------------------------------------------------------------


def refine_road(
    road: np.ndarray,
    position: np.ndarray,
    resolution: float,
    inner_radius_m: float,
    refined: np.ndarray,
    starts: np.ndarray,
) -> np.ndarray:
    """Eq. 4: the road imprint with the disk of radius R^i around ``position`` cleared and 1-px
    lines drawn from ``refined`` to every branch start. (M, M) bool in, (M, M) bool out;
    ``position``, ``refined`` (2,) and ``starts`` (B, 2) in metres, frame S."""
    m = road.shape[0]
    out = road.astype(np.uint8, copy=True)
    centre = metric_to_pixel(position, m, resolution)[0]
    rad = inner_radius_m / resolution
    r0, r1 = max(int(centre[0] - rad) - 1, 0), min(int(centre[0] + rad) + 2, m)
    c0, c1 = max(int(centre[1] - rad) - 1, 0), min(int(centre[1] + rad) + 2, m)
    if r0 < r1 and c0 < c1:
        dr = np.arange(r0, r1) + 0.5 - centre[0]
        dc = np.arange(c0, c1) + 0.5 - centre[1]
        disk = dr[:, None] ** 2 + dc[None, :] ** 2 < rad * rad
        out[r0:r1, c0:c1][disk] = 0
    p = _cv_point(refined, m, resolution)
    for s in np.asarray(starts, dtype=float).reshape(-1, 2):
        cv2.line(out, p, _cv_point(s, m, resolution), 1, thickness=1, lineType=cv2.LINE_8, shift=_LINE_SHIFT)
    return out.astype(bool)


def _cv_point(xy: np.ndarray, m: int, resolution: float) -> tuple[int, int]:
    """A metric point of frame S as a cv2 fixed-point (x, y); cv2 puts integers at pixel centres."""
    rc = metric_to_pixel(xy, m, resolution)[0] - 0.5
    scale = 1 << _LINE_SHIFT
    return round(rc[1] * scale), round(rc[0] * scale)


def cast_rays(building: np.ndarray, origin: np.ndarray, resolution: float, reach_m: float) -> np.ndarray:
    """Eq. 5: the building pixels first met by rays cast from ``origin`` (module docstring, step 4).

    ``building`` (M, M) bool; ``origin`` (2,) metres, frame S; pixels whose centre lies farther
    than ``reach_m`` from the origin are dropped. A pixel containing the origin neither shows nor
    occludes anything. Returns (M, M) bool."""
    m = building.shape[0]
    out = np.zeros_like(building, dtype=bool)
    o = metric_to_pixel(origin, m, resolution)[0]
    reach = reach_m / resolution
    r0, r1 = max(int(o[0] - reach) - 1, 0), min(int(o[0] + reach) + 2, m)
    c0, c1 = max(int(o[1] - reach) - 1, 0), min(int(o[1] + reach) + 2, m)
    if r0 >= r1 or c0 >= c1:
        return out
    rows, cols = pixels(np.asarray(building, dtype=bool)[r0:r1, c0:c1])
    rows, cols = rows + r0, cols + c0
    # Pixel-unit offsets of the pixel centres, y up (counter-clockwise angles as in frame S).
    x = cols + 0.5 - o[1]
    y = o[0] - (rows + 0.5)
    dist = np.hypot(x, y)
    sel = (dist <= reach) & ((np.abs(x) > 0.5) | (np.abs(y) > 0.5))
    rows, cols, x, y, dist = rows[sel], cols[sel], x[sel], y[sel], dist[sel]
    if len(rows) == 0:
        return out
    # A multiple of 8 rays keeps quarter turns of the image exact.
    n_rays = max(8 * math.ceil(2.0 * math.pi * max(reach, 1.0) / 0.5 / 8.0), 360)
    step = 2.0 * math.pi / n_rays
    theta = np.arctan2(y, x)
    corners = np.stack(
        [np.arctan2(y + sy, x + sx) for sx in (-0.5, 0.5) for sy in (-0.5, 0.5)], axis=1
    )  # (P, 4)
    rel = np.mod(corners - theta[:, None] + math.pi, 2.0 * math.pi) - math.pi
    k_lo = np.ceil((theta + rel.min(axis=1)) / step).astype(np.int64)
    k_hi = np.floor((theta + rel.max(axis=1)) / step).astype(np.int64)
    # A pixel narrower than the ray spacing still gets its nearest ray.
    thin = k_hi < k_lo
    k_lo[thin] = k_hi[thin] = np.round(theta[thin] / step).astype(np.int64)
    count = k_hi - k_lo + 1
    pix = np.repeat(np.arange(len(rows)), count)
    first = np.repeat(np.cumsum(count) - count, count)
    ray = np.mod(np.repeat(k_lo, count) + (np.arange(len(pix)) - first), n_rays)
    order = np.lexsort((dist[pix], ray))
    ray_sorted = ray[order]
    head = np.ones(len(order), bool)
    head[1:] = ray_sorted[1:] != ray_sorted[:-1]
    seen = np.unique(pix[order[head]])
    out[rows[seen], cols[seen]] = True
    return out


def road_within(road: np.ndarray, origin: np.ndarray, resolution: float, reach_m: float) -> np.ndarray:
    """The road pixels whose centre lies within ``reach_m`` of ``origin`` ((2,) metres, frame S);
    (M, M) bool in and out."""
    rows, cols = pixels(np.asarray(road, dtype=bool))
    xy = pixel_centres_to_metric(rows, cols, road.shape[0], resolution) - np.asarray(origin, dtype=float)
    far = np.einsum("ij,ij->i", xy, xy) > reach_m * reach_m
    out = np.asarray(road, dtype=bool).copy()
    out[rows[far], cols[far]] = False
    return out
