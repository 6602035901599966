"""Discrepancy mitigation's fast paths give, bit for bit, what their plain formulations give:
the branches found on the few thousand pixels of a 1-px imprint, with OpenCV's component labels
inside the junction cut, are those of the whole-crop computation with scipy's labels; and the
offset search's InterKey path (the road's cells once per query) is describing every shifted
mitigation anew."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
from scipy import ndimage

from interkey.config import Config
from interkey.describe import describe_mitigated, describe_shifted, mitigate_site
from interkey.describe.mitigate import _EIGHT, Branch, find_branches, pixel_shift
from interkey.describe.pattern import interkey_cells_per_ring, polar_cells_turned, set_pixel_offsets
from interkey.geo import RIM_PX, metric_to_pixel, pixel_centres_to_metric, pixel_to_metric
from interkey.lidar.imprint import branch_points, centreline, road_surface
from interkey.matching.match import building_shifts, yaw_turns
from interkey.methods import NO_SHIFT, over_shifts
from synthetic import synthetic_site


def _plain_find_branches(
    road: np.ndarray,
    position: np.ndarray,
    resolution: float,
    *,
    inner_radius_m: float,
    outer_radius_m: float,
    min_length_m: float,
) -> tuple[Branch, ...]:
    """find_branches over the whole crop, with scipy's labels throughout."""
    m = road.shape[0]
    centre = metric_to_pixel(position, m, resolution)[0]  # continuous (row, col)
    half = math.ceil(outer_radius_m / resolution) + 2
    r0, c0 = max(int(centre[0]) - half, 0), max(int(centre[1]) - half, 0)
    r1, c1 = min(int(centre[0]) + half + 1, m), min(int(centre[1]) + half + 1, m)
    if r0 >= r1 or c0 >= c1:
        return ()
    ri, ro = inner_radius_m / resolution, outer_radius_m / resolution
    dr = np.arange(r0, r1) + 0.5 - centre[0]
    dc = np.arange(c0, c1) + 0.5 - centre[1]
    d2 = dr[:, None] ** 2 + dc[None, :] ** 2  # squared pixel distances to rho_I
    ann = road[r0:r1, c0:c1] & (d2 >= ri * ri) & (d2 <= ro * ro)
    if not ann.any():
        return ()
    min_px = max(min_length_m / resolution, 1.0)
    ann = _plain_cut_at_junctions(ann, d2, ri, ro, min_px)

    labels, n = ndimage.label(ann, _EIGHT)
    if n == 0:
        return ()
    rows, cols = np.nonzero(labels)
    lab = labels[rows, cols]
    order = np.argsort(lab, kind="stable")
    rows, cols, lab = rows[order], cols[order], lab[order]
    bounds = np.searchsorted(lab, np.arange(1, n + 2))  # every label 1..n has a pixel
    sizes = np.diff(bounds)
    near = np.minimum.reduceat(d2[rows, cols], bounds[:-1])
    keep = (sizes >= min_px) & (near < (ri + RIM_PX) ** 2)
    out = []
    for k in np.flatnonzero(keep):
        rr = rows[bounds[k] : bounds[k + 1]]
        cc = cols[bounds[k] : bounds[k + 1]]
        first = int(np.argmin(d2[rr, cc]))
        pix = np.column_stack((rr + r0, cc + c0)).astype(np.int64)
        metric = pixel_centres_to_metric(pix[:, 0], pix[:, 1], m, resolution)
        out.append(Branch(start=metric[first].copy(), centroid=metric.mean(axis=0), pixels=pix))
    out.sort(key=lambda b: math.atan2(b.start[1] - position[1], b.start[0] - position[0]))
    return tuple(out)


def _plain_cut_at_junctions(
    ann: np.ndarray, d2: np.ndarray, ri: float, ro: float, min_px: float
) -> np.ndarray:
    u8 = ann.view(np.uint8)
    neighbours = cv2.filter2D(u8, cv2.CV_16S, _EIGHT.astype(np.float32), borderType=cv2.BORDER_CONSTANT)
    junction = ann & (neighbours - u8 >= 3)
    if not junction.any():
        return ann
    grown = ndimage.binary_dilation(junction, _EIGHT) & ann
    seg_lab, n_seg = ndimage.label(ann & ~grown, _EIGHT)
    rim = ann & ((d2 < (ri + RIM_PX) ** 2) | (d2 > (ro - RIM_PX) ** 2))
    seg_size = np.bincount(seg_lab.ravel(), minlength=n_seg + 1)
    seg_rim = np.zeros(n_seg + 1, bool)
    seg_rim[np.unique(seg_lab[rim])] = True
    long_seg = (seg_size >= min_px) | seg_rim
    long_seg[0] = False

    # Junction clusters joined by short pieces make one junction.
    cl_lab, _ = ndimage.label(grown, _EIGHT)
    short = ~long_seg[seg_lab] & (seg_lab > 0)
    jun_lab, n_jun = ndimage.label(grown | short, _EIGHT)
    # Arms: long segments touching a junction; spurs: short segments touching one cluster only.
    jr, jc = np.nonzero(grown)
    pairs_j, pairs_s, pairs_c = [], [], []
    h, w = ann.shape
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
    return ann & ~real[jun_lab] & ~spur[seg_lab]


def _roads(rng: np.random.Generator, m: int) -> np.ndarray:
    img = np.zeros((m, m), np.uint8)
    for _ in range(int(rng.integers(2, 6))):
        p = rng.integers(0, m, 4)
        cv2.line(img, (int(p[0]), int(p[1])), (int(p[2]), int(p[3])), 1, int(rng.integers(20, 60)))
    return img.astype(bool)


def test_find_branches_on_the_imprint_pixels_is_the_whole_crop_computation() -> None:
    cfg = Config()
    dc, m, res = cfg.describe, cfg.image.pixels, cfg.image.resolution
    rng = np.random.default_rng(7)
    cases = 0
    for _ in range(12):
        road = centreline(road_surface(_roads(rng, m), cfg), cfg)
        junctions = branch_points(road)
        # Around the centreline's branch points (where the junction cut works) and anywhere.
        picks = junctions[rng.permutation(len(junctions))[:4]] + rng.uniform(
            -20, 20, (min(4, len(junctions)), 2)
        )
        for rc in (*picks, *rng.uniform(0, m, (2, 2))):
            position = pixel_to_metric(np.asarray(rc, float).reshape(1, 2), m, res)[0]
            args = (road, position, res)
            kw = dict(
                inner_radius_m=dc.inner_radius_m,
                outer_radius_m=dc.outer_radius_m,
                min_length_m=dc.min_branch_length_m,
            )
            got, want = find_branches(*args, **kw), _plain_find_branches(*args, **kw)
            assert len(got) == len(want)
            for a, b in zip(got, want, strict=True):
                assert np.array_equal(a.start, b.start) and np.array_equal(a.centroid, b.centroid)
                assert np.array_equal(a.pixels, b.pixels)
            cases += len(want) > 0
    assert cases > 20


def _plain_polar_cells_turned(
    offsets: np.ndarray, radius_m: float, cells: np.ndarray, orient: np.ndarray, centred: bool
) -> np.ndarray:
    rings = len(cells)
    first = np.concatenate(([0], np.cumsum(cells)[:-1]))
    rho = np.hypot(offsets[:, 0], offsets[:, 1])
    ring = np.floor(rho * (rings / radius_m)).astype(np.int64)
    inside = ring < rings
    angle = np.arctan2(offsets[inside, 1], offsets[inside, 0])
    n = cells[ring[inside]]
    phi = np.mod(angle[None, :] - orient[:, None], 2.0 * math.pi)
    cell = np.mod(np.floor(phi * (n / (2.0 * math.pi)) + (0.5 if centred else 0.0)).astype(np.int64), n)
    out = np.full((len(orient), len(offsets)), -1, dtype=np.int64)
    out[:, inside] = first[ring[inside]] + cell
    return out


def test_compiled_polar_cells_are_numpys() -> None:
    """The compiled cell loop (fmod only where it is not plain arithmetic) against the array code."""
    rng = np.random.default_rng(8)
    cells = interkey_cells_per_ring(8, 8)
    for _ in range(20):
        off = rng.uniform(-45.0, 45.0, (3000, 2))
        off[:100] = np.round(off[:100] / 0.16) * 0.16  # pixel centres: exact angles of the grid
        off[100:110] = 0.0
        orient = np.concatenate(
            (
                rng.uniform(-4.0, 4.0, 20),
                rng.uniform(-40.0, 40.0, 5),
                [0.0, math.pi, -math.pi, 2 * math.pi, 4 * math.pi],
            )
        )
        for centred in (True, False):
            got = polar_cells_turned(off, 40.0, cells, orient, centred=centred)
            assert np.array_equal(got, _plain_polar_cells_turned(off, 40.0, cells, orient, centred))


_SHIFT_CASES = [
    (np.radians([5, 115, 230]), {}),  # three-way, default buildings
    (np.radians([0, 90, 180, 270]), {"junction_m": (2.0, -1.5), "rotation_rad": 0.3}),  # symmetric
    (np.radians([10, 100, 200]), {"buildings": None}),  # no buildings at all
    (np.radians([0, 60]), {"bend_m": 6.0, "modality": "lidar"}),
    (np.radians([0, 120, 240]), {"junction_m": (50.0, 0.0)}),  # buildings at the image's edge
    (np.radians([0]), {}),  # one branch: the description fails
]


@pytest.mark.parametrize(("angles", "kwargs"), _SHIFT_CASES)
def test_describe_shifted_is_over_shifts_bit_for_bit(angles, kwargs) -> None:
    """The offset search's InterKey path (the orientation and the road's cells once, each shift's
    buildings ORed in) gives exactly the keypoints of describing every shifted mitigation anew:
    the same bits, poses and order, shift-major; a failed mitigation or the single no-shift is
    the plain description."""
    cfg = Config()
    mit = mitigate_site(synthetic_site(angles, **kwargs), cfg.describe)
    turns = yaw_turns(cfg.match)
    for shifts in (building_shifts(cfg.match), NO_SHIFT, ((0.0, 0.0), (2.0, 0.0), (-1.0, 4.5))):
        want = over_shifts(mit, shifts, lambda m: describe_mitigated(m, cfg.describe, "all", turns=turns))
        got = describe_shifted(mit, cfg.describe, "all", turns=turns, shifts=shifts)
        assert (got.ok, got.reason, got.branches) == (want.ok, want.reason, want.branches)
        assert len(got.keypoints) == len(want.keypoints)
        for a, b in zip(got.keypoints, want.keypoints, strict=True):
            assert np.array_equal(a.bits, b.bits) and a.symmetric == b.symmetric
            assert (a.pose.x, a.pose.y, a.pose.yaw) == (b.pose.x, b.pose.y, b.pose.yaw)
    if mit.ok:
        # Not vacuous: the search's shifts do change the bits of the buildings' keypoints.
        kps = describe_shifted(
            mit, cfg.describe, "all", turns=turns, shifts=building_shifts(cfg.match)
        ).keypoints
        per = len(kps) // 9
        moved = any(not np.array_equal(kps[k].bits, kps[k + per].bits) for k in range(per))
        assert moved == bool(mit.building.any())


@pytest.mark.parametrize(("angles", "kwargs"), _SHIFT_CASES)
def test_scan_context_shifted_is_over_shifts_bit_for_bit(angles, kwargs) -> None:
    """Scan Context's offset search shares the road's cells in the same way: every turn and shift
    gives exactly the keypoints of describing every shifted mitigation anew, shift-major."""
    from interkey.baselines import scan_context

    cfg = Config()
    sc = cfg.baselines
    mit = mitigate_site(synthetic_site(angles, **kwargs), cfg.describe, reach_m=sc.scan_context_radius_m)
    turns = yaw_turns(cfg.match)
    for shifts in (building_shifts(cfg.match), NO_SHIFT, ((0.0, 0.0), (2.0, 0.0), (-1.0, 4.5))):
        want = over_shifts(mit, shifts, lambda m: scan_context.describe_mitigated(m, sc, turns=turns))
        got = scan_context.describe_mitigated(mit, sc, turns=turns, shifts=shifts)
        assert (got.ok, got.reason, got.branches) == (want.ok, want.reason, want.branches)
        assert len(got.keypoints) == len(want.keypoints)
        for a, b in zip(got.keypoints, want.keypoints, strict=True):
            assert np.array_equal(a.bits, b.bits)
            assert (a.pose.x, a.pose.y, a.pose.yaw) == (b.pose.x, b.pose.y, b.pose.yaw)
    if mit.ok:
        # The compiled bits are the cell indices' of the plain encoder at every turn (the first
        # shift is none: the combined imprint as it is).
        offsets = set_pixel_offsets(mit.combined, mit.refined, mit.resolution, sc.scan_context_radius_m)
        for kp, t in zip(got.keypoints, turns, strict=False):
            assert np.array_equal(kp.bits, _plain_scan_context(offsets, sc, t))


def _plain_scan_context(offsets: np.ndarray, sc, yaw: float) -> np.ndarray:
    """Scan Context's packed bits from the cell indices (the reference of the compiled bits)."""
    from interkey.baselines.scan_context import cells_per_ring
    from interkey.describe.pattern import pack_cells, polar_cells

    cells = cells_per_ring(sc)
    return pack_cells(polar_cells(offsets, sc.scan_context_radius_m, cells, yaw), int(cells.sum()))


def test_pixel_shift_rounds_to_whole_pixels_with_rows_running_down() -> None:
    assert pixel_shift((3.0, -1.0), 0.16) == (6, 19)  # 3.04 m right, 0.96 m down
    assert pixel_shift((0.0, 3.0), 0.16) == (-19, 0)
    assert pixel_shift((0.07, -0.07), 0.16) == (0, 0)


def test_shifted_buildings_may_leave_the_image() -> None:
    """The edge case of the bit-for-bit test above: at a junction 50 m from the imprint's centre a
    3 m shift east pushes building pixels out of the image, which both paths drop."""
    from interkey.describe.mitigate import shift_buildings

    mit = mitigate_site(synthetic_site(np.radians([0, 120, 240]), junction_m=(50.0, 0.0)), Config().describe)
    assert mit.ok and mit.building.sum() - shift_buildings(mit, (3.0, 0.0)).building.sum() > 0
