"""The region of many towns (the scale benchmarks' large map), and the tiled build on it."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from interkey.config import Config, DatabaseConfig
from interkey.database.build import build_tiled
from interkey.database.ikdb import build_database, load_database
from interkey.errors import InterkeyError
from interkey.osm.graph import drivable_graph, intersection_nodes
from interkey.osm.read import read_map
from interkey.sim.region import PITCH_M, parse_tiles, region_town, write_region

TABLES = ("node_id", "xy", "latlon", "yaw", "bits", "symmetric", "site_node_id", "site_xy",
          "site_keypoints", "site_branches", "site_reason")  # fmt: skip


@pytest.fixture(scope="module")
def region(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_region(tmp_path_factory.mktemp("region") / "region.osm.pbf", (1, 2), seed=3)


def test_parse_tiles() -> None:
    assert parse_tiles("4x4") == (4, 4) and parse_tiles(" 2X3 ") == (2, 3)
    for bad in ("4", "0x3", "ax2", "4x4x4"):
        with pytest.raises(InterkeyError, match="--tiles"):
            parse_tiles(bad)


def test_towns_vary_and_the_file_is_deterministic(region: Path, tmp_path: Path) -> None:
    again = write_region(tmp_path / "again.osm.pbf", (1, 2), seed=3)
    assert again.read_bytes() == region.read_bytes()
    assert write_region(tmp_path / "other.osm.pbf", (1, 2), seed=4).read_bytes() != region.read_bytes()
    layouts = {
        (region_town(0, i, j).grid, round(region_town(0, i, j).spacing)) for i in range(3) for j in range(3)
    }
    assert len(layouts) >= 5


def test_region_holds_two_joined_towns(region: Path) -> None:
    data = read_map(region)
    cfg = Config()
    graph = drivable_graph(data.roads, cfg.roads)
    nodes = intersection_nodes(graph)
    assert 40 <= len(nodes) <= 250
    x = graph.xy[nodes, 0]
    assert (x < 0).sum() >= 20 and (x > 0).sum() >= 20  # one town west, one east of the centre
    assert np.ptp(graph.xy[:, 0]) > PITCH_M
    links = [w for w in data.roads.ways if w.name.startswith("Landstraße")]
    assert len(links) == 1


CFG = Config(database=DatabaseConfig(tile_m=600.0))


@pytest.fixture(scope="module")
def tiled(region: Path):
    return build_tiled(region, CFG)


def test_tiled_build_equals_the_whole_map_build(region: Path, tiled) -> None:
    """Small tiles cut both towns many times: every intersection still sees its whole
    surroundings, is described once, and lands where the one-process build puts it."""
    db, report = tiled
    whole = build_database(read_map(region), CFG)
    assert report.tiles >= 12 and report.workers == 1
    assert db.projection == whole.projection
    for name in TABLES:
        a, b = getattr(db, name), getattr(whole, name)
        assert a.dtype == b.dtype and np.array_equal(a, b), name


def test_two_dask_workers_write_the_same_bytes_as_one_process(region: Path, tiled, tmp_path: Path) -> None:
    serial, one = tiled
    parallel, two = build_tiled(region, CFG, workers=2)
    assert one.tiles == two.tiles and all(mb > 0 for mb in two.peak_rss_mb.values())
    a = serial.save(tmp_path / "serial.ikdb").read_bytes()
    b = parallel.save(tmp_path / "parallel.ikdb").read_bytes()
    assert a == b
    assert load_database(tmp_path / "parallel.ikdb").tiles == {
        "count": one.tiles, "tile_deg": round(600.0 / 110_000.0, 9), "overlap_m": 75.0
    }  # fmt: skip


def test_tiled_build_of_a_real_map(shared_data: Path) -> None:
    """KITTI 00's OSM extract (GeoJSON, buildings from the sibling file) cut into 300 m tiles
    gives the database of the whole map."""
    path = shared_data / "osm" / "osm_context_geojson" / "kitti00_roads.geojson"
    cfg = Config(database=DatabaseConfig(tile_m=300.0))
    tiled, report = build_tiled(path, cfg)
    whole = build_database(read_map(path), cfg)
    assert report.tiles >= 6 and len(tiled.site_node_id) == 39
    for name in TABLES:
        assert np.array_equal(getattr(tiled, name), getattr(whole, name)), name
