"""Orientation determination and the symmetric rule (Sec. III-C2, eq. 6)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from interkey.describe import describe
from interkey.describe.orient import determine_orientation
from interkey.errors import InterkeyError
from synthetic import SMALL_IMAGE, small_describe_config, synthetic_site

SMALL = small_describe_config()


def _unit(*deg: float) -> np.ndarray:
    a = np.radians(deg)
    return np.column_stack((np.cos(a), np.sin(a)))


def test_asymmetric_picks_the_branch_nearest_the_summary_vector():
    # A T: the two opposite branches cancel, the stem (90 deg) is the summary.
    o = determine_orientation(np.zeros(2), 10 * _unit(0, 90, 180), 0.1, "all")
    assert not o.symmetric and o.chosen == (1,)
    assert o.angles[0] == pytest.approx(math.pi / 2)
    # A Y of 0, 140, 240 deg: the summary points to about 220 deg -> the 240 deg branch.
    o = determine_orientation(
        np.array([1.0, 1.0]), np.array([1.0, 1.0]) + 10 * _unit(0, 140, 240), 0.1, "all"
    )
    assert o.chosen == (2,)
    assert math.degrees(math.atan2(o.summary[1], o.summary[0])) % 360 == pytest.approx(220.0, abs=1.0)


def test_symmetric_rule():
    plus = 10 * _unit(10, 100, 190, 280)
    o = determine_orientation(np.zeros(2), plus, 0.1, "all")
    assert o.symmetric and o.chosen == (0, 1, 2, 3)
    o = determine_orientation(np.zeros(2), plus, 0.1, "smallest-angle")
    assert o.symmetric and o.chosen == (0,)  # 10 deg is the smallest angle in [0, 360)
    o = determine_orientation(np.zeros(2), 10 * _unit(-80, 10, 100, 190), 0.1, "smallest-angle")
    assert o.chosen == (1,)  # -80 deg is 280 deg in the image coordinate system
    # Threshold: a T has |nu^s| = 1; tau^s = 1 makes it symmetric (|nu^s| <= tau^s), 0.99 not.
    t = 10 * _unit(0, 90, 180)
    assert determine_orientation(np.zeros(2), t, 1.0 + 1e-9, "all").symmetric
    assert not determine_orientation(np.zeros(2), t, 0.99, "all").symmetric


def test_unknown_policy_is_refused():
    with pytest.raises(InterkeyError, match="smallest-angle"):
        determine_orientation(np.zeros(2), _unit(0, 90, 180), 0.1, "first")  # type: ignore[arg-type]


def test_a_perfect_plus_gives_four_keypoints_for_the_map_and_one_for_lidar():
    # The paper's rule on the map side (describe.map_orientations: characteristic).
    paper = dataclasses.replace(SMALL, map_orientations="characteristic")
    site = synthetic_site(np.radians([0, 90, 180, 270]), image=SMALL_IMAGE)
    d_map = describe(site, paper)  # modality "map" -> policy "all"
    assert d_map.ok and len(d_map.keypoints) == 4 and all(k.symmetric for k in d_map.keypoints)
    yaws = sorted(round(math.degrees(k.pose.yaw)) % 360 for k in d_map.keypoints)
    assert yaws == [0, 90, 180, 270]
    d_one = describe(site, SMALL, symmetric_policy="smallest-angle")
    assert len(d_one.keypoints) == 1 and d_one.keypoints[0].symmetric
    assert round(math.degrees(d_one.keypoints[0].pose.yaw)) % 360 == 0
    lidar = synthetic_site(np.radians([0, 90, 180, 270]), image=SMALL_IMAGE, modality="lidar")
    assert len(describe(lidar, SMALL).keypoints) == 1
    # All keypoints of a symmetric site share the refined point.
    assert len({(round(k.pose.x, 9), round(k.pose.y, 9)) for k in d_map.keypoints}) == 1
    t = describe(synthetic_site(np.radians([0, 90, 180]), image=SMALL_IMAGE), paper)
    assert len(t.keypoints) == 1 and not t.keypoints[0].symmetric
    assert math.degrees(t.keypoints[0].pose.yaw) == pytest.approx(90.0, abs=1.0)


def test_map_keypoints_in_every_branch_orientation():
    # describe.map_orientations: every-branch gives an asymmetric map site one keypoint per
    # branch, the characteristic one (eq. 6's, 90 degrees) first; LiDAR sites are not affected.
    every = dataclasses.replace(SMALL, map_orientations="every-branch")
    t = synthetic_site(np.radians([0, 90, 180]), image=SMALL_IMAGE)
    d = describe(t, every)
    yaws = [round(math.degrees(k.pose.yaw)) % 360 for k in d.keypoints]
    assert yaws[0] == 90 and sorted(yaws) == [0, 90, 180]
    assert not any(k.symmetric for k in d.keypoints)
    paper = describe(t, dataclasses.replace(SMALL, map_orientations="characteristic")).keypoints[0]
    assert np.array_equal(d.keypoints[0].bits, paper.bits)  # the paper's keypoint comes first
    lidar = synthetic_site(np.radians([0, 90, 180]), image=SMALL_IMAGE, modality="lidar")
    assert len(describe(lidar, every).keypoints) == 1
