"""The map intersection database: build, save, load, refuse bad files; the KITTI 00 map."""

from __future__ import annotations

import io
import json
import re
import zipfile

import numpy as np
import pytest

from interkey.config import BaselinesConfig, Config
from interkey.database import (
    SCHEMA_VERSION,
    Database,
    build_database,
    build_database_from_sites,
    load_database,
)
from interkey.errors import DatabaseError
from interkey.geo import SE2, Projection
from interkey.match import Matcher
from synthetic import SMALL_IMAGE, small_describe_config, synthetic_site

CFG = Config(
    image=SMALL_IMAGE,
    describe=small_describe_config(),
    baselines=BaselinesConfig(scan_context_radius_m=20.0, brisk_radius_m=20.0),
)
PROJ = Projection(49.0, 8.4)
SHAPES = {
    11: (0, 90, 180),
    12: (0, 90, 180, 270),  # symmetric: 4 keypoints
    13: (0, 140, 240),
    14: (30,),  # a dead end: no keypoint
    15: (20, 100, 200),
}


def _sites():
    for k, (node, angles) in enumerate(SHAPES.items()):
        site = synthetic_site(np.radians(angles), image=SMALL_IMAGE, node_id=node)
        # Map sites are placed in G by a translation to the node.
        yield site.__class__(**{**site.__dict__, "T_ref_S": SE2(100.0 * k, -50.0 * k, 0.0)})


@pytest.fixture(scope="module")
def db() -> Database:
    return build_database_from_sites(_sites(), CFG, projection=PROJ, source="synthetic")


def test_build(db: Database):
    assert db.method == "interkey" and db.nbytes == 36
    assert db.site_node_id.tolist() == list(SHAPES)
    assert db.site_keypoints.tolist() == [1, 4, 1, 0, 1]
    assert db.site_reason.tolist() == ["", "", "", "fewer than two branches", ""]
    assert len(db) == 7 and db.bits.shape == (7, 36) and db.bits.dtype == np.uint8
    assert db.node_id.tolist() == [11, 12, 12, 12, 12, 13, 15]
    assert db.symmetric.tolist() == [False, True, True, True, True, False, False]
    # Keypoint positions are the refined points moved to G: next to their node.
    node_xy = {11: (0, 0), 12: (100, -50), 13: (200, -100), 15: (400, -200)}
    for nid, xy in zip(db.node_id, db.xy, strict=True):
        assert np.linalg.norm(xy - node_xy[int(nid)]) < 0.5
    lat, lon = PROJ.inverse(db.xy)
    assert np.allclose(db.latlon, np.column_stack((lat, lon)))
    info = db.info()
    assert info["method"] == "interkey" and info["intersections"] == "5" and info["keypoints"] == "7"
    assert info["descriptor_bytes"] == "36" and info["symmetric_share"] == "0.250"
    assert info["no_keypoint"] == "1 (fewer than two branches: 1)"
    assert info["schema"] == str(SCHEMA_VERSION) and "+proj=tmerc" in info["projection"]


def test_round_trip_gives_the_same_ranking(db: Database, tmp_path):
    path = db.save(tmp_path / "db.npz")
    assert [p.name for p in tmp_path.iterdir()] == ["db.npz"]  # no temporary left behind
    back = load_database(path)
    for name in ("node_id", "xy", "latlon", "yaw", "bits", "symmetric", "site_node_id", "site_reason"):
        assert np.array_equal(getattr(back, name), getattr(db, name)), name
    assert back.projection == db.projection and back.config == db.config and back.source == "synthetic"
    assert back.resolved_config() == CFG
    queries = np.random.default_rng(0).integers(0, 256, (5, 36), dtype=np.uint8)
    queries = np.vstack((db.bits, queries))
    a = [[(c.index, c.distance) for c in r] for r in Matcher(db).query_batch(queries, top_n=7)]
    b = [[(c.index, c.distance) for c in r] for r in Matcher(back).query_batch(queries, top_n=7)]
    assert a == b
    # A database row finds itself (or its first identical twin: ties go to the lower index).
    for i in range(len(db)):
        first = int(np.flatnonzero((db.bits == db.bits[i]).all(axis=1))[0])
        assert a[i][0] == (first, 0)


def test_every_method_round_trips(tmp_path):
    for method, nbytes in (("scan-context", 60), ("brisk", 64)):
        db = build_database_from_sites(_sites(), CFG, projection=PROJ, source="synthetic", method=method)
        assert db.nbytes == nbytes and len(db) == 4 and not db.symmetric.any()
        back = load_database(db.save(tmp_path / f"{method}.npz"))
        assert back.method == method and np.array_equal(back.bits, db.bits)


def _rewrite(path, tmp_path, edit):
    """Copy of the database archive with its members passed through ``edit(dict) -> dict``."""
    with np.load(path, allow_pickle=False) as npz:
        members = {k: npz[k] for k in npz.files}
    members = edit(members)
    out = tmp_path / "edited.npz"
    buf = io.BytesIO()
    np.savez(buf, **members)
    out.write_bytes(buf.getvalue())
    return out


def _meta_edit(**changes):
    def edit(members):
        meta = json.loads(members["meta"].tobytes().decode())
        meta.update(changes)
        members["meta"] = np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)
        return members

    return edit


def test_bad_files_are_refused_naming_the_file(db: Database, tmp_path):
    good = db.save(tmp_path / "good.npz")
    data = good.read_bytes()
    cases = {}
    cases["truncated"] = tmp_path / "truncated.npz"
    cases["truncated"].write_bytes(data[: len(data) // 2])
    # Flip a byte inside the descriptor member: the zip CRC catches it.
    corrupt = bytearray(data)
    start = data.index(db.bits.tobytes()[:16])
    corrupt[start + 3] ^= 0xFF
    cases["corrupt"] = tmp_path / "corrupt.npz"
    cases["corrupt"].write_bytes(bytes(corrupt))
    cases["text"] = tmp_path / "notes.txt"
    cases["text"].write_text("not a database\n")
    cases["empty"] = tmp_path / "empty.npz"
    cases["empty"].write_bytes(b"")
    cases["foreign npz"] = tmp_path / "foreign.npz"
    np.savez(cases["foreign npz"], a=np.arange(3))
    cases["missing"] = tmp_path / "absent.npz"
    for path in cases.values():
        with pytest.raises(DatabaseError, match=re.escape(path.name)):
            load_database(path)
    with pytest.raises(DatabaseError, match="schema version 99"):
        load_database(_rewrite(good, tmp_path, _meta_edit(schema_version=99)))
    with pytest.raises(DatabaseError, match="not an interkey database"):
        load_database(_rewrite(good, tmp_path, _meta_edit(format="something else")))

    def drop_bits(members):
        members.pop("bits")
        return members

    with pytest.raises(DatabaseError, match="missing array 'bits'"):
        load_database(_rewrite(good, tmp_path, drop_bits))

    def short_yaw(members):
        members["yaw"] = members["yaw"][:-1]
        return members

    with pytest.raises(DatabaseError, match="'yaw' has"):
        load_database(_rewrite(good, tmp_path, short_yaw))
    # A zip that is an npz of objects would need pickle: refused, never unpickled.
    obj = tmp_path / "pickled.npz"
    with zipfile.ZipFile(obj, "w") as zf:
        zf.writestr("meta.npy", b"\x93NUMPY garbage")
    with pytest.raises(DatabaseError, match=r"pickled\.npz"):
        load_database(obj)


def test_save_replaces_atomically(db: Database, tmp_path):
    path = tmp_path / "db.npz"
    path.write_bytes(b"old")
    db.save(path)
    assert load_database(path).method == "interkey"


def test_kitti00_map(shared_data):
    """Every intersection of the KITTI 00 map (paper preset: 39, as in Table I) gets a keypoint
    or a stated reason."""
    from interkey.osm.read import read_map

    data = read_map(shared_data / "osm" / "osm_context_geojson" / "kitti00_roads.geojson")
    db = build_database(data, Config())
    assert len(db.site_node_id) == 39
    described = db.site_keypoints > 0
    assert np.all(described | (db.site_reason != ""))
    assert np.all((db.site_reason == "") == described)
    assert described.sum() == 39 and len(db) == 63  # 8 symmetric four-way junctions x 4 keypoints
    assert db.info()["symmetric_share"] == "0.205"
    # Refined points stay within R^i of their OSM node.
    node_of = dict(zip(db.site_node_id.tolist(), db.site_xy, strict=True))
    off = np.array([np.linalg.norm(xy - node_of[int(n)]) for n, xy in zip(db.node_id, db.xy, strict=True)])
    assert off.max() <= Config().describe.inner_radius_m + 1e-6
