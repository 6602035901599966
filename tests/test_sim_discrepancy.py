"""How the world's streets differ from OSM at the descriptor's scale: junction jitter and branch
turns that fade along the branches, the short-range offset, flared junction mouths, unmapped
driveways and forecourts; every effect off at 0."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import shapely

from interkey.config import SimConfig
from interkey.sim.world import discrepancy as D
from interkey.sim.world.offset import OffsetField
from interkey.types import Way
from test_sim_world import graph, small_map

NO_OFFSET = OffsetField(np.zeros((1, 2)), np.zeros((1, 2)), 0.0)


def cross(arm: float = 100.0):
    """A four-way junction at the origin: two straight ways of one edge per arm."""
    return graph(
        [
            (Way(1, "residential", "A"), [(-arm, 0.0), (0.0, 0.0), (arm, 0.0)]),
            (Way(2, "residential", "B"), [(0.0, -arm), (0.0, 0.0), (0.0, arm)]),
        ]
    )


def config(**kw) -> SimConfig:
    return dataclasses.replace(D.exact_map_config(SimConfig()), **kw)


def test_everything_off_keeps_the_map():
    roads = cross()
    out = D.perturb_roads(roads, np.ones(roads.n_edges, bool), NO_OFFSET, config())
    np.testing.assert_array_equal(out.xy, roads.xy)
    np.testing.assert_array_equal(out.edges, roads.edges)


def test_junction_jitter_moves_the_node_and_fades_along_the_branches():
    moved, far = [], []
    for seed in range(40):
        roads = cross()
        out = D.perturb_roads(
            roads, np.ones(roads.n_edges, bool), NO_OFFSET, config(seed=seed, junction_jitter_m=2.0)
        )
        centre = int(np.argmin(np.hypot(*roads.xy.T)))
        moved.append(out.xy[centre] - roads.xy[centre])
        far.append(np.abs(out.xy[: roads.n_nodes] - roads.xy).max(axis=1)[np.hypot(*roads.xy.T) > 50])
        # Each arm got nodes at a third, two thirds and the full reach.
        new = out.xy[roads.n_nodes :]
        assert len(new) == 4 * 3
        assert (
            sorted(np.round(np.hypot(*(new - out.xy[centre]).T) / D.JUNCTION_REACH_M * 3).astype(int))[0] >= 1
        )
        assert out.degree()[centre] == 4
    moved = np.array(moved)
    assert 1.5 < moved.std(axis=0).mean() < 2.5  # std 2 m per axis
    assert np.max(np.concatenate(far)) == 0.0  # the arms' far ends stay


def test_branch_turn_changes_the_direction_at_the_junction():
    turns = []
    for seed in range(40):
        roads = cross()
        out = D.perturb_roads(
            roads, np.ones(roads.n_edges, bool), NO_OFFSET, config(seed=seed, branch_angle_jitter_deg=5.0)
        )
        centre = int(np.argmin(np.hypot(*roads.xy.T)))
        for e in out.edges:
            if centre in e:
                other = e[1] if e[0] == centre else e[0]
                v0 = out.xy[other] - out.xy[centre]
                ang = math.atan2(v0[1], v0[0])
                nearest = min((0.0, math.pi / 2, math.pi, -math.pi / 2, -math.pi), key=lambda a: abs(ang - a))
                turns.append(math.degrees(ang - nearest))
    # The first segment (a third of the reach) turns by two thirds of the branch's turn.
    assert 2.0 < np.std(turns) < 5.0


def test_local_offset_decorrelates_within_tens_of_metres():
    cfg = config(local_offset_sigma_m=1.0, local_offset_correlation_m=40.0)
    field = D.local_offset(cfg)
    rng = np.random.default_rng(0)
    p = rng.uniform(-2000, 2000, (4000, 2))
    d0, d40, d400 = (field.displacement(p + dx) for dx in (0.0, [40.0, 0.0], [400.0, 0.0]))
    assert 0.6 < d0.std() < 1.4
    # Two points 40 m apart move apart by the order of the std (correlation exp(-1/2) = 0.61 in
    # expectation); 400 m apart, nearly independently (one realisation of 64 waves).
    assert np.median(np.hypot(*(d40 - d0).T)) > 0.6
    assert 0.4 < np.corrcoef(d0[:, 0], d40[:, 0])[0, 1] < 0.8
    assert abs(np.corrcoef(d0[:, 0], d400[:, 0])[0, 1]) < 0.3
    assert D.local_offset(config(local_offset_sigma_m=0.0)) is None


def test_flares_widen_the_mouth_and_vanish_along_the_branch():
    roads = cross()
    junction = roads.degree() >= 3
    flares = D.junction_flares(roads.xy, roads.edges, np.full(roads.n_edges, 3.0), junction, 2.0)
    assert flares.contains(shapely.Point(0.5, 4.8))  # 3 m half-width + 2 m flare at the mouth
    assert not flares.contains(shapely.Point(20.0, 3.5))  # none beyond 12 m
    assert D.junction_flares(roads.xy, roads.edges, np.full(roads.n_edges, 3.0), junction, 0.0).is_empty


def test_driveways_reach_from_the_property_line_to_a_house():
    house = shapely.box(20, 12, 60, 22)  # 7 m behind a property line at y = 5
    sides = [(np.array([-100.0, 0.0]), np.array([100.0, 0.0]), 5.0)]
    ways = D.driveways(sides, house, np.zeros((0, 2)), 10.0, np.random.default_rng(0))
    parts = [p for p in shapely.get_parts(ways) if not p.is_empty]
    assert parts and all(20 <= p.centroid.x <= 60 for p in parts)
    for p in parts:
        _, y0, _, y1 = p.bounds
        assert y0 == np.float64(5.0) or abs(y0 - 5.0) < 1e-6
        assert abs(y1 - 12.0) < 1e-6
    assert D.driveways(sides, house, np.zeros((0, 2)), 0.0, np.random.default_rng(0)).is_empty


def test_forecourts_front_large_buildings_only():
    street = shapely.box(-100, -8, 100, 5)
    large, small = shapely.box(-50, 10, -20, 30), shapely.box(20, 10, 26, 16)
    courts = D.forecourts([large, small], street, 1.0, np.random.default_rng(0))
    assert courts.intersects(shapely.box(-50, 5, -20, 10))
    assert not courts.intersects(shapely.box(15, 5, 30, 10))
    assert not courts.intersects(street.buffer(-0.01))
    assert D.forecourts([large], street, 0.0, np.random.default_rng(0)).is_empty


def test_flared_mouth_is_road_in_the_world():
    """Beside the small map's junction (residential 5.5 m meets tertiary 8 m at the origin), a point
    outside both carriageways and the 3 m kerb fillet is road only with a flared mouth."""
    from interkey.sim.world import G_ROAD, World

    data = small_map()
    p = np.array([[6.0, 3.6]])
    flared = World.build(data, config(junction_flare_m=3.0)).ground_code(p)[0]
    plain = World.build(data, config()).ground_code(p)[0]
    assert flared == G_ROAD
    assert plain != G_ROAD


def test_road_correspondence_carries_a_known_displacement_back_onto_the_map():
    # The world's road is the map's moved by (1.5, -0.5) m and a car drives 2 m left of it.
    map_xy = np.array([[0.0, 0.0], [100.0, 0.0], [100.0, 80.0]])
    shift = np.array([1.5, -0.5])
    corr = D.RoadCorrespondence(map_xy + shift, map_xy, np.array([[0, 1], [1, 2]]))
    car = np.array([[30.0, 2.0], [70.0, 2.0], [98.0, 40.0]]) + shift
    np.testing.assert_allclose(corr.map_position(car), car - shift, atol=1e-9)
    np.testing.assert_allclose(corr.displacement(car), np.tile(shift, (3, 1)), atol=1e-9)


def test_road_correspondence_moves_a_point_with_the_road_point_at_the_same_fraction():
    # The world's edge is the map's turned by 90 degrees about its start and twice as long.
    corr = D.RoadCorrespondence(
        np.array([[0.0, 0.0], [0.0, 20.0]]), np.array([[0.0, 0.0], [10.0, 0.0]]), np.array([[0, 1]])
    )
    # Half way along the world's edge (0, 10) is half way along the map's (5, 0): a point 1 m
    # beside it moves by the same (-5, 10) m displacement.
    p = np.array([[1.0, 10.0], [0.0, 30.0]])  # the second beyond the end: the end's displacement
    np.testing.assert_allclose(corr.displacement(p), [[-5.0, 10.0], [-10.0, 20.0]], atol=1e-9)
    np.testing.assert_allclose(corr.map_position(p), [[6.0, 0.0], [10.0, 10.0]], atol=1e-9)


def test_world_roads_map_positions_follow_the_map_where_the_junctions_move():
    roads = cross()
    cfg = config(seed=3, junction_jitter_m=2.0, branch_angle_jitter_deg=5.0)
    out, map_xy = D.world_roads(roads, np.ones(roads.n_edges, bool), NO_OFFSET, cfg)
    assert len(map_xy) == out.n_nodes > roads.n_nodes  # the branches were split
    np.testing.assert_array_equal(map_xy[: roads.n_nodes], roads.xy)
    # Every inserted node sits on the map's cross (one coordinate 0) at a third of the reach.
    new = map_xy[roads.n_nodes :]
    assert np.all(np.min(np.abs(new), axis=1) < 1e-9)
    thirds = {round(D.JUNCTION_REACH_M * f, 6) for f in (1 / 3, 2 / 3, 1)}
    assert set(np.round(np.max(np.abs(new), axis=1), 6)) <= thirds
    # The junction itself moved in the world; the correspondence takes it back onto the map.
    centre = int(np.argmin(np.hypot(*roads.xy.T)))
    corr = D.RoadCorrespondence(out.xy, map_xy, out.edges)
    assert np.hypot(*(out.xy[centre] - roads.xy[centre])) > 0.1
    np.testing.assert_allclose(corr.map_position(out.xy[centre : centre + 1]), [[0.0, 0.0]], atol=1e-6)
