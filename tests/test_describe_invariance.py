"""Rotation and shift invariance of the whole description (Sec. III-C), at the paper's size.

A junction imprinted as a map site (policy "all") and the same scene rotated by an arbitrary angle
and shifted by up to 3 m, imprinted as a LiDAR site (policy "smallest-angle", preprocessed point
left at the old place): the query must be within 10 of the 288 bits (3.5 %) of one of the map
keypoints -- measured: 1-5 bits -- and its pose must undo the motion to 0.5 m and 3 degrees. The
other junction shapes of the set are 19-49 bits away.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from interkey.config import DescribeConfig
from interkey.describe import describe
from interkey.geo import SE2, wrap_angle
from synthetic import box, default_buildings, synthetic_site

CFG = DescribeConfig()
SCENES = {
    "four-way": (0, 80, 180, 270),
    "plus (symmetric)": (0, 90, 180, 270),
    "T": (0, 90, 180),
    "Y": (0, 140, 240),
}


def _buildings(name: str) -> list[np.ndarray]:
    # The plus gets one extra building, or its scene would be 4-fold symmetric and its pose ambiguous.
    extra = [box((14.0, 24.0), (4.0, 3.0))] if name.startswith("plus") else []
    return default_buildings(np.radians(SCENES[name])) + extra


def _site(name: str, **kw) -> object:
    return synthetic_site(np.radians(SCENES[name]), buildings=_buildings(name), **kw)


MOTIONS = [(0.37, (2.1, -1.5)), (1.9, (-2.9, 0.4)), (-2.6, (0.8, 2.7)), (4.4, (-1.2, -2.2))]
MAX_BITS = 10


def _hamming(a: np.ndarray, b: np.ndarray) -> int:
    return int(np.bitwise_count(a ^ b).sum())


@pytest.fixture(scope="module")
def map_descriptions():
    return {name: describe(_site(name), CFG) for name in SCENES}


@pytest.mark.parametrize("name", list(SCENES))
def test_rotated_and_shifted_copy_matches_and_its_pose_undoes_the_motion(name, map_descriptions):
    db = map_descriptions[name]
    assert db.ok
    for rot, shift in MOTIONS:
        site = _site(name, junction_m=shift, rotation_rad=rot, position_m=(0, 0), modality="lidar")
        q = describe(site, CFG)
        assert q.ok and len(q.keypoints) == 1
        kq = q.keypoints[0]
        dists = [_hamming(kq.bits, k.bits) for k in db.keypoints]
        best = int(np.argmin(dists))
        assert dists[best] <= MAX_BITS, (name, rot, dists)
        expected = SE2(shift[0], shift[1], rot) @ db.keypoints[best].pose  # T_S'_S T_S_K
        assert math.hypot(expected.x - kq.pose.x, expected.y - kq.pose.y) < 0.5
        assert abs(wrap_angle(expected.yaw - kq.pose.yaw)) < math.radians(3.0)


@pytest.mark.parametrize(
    ("road_reach_m", "margin"),
    # The paper's road runs to R^o; the default cuts it at 20 m, where the four-way's branch at
    # 80 degrees lies 3.5 m from the plus's at 90 (7 m at 40 m): still beyond the invariance bound.
    [(None, 5), (20.0, 2)],
)
def test_different_junctions_are_far_apart(road_reach_m, margin):
    """The descriptor separates the shapes by more than the invariance bound."""
    cfg = dataclasses.replace(CFG, road_reach_m=road_reach_m)
    described = {name: describe(_site(name), cfg) for name in SCENES}
    names = list(SCENES)
    for i, a in enumerate(names):
        for b in names[i + 1 :]:
            d = min(_hamming(x.bits, y.bits) for x in described[a].keypoints for y in described[b].keypoints)
            assert d > MAX_BITS + margin, (a, b, d)


def test_edge_alignment_puts_branches_on_cell_boundaries():
    """The literal reading (first cell starting at the characteristic orientation) leaves a T's
    branches on cell boundaries, so a rotated copy flips many more bits than the centred default."""
    edge = DescribeConfig(cell_alignment="edge")
    a = np.radians(SCENES["T"])
    ref_c, ref_e = describe(synthetic_site(a), CFG), describe(synthetic_site(a), edge)
    site = synthetic_site(a, junction_m=(1.0, -0.5), rotation_rad=0.9, position_m=(0, 0))
    d_centred = _hamming(describe(site, CFG).keypoints[0].bits, ref_c.keypoints[0].bits)
    d_edge = _hamming(describe(site, edge).keypoints[0].bits, ref_e.keypoints[0].bits)
    assert d_edge > d_centred + 10, (d_edge, d_centred)
