"""Map imprints with known pixels: the plus junction, the search's stopping rule, building
outlines at known offsets, and the sites of a whole map."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import shapely

from interkey.config import Config, ImageConfig, RoadsConfig
from interkey.errors import InterkeyError
from interkey.geo import SE2
from interkey.osm.imprint import (
    BuildingIndex,
    MapImprinter,
    RoadAdjacency,
    building_imprint,
    map_sites,
    road_imprint,
)
from interkey.osm.read import read_map
from interkey.types import Building, MapData, RoadGraph, Way
from test_osm_read import PLUS_PROJECTION, node_index, write_plus_map

IMAGE = ImageConfig()  # 120 m at 0.16 m/px: M = 750, the node on the corner of pixel (375, 375)
ODD = ImageConfig(size_m=120.16, resolution=0.16)  # M = 751: the node in the middle of pixel (375, 375)
PAPER_ROADS = RoadsConfig(preset="paper")  # the plus map's nodes 1 and 6; the default drive preset adds 12


def _graph(xy: list[tuple[float, float]], edges: list[tuple[int, int]]) -> RoadGraph:
    return RoadGraph(
        node_ids=np.arange(1, len(xy) + 1, dtype=np.int64),
        xy=np.array(xy, dtype=float),
        edges=np.sort(np.array(edges, dtype=np.int64), axis=1),
        edge_way=np.zeros(len(edges), dtype=np.int64),
        ways=(Way(1, "residential", "A"),),
    )


def _outline(m: int, r0: int, r1: int, c0: int, c1: int) -> np.ndarray:
    img = np.zeros((m, m), dtype=bool)
    img[r0 : r1 + 1, [c0, c1]] = True
    img[[r0, r1], c0 : c1 + 1] = True
    return img


@pytest.fixture(scope="module")
def plus_data(tmp_path_factory: pytest.TempPathFactory) -> MapData:
    return read_map(write_plus_map(tmp_path_factory.mktemp("plus")), projection=PLUS_PROJECTION)


def test_plus_junction_fills_the_centre_row_and_column() -> None:
    g = _graph([(0, 0), (100, 0), (-100, 0), (0, 100), (0, -100)], [(0, 1), (0, 2), (0, 3), (0, 4)])
    img = road_imprint(g, 0, IMAGE)
    assert img.shape == (750, 750) and img.dtype == bool
    expected = np.zeros((750, 750), dtype=bool)
    expected[375, :] = True  # y = 0 is the top edge of row 375: the row that contains it
    expected[:, 375] = True  # x = 0 is the left edge of column 375
    np.testing.assert_array_equal(img, expected)


def test_odd_image_centres_the_plus_of_the_osm_map(plus_data: MapData) -> None:
    imp = MapImprinter(plus_data, Config(image=ODD, roads=PAPER_ROADS))
    assert imp.node_ids.tolist() == [1, 6]
    plus = imp.site(node_index(imp.graph, 1)).road
    expected = np.zeros((751, 751), dtype=bool)
    expected[375, :] = True
    expected[:, 375] = True
    np.testing.assert_array_equal(plus, expected)
    # The T at node 6: way C across the whole image, way B leaving south only.
    tee = imp.site(node_index(imp.graph, 6)).road
    expected = np.zeros((751, 751), dtype=bool)
    expected[375, :] = True
    expected[375:, 375] = True
    np.testing.assert_array_equal(tee, expected)


def test_short_arms_end_at_their_nodes() -> None:
    # East arm 8 m = 50 px: columns 375..425 of row 375 (the end pixel included).
    g = _graph([(0, 0), (8, 0), (-8, 0), (0, 8.0)], [(0, 1), (0, 2), (0, 3)])
    img = road_imprint(g, 0, IMAGE)
    rows, cols = np.nonzero(img)
    on_row = cols[rows == 375]
    assert on_row.min() == 325 and on_row.max() == 425
    assert set(rows[cols == 375].tolist()) == set(range(325, 376))  # north arm: 50 px up to row 325
    assert img.sum() == 101 + 50


def test_search_stops_at_nodes_outside_the_image() -> None:
    # 0 -> 1 -> 2 (outside, x = 80) -> 3 (back inside): the edge 2-3 is not part of the subgraph,
    # though it crosses the image; the edge 1-2 is drawn up to the image border.
    g = _graph(
        [(0, 0), (40, 0), (80, 0), (40, 40), (-20, 0), (0, -20)], [(0, 1), (1, 2), (2, 3), (0, 4), (0, 5)]
    )
    adj = RoadAdjacency.build(g)
    assert sorted(adj.local_edges(0, 60.0).tolist()) == [0, 1, 3, 4]
    img = road_imprint(g, 0, IMAGE, adjacency=adj)
    assert img[375, 375:].all() and img[375, 375 - 125 : 375].all()
    # Where 2-3 would be drawn, e.g. around (50, 30) m = pixel (187, 687): nothing.
    assert not img[170:205, 670:705].any()
    # Inside and outside are relative to the start: from node 3 at (40, 40), node 2 is 40 m east
    # and 40 m south, inside its image, so the search goes on through it to every edge.
    assert adj.local_edges(3, 60.0).tolist() == [0, 1, 2, 3, 4]
    assert adj.local_edges(3, 30.0).tolist() == [2]


def test_search_does_not_revisit_edges_around_a_loop() -> None:
    g = _graph([(0, 0), (20, 0), (20, 20), (0, 20), (-30, 0)], [(0, 1), (1, 2), (2, 3), (3, 0), (0, 4)])
    adj = RoadAdjacency.build(g)
    assert sorted(adj.local_edges(0, 60.0).tolist()) == [0, 1, 2, 3, 4]
    img = road_imprint(g, 0, IMAGE, adjacency=adj)
    np.testing.assert_array_equal(img[375, 375 - 187 : 375 + 126], True)  # -30 m .. 20 m
    assert img[250, 375:501].all() and img[250:376, 500].all()  # top (y = 20) and right (x = 20)


def test_adjacency_of_another_graph_is_refused() -> None:
    g = _graph([(0, 0), (1, 0)], [(0, 1)])
    h = _graph([(0, 0), (2, 0)], [(0, 1)])
    with pytest.raises(InterkeyError, match="another graph"):
        road_imprint(g, 0, IMAGE, adjacency=RoadAdjacency.build(h))


def test_building_with_courtyard_lands_at_its_pixels(plus_data: MapData) -> None:
    index = BuildingIndex.build(plus_data.buildings)
    centre = plus_data.roads.xy[node_index(plus_data.roads, 1)]
    img = building_imprint(index, centre, IMAGE)
    # Outer ring x, y in 10..30 m -> cols 437..562, rows 187..312; courtyard 15..25 m ->
    # cols 468..531, rows 218..281. The far house (500 m away) is not drawn, nor the park.
    expected = _outline(750, 187, 312, 437, 562) | _outline(750, 218, 281, 468, 531)
    np.testing.assert_array_equal(img, expected)


def test_building_selection_by_vertex_in_range() -> None:
    inside_one_vertex = shapely.Polygon([(55, 55), (90, 55), (90, 90), (55, 90)])
    covering = shapely.Polygon([(-100, -100), (100, -100), (100, 100), (-100, 100)])  # no vertex inside
    shifted = shapely.MultiPolygon([shapely.Polygon([(200, 0), (210, 0), (210, 10)]),
                                    shapely.Polygon([(-5, -5), (5, -5), (5, 5), (-5, 5)])])  # fmt: skip
    index = BuildingIndex.build([Building(1, inside_one_vertex), Building(2, covering), Building(3, shifted)])
    assert index.n_buildings == 3
    assert index.near(np.zeros(2), 60.0).tolist() == [0, 2]
    img = building_imprint(index, np.zeros(2), IMAGE)
    # Building 1 shows only its corner (55..60 m, clipped); building 3 its small square around
    # the centre (-5..5 m = cols 343..406), not the covering one.
    assert img[0:32, 718:].any() and img[:32, 718:].sum() < 2 * 32 + 2
    np.testing.assert_array_equal(img[343:407, 343:407], _outline(750, 343, 406, 343, 406)[343:407, 343:407])
    assert not img[500:, :300].any()


def test_building_imprint_with_no_buildings() -> None:
    img = building_imprint(BuildingIndex.build([]), np.zeros(2), IMAGE)
    assert img.shape == (750, 750) and not img.any()


def test_map_sites(plus_data: MapData) -> None:
    calls: list[tuple[int, int]] = []
    sites = map_sites(plus_data, Config(roads=PAPER_ROADS), progress=lambda d, t: calls.append((d, t)))
    assert [s.node_id for s in sites] == [1, 6]
    assert calls == [(1, 2), (2, 2)]
    s = sites[0]
    assert s.modality == "map" and s.size == 750 and s.resolution == 0.16
    np.testing.assert_array_equal(s.position, np.zeros(2))
    xy = plus_data.roads.xy[node_index(plus_data.roads, 1)]
    assert s.T_ref_S == SE2(float(xy[0]), float(xy[1]), 0.0)
    assert s.road.dtype == bool and s.building.dtype == bool
    assert (
        s.building.sum() == _outline(750, 187, 312, 437, 562).sum() + _outline(750, 218, 281, 468, 531).sum()
    )
    # Node 6's image (200 m north) holds no building; the drive preset adds node 12.
    assert not sites[1].building.any()
    drive = map_sites(plus_data, Config(roads=RoadsConfig(preset="drive")))
    assert [x.node_id for x in drive] == [1, 6, 12]


def test_map_sites_of_chosen_nodes(plus_data: MapData) -> None:
    sites = map_sites(plus_data, Config(), node_ids=[6, 1])
    assert [s.node_id for s in sites] == [6, 1]
    with pytest.raises(InterkeyError, match="node 4 is not an intersection"):
        map_sites(plus_data, Config(), node_ids=[1, 4])
    with pytest.raises(InterkeyError, match="node 999 is not an intersection"):
        map_sites(plus_data, Config(), node_ids=[999])


def test_kitti00_sites(shared_data: Path) -> None:
    data = read_map(shared_data / "osm/osm_context_geojson/kitti00_roads.geojson")
    imp = MapImprinter(data, Config())
    site = next(imp.sites())
    # Every intersection has at least three branches leaving the centre in its road imprint.
    assert site.road[370:380, 370:380].any()
    assert site.road.sum() > 3 * 300 and site.building.sum() > 1000
