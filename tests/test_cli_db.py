"""Smoke tests of `interkey build-db`, `interkey db info` and `interkey describe` on a tiny map."""

from __future__ import annotations

import numpy as np
import pytest

from clihelp import run_cli_capture
from interkey.database.ikdb import load_database
from synthetic import write_tiny_map

_run = run_cli_capture


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    return write_tiny_map(tmp_path_factory.mktemp("map"))


def _info(text: str) -> dict[str, str]:
    return dict(line.split(": ", 1) for line in text.splitlines() if ": " in line)


def test_build_db_and_info(tiny, tmp_path, capsys):
    roads, _, _ = tiny
    db_path = tmp_path / "tiny.npz"
    code, out, err = _run(["build-db", str(roads), "-o", str(db_path)], capsys)
    assert code == 0, err
    assert db_path.is_file() and f"wrote {db_path}" in out
    info = _info(out)
    assert info["method"] == "interkey" and info["intersections"] == "4" and info["descriptor_bytes"] == "36"
    assert info["keypoints"] == "15"  # one per branch: three four-way junctions x 4 + one T x 3
    code, out, _ = _run(["db", "info", str(db_path)], capsys)
    assert code == 0
    info = _info(out)
    for key in ("method", "intersections", "keypoints", "descriptor_bytes", "symmetric_share", "no_keypoint",
                "projection", "schema"):  # fmt: skip
        assert key in info
    assert info["symmetric_share"] == "0.750" and info["no_keypoint"] == "0 (none)"
    db = load_database(db_path)
    assert db.config["roads"]["preset"] == "drive" and len(db) == 15


def test_build_db_with_a_baseline_and_options(tiny, tmp_path, capsys):
    roads, buildings, _ = tiny
    db_path = tmp_path / "sc.npz"
    code, out, err = _run(
        ["build-db", str(roads), "-o", str(db_path), "--method", "scan-context",
         "--buildings", str(buildings), "--roads", "drive"], capsys)  # fmt: skip
    assert code == 0, err
    info = _info(out)
    assert info["method"] == "scan-context" and info["descriptor_bytes"] == "60" and info["keypoints"] == "4"
    assert info["road_preset"] == "drive"


def test_errors_are_one_line_and_exit_2(tiny, tmp_path, capsys):
    roads, _, _ = tiny
    code, _, err = _run(["build-db", str(roads), "-o", str(tmp_path / "x.npz"), "--method", "orb"], capsys)
    assert code == 2 and "interkey, scan-context, brisk" in err
    assert not (tmp_path / "x.npz").exists()
    bogus = tmp_path / "bogus.npz"
    bogus.write_text("hello")
    code, _, err = _run(["db", "info", str(bogus)], capsys)
    assert code == 2 and "bogus.npz" in err


def test_describe_draws_a_png(tiny, tmp_path, capsys):
    roads, _, _ = tiny
    db_path = tmp_path / "tiny.npz"
    assert _run(["build-db", str(roads), "-o", str(db_path)], capsys)[0] == 0
    db = load_database(db_path)
    t_node = int(db.site_node_id[db.site_branches == 3][0])
    png = tmp_path / "t.png"
    code, out, err = _run(["describe", str(roads), f"--node={t_node}", "--out", str(png)], capsys)
    assert code == 0, err
    assert "3 branches, 1 keypoint(s)" in out
    data = png.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20_000
    four = int(db.site_node_id[db.site_branches == 4][0])
    code, out, err = _run(
        ["describe", str(roads), f"--node={four}", "--out", str(png), "--keypoint", "3"], capsys
    )
    assert code == 0 and "4 keypoint(s)" in out, err
    code, _, err = _run(
        ["describe", str(roads), f"--node={four}", "--out", str(png), "--keypoint", "5"], capsys
    )
    assert code == 2 and "has 4 keypoint(s)" in err
    code, _, err = _run(["describe", str(roads), "--node=12345", "--out", str(tmp_path / "n.png")], capsys)
    assert code == 2 and "12345" in err and not (tmp_path / "n.png").exists()


def test_db_export_writes_rfc7946_keypoints(tiny, tmp_path, capsys):
    import math

    from geocheck import kinds, read_rfc7946

    roads, _, _ = tiny
    db_path = tmp_path / "tiny.npz"
    assert _run(["build-db", str(roads), "-o", str(db_path)], capsys)[0] == 0
    out = tmp_path / "keypoints.geojson"
    code, stdout, err = _run(["db", "export", str(db_path), "--geojson", str(out)], capsys)
    assert code == 0, err
    assert f"wrote {out}: 15 keypoints, 0 intersections without one" in stdout
    db = load_database(db_path)
    points = kinds(read_rfc7946(out), "keypoint")
    assert [p["properties"]["node_id"] for p in points] == db.node_id.tolist()
    assert sum(p["properties"]["symmetric"] for p in points) == 12
    for p, (lat, lon), yaw in zip(points, db.latlon, db.yaw, strict=True):
        assert p["geometry"]["coordinates"] == [round(lon, 8), round(lat, 8)]
        assert p["properties"]["yaw_deg"] == pytest.approx(math.degrees(yaw), abs=0.01)
    assert _run(["db", "export", str(tmp_path / "missing.npz"), "-o", str(out)], capsys)[0] == 2


# ---------------------------------------------------------------------------------------------
# Buildings, the map's hash and the describe settings (issue 36, map input)
# ---------------------------------------------------------------------------------------------


def test_db_info_shows_the_maps_buildings_hash_and_describe_settings(tiny, tmp_path, capsys):
    """The tiny map: 4 intersections, 15 keypoints, 9 buildings; the hash is that of the roads
    file followed by the buildings file (``cat roads buildings | sha256sum``)."""
    import hashlib

    roads, buildings, _ = tiny
    db_path = tmp_path / "tiny.ikdb"
    code, _, err = _run(["build-db", str(roads), "-o", str(db_path)], capsys)
    assert code == 0 and "warning" not in err, err
    code, out, _ = _run(["db", "info", str(db_path)], capsys)
    info = _info(out)
    digest = hashlib.sha256(roads.read_bytes() + buildings.read_bytes()).hexdigest()
    assert (info["intersections"], info["keypoints"], info["buildings"]) == ("4", "15", "9")
    assert info["map_hash"] == f"sha256:{digest}"
    assert info["describe.outer_radius_m"] == "40" and info["describe.inner_radius_m"] == "10"
    assert info["describe.rings"] == "8" and info["describe.map_orientations"] == "every-branch"
    db = load_database(db_path)
    assert (db.map_buildings, db.map_sha256) == (9, digest)
    assert {k.removeprefix("describe.") for k in info if k.startswith("describe.")} == set(
        db.config["describe"]
    )


def test_a_map_without_buildings_warns_and_require_buildings_refuses(tiny, tmp_path, capsys):
    """The tiny map's roads without their buildings file: build-db and imprints warn with the same
    one line and build; --require-buildings refuses (exit 2, one line naming the file, no file)."""
    roads, _, _ = tiny
    bare = tmp_path / "bare_roads.geojson"
    bare.write_bytes(roads.read_bytes())
    expected = (
        f"warning: {bare}: the map has no buildings (none in it and no buildings file "
        f"{tmp_path / 'bare_buildings.geojson'}); building imprints will be empty"
    )
    db_path = tmp_path / "bare.ikdb"
    code, out, err = _run(["build-db", str(bare), "-o", str(db_path)], capsys)
    assert code == 0, err
    assert [ln for ln in err.splitlines() if ln.strip()] == [expected]
    assert _info(out)["buildings"] == "0" and _info(out)["intersections"] == "4"
    code, _, err = _run(["imprints", str(bare), "-o", str(tmp_path / "imp"), "--limit", "1"], capsys)
    assert code == 0 and [ln for ln in err.splitlines() if ln.strip()] == [expected]
    refused = tmp_path / "refused.ikdb"
    before = sorted(p.name for p in tmp_path.iterdir())
    code, out, err = _run(["build-db", str(bare), "-o", str(refused), "--require-buildings"], capsys)
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert code == 2 and len(lines) == 1 and out == ""
    assert lines[0] == expected.replace("warning:", "error:").replace(
        "; building imprints will be empty", ", and buildings are required"
    )
    assert sorted(p.name for p in tmp_path.iterdir()) == before  # no database, no tiles left
    # A map with buildings passes.
    code, _, err = _run(["build-db", str(roads), "-o", str(refused), "--require-buildings"], capsys)
    assert code == 0 and refused.is_file(), err


def test_db_info_of_files_without_the_map_fields(tiny, tmp_path, capsys):
    """A schema-2 file written before the map's buildings and hash were recorded (no ``map`` in
    its metadata) and a schema-1 file load, and show them as unknown."""
    from interkey.formats.arrays import read_arrays, write_arrays
    from test_database import _schema1

    roads, _, _ = tiny
    new = tmp_path / "new.ikdb"
    assert _run(["build-db", str(roads), "-o", str(new)], capsys)[0] == 0
    meta, arrays = read_arrays(new)
    old_meta = {k: v for k, v in meta.items() if k != "map"}
    old = write_arrays(tmp_path / "old.ikdb", old_meta, {k: np.asarray(v) for k, v in arrays.items()})
    older = _schema1(load_database(new), tmp_path / "older.npz")
    reference = _info(_run(["db", "info", str(new)], capsys)[1])
    for path in (old, older):
        code, out, err = _run(["db", "info", str(path)], capsys)
        assert code == 0, err
        info = _info(out)
        assert info["buildings"] == "unknown" and info["map_hash"] == "unknown"
        for key in ("intersections", "keypoints", "describe.outer_radius_m"):
            assert info[key] == reference[key]


def test_overpass_json_builds_the_intersections_of_the_osm_xml(tmp_path, capsys):
    """The plus map of test_osm_read as OSM XML and as Overpass JSON: the same intersections
    (OSM node ids 1, 6, 12 with the drive preset) and the same two buildings."""
    import json

    from test_osm_overpass import plus_overpass
    from test_osm_read import write_plus_map

    xml = write_plus_map(tmp_path)
    js = tmp_path / "plus.json"
    js.write_text(json.dumps(plus_overpass()))
    dbs = {}
    for path in (xml, js):
        out = tmp_path / f"{path.suffix[1:]}.ikdb"
        code, stdout, err = _run(["build-db", str(path), "-o", str(out)], capsys)
        assert code == 0 and "warning" not in err, err
        assert _info(stdout)["buildings"] == "2"
        dbs[path.suffix] = load_database(out)
    a, b = dbs[".osm"], dbs[".json"]
    assert a.site_node_id.tolist() == b.site_node_id.tolist() == [1, 6, 12]
    assert np.array_equal(a.bits, b.bits) and np.array_equal(a.node_id, b.node_id)


def test_malformed_overpass_json_is_one_line_and_exit_2(tmp_path, capsys):
    bad = tmp_path / "export.json"
    bad.write_text('{"elements": [{"type": "way", "id": 1, "nodes": [1, "x"]}]}')
    code, _, err = _run(["build-db", str(bad), "-o", str(tmp_path / "x.ikdb")], capsys)
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert code == 2 and lines == [
        f"error: {bad}: not valid Overpass JSON: element 0: node ref 'x' is not a 64-bit integer"
    ]
    assert not (tmp_path / "x.ikdb").exists()


def test_a_map_changed_after_the_build_is_refused_where_it_is_read_again(tiny, tmp_path, capsys):
    # The database records its map's SHA-256; the map read again for the verification and the
    # registration (pipeline.map_geometry) must be that map, byte for byte.
    import shutil

    from interkey.config import Config
    from interkey.errors import DatabaseError
    from interkey.pipeline import map_geometry

    roads, buildings, _ = tiny
    mine_roads = shutil.copy(roads, tmp_path / roads.name)
    mine_buildings = shutil.copy(buildings, tmp_path / buildings.name)
    db_path = tmp_path / "tiny.ikdb"
    code, _, err = _run(["build-db", str(mine_roads), "-o", str(db_path)], capsys)
    assert code == 0, err
    db = load_database(db_path)
    db.check_map(mine_roads)  # the same files: accepted
    assert map_geometry(None, db, Config()) is not None
    with open(mine_buildings, "a") as fh:
        fh.write("\n")  # the buildings file regenerated: one byte more
    with pytest.raises(DatabaseError, match="not the map this database was built from"):
        db.check_map(mine_roads)
    with pytest.raises(DatabaseError, match=f"{mine_roads.name}: not the map"):
        map_geometry(None, db, Config())
    with pytest.raises(DatabaseError):
        db.check_map(roads, buildings=mine_buildings)  # an explicit map that differs, too
