"""Geometric verification (interkey.matching.verify): a query's candidates re-ranked by how well the
window's points fit the map at the pose each implies, on synthetic maps with known answers: a
look-alike crossing that the descriptor ranks first loses to the true one, and a repeated block
(two crossings the points fit equally well) is refused unless the descriptor's own decision
accepted its best and the fit kept it first."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from interkey.config import MatchConfig, RegisterConfig
from interkey.geo import SE2
from interkey.matching.match import Candidate, SiteMatch
from interkey.matching.verify import (
    GeometricVerifier,
    fit_order,
    geometric_decision,
    kept_descriptor_fix,
    registration_picks,
    rough_fits,
)
from interkey.track.register import LineSamples, MapGeometry, ScanPoints
from interkey.types import Keypoint, Site

REG = RegisterConfig()
MATCH = MatchConfig()
TRUE_T_G_LC = SE2(-10.0, 0.0, 0.0)
"""The vehicle 10 m before crossing A (at the origin of G), heading +x."""


def _box(x0: float, y0: float, x1: float, y1: float) -> list[tuple[tuple[float, float], tuple[float, float]]]:
    c = [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]
    return [(c[i], c[(i + 1) % 4]) for i in range(4)]


def _samples(segs: list) -> LineSamples:
    a = np.array([s[0] for s in segs], dtype=float).reshape(-1, 2)
    b = np.array([s[1] for s in segs], dtype=float).reshape(-1, 2)
    return LineSamples.from_segments(a, b, REG.map_step_m)


def _crossing_blocks(cx: float, layout: str) -> list:
    """Building outlines around a crossing at (cx, 0): ``"a"`` three blocks, ``"b"`` other blocks
    (a crossing of the same shape whose houses stand elsewhere)."""
    if layout == "a":
        boxes = [(8, 8, 30, 25), (-40, 10, -12, 22), (-25, -30, 5, -9)]
    else:
        boxes = [(12, -35, 35, -10), (-30, 15, -8, 38)]
    return [seg for x0, y0, x1, y1 in boxes for seg in _box(cx + x0, y0, cx + x1, y1)]


def _map(second_layout: str) -> MapGeometry:
    """Two plus-shaped crossings 300 m apart on one street along x: A at the origin with layout
    ``"a"``, B at (300, 0) with ``second_layout``."""
    roads = [((-200.0, 0.0), (500.0, 0.0)), ((0.0, -200.0), (0.0, 200.0)), ((300.0, -200.0), (300.0, 200.0))]
    buildings = _crossing_blocks(0.0, "a") + _crossing_blocks(300.0, second_layout)
    return MapGeometry(roads=_samples(roads), buildings=_samples(buildings))


def _window_at_a(geometry: MapGeometry) -> ScanPoints:
    """What the window sees from the true pose: the map's samples within 40 m of the vehicle, in
    L_c, one per metre, with 5 cm of noise."""
    rng = np.random.default_rng(3)

    def near(lines: LineSamples) -> np.ndarray:
        xy = lines.xy[np.hypot(*(lines.xy - TRUE_T_G_LC.xy).T) <= 40.0][::2]
        return TRUE_T_G_LC.inverse().apply(xy) + rng.normal(0.0, 0.05, xy.shape)

    return ScanPoints(road=near(geometry.roads), building=near(geometry.buildings))


# The query: one LiDAR site in L_c (T_ref_S identity) with two keypoints at the crossing 10 m
# ahead, in two branch orientations; the imprints are not read by the verification.
SITE = Site(
    road=np.zeros((4, 4), bool),
    building=np.zeros((4, 4), bool),
    resolution=1.0,
    position=np.array([10.0, 0.0]),
    T_ref_S=SE2.identity(),
    modality="lidar",
)
KEYPOINTS = (
    Keypoint(bits=np.zeros(36, np.uint8), pose=SE2(10.0, 0.0, 0.0)),
    Keypoint(bits=np.zeros(36, np.uint8), pose=SE2(10.0, 0.0, math.pi / 2)),
)


def _candidate(rank: int, node: int, distance: int, pose: SE2) -> Candidate:
    return Candidate(rank=rank, index=node, node_id=node, distance=distance, xy=pose.xy.copy(), pose=pose)


def _query(b_distance: int = 20, a_distance: int = 30) -> SiteMatch:
    """The descriptor's ranking: look-alike B first (retrieved by keypoint 0), the true crossing A
    second (retrieved by keypoint 1, whose orientation is a quarter turn on; its map pose is 1 m
    and 2 degrees off, which the registration absorbs)."""
    a_pose = SE2(0.8, -0.6, math.pi / 2 + math.radians(2.0))
    b_pose = SE2(300.0, 0.0, 0.0)
    return SiteMatch(
        keypoint=KEYPOINTS[0],
        keypoints=KEYPOINTS,
        candidates=(_candidate(1, 2, b_distance, b_pose), _candidate(2, 1, a_distance, a_pose)),
        accepted=True,
        sources=(0, 1),
    )


def _verifier(geometry: MapGeometry, threshold: int = 50) -> GeometricVerifier:
    return GeometricVerifier(geometry=geometry, register_cfg=REG, match_cfg=MATCH, threshold=threshold)


def test_the_true_crossing_overtakes_a_look_alike_and_is_accepted() -> None:
    geometry = _map("b")
    out = _verifier(geometry)(SITE, _query(), _window_at_a(geometry))
    assert [c.node_id for c in out.candidates] == [1, 2]
    assert [c.rank for c in out.candidates] == [1, 2]
    assert out.sources == (1, 0)
    assert out.keypoint is KEYPOINTS[1]  # the keypoint that retrieved the new best
    a, b = out.candidates
    assert a.fit > 0.9 > 0.6 > b.fit  # B: its roads fit, its houses do not
    assert out.accepted


def test_a_repeated_block_that_fits_as_well_is_refused_without_the_fallback() -> None:
    geometry = _map("a")  # B's houses stand as A's do: the points fit both crossings
    verifier = dataclasses.replace(_verifier(geometry), match_cfg=MatchConfig(verify_fallback=False))
    out = verifier(SITE, _query(), _window_at_a(geometry))
    assert min(c.fit for c in out.candidates) > 0.9
    assert not out.accepted


def test_the_fallback_gives_no_fix_on_a_repeated_block_the_descriptor_refused() -> None:
    geometry = _map("a")
    out = _verifier(geometry)(SITE, dataclasses.replace(_query(), accepted=False), _window_at_a(geometry))
    assert min(c.fit for c in out.candidates) > 0.9
    assert not out.accepted


@pytest.mark.parametrize(
    ("accepted", "order", "expected"),
    [
        (True, [0, 1], True),  # the descriptor accepted its best and the fit kept it first
        (True, [1, 0], False),  # the re-ranking put another candidate first
        (False, [0, 1], False),  # the descriptor refused (threshold or ratio test)
        (True, [], False),
    ],
)
def test_kept_descriptor_fix(accepted: bool, order: list[int], expected: bool) -> None:
    match = dataclasses.replace(_query(), accepted=accepted)
    assert kept_descriptor_fix(match, order) is expected
    assert not kept_descriptor_fix(SiteMatch(accepted=True), [])


def test_the_descriptor_threshold_still_applies_to_the_new_best() -> None:
    geometry = _map("b")
    out = _verifier(geometry, threshold=25)(SITE, _query(), _window_at_a(geometry))
    assert out.candidates[0].node_id == 1 and not out.accepted  # 30 bits > 25


def test_without_points_or_candidates_the_match_is_unchanged() -> None:
    geometry = _map("b")
    match = _query()
    assert _verifier(geometry)(SITE, match, None) is match
    empty = SiteMatch(reason="no map keypoint in range")
    assert _verifier(geometry)(SITE, empty, _window_at_a(geometry)) is empty


def test_fit_order_puts_the_best_fit_first_and_the_untried_last_in_the_descriptor_order() -> None:
    assert fit_order([0.2, 0.9, None, 0.9, None, 0.5]) == [1, 3, 5, 0, 2, 4]
    assert fit_order([]) == []


def test_the_rough_fit_is_the_share_of_points_within_the_gate_at_each_pose() -> None:
    """At the true pose every point lies on the map; at the look-alike crossing B its roads do
    but its houses stand elsewhere; in a field nothing does; shifted 1.5 m across both streets
    every point is still within the 3 m gate, so it counts in full (the rough fit only picks
    whom to register: the registration tells the metre). An empty window fits nothing."""
    geometry = _map("b")
    scan = _window_at_a(geometry)
    at_b = SE2(TRUE_T_G_LC.x + 300.0, TRUE_T_G_LC.y, TRUE_T_G_LC.yaw)
    shifted = SE2(TRUE_T_G_LC.x + 1.5, TRUE_T_G_LC.y + 1.5, TRUE_T_G_LC.yaw)
    field = SE2(1000.0, 400.0, 0.0)
    poses = [TRUE_T_G_LC, at_b, shifted, field]
    true, b, off, nowhere = rough_fits(scan, geometry, poses, REG.max_distance_m)
    roads = len(scan.road[::4]) / (len(scan.road[::4]) + len(scan.building[::4]))
    assert true == 1.0 and off == 1.0 and nowhere == 0.0
    assert roads - 0.05 <= b < 0.9  # B's roads, a few of A's houses near B's streets by chance
    empty = ScanPoints(road=np.zeros((0, 2)), building=np.zeros((0, 2)))
    assert rough_fits(empty, geometry, [TRUE_T_G_LC], REG.max_distance_m).tolist() == [0.0]


def _behind_a_field(nodes: list[int], distances: list[int]) -> SiteMatch:
    """The query's two candidates A and B (:func:`_query`) ranked after twelve keypoints of
    intersections ``nodes`` at ``distances`` bits, whose implied poses lie in a field far off."""
    far = [
        _candidate(3 + k, n, d, SE2(1000.0 + 50 * k, 400.0, 0.0))
        for k, (n, d) in enumerate(zip(nodes, distances, strict=True))
    ]
    q = _query()
    return SiteMatch(
        keypoint=q.keypoint,
        keypoints=q.keypoints,
        candidates=(*far, *q.candidates),
        sources=(0,) * len(far) + (0, 1),
    )


def test_only_the_candidates_nearest_the_map_are_registered_and_the_pool_is_cut_to_top_n() -> None:
    geometry = _map("b")
    match = _behind_a_field([10 + k for k in range(12)], [25] * 12)
    verifier = GeometricVerifier(
        geometry=geometry,
        register_cfg=REG,
        match_cfg=MatchConfig(verify_registrations=2, top_n=5),
        threshold=50,
    )
    out = verifier(SITE, match, _window_at_a(geometry))
    assert len(out.candidates) == 5 and len(out.sources) == 5
    assert [c.node_id for c in out.candidates[:2]] == [1, 2]  # A and B lie on the map, the rest in a field
    assert all(c.fit is None for c in out.candidates[2:])
    assert [c.node_id for c in out.candidates[2:]] == [10, 11, 12]  # untried: the descriptor's order
    assert out.accepted


@pytest.mark.parametrize(
    ("fits", "nodes", "expected"),
    [
        ((0.9, 0.6), (1, 2), True),  # margin 0.3 >= 0.2
        ((0.9, 0.75), (1, 2), False),  # margin 0.15 < 0.2
        ((0.9, 0.89), (1, 1), True),  # the same intersection in another orientation is no rival
        ((0.45, 0.0), (1, 2), False),  # below verify_min_share 0.5
        ((0.55,), (1,), True),  # no rival at all
        ((0.9, None), (1, 2), True),  # an untried candidate is no rival
        ((None, 0.9), (1, 2), False),  # the best was not tried
    ],
)
def test_geometric_decision(fits: tuple, nodes: tuple[int, ...], expected: bool) -> None:
    cands = tuple(
        dataclasses.replace(_candidate(k + 1, n, 40, SE2(0.0, 0.0, 0.0)), fit=f)
        for k, (n, f) in enumerate(zip(nodes, fits, strict=True))
    )
    assert geometric_decision(cands, 50, MATCH) is expected
    assert not geometric_decision((), 50, MATCH)


def test_registration_picks_one_candidate_per_intersection_in_rough_fit_order() -> None:
    rough = np.array([0.5, 0.9, 0.8, 0.9, 0.6, 0.7])
    nodes = [3, 1, 1, 2, None, None]
    # by rough fit: positions 1 (node 1), 3 (node 2), 2 (node 1 again: skipped), 5, 4, 0
    assert registration_picks(rough, nodes, 3) == [1, 3, 5]
    assert registration_picks(rough, nodes, 10) == [1, 3, 5, 4, 0]  # every intersection once
    assert registration_picks(rough, nodes, 0) == []


def test_a_look_alike_filling_the_registrations_still_meets_a_rival() -> None:
    """A repeated block: B (300 m on) has A's houses, and the descriptor's pool holds three
    keypoints of B (its orientation turned by the refinement's small turns) before A. With two
    registrations, one intersection's keypoints alone would take both and leave no rival fit, so
    the margin over "every other intersection tried" would pass on B. One registration per
    intersection tries A too: both fit, the margin refuses, and the descriptor had refused."""
    geometry = _map("a")
    b_poses = [SE2(300.0, 0.0, math.radians(d)) for d in (0.0, 1.5, -1.5)]
    a_pose = SE2(0.8, -0.6, math.pi / 2 + math.radians(2.0))
    b_cands = (_candidate(k + 1, 2, 20 + k, p) for k, p in enumerate(b_poses))
    match = SiteMatch(
        keypoint=KEYPOINTS[0],
        keypoints=KEYPOINTS,
        candidates=(*b_cands, _candidate(4, 1, 30, a_pose)),
        accepted=False,
        sources=(0, 0, 0, 1),
    )
    verifier = GeometricVerifier(
        geometry=geometry, register_cfg=REG, match_cfg=MatchConfig(verify_registrations=2), threshold=50
    )
    out = verifier(SITE, match, _window_at_a(geometry))
    tried = {c.node_id for c in out.candidates if c.fit is not None}
    assert tried == {1, 2}
    assert not out.accepted


def test_the_cut_keeps_one_candidate_per_intersection() -> None:
    """The pool holds an intersection's every keypoint; the top-N lists distinct intersections,
    each where its best keypoint ranks (match.distinct_candidates), or every keypoint without."""
    geometry = _map("b")
    # Twelve keypoints in a field, three of each of four intersections (10, 11, 12, 13).
    match = _behind_a_field([10 + k // 3 for k in range(12)], [25 + k for k in range(12)])

    def verified(distinct: bool) -> SiteMatch:
        cfg = MatchConfig(verify_registrations=2, top_n=5, distinct_candidates=distinct)
        return GeometricVerifier(geometry=geometry, register_cfg=REG, match_cfg=cfg, threshold=50)(
            SITE, match, _window_at_a(geometry)
        )

    out = verified(True)
    assert [c.node_id for c in out.candidates] == [1, 2, 10, 11, 12]
    assert [c.distance for c in out.candidates[2:]] == [25, 28, 31]  # each intersection's best
    assert [c.rank for c in out.candidates] == [1, 2, 3, 4, 5]
    assert out.accepted
    assert [c.node_id for c in verified(False).candidates] == [1, 2, 10, 10, 10]
    # Without points the descriptor's order is only cut, distinct alike.
    unverified = GeometricVerifier(
        geometry=geometry, register_cfg=REG, match_cfg=MatchConfig(top_n=3), threshold=50
    )(SITE, match, None)
    assert [c.node_id for c in unverified.candidates] == [10, 11, 12]
    assert unverified.sources == (0, 0, 0)


def test_candidates_after_the_pool_only_fill_the_top_n() -> None:
    """The matcher appends further intersections after the pool so that the top-N is full; the
    verifier tries only the pool: A, which fits the map, comes after a pool of twelve keypoints
    in a field, stays untried, and nothing is accepted."""
    geometry = _map("b")
    match = _behind_a_field([10 + k for k in range(12)], [25] * 12)
    cfg = MatchConfig(verify_registrations=2, verify_pool=12, top_n=5)
    out = GeometricVerifier(geometry=geometry, register_cfg=REG, match_cfg=cfg, threshold=50)(
        SITE, match, _window_at_a(geometry)
    )
    assert all(c.node_id not in (1, 2) for c in out.candidates if c.fit is not None)
    assert len([c for c in out.candidates if c.fit is not None]) == 2
    assert not out.accepted
