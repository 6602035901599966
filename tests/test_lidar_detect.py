"""Imprints and intersection detection (Sec. III-B) on synthetic accumulated clouds with known
junction centres."""

from __future__ import annotations

import dataclasses
import importlib

import cv2
import numpy as np
import pytest

from interkey.config import Config
from interkey.geo import SE2, metric_to_pixel, pixel_centres_to_metric
from interkey.lidar.accumulate import Cloud
from interkey.lidar.detect import detect, detect_site, refine_junction, translated
from interkey.lidar.imprint import (
    branch_points,
    crossing_numbers,
    fill_small_holes,
    make_imprints,
    pixels,
    prune_spurs,
    rasterize,
    thin,
)
from synthetic import assert_detected_at

CFG = Config()


def junction_cloud(
    arm_angles_deg: list[float],
    *,
    centre: tuple[float, float],
    rotation_deg: float,
    width: float = 7.0,
    seed: int = 0,
    density: float = 25.0,
    length: float = 90.0,
    holes: int = 4,
    noise: float = 0.05,
) -> Cloud:
    """Road arms of ``width`` metres leaving ``centre`` at the given angles (before a rotation
    by ``rotation_deg``), densely sampled, with building walls 3 m beside every arm, a little
    noise and a few missing patches; frame L_c, the vehicle at the origin."""
    rng = np.random.default_rng(seed)
    road, building = [], []
    for a in np.radians(arm_angles_deg):
        u = np.array([np.cos(a), np.sin(a)])
        n = np.array([-u[1], u[0]])
        k = int(length * width * density)
        t = rng.uniform(0.0, length, k)
        s = rng.uniform(-width / 2, width / 2, k)
        road.append(t[:, None] * u + s[:, None] * n)
        for side in (-1.0, 1.0):
            t = np.arange(width / 2 + 4.0, length, 0.1)
            building.append(t[:, None] * u + side * (width / 2 + 3.0) * n + rng.normal(0, 0.1, (len(t), 2)))
    road_xy = np.concatenate(road)
    for _ in range(holes):
        c = rng.uniform(-40, 40, 2)
        road_xy = road_xy[np.linalg.norm(road_xy - c, axis=1) > 1.5]
    road_xy = road_xy + rng.normal(0, noise, road_xy.shape)
    T = SE2(centre[0], centre[1], np.radians(rotation_deg))
    return Cloud(
        road=T.apply(road_xy).astype(np.float32),
        building=T.apply(np.concatenate(building)).astype(np.float32),
        centre=0,
        keyframe_xy=np.zeros((1, 2)),
    )


FOUR_WAY = [0.0, 90.0, 180.0, 270.0]
T_JUNCTION = [0.0, 90.0, 180.0]
CASES = [(17.0, (8.0, -5.0)), (-40.0, (-12.0, 9.0)), (100.0, (15.0, 12.0))]


@pytest.mark.parametrize("width", [6.0, 8.0])
@pytest.mark.parametrize(("rotation", "centre"), CASES)
@pytest.mark.parametrize("arms", [FOUR_WAY, T_JUNCTION], ids=["four-way", "T"])
def test_detects_junction_within_2m(arms, rotation, centre, width):
    cloud = junction_cloud(arms, centre=centre, rotation_deg=rotation, width=width, seed=int(rotation) + 100)
    site = detect_site(cloud, CFG)
    assert site is not None
    assert np.linalg.norm(site.position - np.array(centre)) < 2.0
    m = CFG.image.pixels
    assert site.road.shape == site.building.shape == (m, m)
    assert site.road.dtype == site.building.dtype == np.bool_
    assert site.modality == "lidar"
    assert site.T_ref_S == SE2.identity()
    assert site.resolution == CFG.image.resolution
    assert site.node_id is None
    # The building imprint holds the walls: a wall point beside the first arm is set.
    a = np.radians(arms[0] + rotation)
    wall = (
        np.array(centre)
        + 30.0 * np.array([np.cos(a), np.sin(a)])
        + (width / 2 + 3.0) * np.array([-np.sin(a), np.cos(a)])
    )
    r, c = np.floor(metric_to_pixel(wall, m, CFG.image.resolution)[0]).astype(int)
    assert site.building[r - 2 : r + 3, c - 2 : c + 3].any()


@pytest.mark.parametrize("arms", [[0.0, 90.0], [0.0, 180.0]], ids=["bend", "straight"])
def test_bend_and_straight_road_are_not_intersections(arms):
    cloud = junction_cloud(arms, centre=(6.0, -3.0), rotation_deg=25.0, seed=3)
    det = detect(make_imprints(cloud, CFG), CFG)
    assert len(det.corners) > 0  # Harris does fire on the bend / the road ends ...
    assert det.position is None  # ... but none of it is near a branch point
    assert detect_site(cloud, CFG) is None


def test_plain_harris_takes_a_bend_for_a_corner():
    # The paper's detector without the branch-point test: a bend is a "corner".
    cfg = CFG.replace(lidar=dataclasses.replace(CFG.lidar, junction_radius_m=None))
    cloud = junction_cloud([0.0, 90.0], centre=(6.0, -3.0), rotation_deg=25.0, seed=3)
    assert detect(make_imprints(cloud, cfg), cfg).position is not None


def test_nearest_junction_to_the_vehicle_is_kept():
    near = junction_cloud(FOUR_WAY, centre=(-14.0, 3.0), rotation_deg=10.0, seed=1, length=30.0)
    far = junction_cloud(T_JUNCTION, centre=(28.0, 20.0), rotation_deg=-30.0, seed=2, length=30.0)
    cloud = Cloud(
        road=np.concatenate([near.road, far.road]),
        building=np.concatenate([near.building, far.building]),
        centre=0,
        keyframe_xy=np.zeros((1, 2)),
    )
    det = detect(make_imprints(cloud, CFG), CFG)
    assert len(det.candidates) >= 2
    assert np.linalg.norm(det.position - np.array([-14.0, 3.0])) < 2.0
    # With a distance limit closer than both, nothing is detected.
    cfg = CFG.replace(lidar=dataclasses.replace(CFG.lidar, detect_max_distance_m=10.0))
    assert detect(make_imprints(cloud, cfg), cfg).position is None


def test_empty_cloud_gives_no_site():
    cloud = Cloud(np.zeros((0, 2), np.float32), np.zeros((0, 2), np.float32), 0, np.zeros((1, 2)))
    assert detect_site(cloud, CFG) is None


def test_refined_point_after_describe_within_2m():
    describe_mod = pytest.importorskip("interkey.describe")
    if not hasattr(describe_mod, "describe"):
        pytest.skip("interkey.describe.describe not available yet")
    for arms, centre, rot in [(FOUR_WAY, (8.0, -5.0), 17.0), (T_JUNCTION, (-6.0, 7.0), -40.0)]:
        site = detect_site(junction_cloud(arms, centre=centre, rotation_deg=rot, seed=7), CFG)
        assert site is not None
        desc = describe_mod.describe(site, CFG.describe)
        assert desc.ok, desc.reason
        assert np.linalg.norm(desc.refined - np.array(centre)) < 2.0


# ---------------------------------------------------------------------------------------------
# Building blocks
# ---------------------------------------------------------------------------------------------


def test_rasterize_uses_the_imprint_layout():
    m, res = 750, 0.16
    xy = np.array([[10.0, 5.0], [-59.9, 59.9], [61.0, 0.0], [0.0, -70.0]])
    img = rasterize(xy, m, res)
    rows, cols = pixels(img)
    assert len(rows) == 2  # the last two lie outside the 120 m image
    expected = np.floor(metric_to_pixel(xy[:2], m, res)).astype(int)
    assert {tuple(p) for p in expected} == set(zip(rows.tolist(), cols.tolist(), strict=True))
    back = pixel_centres_to_metric(rows, cols, m, res)
    assert np.abs(np.sort(back, axis=0) - np.sort(xy[:2], axis=0)).max() <= res


def test_fill_small_holes_fills_only_small_enclosed_holes():
    mask = np.zeros((100, 100), np.uint8)
    mask[10:90, 10:90] = 1
    mask[20:23, 20:23] = 0  # small hole
    mask[40:80, 40:80] = 0  # large hole
    mask[0:5, 50] = 0  # touches nothing enclosed
    out = fill_small_holes(mask, 50)
    assert out[20:23, 20:23].all()
    assert not out[45:75, 45:75].any()
    assert out[10:90, 10:90].sum() == mask[10:90, 10:90].sum() + 9


def test_thin_gives_one_pixel_wide_connected_centreline():
    mask = np.zeros((120, 200), bool)
    mask[40:80, 10:190] = True  # a 40 px wide bar
    mask[40:115, 90:120] = True  # a stem: a T
    sk = thin(mask)
    assert sk.any() and not (sk & ~mask).any()
    assert not (sk[:-1, :-1] & sk[1:, :-1] & sk[:-1, 1:] & sk[1:, 1:]).any()  # no 2x2 block
    assert cv2.connectedComponents(sk.astype(np.uint8), connectivity=8)[0] == 2  # one piece
    rows, _ = pixels(sk[:, 40:60])
    assert np.all(np.abs(rows - 59.5) <= 1.5)  # the bar's centreline runs along its middle
    assert len(branch_points(sk)) >= 1


def test_crossing_numbers_tell_ends_lines_branches_and_staircases():
    sk = np.zeros((9, 9), bool)
    sk[4, 1:8] = True  # a horizontal line
    sk[5:8, 4] = True  # a stem down from its middle
    rows = np.array([4, 4, 7, 4])
    cols = np.array([1, 2, 4, 4])
    assert crossing_numbers(sk, rows, cols).tolist() == [1, 2, 1, 3]
    stair = np.zeros((5, 5), bool)
    stair[[1, 1, 2, 2, 3], [0, 1, 1, 2, 2]] = True  # 4-connected steps: each has 3 neighbours
    assert crossing_numbers(stair, np.array([1, 2]), np.array([1, 2])).tolist() == [2, 2]


def test_prune_spurs_removes_short_spurs_and_keeps_branches():
    sk = np.zeros((100, 100), bool)
    sk[50, 5:95] = True  # main line
    sk[51:60, 30] = True  # 9 px spur
    sk[51:90, 70] = True  # 39 px branch
    sk[10, 10:15] = True  # isolated 5 px piece
    out = prune_spurs(sk, 20.0)
    assert not out[51:60, 30].any()
    assert out[51:90, 70].all()
    assert out[50, 5:95].all()
    assert not out[10].any()
    assert len(branch_points(out)) == 1
    assert np.array_equal(prune_spurs(sk, 0.0), sk)


def test_prune_spurs_repeats_when_a_pruned_fork_leaves_a_stem():
    sk = np.zeros((60, 100), bool)
    sk[10, 5:95] = True  # main line
    sk[11:25, 50] = True  # 14 px stem ...
    for k in range(1, 8):  # ... forking into two 7 px tines
        sk[24 + k, 50 - k] = sk[24 + k, 50 + k] = True
    out = prune_spurs(sk, 18.0)
    assert not out[11:, :].any()
    assert out[10, 5:95].all()
    assert len(branch_points(out)) == 0
    once = prune_spurs(sk, 18.0, max_passes=1)
    assert once[11:24, 50].all() and not once[25:, :].any()


def test_refine_junction_undoes_the_thinning_kink_of_a_t():
    cloud = junction_cloud(T_JUNCTION, centre=(0.0, 0.0), rotation_deg=0.0, width=8.0, seed=5, holes=0)
    im = make_imprints(cloud, CFG)
    junction = pixel_centres_to_metric(*branch_points(im.skeleton).T, CFG.image.pixels, CFG.image.resolution)
    # Thinning puts the branch point of a T up the stem, over a metre from the crossing ...
    assert np.linalg.norm(junction, axis=1).min() > 1.0
    refined = refine_junction(im.skeleton, junction[0], CFG)
    # ... and the branch lines put it back.
    assert refined is not None and np.linalg.norm(refined) < 0.5


def _strip(rng: np.random.Generator, a: np.ndarray, b: np.ndarray, width: float) -> np.ndarray:
    """Road points filling a strip of ``width`` metres from ``a`` to ``b`` (metres, L_c)."""
    d = b - a
    length = float(np.hypot(*d))
    u, n = d / length, np.array([-d[1], d[0]]) / length
    k = int(length * width * 25.0)
    return a + rng.uniform(0.0, length, k)[:, None] * u + rng.uniform(-width / 2, width / 2, k)[:, None] * n


def _road_cloud(road: np.ndarray) -> Cloud:
    """A one-keyframe cloud of road points only (``road`` (N, 2) metres, L_c), no buildings."""
    none = np.zeros((0, 2), np.float32)
    return Cloud(road=road.astype(np.float32), building=none, centre=0, keyframe_xy=np.zeros((1, 2)))


def test_a_dual_carriageway_gives_the_crossing_nearest_not_the_middle_of_both() -> None:
    """A cross street over a dual road whose carriageways lie 14 m apart: OSM has two junction
    nodes, A (20, 0) and B (20, -14). The vehicle at the origin sees A nearest; the detection is A,
    not half-way to B: the corners of both crossings are not averaged, and B's crossing, inside
    the refinement's annulus, is cut out of it (its carriageway would pull the point 4.6 m)."""
    rng = np.random.default_rng(11)
    road = np.concatenate(
        [
            _strip(rng, np.array([-45.0, 0.0]), np.array([70.0, 0.0]), 7.0),
            _strip(rng, np.array([-45.0, -14.0]), np.array([70.0, -14.0]), 7.0),
            _strip(rng, np.array([20.0, -60.0]), np.array([20.0, 50.0]), 7.0),
        ]
    )
    cloud = _road_cloud(road)
    det = detect(make_imprints(cloud, CFG), CFG)
    assert det.position is not None
    assert np.linalg.norm(det.position - [20.0, 0.0]) < 2.0


@pytest.mark.parametrize(("width", "opening_m", "junction"), [
    (2.6, 1.5, False),  # a driveway the network calls road: opened away, no junction
    (2.6, 1.0, True),  # the 1 m opening used before: a false junction at the driveway
    (4.0, 1.5, True),  # a 4 m service road stays a side road
])  # fmt: skip
def test_the_opening_removes_driveways_and_keeps_narrow_side_roads(width, opening_m, junction) -> None:
    """A straight 7 m road along x with a strip of ``width`` metres leaving it at x = 12 m and
    running 15 m beyond the kerb (to y = 18.5 m: a spur of ~17 m from the centreline, longer
    than the spur limit). The opening's disk (``lidar.opening_radius_m``, 1.5 m: 3 m across)
    does not fit into a 2.6 m driveway, the narrowest of the simulator's unmapped paved strips,
    so it leaves no side branch; it fits into a 4 m service road, which is detected at its
    junction."""
    rng = np.random.default_rng(5)
    road = np.concatenate(
        [
            _strip(rng, np.array([-50.0, 0.0]), np.array([60.0, 0.0]), 7.0),
            _strip(rng, np.array([12.0, 3.0]), np.array([12.0, 18.5]), width),
        ]
    )
    cloud = _road_cloud(road)
    cfg = CFG.replace(lidar=dataclasses.replace(CFG.lidar, opening_radius_m=opening_m))
    det = detect(make_imprints(cloud, cfg), cfg)
    assert_detected_at(det.position, (12.0, 0.0) if junction else None)


def _skeleton_near(site, xy_ref: np.ndarray, radius_m: float = 1.5) -> bool:
    """Whether ``site``'s centreline has a pixel within ``radius_m`` of ``xy_ref`` ((2,) metres
    in L_c, the site's reference frame); False when that point lies outside its image."""
    xy_s = site.T_ref_S.inverse().apply(np.asarray(xy_ref, dtype=float))[0]
    m, res = site.size, site.resolution
    if np.abs(xy_s).max() > m * res / 2 - radius_m:
        return False
    rows, cols = np.nonzero(site.road)
    pts = pixel_centres_to_metric(rows, cols, m, res)
    return bool((np.linalg.norm(pts - xy_s, axis=1) <= radius_m).any())


def test_far_junction_described_on_imprints_made_around_it():
    """A four-way crossing 45 m from the vehicle: the vehicle-centred imprint (60 m to its edge)
    cuts the arm beyond the junction at 15 m, inside the descriptor's 40 m disk. The site is
    re-made around the detection: its frame S is L_c moved to the junction, the point is still
    the crossing, and the arm is there 35 m beyond it. ``recentre_beyond_m: null`` keeps the
    paper's imprint, where that part of the arm is missing."""
    centre, rot = np.array([43.0, 13.0]), 17.0
    cloud = junction_cloud(FOUR_WAY, centre=tuple(centre), rotation_deg=rot, length=70.0, seed=3)
    u = np.array([np.cos(np.radians(rot)), np.sin(np.radians(rot))])
    beyond = centre + 35.0 * u  # on the arm pointing away from the vehicle, 81 m from it

    site = detect_site(cloud, CFG)
    assert site is not None
    assert np.hypot(site.T_ref_S.x, site.T_ref_S.y) > CFG.lidar.recentre_beyond_m
    assert site.T_ref_S.yaw == 0.0  # a translation: the axes stay L_c's
    assert_detected_at(site.T_ref_S.apply(site.position)[0], centre)
    assert np.linalg.norm(site.position) < CFG.lidar.refine_inner_m
    assert _skeleton_near(site, beyond)

    paper = CFG.replace(lidar=dataclasses.replace(CFG.lidar, recentre_beyond_m=None))
    old = detect_site(cloud, paper)
    assert old is not None and old.T_ref_S == SE2.identity()
    assert_detected_at(old.position, centre)
    assert not _skeleton_near(old, beyond)


def test_near_junction_keeps_vehicle_centred_imprints():
    """Within ``recentre_beyond_m`` of the vehicle nothing changes: the same site either way."""
    cloud = junction_cloud(T_JUNCTION, centre=(8.0, -5.0), rotation_deg=17.0, seed=4)
    on = detect_site(cloud, CFG)
    off = detect_site(cloud, CFG.replace(lidar=dataclasses.replace(CFG.lidar, recentre_beyond_m=None)))
    assert on is not None and off is not None
    assert on.T_ref_S == SE2.identity()
    assert np.array_equal(on.position, off.position)
    assert np.array_equal(on.road, off.road) and np.array_equal(on.building, off.building)


def test_translated_moves_every_coordinate_and_keeps_dtypes():
    cloud = Cloud(
        road=np.array([[1.0, 2.0]], np.float32),
        building=np.array([[3.0, -1.0]], np.float32),
        centre=5,
        keyframe_xy=np.array([[0.0, 0.0], [2.0, 0.0]]),
        building_source=np.array([0], np.int16),
        free_space=np.array([[[1.0, 1.0], [2.0, 1.0], [1.0, 2.0]]], np.float32),
        path_xy=None,
    )
    moved = translated(cloud, np.array([1.0, 1.0]))
    assert np.array_equal(moved.road, [[0.0, 1.0]]) and moved.road.dtype == np.float32
    assert np.array_equal(moved.building, [[2.0, -2.0]])
    assert np.array_equal(moved.keyframe_xy, [[-1.0, -1.0], [1.0, -1.0]])
    assert np.array_equal(moved.free_space, [[[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]])
    assert moved.free_space.dtype == np.float32
    assert moved.path_xy is None and moved.ground is None
    assert moved.centre == 5 and np.array_equal(moved.building_source, [0])


def test_far_site_kept_where_the_second_detection_finds_another_junction(monkeypatch):
    """Where the detection on the re-made imprints lies farther than ``refine_inner_m`` from
    their origin (another junction, not the one detected first), or finds nothing, the first
    site stands: the vehicle-centred imprints and the identity ``T_ref_S``."""
    # The package's `detect` (the function) hides the module of that name as an attribute.
    detect_mod = importlib.import_module("interkey.lidar.detect")

    cloud = junction_cloud(FOUR_WAY, centre=(43.0, 13.0), rotation_deg=17.0, length=70.0, seed=3)
    first = detect(make_imprints(cloud, CFG), CFG)
    for elsewhere in (np.array([CFG.lidar.refine_inner_m + 1.0, 0.0]), None):
        monkeypatch.setattr(
            detect_mod, "detect", lambda im, cfg, p=elsewhere: dataclasses.replace(first, position=p)
        )
        site = detect_mod.recentred_site(cloud, first, CFG)
        assert site is not None and site.T_ref_S == SE2.identity()
        assert np.array_equal(site.position, first.position)
        assert site.road is first.imprints.skeleton
