"""Discrepancy mitigation (Sec. III-C1, eqs. 3-5): branches, the refined point, refined imprints."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from interkey.config import DescribeConfig
from interkey.describe import REASON_EMPTY, REASON_FEW_BRANCHES, describe, mitigate_site
from interkey.describe.mitigate import cast_rays, raster_numbered, refine_point, road_within, runs_outward
from interkey.geo import metric_to_pixel, pixel_centres_to_metric
from interkey.types import Site
from synthetic import SMALL_IMAGE, _polyline, small_describe_config, synthetic_site

SMALL = small_describe_config()


def _deg(*a: float) -> np.ndarray:
    return np.radians(a)


@pytest.mark.parametrize("angles", [(0, 90, 180, 270), (0, 90, 180), (0, 140, 240), (20, 100, 200)])
@pytest.mark.parametrize("offset", [(4.0, 0.0), (0.0, -4.0), (2.8, 2.8), (-3.0, 2.6)])
def test_centre_drawn_4m_off_is_refined_to_the_truth(angles, offset):
    """A skeleton whose junction lies 4 m off the true centre, the branches' inner parts bent
    towards it: the branch lines in the annulus still meet at the truth (paper default size)."""
    truth = -np.array(offset)
    site = synthetic_site(
        _deg(*angles), junction_m=truth, position_m=(0.0, 0.0), bend_m=5.0, modality="lidar"
    )
    mit = mitigate_site(site, DescribeConfig())
    assert mit.ok and len(mit.branches) == len(angles)
    assert np.linalg.norm(mit.refined - truth) < 1.0
    # Inside the disk the refined road imprint runs straight from the refined point along the
    # true branches: every pixel there lies within 1 m of a true branch ray.
    rows, cols = np.nonzero(mit.road)
    xy = pixel_centres_to_metric(rows, cols, site.size, site.resolution)
    xy = xy[np.linalg.norm(xy, axis=1) < DescribeConfig().inner_radius_m]
    assert len(xy) > 20
    u = np.column_stack((np.cos(_deg(*angles)), np.sin(_deg(*angles))))
    rel = xy - truth
    along = rel @ u.T
    perp = np.abs(rel[:, :1] * u[:, 1] - rel[:, 1:] * u[:, 0])
    perp[along < -1.0] = np.inf
    assert perp.min(axis=1).max() < 1.0


def test_refined_point_stays_in_the_disk():
    """Three branch lines that meet at (8, 0), outside the disk of R^i = 5 m around the
    preprocessed point: the refined point is the constrained optimum on the disk boundary."""
    m, res = SMALL_IMAGE.pixels, SMALL_IMAGE.resolution
    road = np.zeros((m, m), np.uint8)
    meet = np.array([8.0, 0.0])
    for a in _deg(160, 180, 200):
        u = np.array([math.cos(a), math.sin(a)])
        # Far intersection of the line meet + t u with the circle |p| = 5.
        b = meet @ u
        t = -b + math.sqrt(b * b - (meet @ meet - 25.0))
        exit_ = meet + t * u
        _polyline(road, np.array([[0.0, 0.0], exit_, meet + 27.0 * u]), m, res, closed=False)
    site = synthetic_site(_deg(0), image=SMALL_IMAGE, buildings=None)
    site = dataclasses.replace(site, road=road.astype(bool))
    mit = mitigate_site(site, SMALL)
    assert mit.ok and len(mit.branches) == 3
    assert np.linalg.norm(mit.refined) == pytest.approx(SMALL.inner_radius_m, abs=1e-6)
    assert mit.refined == pytest.approx([5.0, 0.0], abs=0.3)


def test_refine_point_known_answers():
    # Two perpendicular lines crossing at (1, 2).
    p = refine_point(
        np.array([[5.0, 2.0], [1.0, 6.0]]), np.array([[9.0, 2.0], [1.0, 9.0]]), np.zeros(2), 10.0
    )
    assert p == pytest.approx([1.0, 2.0])
    # The same lines with a disk of radius 1 around the origin: the minimiser of
    # (x - 1)^2 + (y - 2)^2 over the unit disk is (1, 2) / sqrt(5).
    p = refine_point(np.array([[5.0, 2.0], [1.0, 6.0]]), np.array([[9.0, 2.0], [1.0, 9.0]]), np.zeros(2), 1.0)
    assert p == pytest.approx(np.array([1.0, 2.0]) / math.sqrt(5.0), abs=1e-6)
    # Two parallel (collinear) branches of a straight road through (0, 3): the point nearest the
    # preprocessed point.
    p = refine_point(
        np.array([[5.0, 3.0], [-5.0, 3.0]]), np.array([[9.0, 3.0], [-9.0, 3.0]]), np.zeros(2), 10.0
    )
    assert p == pytest.approx([0.0, 3.0])


def test_a_branch_is_cut_where_it_meets_another_junction():
    site = synthetic_site(_deg(0, 90, 180), buildings=None)
    road = site.road.astype(np.uint8)
    _polyline(road, np.array([[25.0, -40.0], [25.0, 40.0]]), site.size, site.resolution, closed=False)
    mit = mitigate_site(dataclasses.replace(site, road=road.astype(bool)), DescribeConfig())
    east = [b for b in mit.branches if b.start[0] > 5.0]
    assert len(mit.branches) == 3 and len(east) == 1
    # The east branch runs from R^i = 10 m to the cross street at 25 m, not along it.
    assert east[0].centroid == pytest.approx([17.4, 0.0], abs=0.6)
    assert np.abs(east[0].centroid[1]) < 0.3


def test_skeleton_spurs_neither_cut_nor_bend_a_branch():
    site = synthetic_site(_deg(0, 90, 180), buildings=None)
    road = site.road.astype(np.uint8)
    for y in (15.0, 22.0, 30.0):  # 1.5 m spurs sticking out of the north branch
        _polyline(road, np.array([[0.0, y], [1.2, y + 0.9]]), site.size, site.resolution, closed=False)
    mit = mitigate_site(dataclasses.replace(site, road=road.astype(bool)), DescribeConfig())
    north = [b for b in mit.branches if b.start[1] > 5.0]
    assert len(north) == 1
    assert north[0].centroid == pytest.approx([0.0, 25.0], abs=0.35)


def test_fewer_than_two_branches_gives_no_keypoint_and_the_reason():
    dead_end = synthetic_site(_deg(30), image=SMALL_IMAGE)
    d = describe(dead_end, SMALL)
    assert not d.ok and d.keypoints == () and d.reason == REASON_FEW_BRANCHES and d.branches == 1
    empty = dataclasses.replace(dead_end, road=np.zeros_like(dead_end.road))
    d = describe(empty, SMALL)
    assert not d.ok and d.reason == REASON_EMPTY and d.branches == 0
    # Roads only inside the discrepant disk are no branches either.
    short = synthetic_site(_deg(0, 120, 240), image=SMALL_IMAGE, branch_length_m=4.0)
    assert describe(short, SMALL).reason == REASON_FEW_BRANCHES


def test_ray_casting_keeps_only_the_first_building_pixels():
    m, res = 200, 0.2
    b = np.zeros((m, m), np.uint8)
    _polyline(b, np.array([[5.0, -3.0], [5.0, 3.0]]), m, res, closed=False)  # near wall, x = 5 m
    _polyline(b, np.array([[10.0, -1.0], [10.0, 1.0]]), m, res, closed=False)  # hidden behind it
    _polyline(b, np.array([[10.0, 8.0], [10.0, 10.0]]), m, res, closed=False)  # visible, off to the side
    # A diagonal 8-connected outline: no ray may slip through its corner gaps.
    _polyline(b, np.array([[-4.0, -8.0], [-8.0, -4.0]]), m, res, closed=False)
    _polyline(b, np.array([[-9.0, -11.0], [-11.0, -9.0]]), m, res, closed=False)
    seen = cast_rays(b.astype(bool), np.zeros(2), res, 19.0)

    def count(x0, x1, y0, y1):
        rc0 = metric_to_pixel(np.array([[x0, y1]]), m, res)[0].astype(int)
        rc1 = metric_to_pixel(np.array([[x1, y0]]), m, res)[0].astype(int)
        return int(seen[rc0[0] : rc1[0] + 1, rc0[1] : rc1[1] + 1].sum())

    assert count(4.5, 5.5, -3.1, 3.1) >= 29  # the whole near wall (31 px) is seen
    assert count(9.5, 10.5, -1.2, 1.2) == 0  # the wall behind it is not
    assert count(9.5, 10.5, 7.9, 10.1) >= 9
    assert count(-8.2, -3.8, -8.2, -3.8) >= 20
    assert count(-11.2, -8.8, -11.2, -8.8) == 0
    # Nothing beyond the reach.
    far = np.zeros((m, m), bool)
    far[5, 5] = True
    assert not cast_rays(far, np.zeros(2), res, 10.0).any()


def test_refined_building_imprint_is_ray_cast_from_the_refined_point():
    """Two boxes on the same bearing: the farther one is hidden, whatever the map drew."""
    near_box = np.array([[12.0, -3.0], [14.0, -3.0], [14.0, 3.0], [12.0, 3.0]])
    far_box = near_box + np.array([5.0, 0.0])
    site = synthetic_site(_deg(90, 200, 340), image=SMALL_IMAGE, buildings=[near_box, far_box])
    mit = mitigate_site(site, SMALL)
    assert site.building.sum() > mit.building.sum() > 0
    cols = np.nonzero(mit.building)[1]
    x = (cols + 0.5 - site.size / 2) * site.resolution
    assert x.max() < 16.0  # only the near box's front face and corners


def test_road_within_keeps_the_road_up_to_the_reach_from_the_refined_point() -> None:
    """A + junction: with ``road_reach_m`` 20 every kept road pixel centre lies within 20 m of the
    refined point and every road pixel within it is kept; the buildings are untouched."""
    site = synthetic_site([0.0, math.pi / 2, math.pi, 3 * math.pi / 2])
    cfg = dataclasses.replace(DescribeConfig(), road_reach_m=None)  # the paper: road up to R^o
    plain = mitigate_site(site, cfg)
    near = mitigate_site(site, dataclasses.replace(cfg, road_reach_m=20.0))
    np.testing.assert_array_equal(near.building, plain.building)
    m, res = plain.road.shape[0], site.resolution
    d_plain = np.hypot(*(pixel_centres_to_metric(*np.nonzero(plain.road), m, res) - plain.refined).T)
    d_near = np.hypot(*(pixel_centres_to_metric(*np.nonzero(near.road), m, res) - plain.refined).T)
    assert d_near.max() <= 20.0 and len(d_near) == int((d_plain <= 20.0).sum())
    assert d_plain.max() > 40.0  # the paper's imprint runs to the image edge
    np.testing.assert_array_equal(road_within(plain.road, plain.refined, res, 1000.0), plain.road)


def _dual_carriageway_site(position: tuple[float, float], gap_m: float) -> Site:
    """A cross street (x = 0) over a dual road: carriageways y = 0 (crossing A at the origin) and
    y = -gap_m (crossing B), the preprocessed point at ``position`` (a LiDAR detection a few
    metres off A, towards B)."""
    site = synthetic_site(_deg(0), buildings=None, modality="lidar", position_m=position)
    road = np.zeros(site.road.shape, np.uint8)
    for line in ([[-40.0, 0.0], [40.0, 0.0]], [[-40.0, -gap_m], [40.0, -gap_m]], [[0.0, -40.0], [0.0, 40.0]]):
        _polyline(road, np.array(line), site.size, site.resolution, closed=False)
    return dataclasses.replace(site, road=road.astype(bool))


def test_a_carriageway_passing_by_is_no_branch_and_does_not_pull_the_point() -> None:
    """From 3 m off A the other carriageway passes 9.5 m away, inside R^i = 10 m: the circle cuts
    it into two pieces that start on it 72 degrees off the radial. With the outward test they are
    no branches and the point is refined to A; the paper's branches take them and the point
    moves half-way to B."""
    site = _dual_carriageway_site((0.0, -3.0), 12.5)
    ours = mitigate_site(site, DescribeConfig())
    assert ours.ok and len(ours.branches) == 4  # A's east, west and north; the cross street past B
    assert np.linalg.norm(ours.refined) < 0.5
    paper = mitigate_site(site, DescribeConfig(branch_max_angle_deg=None))
    assert len(paper.branches) == 6
    assert paper.refined[1] < -4.0


@pytest.mark.parametrize(
    ("start", "centroid", "expected"),
    [
        ((10.0, 0.0), (20.0, 0.0), True),  # straight out
        ((10.0, 0.0), (18.0, 13.0), True),  # 58 degrees off the radial
        ((10.0, 0.0), (15.0, 10.0), False),  # 63 degrees
        ((0.0, -10.0), (10.0, -10.0), False),  # side-on: across the radial
        ((10.0, 0.0), (5.0, 0.0), False),  # back towards the point
        ((10.0, 0.0), (10.0, 0.0), True),  # no direction
    ],
)
def test_runs_outward(start, centroid, expected) -> None:
    assert runs_outward(np.array(start), np.array(centroid), np.zeros(2), 60.0) is expected


def test_nearly_parallel_branch_lines_keep_the_point_along_the_road() -> None:
    """Two branches of one straight road whose centreline wanders: the west line falls 1 in 30,
    the east 1 in 20, 1 m either side of the centre. They cross at (-70, 3), so the paper's
    minimiser runs along the road to the disk's rim. With ``min_angle_deg`` the point only moves
    across the road, onto the mean of the two lines."""
    starts = np.array([[-10.0, 1.0], [10.0, -1.0]])
    centroids = np.array([[-25.0, 1.5], [25.0, -1.75]])
    paper = refine_point(starts, centroids, np.zeros(2), 10.0)
    assert np.linalg.norm(paper) == pytest.approx(10.0, abs=1e-6)  # on the rim
    assert paper[0] < -9.9
    ours = refine_point(starts, centroids, np.zeros(2), 10.0, min_angle_deg=20.0)
    assert abs(ours[0]) < 0.01 and abs(ours[1]) < 0.2
    # Lines that do cross (a right angle, or 30 degrees) are refined as before.
    cross = (np.array([[5.0, 2.0], [1.0, 6.0]]), np.array([[9.0, 2.0], [1.0, 9.0]]))
    assert refine_point(*cross, np.zeros(2), 10.0, min_angle_deg=20.0) == pytest.approx([1.0, 2.0])
    b = math.radians(30.0)
    fork_starts = np.array([[3.0, 0.0], [3.0, 0.0]])
    fork_centroids = np.array([[13.0, 0.0], [3.0 + 10 * math.cos(b), 10 * math.sin(b)]])
    fork = refine_point(fork_starts, fork_centroids, np.zeros(2), 10.0, min_angle_deg=20.0)
    assert fork == pytest.approx([3.0, 0.0], abs=1e-6)


def test_a_side_road_too_short_to_be_a_branch_leaves_the_point_at_the_junction() -> None:
    """A LiDAR detection at a T whose side road is seen over 12 m only, so that it ends 2 m into
    the annulus and is no branch: the road west and east are the only branches, their lines the
    ones of the test above. The refined point stays at the junction; the paper's runs 10 m along
    the road to the rim of the disk."""
    site = synthetic_site(_deg(0), buildings=None, modality="lidar", position_m=(0.0, 0.0))
    road = np.zeros(site.road.shape, np.uint8)
    lines = ([[-40.0, 2.0], [-10.0, 1.0], [0.0, 0.0], [10.0, -1.0], [40.0, -2.5]], [[0.0, 0.0], [0.0, -12.0]])
    for line in lines:
        _polyline(road, np.array(line), site.size, site.resolution, closed=False)
    site = dataclasses.replace(site, road=road.astype(bool))
    ours = mitigate_site(site, DescribeConfig())
    assert ours.ok and len(ours.branches) == 2
    assert np.linalg.norm(ours.refined) < 0.5
    paper = mitigate_site(site, DescribeConfig(min_crossing_angle_deg=0.0))
    assert np.linalg.norm(paper.refined) > 9.0


def _curved_side_road_site(bend_m: float, modality: str = "map") -> Site:
    """A site: a straight road along y through the node, and a side road leaving the node at
    150 degrees that turns north ``bend_m`` metres from it (a side road curving away)."""
    site = synthetic_site(_deg(0), buildings=None, modality=modality, position_m=(0.0, 0.0))
    road = np.zeros(site.road.shape, np.uint8)
    bend = bend_m * np.array([math.cos(_deg(150)[0]), math.sin(_deg(150)[0])])
    for line in ([[0.0, -45.0], [0.0, 45.0]], [[0.0, 0.0], bend, bend + np.array([0.0, 40.0])]):
        _polyline(road, np.array(line, dtype=float), site.size, site.resolution, closed=False)
    return dataclasses.replace(site, road=road.astype(bool))


@pytest.mark.parametrize("bend_m", [25.0, 28.0])
def test_a_map_side_road_curving_away_leaves_the_point_at_the_node(bend_m: float) -> None:
    """The side road's line through the centroid of its whole branch (10-40 m) is a chord that
    crosses the straight road metres south of the node, and the straight road's two parallel
    branches cannot hold the point along it: the paper's refined point runs 3.5-5.5 m along the
    road. Through the mean of the branch's pixels within 25 m, the line meets the node."""
    site = _curved_side_road_site(bend_m)
    assert DescribeConfig().map_line_reach_m == 25.0
    ours = mitigate_site(site, DescribeConfig())
    assert ours.ok and len(ours.branches) == 3
    assert np.linalg.norm(ours.refined) < 0.2
    paper = mitigate_site(site, DescribeConfig(map_line_reach_m=None))
    assert paper.ok and len(paper.branches) == 3
    assert paper.refined[1] < -3.5 and abs(paper.refined[0]) < 0.2


def test_the_line_point_is_the_mean_of_a_map_branch_within_the_reach() -> None:
    """A map branch's line point is the mean of its pixels within the reach of rho_I: on the
    straight branch along +y from 10 to 40 m, the pixels from 10 to 25 m, so (0, 17.5) to within
    a pixel, where its centroid is (0, 25). With no reach, and on a LiDAR site, there is no line
    point and eq. 3's line runs through the centroid (the paper)."""
    site = _curved_side_road_site(30.0)
    ours = mitigate_site(site, DescribeConfig())
    north = [b for b in ours.branches if abs(b.start[0]) < 1.0 and b.start[1] > 0.0]
    assert len(north) == 1
    assert north[0].through == pytest.approx([0.0, 17.5], abs=0.2)
    assert north[0].centroid == pytest.approx([0.0, 25.0], abs=0.2)
    for paper in (
        mitigate_site(site, DescribeConfig(map_line_reach_m=None)),
        mitigate_site(_curved_side_road_site(30.0, modality="lidar"), DescribeConfig()),
    ):
        assert len(paper.branches) == 3
        assert all(b.line_point is None for b in paper.branches)
        assert [b.through.tolist() for b in paper.branches] == [b.centroid.tolist() for b in paper.branches]


def test_shift_buildings_moves_the_building_imprint_only_by_whole_pixels() -> None:
    """The offset search's shift: every building pixel moves by the shift rounded to whole pixels
    (+x right, +y up), pixels shifted in from outside are empty, the road imprint and the refined
    point stay; no shift, or one that rounds to no pixel, is the mitigation itself."""
    from interkey.describe.mitigate import shift_buildings

    site = synthetic_site(_deg(0, 90, 180, 270))
    mit = mitigate_site(site, DescribeConfig())
    res = mit.resolution
    moved = shift_buildings(mit, (3.0, -1.0))
    assert moved.road is mit.road and np.array_equal(moved.refined, mit.refined)
    rows, cols = np.nonzero(mit.building)
    xy = pixel_centres_to_metric(rows, cols, site.size, res)
    rows2, cols2 = np.nonzero(moved.building)
    xy2 = pixel_centres_to_metric(rows2, cols2, site.size, res)
    step = np.array([round(3.0 / res), round(-1.0 / res)]) * res  # 19 and -6 px: (3.04, -0.96) m
    want = {tuple(p) for p in np.floor((xy + step) / res).astype(int)}
    got = {tuple(p) for p in np.floor(xy2 / res).astype(int)}
    assert got == want and len(got) == len(xy) > 0  # the default buildings lie well inside
    assert shift_buildings(mit, (0.0, 0.0)) is mit
    assert shift_buildings(mit, (0.4 * res, -0.4 * res)) is mit
    edge = shift_buildings(mit, (site.size * res, 0.0))
    assert not edge.building.any()
    failed = mitigate_site(synthetic_site(_deg(0)), DescribeConfig())
    assert not failed.ok and shift_buildings(failed, (3.0, 0.0)) is failed


def test_opencv_components_renumbered_in_raster_order_are_scipys_labels() -> None:
    """find_branches labels the annulus with OpenCV and renumbers: the labels scipy gives."""
    import cv2
    from scipy import ndimage

    from interkey.geo import pixels

    rng = np.random.default_rng(4)
    for _ in range(200):
        shape = tuple(int(v) for v in rng.integers(3, 150, 2))
        mask = rng.random(shape) < rng.uniform(0.01, 0.6)
        want, n_want = ndimage.label(mask, np.ones((3, 3), bool))
        n, cv_labels = cv2.connectedComponents(mask.view(np.uint8), connectivity=8, ltype=cv2.CV_32S)
        rows, cols = pixels(mask)
        assert n - 1 == n_want
        np.testing.assert_array_equal(raster_numbered(cv_labels[rows, cols], n - 1), want[rows, cols])
