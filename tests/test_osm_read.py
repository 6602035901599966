"""Reading OSM extracts: the hand-made plus/T map, format equivalence, GeoJSON, bad inputs."""

from __future__ import annotations

import bz2
import json
import logging
from pathlib import Path

import numpy as np
import osmium
import pytest

from interkey.errors import InputFileError, MapError
from interkey.geo import Projection
from interkey.osm.read import (
    default_buildings_path,
    geojson_node_ids,
    is_building_record,
    iter_map_records,
    parse_hstore,
    read_map,
)
from interkey.sim.town import write_town

# ---------------------------------------------------------------------------------------------
# The hand-made map, shared with test_osm_graph / test_osm_imprint / test_cli_map.
#
# Positions are metres in frame G of PLUS_PROJECTION. Way A (W-E) and way B (S-N) cross at node 1
# (a plus); B ends at node 6 on way C, a T. An unnamed service road leaves A at node 12, a footway
# leaves C's end 8. Building 30 (relation) is a square 10..30 m north-east of node 1 with a
# courtyard 15..25 m; building 40 is a house far away; 50 is a park.
# ---------------------------------------------------------------------------------------------

PLUS_PROJECTION = Projection(49.0, 8.4)
PLUS_NODES = {
    1: (0.0, 0.0), 2: (100.0, 0.0), 3: (-100.0, 0.0), 4: (0.0, 100.0), 5: (0.0, -100.0),
    6: (0.0, 200.0), 7: (-80.0, 200.0), 8: (80.0, 200.0), 12: (50.0, 0.0), 13: (50.0, -40.0),
    14: (80.0, 260.0),
    21: (10.0, 10.0), 22: (30.0, 10.0), 23: (30.0, 30.0), 24: (10.0, 30.0),
    25: (15.0, 15.0), 26: (25.0, 15.0), 27: (25.0, 25.0), 28: (15.0, 25.0),
    31: (500.0, 500.0), 32: (510.0, 500.0), 33: (510.0, 512.0),
    41: (-50.0, -50.0), 42: (-20.0, -50.0), 43: (-20.0, -20.0), 44: (-50.0, -20.0),
}  # fmt: skip
PLUS_WAYS = {
    100: ([3, 1, 12, 2], {"highway": "residential", "name": "Querstraße", "lanes": "2"}),
    101: ([5, 1, 4, 6], {"highway": "residential", "name": "Nordweg", "oneway": "no"}),
    102: ([7, 6, 8], {"highway": "tertiary", "name": "Ringstraße", "width": "7"}),
    103: ([12, 13], {"highway": "service"}),
    104: ([8, 14], {"highway": "footway"}),
    110: ([21, 22, 23, 24, 21], {}),
    111: ([25, 26, 27, 28, 25], {}),
    40: ([31, 32, 33, 31], {"building": "house", "building:levels": "2", "height": "7.5 m"}),
    50: ([41, 42, 43, 44, 41], {"leisure": "park"}),
}
PLUS_RELATIONS = {
    30: ([("way", 110, "outer"), ("way", 111, "inner")], {"type": "multipolygon", "building": "apartments"}),
}


def osm_xml(nodes: dict[int, tuple[float, float]], ways: dict, relations: dict | None = None) -> str:
    """OSM 0.6 XML of nodes given in metres of PLUS_PROJECTION."""
    ids = sorted(nodes)
    lat, lon = PLUS_PROJECTION.inverse(np.array([nodes[i] for i in ids]))
    stamp = 'version="1" timestamp="2020-01-01T00:00:00Z"'
    out = ['<?xml version="1.0" encoding="UTF-8"?>', '<osm version="0.6" generator="test">']
    rows = zip(ids, lat, lon, strict=True)
    out += [f'<node id="{i}" {stamp} lat="{a:.7f}" lon="{o:.7f}"/>' for i, a, o in rows]
    for wid in sorted(ways):
        refs, tags = ways[wid]
        out.append(f'<way id="{wid}" {stamp}>')
        out += [f'<nd ref="{r}"/>' for r in refs] + [f'<tag k="{k}" v="{v}"/>' for k, v in tags.items()]
        out.append("</way>")
    for rid in sorted(relations or {}):
        members, tags = relations[rid]
        out.append(f'<relation id="{rid}" {stamp}>')
        out += [f'<member type="{t}" ref="{r}" role="{role}"/>' for t, r, role in members]
        out += [f'<tag k="{k}" v="{v}"/>' for k, v in tags.items()] + ["</relation>"]
    return "\n".join([*out, "</osm>", ""])


def write_plus_map(folder: Path) -> Path:
    path = folder / "plus.osm"
    path.write_text(osm_xml(PLUS_NODES, PLUS_WAYS, PLUS_RELATIONS), encoding="utf-8")
    return path


def node_index(graph, osm_id: int) -> int:
    (i,) = np.flatnonzero(graph.node_ids == osm_id)
    return int(i)


# ---------------------------------------------------------------------------------------------


def test_plus_map_graph_nodes_and_edges(tmp_path: Path) -> None:
    data = read_map(write_plus_map(tmp_path), projection=PLUS_PROJECTION)
    g = data.roads
    # Every highway node, ascending OSM id; polygon nodes are not road nodes.
    assert g.node_ids.tolist() == [1, 2, 3, 4, 5, 6, 7, 8, 12, 13, 14]
    np.testing.assert_allclose(g.xy, [PLUS_NODES[i] for i in g.node_ids.tolist()], atol=0.02)
    pairs = {tuple(sorted((int(g.node_ids[a]), int(g.node_ids[b])))) for a, b in g.edges}
    assert pairs == {(1, 3), (1, 12), (2, 12), (1, 5), (1, 4), (4, 6), (6, 7), (6, 8), (12, 13), (8, 14)}
    assert g.n_edges == 10 and (g.edges[:, 0] < g.edges[:, 1]).all()
    deg = dict(zip(g.node_ids.tolist(), g.degree().tolist(), strict=True))
    assert deg == {1: 4, 2: 1, 3: 1, 4: 2, 5: 1, 6: 3, 7: 1, 8: 2, 12: 3, 13: 1, 14: 1}
    ways = {w.osm_id: w for w in g.ways}
    assert sorted(ways) == [100, 101, 102, 103, 104]
    assert ways[100].name == "Querstraße" and ways[100].highway == "residential"
    assert ways[100].tags == {"lanes": "2"} and ways[102].tags == {"width": "7"}
    assert ways[103].name == "" and ways[104].highway == "footway"
    # Each edge points at the way it came from.
    for (a, b), w in zip(g.edges, g.edge_way, strict=True):
        refs = PLUS_WAYS[g.ways[w].osm_id][0]
        assert int(g.node_ids[a]) in refs and int(g.node_ids[b]) in refs


def test_plus_map_buildings_and_areas(tmp_path: Path) -> None:
    data = read_map(write_plus_map(tmp_path), projection=PLUS_PROJECTION)
    by_id = {b.osm_id: b for b in data.buildings}
    assert sorted(by_id) == [30, 40]
    court = by_id[30].polygon
    assert len(court.interiors) == 1
    assert court.area == pytest.approx(20 * 20 - 10 * 10, rel=1e-3)
    assert court.bounds == pytest.approx((10, 10, 30, 30), abs=0.02)
    house = by_id[40]
    assert house.levels == 2.0 and house.height == 7.5
    assert by_id[30].levels is None
    assert [(a.osm_id, a.kind) for a in data.areas] == [(50, "park")]
    assert data.areas[0].polygon.area == pytest.approx(900, rel=1e-3)
    assert data.source.endswith("plus.osm")


def test_default_projection_is_centred_on_every_node_read(tmp_path: Path) -> None:
    data = read_map(write_plus_map(tmp_path))
    # All nodes count, the far house at (510, 512) included: the bbox is x -100..510, y -100..512.
    lat, lon = PLUS_PROJECTION.inverse(np.array([[205.0, 206.0]]))
    # (The middle of the degree bbox is not exactly the metric middle: 1e-6 degree is ~7 cm.)
    assert data.projection.lat0 == pytest.approx(lat[0], abs=1e-6)
    assert data.projection.lon0 == pytest.approx(lon[0], abs=1e-6)
    i1 = node_index(data.roads, 1)
    np.testing.assert_allclose(data.roads.xy[i1], (-205.0, -206.0), atol=0.2)


@pytest.fixture(scope="module")
def town_files(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    """One town as .osm, .osm.bz2 (bz2 module) and .osm.pbf (written by pyosmium)."""
    tmp_path = tmp_path_factory.mktemp("town")
    osm = write_town(tmp_path / "town.osm", seed=1)
    bz = tmp_path / "town.osm.bz2"
    bz.write_bytes(bz2.compress(osm.read_bytes()))
    pbf = tmp_path / "town.osm.pbf"
    with osmium.SimpleWriter(str(pbf)) as writer:
        for obj in osmium.FileProcessor(str(osm)):
            writer.add(obj)
    return [osm, bz, pbf]


def test_osm_bz2_and_pbf_give_identical_map_data(town_files: list[Path]) -> None:
    maps = [read_map(p) for p in town_files]
    ref = maps[0]
    assert ref.roads.n_nodes > 300 and len(ref.buildings) > 300
    for other in maps[1:]:
        assert other.projection == ref.projection
        for name in ("node_ids", "xy", "edges", "edge_way"):
            np.testing.assert_array_equal(getattr(other.roads, name), getattr(ref.roads, name))
        assert other.roads.ways == ref.roads.ways
        assert [b.osm_id for b in other.buildings] == [b.osm_id for b in ref.buildings]
        pairs = zip(other.buildings, ref.buildings, strict=True)
        assert all(a.polygon.equals_exact(b.polygon, 0.0) for a, b in pairs)
        assert [(a.osm_id, a.kind) for a in other.areas] == [(a.osm_id, a.kind) for a in ref.areas]


# ---------------------------------------------------------------------------------------------
# GeoJSON
# ---------------------------------------------------------------------------------------------


def _feature(geom_type: str, coords: list, **props: object) -> dict:
    return {"type": "Feature", "properties": props, "geometry": {"type": geom_type, "coordinates": coords}}


def _collection(features: list[dict]) -> dict:
    crs = {"type": "name", "properties": {"name": "urn:ogc:def:crs:OGC:1.3:CRS84"}}
    return {"type": "FeatureCollection", "name": "t", "crs": crs, "features": features}


def test_geojson_roads_share_vertices_and_take_sibling_buildings(tmp_path: Path) -> None:
    c = (8.4, 49.0)
    e, w, n, s = (8.401, 49.0), (8.399, 49.0), (8.4, 49.001), (8.4, 48.999)
    roads = _collection(
        [
            _feature("LineString", [w, c, e], osm_id="7", name="A", highway="residential",
                     other_tags='"lanes"=>"2","oneway"=>"yes"', z_order=3, barrier=None),
            _feature("MultiLineString", [[s, c], [c, n, n]], osm_id="8", name="B", highway="tertiary",
                     other_tags=None),
            _feature("LineString", [e, (8.402, 49.0)], osm_id="9", name=None, highway="footway"),
            _feature("LineString", [c, s], osm_id="10", name="W", waterway="river"),
        ]
    )  # fmt: skip
    ring = [(8.4002, 49.0002), (8.4004, 49.0002), (8.4004, 49.0004), (8.4002, 49.0004), (8.4002, 49.0002)]
    buildings = _collection(
        [_feature("MultiPolygon", [[ring]], osm_id=None, osm_way_id="55", building="yes",
                  other_tags='"building:levels"=>"3"')]
    )  # fmt: skip
    roads_path = tmp_path / "area_roads.geojson"
    roads_path.write_text(json.dumps(roads))
    (tmp_path / "area_buildings.geojson").write_text(json.dumps(buildings))
    assert default_buildings_path(roads_path) == tmp_path / "area_buildings.geojson"

    data = read_map(roads_path)
    g = data.roads
    assert g.n_nodes == 6  # w, c, e, s, n and the footway's end; the repeated n is one node
    assert (g.node_ids < 0).all()
    c_idx = int(np.flatnonzero(g.node_ids == geojson_node_ids(np.array([c]))[0])[0])
    assert g.degree()[c_idx] == 4
    assert g.n_edges == 5
    ways = {w.osm_id: w for w in g.ways}
    assert sorted(ways) == [7, 8, 9]  # the river is not a road
    assert ways[7].tags == {"lanes": "2", "oneway": "yes"} and ways[8].name == "B" and ways[9].name == ""
    assert [(b.osm_id, b.levels) for b in data.buildings] == [(55, 3.0)]


def test_geojson_without_buildings_file_warns(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    p = tmp_path / "x_roads.geojson"
    p.write_text(
        json.dumps(_collection([_feature("LineString", [(8.4, 49.0), (8.41, 49.0)], highway="service")]))
    )
    with caplog.at_level(logging.WARNING):
        data = read_map(p)
    assert data.buildings == ()
    assert "no buildings" in caplog.text


def test_osm_map_without_buildings_warns(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    ways = {k: v for k, v in PLUS_WAYS.items() if 100 <= k < 110}  # the roads only
    p = tmp_path / "roads.osm"
    p.write_text(osm_xml(PLUS_NODES, ways))
    with caplog.at_level(logging.WARNING):
        data = read_map(p)
    assert data.buildings == () and data.roads.n_edges == 10
    assert caplog.messages == [
        f"{p}: the map has no buildings (no building=* ways or relations in it); "
        "building imprints will be empty"
    ]
    caplog.clear()
    with caplog.at_level(logging.WARNING), pytest.raises(MapError, match=r"roads\.osm: .* are required$"):
        read_map(p, require_buildings=True)  # localize --method osm-context
    assert caplog.messages == []


def _roads_and_points(points: list[dict], *, b_id: dict | None = None) -> dict:
    """Two roads crossing at c = (8.4, 49.0) (A: w-c-e, B: s-c-n) and the given Point features."""
    c, e, w, n, s = (8.4, 49.0), (8.401, 49.0), (8.399, 49.0), (8.4, 49.001), (8.4, 48.999)
    b = _feature("LineString", [s, c, n], highway="residential", **(b_id or {"osm_id": "8"}))
    return _collection([_feature("LineString", [w, c, e], osm_id="7", highway="residential"), b, *points])


def test_geojson_points_give_their_node_ids_to_road_vertices(tmp_path: Path) -> None:
    """Node ids from ``@id``, ``osm_id``, ``id`` and the Feature's ``id`` (``123`` or
    ``"node/123"``); an id of another kind, or none, leaves the coordinate id."""
    at_s = {**_feature("Point", [8.4, 48.999], highway="stop"), "id": "node/104"}
    points = [
        _feature("Point", [8.4, 49.0], **{"@id": "node/101", "highway": "traffic_signals"}),
        _feature("Point", [8.401, 49.0], osm_id="102"),
        _feature("Point", [8.4, 49.001], id=103),
        at_s,
        _feature("Point", [8.399, 49.0], id="way/999"),  # not a node: w keeps its coordinate id
        _feature("Point", [8.41, 49.01], osm_id="105", amenity="bench"),  # on no road
    ]
    p = tmp_path / "ids_roads.geojson"
    p.write_text(json.dumps(_roads_and_points(points, b_id={"id": "way/8"})))
    g = read_map(p).roads
    w_id = int(geojson_node_ids(np.array([[8.399, 49.0]]))[0])
    assert g.node_ids.tolist() == sorted([w_id, 101, 102, 103, 104])
    assert g.degree()[node_index(g, 101)] == 4
    assert sorted(w.osm_id for w in g.ways) == [7, 8]  # B's way id from the Feature's "way/8"
    assert all("id" not in w.tags and "@id" not in w.tags for w in g.ways)


def test_geojson_node_id_conflicts(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    """Two ids at one position: the smallest; one id at two positions: not used, a warning."""
    points = [
        _feature("Point", [8.4, 49.0], osm_id="60"),
        _feature("Point", [8.4, 49.0], osm_id="50"),
        _feature("Point", [8.401, 49.0], osm_id="70"),
        _feature("Point", [8.399, 49.0], osm_id="70"),
    ]
    p = tmp_path / "dup_roads.geojson"
    p.write_text(json.dumps(_roads_and_points(points)))
    with caplog.at_level(logging.WARNING):
        g = read_map(p).roads
    assert 50 in g.node_ids and 60 not in g.node_ids and 70 not in g.node_ids
    assert (g.node_ids < 0).sum() == 4
    assert "node id 70 is given to Points at 2 positions" in caplog.text


def test_kitti_geojson_maps_have_no_node_ids(shared_data: Path) -> None:
    """The benchmark's maps: every feature's ``osm_id`` is a way's (LineStrings) or a polygon's,
    and no feature is a Point, so every node keeps its coordinate id."""
    for path in sorted((shared_data / "osm/osm_context_geojson").glob("*_roads.geojson")):
        features = json.loads(path.read_text())["features"]
        assert {f["geometry"]["type"] for f in features} == {"LineString"}, path.name
        ids = read_map(path).roads.node_ids
        assert (ids < 0).all(), path.name


def test_streamed_building_count_is_read_maps(tmp_path: Path, shared_data: Path) -> None:
    """What a tiled build counts from the records is what read_map assembles."""
    for path, known in ((write_plus_map(tmp_path), 2),
                        (shared_data / "osm/osm_context_geojson/kitti00_roads.geojson", 1134)):  # fmt: skip
        n = sum(is_building_record(r) for r in iter_map_records(path))
        assert n == len(read_map(path).buildings) == known


def test_explicit_buildings_file_must_exist(tmp_path: Path) -> None:
    p = tmp_path / "x_roads.geojson"
    p.write_text(
        json.dumps(_collection([_feature("LineString", [(8.4, 49.0), (8.41, 49.0)], highway="service")]))
    )
    with pytest.raises(InputFileError, match=r"elsewhere\.geojson: no such file"):
        read_map(p, buildings=tmp_path / "elsewhere.geojson")


def test_buildings_file_replaces_the_buildings_of_an_osm_map(tmp_path: Path) -> None:
    ring = [(8.4002, 49.0002), (8.4004, 49.0002), (8.4004, 49.0004), (8.4002, 49.0002)]
    other = tmp_path / "houses.geojson"
    garage = _feature("Polygon", [ring], osm_way_id="77", building="garage")
    other.write_text(json.dumps(_collection([garage])))
    data = read_map(write_plus_map(tmp_path), buildings=other, projection=PLUS_PROJECTION)
    assert [b.osm_id for b in data.buildings] == [77]
    assert [a.kind for a in data.areas] == ["park"]  # the map's own areas stay
    assert data.roads.n_edges == 10


def test_geojson_node_ids_are_exact_and_negative() -> None:
    ll = np.array(
        [[8.3956815, 48.988517], [8.3956815, 48.9885171], [8.39568150000001, 48.988517], [-180, -90]]
    )
    ids = geojson_node_ids(ll)
    assert ids[0] == ids[2] and ids[0] != ids[1]
    assert (ids < 0).all() and ids[3] == -1
    # The packing is invertible: lat7 above 32 bits of lon7.
    v = -ids[0] - 1
    assert (v >> 32) - 900_000_000 == 489885170 and (v & 0xFFFFFFFF) - 1_800_000_000 == 83956815


def test_parse_hstore() -> None:
    assert parse_hstore('"maxspeed"=>"30","name:de"=>"A \\"B\\"","x"=>""') == {
        "maxspeed": "30",
        "name:de": 'A "B"',
        "x": "",
    }
    assert parse_hstore(None) == {}


def test_kitti00_geojson(shared_data: Path) -> None:
    data = read_map(shared_data / "osm/osm_context_geojson/kitti00_roads.geojson")
    assert len(data.buildings) == 1134  # SOURCES.md §9
    assert len(data.roads.ways) == 42
    assert sum(len(b.polygon.interiors) for b in data.buildings if hasattr(b.polygon, "interiors")) >= 1


# ---------------------------------------------------------------------------------------------
# Bad inputs
# ---------------------------------------------------------------------------------------------


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(InputFileError, match=r"nope\.osm: no such file"):
        read_map(tmp_path / "nope.osm")


def test_unsupported_suffix(tmp_path: Path) -> None:
    p = tmp_path / "map.txt"
    p.write_text("x")
    with pytest.raises(InputFileError, match=r"map\.txt: unsupported map format"):
        read_map(p)


@pytest.mark.parametrize("name", ["town.osm", "town.osm.bz2", "town.osm.pbf"])
def test_truncated_osm_files(tmp_path: Path, town_files: list[Path], name: str) -> None:
    src = {p.name: p for p in town_files}[name]
    bad = tmp_path / f"cut_{name}"
    bad.write_bytes(src.read_bytes()[: src.stat().st_size // 2])
    with pytest.raises(InputFileError, match=f"cut_{name}: not a readable OSM file"):
        read_map(bad)


@pytest.mark.parametrize("name", ["g.osm", "g.osm.pbf", "g.osm.bz2"])
def test_garbage_osm_files(tmp_path: Path, name: str) -> None:
    p = tmp_path / name
    p.write_bytes(b"this is not an OSM file at all \x00\x01\x02" * 20)
    with pytest.raises(InputFileError, match=f"{name}: not a readable OSM file"):
        read_map(p)


@pytest.mark.parametrize(
    "text",
    ['{"type": "FeatureCollection", "features": [', '{"type": "Feature"}', "[1, 2]",
     '{"type": "FeatureCollection", "features": [{"geometry": {"type": "LineString", "coordinates": 5},'
     ' "properties": {"highway": "service"}}]}'],
)  # fmt: skip
def test_invalid_geojson(tmp_path: Path, text: str) -> None:
    p = tmp_path / "bad_roads.geojson"
    p.write_text(text)
    with pytest.raises(InputFileError, match=r"bad_roads\.geojson: not valid GeoJSON"):
        read_map(p)


def test_roadless_map(tmp_path: Path) -> None:
    nodes = {k: v for k, v in PLUS_NODES.items() if k >= 31}
    p = tmp_path / "houses.osm"
    p.write_text(osm_xml(nodes, {40: PLUS_WAYS[40]}))
    with pytest.raises(MapError, match=r"houses\.osm: the map has no roads"):
        read_map(p)


def test_empty_osm_file(tmp_path: Path) -> None:
    p = tmp_path / "empty.osm"
    p.write_text('<?xml version="1.0"?>\n<osm version="0.6"></osm>\n')
    with pytest.raises(MapError, match=r"empty\.osm: the map has no roads"):
        read_map(p)


def test_mapped_trees_from_osm_nodes_and_geojson_points(tmp_path: Path) -> None:
    nodes = {**PLUS_NODES, 90: (12.0, -7.0), 91: (-30.0, 40.0)}
    tags = {'<node id="90" ': ("natural", "tree"), '<node id="91" ': ("amenity", "bench")}
    lines = []
    for line in osm_xml(nodes, PLUS_WAYS, PLUS_RELATIONS).split("\n"):
        for start, (k, v) in tags.items():
            if line.startswith(start):
                line = line.replace("/>", f'><tag k="{k}" v="{v}"/></node>')
        lines.append(line)
    path = tmp_path / "trees.osm"
    path.write_text("\n".join(lines), encoding="utf-8")
    data = read_map(path, projection=PLUS_PROJECTION)
    np.testing.assert_allclose(data.trees, [[12.0, -7.0]], atol=0.01)
    # GeoJSON: a Point feature tagged natural=tree.
    c = (8.4, 49.0)
    roads = _collection(
        [
            _feature("LineString", [c, (8.401, 49.0)], osm_id="1", name="A", highway="residential"),
            _feature("Point", [8.4005, 49.0003], osm_id="2", natural="tree"),
            _feature("Point", [8.4001, 49.0001], osm_id="3", amenity="bench"),
        ]
    )
    gj = tmp_path / "t_roads.geojson"
    gj.write_text(json.dumps(roads))
    data = read_map(gj)
    assert data.trees.shape == (1, 2)
    np.testing.assert_allclose(data.trees[0], data.projection.forward(49.0003, 8.4005)[0], atol=1e-6)
