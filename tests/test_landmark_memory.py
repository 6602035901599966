"""Landmark memory (interkey.matching.landmark_memory): the candidates an intersection's earlier windows
registered, carried to its next window, on synthetic queries with known answers. A window whose
own verification ranks a look-alike first, without retrieving the true crossing at all, gets the
true crossing back from the window before, at the pose that window measured it; fits of another
intersection, or older than the memory, are not carried; and the wiring in ``match_queries``."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from interkey.config import MatchConfig
from interkey.geo import SE2
from interkey.lidar.keyframes import Window
from interkey.matching.landmark_memory import Measured, measured, merged, remember
from interkey.matching.match import Candidate, SiteMatch
from interkey.pose import georeference
from interkey.query import QuerySite, match_queries
from interkey.types import Keypoint, Site

CFG = MatchConfig(landmark_memory=6)
THRESHOLD = 50
A, B, C = 1, 2, 3
"""Node ids: A the true crossing, B and C look-alikes elsewhere."""

T_G_O = SE2(500.0, -200.0, math.radians(30.0))
"""The true alignment of the odometry frame O with the map G."""


def _site(x: float) -> Site:
    """A LiDAR site (frame L_c) whose detected crossing lies ``x`` metres ahead."""
    return Site(
        road=np.zeros((4, 4), bool),
        building=np.zeros((4, 4), bool),
        resolution=1.0,
        position=np.array([x, 0.0]),
        T_ref_S=SE2.identity(),
        modality="lidar",
    )


def _keypoint(x: float, yaw: float = 0.0) -> Keypoint:
    return Keypoint(bits=np.zeros(36, np.uint8), pose=SE2(x, 0.0, yaw))


def _cand(node: int, pose: SE2, fit: float | None, distance: int = 40) -> Candidate:
    return Candidate(
        rank=1, index=10 * node, node_id=node, distance=distance, xy=pose.xy.copy(), pose=pose, fit=fit
    )


def _true_map_pose(T_O_Lc: SE2, keypoint: Keypoint) -> SE2:
    """The map pose ``T_G_Y`` of ``keypoint`` (site frame of a window at ``T_O_Lc``) that implies
    the true vehicle pose: ``T_G_O @ T_O_Lc @ T_Lc_K``."""
    return T_G_O @ T_O_Lc @ keypoint.pose


def _match(
    cands: list[tuple[Candidate, int]], keypoints: tuple[Keypoint, ...], accepted: bool = False
) -> SiteMatch:
    cs = tuple(dataclasses.replace(c, rank=r) for r, (c, _) in enumerate(cands, start=1))
    return SiteMatch(
        keypoint=keypoints[cands[0][1]],
        keypoints=keypoints,
        candidates=cs,
        accepted=accepted,
        sources=tuple(s for _, s in cands),
    )


# Two windows of one drive along +x of O, 3 m apart, both seeing crossing A 12 and 9 m ahead.
POSE_0 = SE2(100.0, 50.0, 0.0)
POSE_1 = SE2(103.0, 50.0, 0.0)
KP_0 = (_keypoint(12.0),)
KP_1 = (_keypoint(9.2, 0.01),)  # this window's detection: 20 cm and half a degree off


def _window_0() -> SiteMatch:
    """The first window registered A with a clear fit (0.8), look-alike C far behind (0.4)."""
    a = _cand(A, _true_map_pose(POSE_0, KP_0[0]), 0.8)
    c = _cand(C, SE2(-900.0, 40.0, 1.0), 0.4)
    return _match([(a, 0), (c, 0)], KP_0, accepted=True)


def _window_1() -> SiteMatch:
    """The next window ranks look-alike B first (fit 0.55) and did not retrieve A at all; D is
    listed but was not tried."""
    b = _cand(B, SE2(800.0, 300.0, 2.0), 0.55)
    c = _cand(C, SE2(-900.0, 40.0, 1.0), 0.3)
    d = _cand(4, SE2(0.0, 900.0, 0.0), None)
    return _match([(b, 0), (c, 0), (d, 0)], KP_1)


def _odometry(*poses: SE2) -> np.ndarray:
    return np.stack([p.matrix4() for p in poses])


def test_an_earlier_clear_fit_puts_the_true_crossing_first_at_the_pose_it_was_measured() -> None:
    first = _window_0()
    out = _merge(_window_1(), _earlier(first, POSE_0), CFG)
    assert [c.node_id for c in out.candidates] == [A, B, C, 4]
    assert [c.rank for c in out.candidates] == [1, 2, 3, 4]
    assert [c.fit for c in out.candidates] == [0.8, 0.55, 0.4, None]  # C at its best fit, the earlier one
    # A comes with window 0's query keypoint, moved into window 1's frame by the odometry: eq. 8
    # then implies window 1's true pose.
    assert out.keypoint is out.keypoints[out.sources[0]]
    assert len(out.keypoints) == 2 and out.keypoints[0] is KP_1[0]
    implied = georeference(out.candidates[0].pose, out.keypoint.pose)
    truth = T_G_O @ POSE_1
    assert implied.xy == pytest.approx(truth.xy, abs=1e-9)
    assert implied.yaw == pytest.approx(truth.yaw, abs=1e-12)
    assert out.keypoint.pose.xy == pytest.approx([9.0, 0.0])  # 12 m ahead, 3 m later
    assert out.accepted  # 0.8 - 0.55 >= verify_margin, distance within tau


def _merge(match: SiteMatch, earlier: list[Measured], cfg: MatchConfig = CFG) -> SiteMatch:
    """``match`` as window 1 (at ``POSE_1``, the crossing 9 m ahead) merged with ``earlier``."""
    return merged(match, _site(9.0), POSE_1, measured(match, _site(9.0), POSE_1, 1), earlier, cfg, THRESHOLD)


def _earlier(match: SiteMatch, pose: SE2, query: int = 0) -> list[Measured]:
    """What ``match`` (a window at ``pose`` seeing the crossing 12 m ahead) registered."""
    return measured(match, _site(12.0), pose, query)


def test_the_merged_best_is_decided_geometrically() -> None:
    first = _window_0()
    far = dataclasses.replace(first.candidates[0], distance=THRESHOLD + 1)
    first = dataclasses.replace(first, candidates=(far, first.candidates[1]))
    out = _merge(_window_1(), _earlier(first, POSE_0), CFG)
    assert out.candidates[0].node_id == A
    assert not out.accepted  # the carried best's descriptor distance is beyond tau


def test_the_window_s_own_better_fit_wins_and_its_own_decision_stands() -> None:
    own = _window_1()
    strong = dataclasses.replace(own.candidates[0], fit=0.9)
    own = dataclasses.replace(own, candidates=(strong, *own.candidates[1:]), accepted=True)
    # A at 0.8 from the window before is only 0.1 behind: no geometric margin, but B stays first
    # and the window's own acceptance stands.
    out = _merge(own, _earlier(_window_0(), POSE_0), CFG)
    assert [c.node_id for c in out.candidates[:2]] == [B, A]
    assert out.candidates[0].fit == 0.9
    assert out.keypoint is KP_1[0]
    assert out.accepted


def test_without_earlier_windows_the_match_is_unchanged() -> None:
    own = _window_1()
    assert _merge(own, [], CFG) is own


def test_the_top_n_is_cut_to_distinct_intersections() -> None:
    cfg = dataclasses.replace(CFG, top_n=2)
    out = _merge(_window_1(), _earlier(_window_0(), POSE_0), cfg)
    assert [c.node_id for c in out.candidates] == [A, B]
    assert len(out.sources) == 2


def _sites(*xs: float | None) -> list[Site | None]:
    return [None if x is None else _site(x) for x in xs]


def test_remember_carries_within_one_landmark_and_is_causal() -> None:
    first, second = _window_0(), _window_1()
    out = remember(
        _sites(12.0, 9.0), [first, second], [0, 1], [0, 1], _odometry(POSE_0, POSE_1), CFG, THRESHOLD
    )
    assert out[0] is first  # nothing before it
    assert out[1].candidates[0].node_id == A
    # The other order: the later window's weak fits do not change the first one's list.
    back = remember(_sites(9.0, 12.0), [second, first], [0, 1], [0, 0], _odometry(POSE_1), CFG, THRESHOLD)
    assert back[0] is second


def test_another_intersection_s_windows_share_nothing() -> None:
    far = SE2(160.0, 50.0, 0.0)  # 60 m on: its crossing is not window 0's
    second = _window_1()
    out = remember(
        _sites(12.0, 9.0), [_window_0(), second], [0, 1], [0, 1], _odometry(POSE_0, far), CFG, THRESHOLD
    )
    assert out[1] is second


@pytest.mark.parametrize(("memory", "carried"), [(3, True), (2, False)])
def test_fits_older_than_the_memory_are_forgotten(memory: int, carried: bool) -> None:
    """Window 0's fit reaches query 3 with a memory of 3 windows, not with 2."""
    second = _window_1()
    out = remember(
        _sites(12.0, None, None, 9.0),
        [_window_0(), None, None, second],
        [0, 1, 2, 3],
        [0, 1, 2, 3],
        _odometry(POSE_0, POSE_0, POSE_0, POSE_1),
        dataclasses.replace(CFG, landmark_memory=memory),
        THRESHOLD,
    )
    if carried:
        assert out[3].candidates[0].node_id == A
    else:
        assert out[3] is second


class _Matcher:
    """A stand-in for :class:`~interkey.matching.match.Matcher` that returns the prepared matches in turn."""

    def __init__(self, matches: list[SiteMatch]) -> None:
        self._matches = iter(matches)

    def site_matcher(self, cfg: MatchConfig, *, prior_xy=None, pool=None):
        return lambda site: next(self._matches)


@dataclasses.dataclass
class _Verifier:
    """A stand-in for the geometric verifier: the prepared matches already carry their fits."""

    pool: int = 30
    threshold: int = THRESHOLD

    def __call__(self, site, match, scan):
        return match


def _query_sites() -> list[QuerySite]:
    return [
        QuerySite(index=i, window=Window(centre=i, frames=(i,), index=i), site=_site(x))
        for i, x in enumerate((12.0, 9.0))
    ]


@pytest.mark.parametrize("memory", [0, 6])
def test_match_queries_carries_the_memory_with_the_odometry(memory: int) -> None:
    cfg = dataclasses.replace(CFG, landmark_memory=memory)
    records = match_queries(
        _query_sites(),
        _Matcher([_window_0(), _window_1()]),  # type: ignore[arg-type]
        cfg,
        verifier=_Verifier(),  # type: ignore[arg-type]
        odometry=_odometry(POSE_0, POSE_1),
    )
    top = records[1].candidates[0]
    if memory:
        assert top.node_id == A and records[1].accepted
        assert records[1].T_G_Lc is not None
        assert records[1].T_G_Lc.xy == pytest.approx((T_G_O @ POSE_1).xy, abs=1e-9)
    else:
        assert top.node_id == B and not records[1].accepted
