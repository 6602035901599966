"""The ground veto (``lidar.veto_labels``, beyond the paper): ground the sensor saw as another
class than road takes a pixel out of the closed road surface, so that a driveway or forecourt,
whose parking the segmentation takes for road in blobs, is not paved into a side road."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from interkey.config import Config
from interkey.geo import pixel_centres_to_metric
from interkey.lidar.accumulate import Cloud, accumulate, keyframe_points
from interkey.lidar.detect import detect
from interkey.lidar.imprint import ground_veto, make_imprints, point_counts, rasterize
from interkey.lidar.keyframes import Window
from interkey.types import Scan
from synthetic import assert_detected_at

CFG = Config()
VETO = (44, 48, 49, 72)
ON = CFG.replace(lidar=dataclasses.replace(CFG.lidar, veto_labels=VETO))
OFF = CFG.replace(lidar=dataclasses.replace(CFG.lidar, veto_labels=()))


def _area(
    rng: np.random.Generator, x: tuple[float, float], y: tuple[float, float], density: float
) -> np.ndarray:
    """(N, 2) points uniformly over the rectangle ``x`` x ``y`` (metres), ``density`` per m^2."""
    k = int((x[1] - x[0]) * (y[1] - y[0]) * density)
    return np.column_stack((rng.uniform(*x, k), rng.uniform(*y, k)))


def test_ground_veto_marks_where_the_other_class_outnumbers_the_road() -> None:
    """Per pixel: 5 road points and 2 parking points keep it; 1 road point among 6 parking points
    is vetoed; a pixel with no point at all is not (nothing was seen there)."""
    m, res = 60, 1.0  # 1 m pixels: the 0.5 m box is one pixel
    road_rc = [(10, 10)] * 5 + [(30, 30)]
    ground_rc = [(10, 10)] * 2 + [(30, 30)] * 6
    xy = lambda rc: pixel_centres_to_metric(*np.array(rc).T, m, res)  # noqa: E731
    road, ground = point_counts(xy(road_rc), m, res), point_counts(xy(ground_rc), m, res)
    assert road[10, 10] == 5 and ground[30, 30] == 6 and road.sum() == 6
    veto = ground_veto(road, ground, res)
    assert not veto[10, 10] and veto[30, 30]
    assert veto.sum() == 1


def _street_with_side_area(side_road: bool, seed: int = 3) -> Cloud:
    """A 7 m road along x (|y| < 3.5) and, at x = 12 m, a 5 m wide area running 15 m beyond the
    kerb (to y = 18.5). As a forecourt (``side_road`` false) it is parking, of which blobs of 1.2 m
    radius on a 3 m grid read road: the closing joins them into a 5 m strip, which the opening's
    3 m disk fits into. As a side road its ground is road, with a sprinkle of sidewalk points (a
    segmentation error, 1 in 10). Sidewalks of 2 m, seen as sidewalk, line the road up to the
    area's mouth."""
    rng = np.random.default_rng(seed)
    road = [_area(rng, (-50, 60), (-3.5, 3.5), 25.0)]
    ground = [_area(rng, (-50, 60), (-5.5, -3.5), 25.0)]
    ground += [_area(rng, x, (3.5, 5.5), 25.0) for x in ((-50, 9.5), (14.5, 60))]
    area = _area(rng, (9.5, 14.5), (3.5, 18.5), 25.0)
    if side_road:
        road.append(area)
        ground.append(area[rng.random(len(area)) < 0.1])
    else:
        centres = np.array([(x, y) for x in (10.5, 13.5) for y in np.arange(4.5, 18.6, 3.0)])
        blob = (np.linalg.norm(area[:, None] - centres[None], axis=2) < 1.2).any(axis=1)
        road.append(area[blob])
        ground.append(area[~blob])
    none = np.zeros((0, 2), np.float32)
    return Cloud(
        road=np.concatenate(road).astype(np.float32),
        building=none,
        centre=0,
        keyframe_xy=np.zeros((1, 2)),
        ground=np.concatenate(ground).astype(np.float32),
    )


@pytest.mark.parametrize(("side_road", "cfg", "junction"), [
    (False, OFF, True),  # without the veto the closing paves the forecourt: a false junction
    (False, ON, False),  # with it the blobs stay islands and the opening removes them
    (True, ON, True),  # a real side road keeps its junction
])  # fmt: skip
def test_the_veto_removes_a_paved_forecourt_and_keeps_a_side_road(side_road, cfg, junction) -> None:
    cloud = _street_with_side_area(side_road)
    det = detect(make_imprints(cloud, cfg), cfg)
    assert_detected_at(det.position, (12.0, 0.0) if junction else None)


def test_point_counts_set_the_pixels_rasterize_sets() -> None:
    """With the veto the raw road image is read off the counts: the same pixels as rasterize."""
    cloud = _street_with_side_area(False)
    m, res = CFG.image.pixels, CFG.image.resolution
    assert np.array_equal(point_counts(cloud.road, m, res) > 0, rasterize(cloud.road, m, res))
    assert np.array_equal(make_imprints(cloud, ON).raw_road, make_imprints(cloud, OFF).raw_road)


def test_the_veto_only_takes_pixels_out_of_the_surface() -> None:
    """With the veto the surface is a subset of the one without: the veto removes ground, it never
    adds any. The difference is the forecourt and, along the kerbs, the pixels whose 0.5 m box
    holds more sidewalk than road points."""
    cloud = _street_with_side_area(False)
    on, off = make_imprints(cloud, ON).surface, make_imprints(cloud, OFF).surface
    assert not (on & ~off).any()
    res, m = CFG.image.resolution, CFG.image.pixels
    rows, cols = np.nonzero(off & ~on)
    xy = pixel_centres_to_metric(rows, cols, m, res)
    forecourt = (xy[:, 1] > 3.0) & (np.abs(xy[:, 0] - 12.0) < 3.5)
    kerb = np.abs(np.abs(xy[:, 1]) - 3.5) < 0.5
    assert (forecourt | kerb).all()
    assert forecourt.sum() * res**2 > 40.0


class _Frames:
    name = "synthetic"

    def __init__(self, scans: list[Scan], poses: np.ndarray) -> None:
        self._scans, self.odometry = scans, poses

    def __len__(self) -> int:
        return len(self._scans)

    def scan(self, k: int) -> Scan:
        return self._scans[k]


def test_keyframe_points_and_accumulate_carry_the_vetoing_ground() -> None:
    """The points of ``veto_labels`` are kept per keyframe (none without the list) and moved into
    L_c with the road: keyframe 1 lies 10 m ahead, so its point at x = 2 lands at x = 12."""
    pts = np.array([[1.0, 0.0, -1.7, 0.5], [2.0, 1.0, -1.7, 0.5], [3.0, 0.0, -1.7, 0.5]], np.float32)
    labels = np.array([40, 44, 70], np.uint32)
    scan = Scan(points=pts, labels=labels)
    assert np.allclose(keyframe_points(scan, ON).ground[:, :2], [[2.0, 1.0]])
    assert len(keyframe_points(scan, OFF).ground) == 0
    poses = np.stack([np.eye(4), np.eye(4)])
    poses[1][0, 3] = 10.0
    seq = _Frames([scan, scan], poses)
    cloud = accumulate(seq, Window(centre=0, frames=(0, 1), index=0), ON)
    assert cloud.ground is not None
    assert np.allclose(np.sort(cloud.ground[:, 0]), [2.0, 12.0])
    assert accumulate(seq, Window(centre=0, frames=(0, 1), index=0), OFF).ground is None
