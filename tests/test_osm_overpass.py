"""Overpass JSON maps: the same map data as the equivalent OSM XML, ``out geom``, bad files."""

from __future__ import annotations

import json
import logging
from pathlib import Path

import numpy as np
import osmium
import pytest
import shapely
from hypothesis import given
from hypothesis import strategies as st

from fuzzing import budget, files_of, json_replaced, result_or_error
from interkey.config import RoadsConfig
from interkey.errors import InputFileError, MapError
from interkey.osm.graph import drivable_graph, intersection_nodes
from interkey.osm.read import read_map
from interkey.sim.town import write_town
from test_osm_read import PLUS_NODES, PLUS_PROJECTION, PLUS_RELATIONS, PLUS_WAYS, write_plus_map


def plus_overpass(*, geometry: bool = False) -> dict:
    """The hand-made plus map of ``test_osm_read`` as the Overpass API writes it (``[out:json]``;
    with ``geometry`` as ``out geom`` does: positions inline in the ways, no node elements)."""
    ids = sorted(PLUS_NODES)
    lat, lon = PLUS_PROJECTION.inverse(np.array([PLUS_NODES[i] for i in ids]))
    # Seven decimals, as the XML of the same map (and as Overpass writes them).
    where = {i: (float(f"{a:.7f}"), float(f"{o:.7f}")) for i, a, o in zip(ids, lat, lon, strict=True)}
    elements: list[dict] = []
    if not geometry:
        elements += [{"type": "node", "id": i, "lat": where[i][0], "lon": where[i][1]} for i in ids]
    for wid in sorted(PLUS_WAYS):
        refs, tags = PLUS_WAYS[wid]
        way = {"type": "way", "id": wid, "nodes": refs, "tags": tags}
        if geometry:
            way["geometry"] = [{"lat": where[r][0], "lon": where[r][1]} for r in refs]
        elements.append(way)
    for rid in sorted(PLUS_RELATIONS):
        members, tags = PLUS_RELATIONS[rid]
        elements.append(
            {"type": "relation", "id": rid, "tags": tags,
             "members": [{"type": t, "ref": r, "role": role} for t, r, role in members]}
        )  # fmt: skip
    return {"version": 0.6, "generator": "Overpass API 0.7.62", "elements": elements}


def osm_to_overpass(path: Path) -> dict:
    """Every node, way and relation of an OSM file as Overpass JSON."""
    kinds = {"n": "node", "w": "way", "r": "relation"}
    elements: list[dict] = []
    for obj in osmium.FileProcessor(str(path)):
        tags = {t.k: t.v for t in obj.tags}
        if obj.is_node():
            elements.append({"type": "node", "id": obj.id, "lat": obj.location.lat, "lon": obj.location.lon,
                             "tags": tags})  # fmt: skip
        elif obj.is_way():
            elements.append({"type": "way", "id": obj.id, "nodes": [n.ref for n in obj.nodes], "tags": tags})
        elif obj.is_relation():
            members = [{"type": kinds[m.type], "ref": m.ref, "role": m.role} for m in obj.members]
            elements.append({"type": "relation", "id": obj.id, "members": members, "tags": tags})
    return {"elements": elements}


def _write(path: Path, doc: object) -> Path:
    path.write_text(json.dumps(doc), encoding="utf-8")
    return path


def assert_same_map(a, b) -> None:
    for name in ("node_ids", "xy", "edges", "edge_way"):
        np.testing.assert_array_equal(getattr(a.roads, name), getattr(b.roads, name), err_msg=name)
    assert a.roads.ways == b.roads.ways
    assert [x.osm_id for x in a.buildings] == [x.osm_id for x in b.buildings]
    # The same polygons (rings may start at another vertex or run the other way round).
    pairs = [*zip(a.buildings, b.buildings, strict=True), *zip(a.areas, b.areas, strict=True)]
    assert all(x.polygon.equals(y.polygon) for x, y in pairs)
    assert all(
        len(shapely.get_coordinates(x.polygon)) == len(shapely.get_coordinates(y.polygon)) for x, y in pairs
    )
    assert [(x.levels, x.height) for x in a.buildings] == [(x.levels, x.height) for x in b.buildings]
    assert [(x.osm_id, x.kind) for x in a.areas] == [(x.osm_id, x.kind) for x in b.areas]
    np.testing.assert_allclose(a.trees, b.trees, atol=1e-9)


@pytest.mark.parametrize("geometry", [False, True], ids=["nodes", "out-geom"])
def test_overpass_json_reads_as_the_same_osm_xml(tmp_path: Path, geometry: bool) -> None:
    """The plus map (a plus at node 1, T's at 6 and 12, a courtyard relation, a house, a park):
    Overpass JSON gives the OSM XML's map data, node ids, buildings and intersections."""
    xml = read_map(write_plus_map(tmp_path), projection=PLUS_PROJECTION)
    js = read_map(
        _write(tmp_path / "plus.json", plus_overpass(geometry=geometry)), projection=PLUS_PROJECTION
    )
    assert_same_map(js, xml)
    assert [b.osm_id for b in js.buildings] == [30, 40] and len(js.buildings[0].polygon.interiors) == 1
    for preset, known in (("drive", [1, 6, 12]), ("paper", [1, 6])):
        for d in (js, xml):
            g = drivable_graph(d.roads, RoadsConfig(preset=preset))
            assert g.node_ids[intersection_nodes(g)].tolist() == known, preset


def test_overpass_json_of_a_town_is_its_osm_file(tmp_path: Path) -> None:
    """A procedural town (hundreds of buildings, courtyard multipolygons, areas, a default
    projection) converted element by element gives the same map."""
    osm = write_town(tmp_path / "town.osm", seed=1)
    js = _write(tmp_path / "town_export.json", osm_to_overpass(osm))
    a, b = read_map(js), read_map(osm)
    assert a.projection == b.projection and len(a.buildings) > 300
    assert_same_map(a, b)


def test_overpass_warnings_missing_nodes_incomplete_polygons_and_remark(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    doc = plus_overpass()
    doc["remark"] = 'runtime error: Query timed out in "query" at line 3 after 26 seconds.'
    doc["elements"] = [e for e in doc["elements"] if not (e["type"] == "node" and e["id"] in (13, 24))]
    with caplog.at_level(logging.WARNING):
        data = read_map(_write(tmp_path / "cut.json", doc), projection=PLUS_PROJECTION)
    assert "1 way nodes have no location" in caplog.text  # node 13 of the service road
    assert "1 polygon(s) are incomplete" in caplog.text  # relation 30 lost a corner
    assert "Overpass remark: runtime error: Query timed out" in caplog.text
    assert [b.osm_id for b in data.buildings] == [40]


def test_overpass_map_without_buildings_warns(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    doc = plus_overpass()
    doc["elements"] = [e for e in doc["elements"] if e["type"] != "relation" and e.get("id") != 40]
    with caplog.at_level(logging.WARNING):
        data = read_map(_write(tmp_path / "roads.json", doc))
    assert data.buildings == ()
    assert "roads.json: the map has no buildings (none in it and no buildings file given)" in caplog.text


@pytest.mark.parametrize(
    ("elements", "problem"),
    [
        ('{"elements": 5}', "'elements' is not a list but 5"),
        ('{"elements": [1]}', "element 0: not an object but 1"),
        ('{"elements": [{"type": "node", "id": "1", "lat": 1, "lon": 2}]}', "id '1' is not a 64-bit"),
        ('{"elements": [{"type": "node", "id": 1, "lat": 100, "lon": 2}]}', "the node has lat 100"),
        ('{"elements": [{"type": "node", "id": 1, "lat": 1}]}', "element 0: the node has lat 1, lon None"),
        ('{"elements": [{"type": "way", "id": 1, "nodes": 3}]}', "element 0: 'nodes' is not a list but 3"),
        ('{"elements": [{"type": "way", "id": 1, "nodes": [1, 2], "geometry": [null]}]}',
         "element 0: 'geometry' has 1 positions for 2 nodes"),
        ('{"elements": [{"type": "way", "id": 1, "nodes": [], "tags": {"highway": 1}}]}',
         "element 0: 'tags' is not an object of strings"),
        ('{"elements": [{"type": 7}]}', "element 0: 'type' is not a string but 7"),
        ('{"elements": [{"type": "relation", "id": 1, "members": [{"type": "way", "ref": 1.5}]}]}',
         "element 0: member 0 ref 1.5 is not a 64-bit integer"),
    ],
)  # fmt: skip
def test_malformed_overpass_json_names_the_file_and_the_problem(
    tmp_path: Path, elements: str, problem: str
) -> None:
    path = tmp_path / "bad.json"
    path.write_text(elements)
    with pytest.raises(InputFileError, match=r"bad\.json: not valid Overpass JSON") as info:
        read_map(path)
    assert problem in str(info.value) and "\n" not in str(info.value)


def test_overpass_json_without_roads(tmp_path: Path) -> None:
    with pytest.raises(MapError, match=r"empty\.json: the map has no roads"):
        read_map(_write(tmp_path / "empty.json", {"version": 0.6, "elements": []}))


@budget(40)
@given(data=st.data())
def test_fuzz_overpass_json(tmp_path_factory: pytest.TempPathFactory, data: st.DataObject) -> None:
    """Byte mutations and structured ones (any JSON value anywhere) of the plus map's Overpass
    JSON: a map or the project's one-line error naming the file."""
    seed = plus_overpass(geometry=data.draw(st.booleans()))
    if data.draw(st.booleans()):
        raw = data.draw(files_of(json.dumps(seed).encode()))
    else:
        raw = json.dumps(data.draw(json_replaced(seed))).encode()
    path = tmp_path_factory.getbasetemp() / "fuzz_overpass.json"
    path.write_bytes(raw)
    result_or_error(lambda: read_map(path), names=path)
