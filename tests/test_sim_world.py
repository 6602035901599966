"""The simulated world: road widths, the offset field, what stands where, determinism, errors.

``small_map`` (used by the other simulator tests too) is a hand-built MapData, frame G metres: a
residential street along y = 0 (x -150..150), a tertiary street along x = 0 (y -150..150), a
service road along x = 100 (y 0..100), a footway along y = -100, a house of two levels at
x 30..50, y 20..40, a shed without tags at x -60..-40, y -45..-25, and a park at x 60..140,
y -140..-60.
"""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import pytest
import shapely

from interkey.config import SimConfig
from interkey.datasets.sim import SimulatedSequence
from interkey.errors import MapError
from interkey.evaluation.accuracy import map_floor
from interkey.geo import Projection
from interkey.sim import world as W
from interkey.sim.world.discrepancy import exact_map_config
from interkey.types import Area, Building, MapData, RoadGraph, Way

PROJECTION = Projection(49.0, 8.4)


def graph(polylines: list[tuple[Way, list[tuple[float, float]]]]) -> RoadGraph:
    """A RoadGraph of polylines (one way each); vertices at equal positions are one node."""
    keys: dict[tuple[float, float], int] = {}
    edges, edge_way = [], []
    for wi, (_, pts) in enumerate(polylines):
        ids = [keys.setdefault((float(x), float(y)), len(keys)) for x, y in pts]
        for a, b in itertools.pairwise(ids):
            edges.append((min(a, b), max(a, b)))
            edge_way.append(wi)
    xy = np.array(list(keys), dtype=float)
    return RoadGraph(
        node_ids=np.arange(1, len(xy) + 1, dtype=np.int64),
        xy=xy,
        edges=np.array(edges, dtype=np.int64).reshape(-1, 2),
        edge_way=np.array(edge_way, dtype=np.int64),
        ways=tuple(w for w, _ in polylines),
    )


def small_map(*, roads: bool = True) -> MapData:
    line = np.linspace(-150, 150, 7)
    polylines = [
        (Way(1, "residential", "Erste Strasse"), [(x, 0.0) for x in line]),
        (Way(2, "tertiary", "Hauptstrasse"), [(0.0, y) for y in line]),
        (Way(3, "service", ""), [(100.0, 0.0), (100.0, 50.0), (100.0, 100.0)]),
        (Way(4, "footway", ""), [(-150.0, -100.0), (150.0, -100.0)]),
    ]
    rg = graph(polylines if roads else [])
    buildings = (
        Building(11, shapely.box(30, 20, 50, 40), levels=2.0),
        Building(12, shapely.box(-60, -45, -40, -25)),
    )
    areas = (Area(21, "park", shapely.box(60, -140, 140, -60)),)
    return MapData(PROJECTION, rg, buildings, areas, "small-map")


def exact_config(**kw) -> SimConfig:
    """No randomness in the world's layout: every world-vs-map discrepancy off."""
    return dataclasses.replace(exact_map_config(SimConfig()), **kw)


def bare_config(**kw) -> SimConfig:
    """An exact world without any clutter: no trees, cars, lamps, hedges or bushes."""
    base = dict(
        tree_spacing_m=0.0, parked_car_share=0.0, pole_spacing_m=0.0, hedge_share=0.0, fence_share=0.0,
        wall_share=0.0, bush_density_per_ha=0.0, garden_tree_density_per_ha=0.0, park_tree_density_per_ha=0.0,
        label_error_scale=0.0, range_noise_m=0.0, shrub_bed_density_per_m2=0.0,
    )  # fmt: skip
    base.update(kw)
    return exact_config(**base)


def test_road_width_by_type_lanes_and_tags():
    assert W.road_width(Way(1, "service", "")) == 4.0
    assert W.road_width(Way(1, "residential", "a")) == 5.5
    assert W.road_width(Way(1, "tertiary", "a")) == 8.0
    assert W.road_width(Way(1, "primary", "a")) > W.road_width(Way(1, "secondary", "a")) > 8.0
    assert W.road_width(Way(1, "tertiary", "a", {"lanes": "4"})) == pytest.approx(13.0)
    assert W.road_width(Way(1, "residential", "a", {"width": "7.5 m"})) == 7.5
    assert W.road_width(Way(1, "footway", "")) == 2.0
    assert W.road_width(Way(1, "service", "", {"tunnel": "yes"})) == 0.0
    assert W.way_kind(Way(1, "footway", "")) == "foot"
    assert W.way_kind(Way(1, "track", "")) == "dirt"
    assert W.way_kind(Way(1, "proposed", "")) == "none"


def test_offset_field_is_smooth_with_the_requested_spread():
    rng = np.random.default_rng(5)
    stds = []
    for seed in range(20):
        f = W.OffsetField.random(1.5, 300.0, np.random.default_rng(seed))
        p = rng.uniform(-5000, 5000, size=(2000, 2))
        stds.append(f.displacement(p).std(axis=0))
        # Smooth: one metre apart the displacement differs by far less than its spread.
        d = f.displacement(p + np.array([1.0, 0.0])) - f.displacement(p)
        assert np.abs(d).max() < 0.05
    assert np.mean(stds) == pytest.approx(1.5, rel=0.2)
    zero = W.OffsetField.random(0.0, 300.0, np.random.default_rng(0))
    assert np.all(zero.apply(p) == p)


def test_world_layout_matches_the_map_without_offsets():
    world = W.World.build(small_map(), bare_config(parking_strip_share=0.0))
    g = world.ground_code(
        [
            (-100, 0), (0, 100), (-100, 2.7), (3.9, 100),  # residential (5.5 m) and tertiary (8 m)
            (100, 50), (101.9, 50), (102.1, 50),  # service road (4 m), no sidewalk
            (-50, -100),  # footway: sidewalk label
            (-100, 40), (100, -120),  # gardens and the park: terrain
        ]
    )  # fmt: skip
    assert list(g) == [W.G_ROAD] * 6 + [W.G_TERRAIN, W.G_SIDEWALK, W.G_TERRAIN, W.G_TERRAIN]
    # Beside the residential street: a sidewalk (maybe behind a grass verge) within 3..8 m.
    across = world.ground_code(np.column_stack((np.full(50, -100.0), np.linspace(2.9, 8.0, 50))))
    assert across[0] != W.G_ROAD
    assert W.G_SIDEWALK in across
    am, at, _bm, _ = world.obstacles([(40, 30), (-50, -35), (0, 60)])
    assert list(am) == [W.M_BUILDING, W.M_BUILDING, W.M_NONE]
    assert at[0] == pytest.approx(2 * 3.0 + 1.0)  # building:levels = 2
    assert 2.0 < at[1] < 20.0  # a random height by footprint
    assert world.counts["osm buildings"] == 2 and world.counts["cars"] == 0


def test_rounded_corners_at_junctions():
    world = W.World.build(small_map(), bare_config())
    # The kerb corner between the residential (half width 3) and tertiary (half width 4) roads
    # is filled by a 3 m fillet: just outside the square corner it is still road.
    assert world.ground_code([(4.4, 3.4)])[0] == W.G_ROAD
    assert world.ground_code([(12.0, 12.0)])[0] != W.G_ROAD


def test_offsets_move_the_world_but_not_the_map():
    cfg = exact_config(offset_sigma_m=3.0, seed=4)
    world = W.World.build(small_map(), cfg)
    d = world.offset.displacement(np.array([[40.0, 30.0]]))[0]
    assert np.hypot(*d) > 0.3
    moved = world.obstacles([(40.0 + d[0], 30.0 + d[1])])[0]
    assert moved[0] == W.M_BUILDING


def test_missing_and_extra_buildings():
    data = small_map()
    none = W.World.build(data, exact_config(missing_building_share=1.0))
    assert none.counts["osm buildings"] == 0
    extra = W.World.build(data, exact_config(extra_building_share=1.0))
    assert extra.counts["extra buildings"] == 2
    geoms = extra.solids.geoms[extra.solids.kind == 1]
    street = shapely.union_all([shapely.box(-150, -7, 150, 7), shapely.box(-8, -150, 8, 150)])
    assert not any(g.intersects(street) for g in geoms)


def test_clutter_exists_and_the_path_is_cleared():
    data = small_map()
    cfg = exact_config(parking_strip_share=1.0, parked_car_share=1.0)
    world = W.World.build(data, cfg)
    c = world.counts
    assert c["cars"] > 10 and c["tree crowns"] > 10 and c["bushes"] > 10
    path = np.column_stack((np.linspace(-140, 140, 50), np.full(50, 4.0)))  # through the parked cars
    cleared = W.World.build(data, cfg, clear_path=path)
    near = shapely.buffer(shapely.LineString(path), 1.9)
    assert any(g.intersects(near) for g in world.solids.geoms)
    assert not any(g.intersects(near) for g in cleared.solids.geoms)


def test_same_seed_same_world_other_seed_other_world():
    data = small_map()
    a = W.World.build(data, SimConfig(seed=3))
    b = W.World.build(data, SimConfig(seed=3))
    c = W.World.build(data, SimConfig(seed=4))
    va, vb = a.raster(np.zeros(2), 30.0), b.raster(np.zeros(2), 30.0)
    for name in ("ground", "a_top", "a_mat", "b_top"):
        assert np.array_equal(getattr(va, name), getattr(vb, name))
    assert a.counts == b.counts
    assert a.counts != c.counts


def test_tiles_are_built_lazily_and_reused():
    world = W.World.build(small_map(), SimConfig())
    assert (world._pool.slot_of >= 0).sum() == 0
    v = world.raster(np.zeros(2), 40.0)
    built = int((v.slot_of >= 0).sum())
    assert 9 <= built <= 36
    world.raster(np.array([120.0, 0.0]), 40.0)
    assert (world._pool.slot_of >= 0).sum() >= built


def test_a_map_without_roads_is_refused():
    with pytest.raises(MapError, match="small-map: the map has no roads"):
        W.World.build(small_map(roads=False), SimConfig())


def test_map_positions_take_the_world_offset_back_off():
    """The map-error floor's known answer: a car 1.5 m beside the centreline of a world moved by
    a smooth offset is placed by the map where it was before the offset moved it."""
    cfg = bare_config(offset_sigma_m=2.0, offset_correlation_m=150.0, seed=7)
    x = np.linspace(-120.0, 120.0, 41)
    poses_map = np.column_stack((x, np.full_like(x, -1.5), np.zeros_like(x)))
    field = W.OffsetField.from_config(cfg)
    poses = field.apply_poses(poses_map)
    seq = SimulatedSequence(small_map(), poses, np.arange(len(x), dtype=float), cfg)
    np.testing.assert_allclose(seq.map_positions(), poses_map[:, :2], atol=0.1)
    shift = np.hypot(*field.displacement(poses_map[:, :2]).T)
    assert shift.min() < 2.0 < shift.max()  # the floor is neither 0 nor 1 here
    floor = map_floor(seq, seq.world.projection, (2.0, 5.0))
    assert set(floor) == {"map_floor_2m", "map_floor_5m"}
    # Within one frame of the true shift's share (a shift within 0.1 m of 2 m may fall either way).
    assert abs(floor["map_floor_2m"] - float(np.mean(shift < 2.0))) <= 1.5 / len(x)
    assert floor["map_floor_5m"] == float(np.mean(shift < 5.0))


def divided_road(*, median_grass: bool) -> MapData:
    """Two one-way tertiary carriageways along y = +8 and y = -8 (x -150..150; the form OSM draws
    a divided road in), optionally with the grass median between them that OSM maps there."""
    line = np.linspace(-150, 150, 7)
    rg = graph(
        [
            (Way(1, "tertiary", "Allee", {"oneway": "yes"}), [(x, 8.0) for x in line]),
            (Way(2, "tertiary", "Allee", {"oneway": "yes"}), [(x, -8.0) for x in line[::-1]]),
        ]
    )
    areas = (Area(31, "grass", shapely.box(-150, -4, 150, 4)),) if median_grass else ()
    return MapData(PROJECTION, rg, (), areas, "divided-road")


def test_a_mapped_grass_median_is_not_paved_over_by_sidewalks():
    # Half width 4 m + sidewalk 3 m +- 30 %: each band reaches 6.1-7.9 m, so the two bands leave
    # a gap of at most 3.8 m, which the sidewalk fillet (2 m) closes: without the grass area the
    # middle of the median is sidewalk. OSM's grass there wins over the guessed sidewalk.
    cfg = bare_config(parking_strip_share=0.0, sidewalk_width_m=3.0)
    middle = [(-100.0, 0.0), (0.0, 0.0), (100.0, 0.0)]
    paved = W.World.build(divided_road(median_grass=False), cfg)
    assert list(paved.ground_code(middle)) == [W.G_SIDEWALK] * 3
    green = W.World.build(divided_road(median_grass=True), cfg)
    assert list(green.ground_code(middle)) == [W.G_TERRAIN] * 3
    # The carriageways and the outer sidewalks are unchanged.
    outer = [(0.0, 8.0), (0.0, -8.0), (0.0, 13.8), (0.0, -13.8)]  # 5.8 m out: sidewalk, verge or not
    assert list(green.ground_code(outer)) == [W.G_ROAD, W.G_ROAD, W.G_SIDEWALK, W.G_SIDEWALK]
    assert list(paved.ground_code(outer)) == list(green.ground_code(outer))


def test_solids_painted_at_once_are_those_painted_one_by_one() -> None:
    """A tile's solids, their rings converted in one pass (raster._fill_each), paint exactly the
    ids that painting each alone with _fill does: overlaps (the later on top), holes, multi-parts."""
    import shapely

    from interkey.sim.world.raster import CELL_M, TILE_CELLS, _fill, _fill_each

    rng = np.random.default_rng(12)
    side = TILE_CELLS * CELL_M
    geoms = []
    for _ in range(60):
        x, y = rng.uniform(-5, side + 5, 2)
        box = shapely.box(x, y, x + rng.uniform(0.1, 12), y + rng.uniform(0.1, 12))
        kind = rng.integers(4)
        if kind == 1:
            box = box.difference(box.centroid.buffer(rng.uniform(0.2, 2)))  # a hole or a cut
        elif kind == 2:
            box = shapely.MultiPolygon([box, shapely.box(x + 15, y, x + 17, y + 3)])
        elif kind == 3:
            box = shapely.Point(x, y).buffer(rng.uniform(0.05, 4))
        geoms.append(box)
    geoms = np.array(geoms, dtype=object)
    one_by_one = np.zeros((TILE_CELLS, TILE_CELLS), np.int32)
    for i in range(len(geoms)):
        _fill(one_by_one, geoms[i : i + 1], 0.0, 0.0, i + 1)
    at_once = np.zeros_like(one_by_one)
    _fill_each(at_once, geoms, 0.0, 0.0, np.arange(1, len(geoms) + 1))
    assert (one_by_one > 0).sum() > 1000
    np.testing.assert_array_equal(at_once, one_by_one)
