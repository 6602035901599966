"""The localization job's own decisions: the distinctiveness test, the consistency check and the
building persistence filter, with hand-made inputs whose answers are known."""

from __future__ import annotations

import math

import numpy as np

from interkey.geo import SE2
from interkey.lidar.imprint import persistent_pixels
from interkey.matching.match import Candidate, distinctive
from interkey.pose import Fix, consistent_fixes


def _cand(rank: int, node: int, distance: int) -> Candidate:
    # One database row per node here: the row index is the node id.
    return Candidate(rank=rank, index=node, node_id=node, distance=distance, xy=np.zeros(2), pose=SE2())


def test_distinctive_compares_with_other_intersections_only() -> None:
    # The second candidate is the same (symmetric) intersection in another orientation: it is
    # ignored, the third (another intersection) decides.
    cands = (_cand(1, 7, 30), _cand(2, 7, 31), _cand(3, 9, 40))
    assert distinctive(cands, 0.8)  # 30 <= 0.8 * 40 = 32
    assert not distinctive(cands, 0.7)  # 30 > 28
    assert distinctive(cands, None)
    assert distinctive((_cand(1, 7, 30),), 0.5)  # nothing to compare with


def _straight_odometry(n: int) -> np.ndarray:
    return np.stack([SE2(float(k), 0.0, 0.0).matrix4() for k in range(n)])


def test_consistent_fixes_drop_an_isolated_false_match() -> None:
    odom = _straight_odometry(100)
    # True alignment: G = O rotated by 90 degrees and shifted.
    T_G_O = SE2(1000.0, 2000.0, math.pi / 2)

    def true_fix(q: int, c: int) -> Fix:
        return Fix(q, c, c + 5, T_G_O @ SE2(float(c), 0.0, 0.0))

    false = Fix(1, 20, 25, SE2(-300.0, 50.0, 1.0))
    matches = [true_fix(0, 10), false, true_fix(2, 30), true_fix(3, 40)]
    kept = consistent_fixes(matches, odom, min_agreeing=2, agree_m=5.0, agree_rad=math.radians(5), memory=10)
    # The first true match has no predecessor to agree with; the false one agrees with nothing.
    assert [f.query for f in kept] == [2, 3]
    every = consistent_fixes(matches, odom, min_agreeing=1, agree_m=5.0, agree_rad=0.1, memory=10)
    assert [f.query for f in every] == [0, 1, 2, 3]


def test_consistent_fixes_tolerate_drift_within_the_gate() -> None:
    odom = _straight_odometry(100)
    a = Fix(0, 10, 15, SE2(10.0, 0.0, 0.0))
    b = Fix(1, 50, 55, SE2(53.0, 0.0, 0.0))  # 3 m of drift over 40 m: within 5 m
    c = Fix(2, 90, 95, SE2(90.0, 9.0, 0.0))  # 9 m off what a predicts: outside
    kept = consistent_fixes([a, b, c], odom, min_agreeing=2, agree_m=5.0, agree_rad=0.1, memory=10)
    assert [f.query for f in kept] == [1]


def test_persistent_pixels_need_several_keyframes() -> None:
    m, res = 10, 1.0
    # Pixel of (0.5, 0.5): seen by keyframes 0, 1, 2; pixel of (-2.5, 3.5): by keyframe 4 only
    # (three points, but one keyframe).
    xy = np.array([[0.5, 0.5], [0.6, 0.4], [0.5, 0.5], [0.5, 0.5], [-2.5, 3.5], [-2.4, 3.6], [-2.6, 3.4]])
    source = np.array([0, 0, 1, 2, 4, 4, 4], dtype=np.int16)
    img = persistent_pixels(xy, source, m, res, 3)
    assert img.sum() == 1
    assert img[4, 5]  # row = M/2 - y = 4.5 -> 4, col = M/2 + x = 5.5 -> 5
    assert persistent_pixels(xy, source, m, res, 1).sum() == 2
    assert persistent_pixels(xy, source, m, res, 4).sum() == 0


def test_every_branch_policy_lists_the_characteristic_orientation_first() -> None:
    from interkey.describe.orient import determine_orientation

    # A T junction: branches east, west and north. The summary vector points north, so eq. 6
    # picks the north branch; "every-branch" adds east and west after it.
    centroids = np.array([[20.0, 0.0], [-20.0, 0.0], [0.0, 20.0]])
    ori = determine_orientation(np.zeros(2), centroids, 0.1, "every-branch")
    assert not ori.symmetric
    assert ori.chosen == (2, 0, 1)
    assert determine_orientation(np.zeros(2), centroids, 0.1, "smallest-angle").chosen == (2,)


def test_every_orientation_in_one_pass_keeps_each_row_once_at_its_smallest_distance() -> None:
    """Two query keypoints (orientations): each database row once, at the smaller of its two
    distances, and the orientation of the best candidate reported."""
    from interkey.matching.match import Matcher
    from synthetic import keypoint_database

    rows = np.zeros((4, 36), np.uint8)  # InterKey's 36 bytes; only the first differs
    rows[:, 0] = [0b0000_0000, 0b1111_0000, 0b0000_0111, 0b1111_1111]
    db = keypoint_database(rows, xy=np.zeros((4, 2)), yaw=np.zeros(4), node_ids=np.arange(5, 9))
    q = np.zeros((2, 36), np.uint8)
    q[:, 0] = [0b1111_1000, 0b0000_0011]  # distances (5, 1, 8, 3) and (2, 6, 1, 6)
    cands, which = Matcher(db).query_keypoints(q, top_n=10)
    assert [(c.node_id, c.distance, c.rank) for c in cands] == [(6, 1, 1), (7, 1, 2), (5, 2, 3), (8, 3, 4)]
    assert which.tolist() == [0, 1, 1, 0]  # row 1 is nearest to the first orientation
