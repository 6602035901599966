"""The procedural town: determinism, validity, and the mix of junctions, buildings and areas."""

from __future__ import annotations

import bz2
import math
import re
from pathlib import Path

import numpy as np
import pytest
import shapely

from interkey.config import RoadsConfig
from interkey.errors import InterkeyError
from interkey.osm.graph import drivable_graph, intersection_nodes
from interkey.osm.read import read_map
from interkey.sim.town import generate_town, write_town
from interkey.types import MapData, RoadGraph


@pytest.fixture(scope="module")
def towns(tmp_path_factory: pytest.TempPathFactory) -> dict[int, MapData]:
    folder = tmp_path_factory.mktemp("towns")
    return {seed: read_map(write_town(folder / f"t{seed}.osm", seed)) for seed in (0, 1, 2)}


def test_same_seed_same_bytes_other_seed_other_bytes() -> None:
    a = generate_town(5)
    assert a == generate_town(5)
    assert a != generate_town(6)


def test_osm_xml_layout() -> None:
    text = generate_town(0)
    assert text.startswith("<?xml version='1.0' encoding='UTF-8'?>\n<osm version=\"0.6\"")
    node = r'<node id="(\d+)" version="1" timestamp="2024-01-01T00:00:00Z" lat="([\d.]+)" lon="([\d.]+)"/>'
    nodes = re.findall(node, text)
    assert len(nodes) == text.count("<node ")
    ids = [int(n[0]) for n in nodes]
    assert ids == sorted(ids) and ids[0] == 1
    lat = np.array([float(n[1]) for n in nodes])
    lon = np.array([float(n[2]) for n in nodes])
    assert lat.min() > 48.97 and lat.max() < 49.03 and lon.min() > 8.36 and lon.max() < 8.44
    # about 1.5 km across: 0.0135 degree of latitude, 0.0205 of longitude at 49 N
    assert 0.011 < lat.max() - lat.min() < 0.02 and 0.016 < lon.max() - lon.min() < 0.03
    assert all(len(n[1].split(".")[1]) == 7 for n in nodes[:20])
    assert text.count("<way ") == len(re.findall(r'<way id="\d+" version="1" timestamp=', text))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_intersection_counts(towns: dict[int, MapData], seed: int) -> None:
    data = towns[seed]
    paper = len(intersection_nodes(drivable_graph(data.roads, RoadsConfig(preset="paper"))))
    drive = len(intersection_nodes(drivable_graph(data.roads, RoadsConfig(preset="drive"))))
    assert 40 <= paper <= 80
    assert paper + 3 <= drive  # the service roads' junctions


def _branch_angles(g: RoadGraph, i: int) -> np.ndarray:
    """Sorted directions (radians) of the edges leaving node i."""
    nb = np.concatenate((g.edges[g.edges[:, 0] == i, 1], g.edges[g.edges[:, 1] == i, 0]))
    d = g.xy[nb] - g.xy[i]
    return np.sort(np.mod(np.arctan2(d[:, 1], d[:, 0]), 2 * math.pi))


def _gaps(angles: np.ndarray) -> np.ndarray:
    return np.diff(np.append(angles, angles[0] + 2 * math.pi))


def test_junction_shapes(towns: dict[int, MapData]) -> None:
    g = drivable_graph(towns[0].roads, RoadsConfig(preset="paper"))
    deg = g.degree()
    nodes = intersection_nodes(g)
    gaps = [_gaps(_branch_angles(g, i)) for i in nodes]
    assert (deg == 1).sum() >= 6  # dead ends: cul-de-sacs, the main roads' ends
    assert (deg[nodes] == 5).sum() >= 2  # five-way
    assert (deg[nodes] == 4).sum() >= 10  # four-way
    tees = [gp for gp, i in zip(gaps, nodes, strict=True) if deg[i] == 3 and gp.max() > math.radians(160)]
    wyes = [gp for gp, i in zip(gaps, nodes, strict=True) if deg[i] == 3 and gp.max() < math.radians(150)]
    skewed = [gp for gp in gaps if gp.min() < math.radians(65)]
    assert len(tees) >= 10 and len(wyes) >= 1 and len(skewed) >= 2


def test_roads_and_tags(towns: dict[int, MapData]) -> None:
    ways = towns[0].roads.ways
    kinds = {w.highway for w in ways}
    assert kinds == {"tertiary", "residential", "service", "footway"}
    assert all(w.name for w in ways if w.highway in ("tertiary", "residential"))
    assert not any(w.name for w in ways if w.highway == "service")
    assert any("lanes" in w.tags for w in ways if w.highway == "residential")
    assert all(w.tags.get("lanes") == "2" for w in ways if w.highway == "tertiary")


def test_buildings_and_areas(towns: dict[int, MapData]) -> None:
    data = towns[0]
    assert 300 < len(data.buildings) < 2000
    courtyards = [b for b in data.buildings if isinstance(b.polygon, shapely.Polygon) and b.polygon.interiors]
    assert len(courtyards) == 2 and all(b.levels is not None for b in courtyards)
    assert sum(b.levels is not None for b in data.buildings) > 0.3 * len(data.buildings)
    assert any(b.height is not None for b in data.buildings)
    assert {a.kind for a in data.areas} == {"park", "grass", "forest", "parking", "water"}
    # Set back from every road, and never overlapping one another.
    g = data.roads
    roads = shapely.MultiLineString([g.xy[e] for e in g.edges])
    polys = [b.polygon for b in data.buildings]
    assert min(shapely.distance(roads, p) for p in polys) > 2.5
    tree = shapely.STRtree(polys)
    pairs = tree.query(polys, predicate="intersects")
    assert (pairs[0] == pairs[1]).all()


def test_write_town_atomically_as_osm_or_bz2(tmp_path: Path) -> None:
    p = write_town(tmp_path / "sub" / "t.osm", seed=3)
    assert p.read_text(encoding="utf-8") == generate_town(3)
    b = write_town(tmp_path / "t.osm.bz2", seed=3)
    assert bz2.decompress(b.read_bytes()).decode("utf-8") == generate_town(3)
    assert sorted(x.name for x in tmp_path.iterdir()) == ["sub", "t.osm.bz2"]  # no temporary left
    with pytest.raises(InterkeyError, match=r"t\.xml: a town is written as \.osm or \.osm\.bz2"):
        write_town(tmp_path / "t.xml")
    with pytest.raises(InterkeyError, match="non-negative"):
        generate_town(-1)
