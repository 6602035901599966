"""Maps the projection cannot hold, and what a map file says about itself (issue 37, item 4 and the
smaller causes): the antimeridian and the projection's accuracy bound, the same warnings from the
direct reader and the tiled build (one code path), node ids given twice, a GeoJSON ``crs``."""

from __future__ import annotations

import json
import logging
import math
from pathlib import Path

import numpy as np
import pyproj
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from catalogue import _lat_91, _node_twice, _roads_geojson
from interkey.config import Config
from interkey.database.build import build_tiled
from interkey.errors import InputFileError, InterkeyError
from interkey.geo import MAP_MAX_CONVERGENCE_DEG, MAP_MAX_HALF_WIDTH_M, Projection, map_projection
from interkey.osm.read import read_map
from test_osm_overpass import plus_overpass
from test_osm_read import PLUS_NODES, PLUS_RELATIONS, PLUS_WAYS, osm_xml

# -- the projection's bound ---------------------------------------------------------------------


def test_the_stated_scale_error_is_the_projections() -> None:
    """At the bound's half-width the transverse Mercator stretches east-west distances by about
    x^2 / 2R^2 = 4.9e-4 (pyproj's geodesic against frame G), as docs/map.md states."""
    lat, lon0 = 49.0, 8.4
    p = Projection(lat, lon0)
    dlon = math.degrees(MAP_MAX_HALF_WIDTH_M / (6378137.0 * math.cos(math.radians(lat))))
    lon = lon0 + dlon
    g = p.forward(np.array([lat, lat]), np.array([lon, lon + 0.001]))
    _, _, true = pyproj.Geod(ellps="WGS84").inv(lon, lat, lon + 0.001, lat)
    scale_error = float(np.linalg.norm(g[1] - g[0]) / true - 1.0)
    assert 4.0e-4 < scale_error < 5.5e-4
    # The documented worth: under a fifth of a 0.16 m pixel across the 60 m half of an imprint.
    assert 60.0 * scale_error < 0.2 * 0.16


@pytest.mark.parametrize(
    "lat, lon, says",
    [
        ((-17.0, -16.9), (-179.999, 179.999), "crosses the antimeridian"),
        ((49.0, 49.1), (8.0, 20.0), "km wide east-west"),
        ((80.0, 80.1), (0.0, 20.0), "km wide east-west"),  # 380 km, but meridians 10 degrees off
    ],
)
def test_maps_beyond_the_projection_are_refused_naming_the_extent(lat, lon, says) -> None:
    with pytest.raises(InterkeyError, match=rf"^m\.osm: .*{says}.*longitudes"):
        map_projection(lat, lon, source="m.osm")


@settings(max_examples=200, deadline=None, derandomize=True)
@given(
    lat=st.floats(-89.0, 89.0),
    span_lat=st.floats(0.0, 5.0),
    lon=st.floats(-180.0, 179.0),
    span_lon=st.floats(0.0, 10.0),
)
def test_property_an_accepted_map_is_within_the_stated_accuracy(lat, span_lat, lon, span_lon) -> None:
    """Whatever box is accepted keeps every point within the half-width (measured by pyproj in the
    map's own frame G) and the meridian convergence of the docs; a refusal is one line."""
    box_lat = (lat, min(lat + span_lat, 90.0))
    box_lon = (lon, min(lon + span_lon, 180.0))
    try:
        p = map_projection(box_lat, box_lon, source="m")
    except InterkeyError as exc:
        assert "\n" not in str(exc)
        return
    corners_lat = np.array([box_lat[0], box_lat[0], box_lat[1], box_lat[1]])
    corners_lon = np.array([box_lon[0], box_lon[1], box_lon[0], box_lon[1]])
    xy = p.forward(corners_lat, corners_lon)
    assert np.abs(xy[:, 0]).max() <= MAP_MAX_HALF_WIDTH_M * 1.01
    conv = np.degrees(np.abs(np.radians(corners_lon - p.lon0) * np.sin(np.radians(corners_lat))))
    assert conv.max() <= MAP_MAX_CONVERGENCE_DEG + 1e-6


@pytest.mark.parametrize("where", [[(179.999, -17.0), (-179.999, -17.0)], [(8.0, 49.0), (20.0, 49.0)]])
def test_the_direct_reader_and_the_tiled_build_refuse_alike(tmp_path: Path, where) -> None:
    path = tmp_path / "m_roads.geojson"
    path.write_text(_roads_geojson(where))
    with pytest.raises(InterkeyError) as direct:
        read_map(path)
    with pytest.raises(InterkeyError) as tiled:
        build_tiled(path, Config(), work_dir=tmp_path)
    assert str(direct.value) == str(tiled.value)
    assert [p.name for p in tmp_path.iterdir()] == ["m_roads.geojson"]  # no spill folder left


# -- one code path for the map's warnings ---------------------------------------------------------


def _warnings(caplog: pytest.LogCaptureFixture) -> list[str]:
    return [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]


def _node_13_twice_unsorted(text: str) -> str:
    again = '<node id="13" version="1" timestamp="2020-01-01T00:00:00Z" lat="49.1" lon="8.5"/>\n'
    return text.replace("</osm>", again + "</osm>")  # after the ways: the file is not sorted


@pytest.mark.parametrize(
    "edit, says",
    [
        (_lat_91, "1 way nodes have no location in the extract"),
        (_node_twice, "node id 13 is given more than once (1 repeated node elements)"),
        (_node_13_twice_unsorted, "node id 13 is given more than once (1 repeated node elements)"),
    ],
)
def test_the_tiled_build_warns_exactly_as_the_direct_reader(
    tmp_path: Path, caplog: pytest.LogCaptureFixture, edit, says: str
) -> None:
    path = tmp_path / "p.osm"
    plain = osm_xml(PLUS_NODES, PLUS_WAYS, PLUS_RELATIONS)
    path.write_text(edit(plain))
    assert path.read_text() != plain
    with caplog.at_level(logging.WARNING, logger="interkey"):
        caplog.clear()
        read_map(path)
        direct = _warnings(caplog)
        caplog.clear()
        build_tiled(path, Config(), work_dir=tmp_path)
        tiled = _warnings(caplog)
    assert any(says in w for w in direct), direct
    assert direct == tiled


def test_a_sorted_file_without_repeats_says_nothing(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    path = tmp_path / "p.osm"
    path.write_text(osm_xml(PLUS_NODES, PLUS_WAYS, PLUS_RELATIONS))
    with caplog.at_level(logging.WARNING, logger="interkey"):
        read_map(path)
    assert not [w for w in _warnings(caplog) if "more than once" in w or "no location" in w]


def test_overpass_nodes_given_twice_at_two_places_are_named(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    doc = plus_overpass()
    first = next(e for e in doc["elements"] if e["type"] == "node" and e["id"] == 13)
    same = dict(first)
    moved = {**first, "lat": first["lat"] + 0.01}
    doc["elements"] += [same, moved]  # merged queries repeat nodes; once at another place
    path = tmp_path / "o.json"
    path.write_text(json.dumps(doc))
    with caplog.at_level(logging.WARNING, logger="interkey"):
        read_map(path)
    said = [w for w in _warnings(caplog) if "more than once" in w]
    assert said == [
        f"{path}: node id 13 is given more than once at different positions (1 such elements); "
        "the first location of each is used"
    ]


# -- GeoJSON crs -------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["EPSG:3857", "urn:ogc:def:crs:EPSG::25832", "EPSG:14326", None])
def test_a_geojson_crs_other_than_wgs84_is_refused(tmp_path: Path, name: str | None) -> None:
    crs = {"type": "name", "properties": {"name": name}} if name else {"type": "link", "properties": {}}
    path = tmp_path / "r_roads.geojson"
    path.write_text(_roads_geojson([(8.4, 49.0)], crs=crs))
    with pytest.raises(InputFileError, match=r"r_roads\.geojson: its 'crs' member names"):
        read_map(path)


@pytest.mark.parametrize(
    "name",
    [
        "urn:ogc:def:crs:OGC:1.3:CRS84",  # what GDAL writes (the shared data's maps)
        "EPSG:4326",
        "urn:ogc:def:crs:EPSG::4326",
        "http://www.opengis.net/def/crs/OGC/1.3/CRS84",
    ],
)
def test_a_geojson_crs_of_wgs84_is_read(tmp_path: Path, name: str) -> None:
    path = tmp_path / "r_roads.geojson"
    path.write_text(_roads_geojson([(8.4, 49.0)], crs={"type": "name", "properties": {"name": name}}))
    assert len(read_map(path).roads.node_ids) == 5
