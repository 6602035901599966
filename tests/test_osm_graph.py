"""Road presets and intersection nodes: the hand-made map, the KITTI maps of the paper."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from interkey.config import RoadsConfig
from interkey.errors import MapError
from interkey.osm.graph import drivable_graph, intersection_nodes
from interkey.osm.read import read_map
from interkey.types import RoadGraph, Way
from test_osm_read import PLUS_PROJECTION, write_plus_map


@pytest.fixture(scope="module")
def plus_roads(tmp_path_factory: pytest.TempPathFactory) -> RoadGraph:
    return read_map(write_plus_map(tmp_path_factory.mktemp("plus")), projection=PLUS_PROJECTION).roads


def _ids(graph: RoadGraph, idx: np.ndarray) -> list[int]:
    return graph.node_ids[idx].tolist()


def test_paper_preset_keeps_named_residential_service_tertiary(plus_roads: RoadGraph) -> None:
    g = drivable_graph(plus_roads, RoadsConfig(preset="paper"))
    assert [w.osm_id for w in g.ways] == [100, 101, 102]  # not the unnamed service, not the footway
    assert g.node_ids.tolist() == [1, 2, 3, 4, 5, 6, 7, 8, 12]  # 13, 14 only on dropped ways
    assert g.n_edges == 8
    assert _ids(g, intersection_nodes(g)) == [1, 6]  # the plus and the T
    assert dict(zip(g.node_ids.tolist(), g.degree().tolist(), strict=True))[6] == 3


def test_drive_preset_adds_the_service_road(plus_roads: RoadGraph) -> None:
    g = drivable_graph(plus_roads, RoadsConfig(preset="drive"))
    assert [w.osm_id for w in g.ways] == [100, 101, 102, 103]
    assert g.n_edges == 9
    assert _ids(g, intersection_nodes(g)) == [1, 6, 12]
    # Edges are re-indexed consistently: every edge joins the same OSM nodes as before.
    before = {tuple(sorted(plus_roads.node_ids[e].tolist())) for e in plus_roads.edges}
    after = {tuple(sorted(g.node_ids[e].tolist())) for e in g.edges}
    assert after <= before and len(after) == 9


def test_custom_preset(plus_roads: RoadGraph) -> None:
    g = drivable_graph(
        plus_roads, RoadsConfig(preset="custom", highways=("tertiary", "service"), require_name=False)
    )
    assert [w.osm_id for w in g.ways] == [102, 103]
    assert g.n_edges == 3
    assert g.node_ids.tolist() == [6, 7, 8, 12, 13]


def test_custom_preset_requiring_names_can_leave_nothing(plus_roads: RoadGraph) -> None:
    with pytest.raises(MapError, match=r"plus: no drivable roads with the 'custom' road preset"):
        drivable_graph(plus_roads, RoadsConfig(preset="custom", highways=("service",)), source="plus")


def test_no_intersections(plus_roads: RoadGraph) -> None:
    g = drivable_graph(plus_roads, RoadsConfig(preset="custom", highways=("footway",), require_name=False))
    assert g.node_ids.tolist() == [8, 14]
    with pytest.raises(MapError, match=r"plus: the road graph has no intersections.*'custom' road preset"):
        intersection_nodes(g, source="plus", preset="custom")


def _graph(edges: list[tuple[int, int]], n: int) -> RoadGraph:
    xy = np.column_stack((np.arange(n, dtype=float), np.zeros(n)))
    return RoadGraph(
        node_ids=np.arange(10, 10 + n, dtype=np.int64),
        xy=xy,
        edges=np.array(edges, dtype=np.int64).reshape(-1, 2),
        edge_way=np.zeros(len(edges), dtype=np.int64),
        ways=(Way(1, "residential", "A"),),
    )


def test_degree_counts_distinct_segments() -> None:
    # A star with three arms and a dead end: node 0 is the only intersection.
    g = _graph([(0, 1), (0, 2), (0, 3), (3, 4)], 5)
    assert intersection_nodes(g).tolist() == [0]
    assert intersection_nodes(g).dtype == np.int64


def test_drive_excludes_non_car_highways() -> None:
    kinds = ["primary", "motorway_link", "living_street", "unclassified", "footway", "path", "cycleway",
             "steps", "track", "pedestrian", "bridleway", "construction", "proposed"]  # fmt: skip
    n = len(kinds)
    g = RoadGraph(
        node_ids=np.arange(2 * n, dtype=np.int64),
        xy=np.arange(4 * n, dtype=float).reshape(-1, 2),
        edges=np.arange(2 * n, dtype=np.int64).reshape(-1, 2),
        edge_way=np.arange(n, dtype=np.int64),
        ways=tuple(Way(i, k, "") for i, k in enumerate(kinds)),
    )
    kept = drivable_graph(g, RoadsConfig(preset="drive"))
    assert [w.highway for w in kept.ways] == ["primary", "motorway_link", "living_street", "unclassified"]


# KITTI maps of OSM Context (SOURCES.md §9) with the paper's filter. 00 must give Table I's 39; the
# other exports cover different areas than the paper's, so their counts differ from Table I.
KITTI_PAPER_COUNTS = {"00": 39, "02": 63, "05": 49, "08": 25, "09": 13}


@pytest.mark.parametrize("seq", sorted(KITTI_PAPER_COUNTS))
def test_kitti_intersection_counts(shared_data: Path, seq: str) -> None:
    data = read_map(shared_data / f"osm/osm_context_geojson/kitti{seq}_roads.geojson")
    g = drivable_graph(data.roads, RoadsConfig(preset="paper"))
    assert len(intersection_nodes(g)) == KITTI_PAPER_COUNTS[seq]


def test_kitti00_has_39_intersections_like_table_1(shared_data: Path) -> None:
    data = read_map(shared_data / "osm/osm_context_geojson/kitti00_roads.geojson")
    g = drivable_graph(data.roads, RoadsConfig(preset="paper"))
    nodes = intersection_nodes(g)
    assert len(nodes) == 39
    assert sorted(np.bincount(g.degree()[nodes]).tolist()[3:]) == [9, 30]  # 30 T/Y, 9 four-way
