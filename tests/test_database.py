"""The map intersection database: build, save, load, refuse bad files; the KITTI 00 map."""

from __future__ import annotations

import dataclasses
import io
import json
import re
import zipfile

import numpy as np
import pytest

from interkey.config import BaselinesConfig, Config, DescribeConfig
from interkey.database.ikdb import (
    SCHEMA_VERSION,
    Database,
    build_database,
    build_database_from_sites,
    load_database,
)
from interkey.errors import DatabaseError
from interkey.geo import SE2, Projection
from interkey.matching.match import Matcher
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
    # One keypoint per branch orientation (describe.map_orientations: every-branch).
    assert db.site_keypoints.tolist() == [3, 4, 3, 0, 3]
    assert db.site_reason.tolist() == ["", "", "", "fewer than two branches", ""]
    assert len(db) == 13 and db.bits.shape == (13, 36) and db.bits.dtype == np.uint8
    assert db.node_id.tolist() == [11] * 3 + [12] * 4 + [13] * 3 + [15] * 3
    assert db.symmetric.tolist() == [False] * 3 + [True] * 4 + [False] * 6
    # Keypoint positions are the refined points moved to G: next to their node.
    node_xy = {11: (0, 0), 12: (100, -50), 13: (200, -100), 15: (400, -200)}
    for nid, xy in zip(db.node_id, db.xy, strict=True):
        assert np.linalg.norm(xy - node_xy[int(nid)]) < 0.5
    lat, lon = PROJ.inverse(db.xy)
    assert np.allclose(db.latlon, np.column_stack((lat, lon)))
    info = db.info()
    assert info["method"] == "interkey" and info["intersections"] == "5" and info["keypoints"] == "13"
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
    gradient = CFG.replace(baselines=dataclasses.replace(CFG.baselines, brisk_orientation="gradient"))
    interkey = build_database_from_sites(_sites(), CFG, projection=PROJ, source="synthetic")
    for method, nbytes, cfg in (("scan-context", 60, CFG), ("brisk", 64, gradient), ("brisk", 64, CFG)):
        db = build_database_from_sites(_sites(), cfg, projection=PROJ, source="synthetic", method=method)
        if cfg is gradient or method == "scan-context":
            # One keypoint per site, in its own frame or orientation.
            assert db.nbytes == nbytes and len(db) == 4 and not db.symmetric.any()
        else:
            # BRISK turned to InterKey's orientations: InterKey's keypoints, one per branch of the
            # symmetric site.
            assert db.nbytes == nbytes and np.array_equal(db.node_id, interkey.node_id)
            np.testing.assert_allclose(db.yaw, interkey.yaw)
        back = load_database(db.save(tmp_path / f"{method}.npz"))
        assert back.method == method and np.array_equal(back.bits, db.bits)


def _schema1(db: Database, path):
    """``db`` as interkey 0.1 wrote it: one .npz of the two tables and a JSON ``meta`` member."""
    meta = {"format": "interkey-database", "schema_version": 1, "method": db.method,
            "descriptor_bytes": db.nbytes, "source": db.source, "projection": db.projection.to_dict(),
            "config": db.config, "interkey_version": "0.1.0"}  # fmt: skip
    names = ("node_id", "xy", "latlon", "yaw", "bits", "symmetric", "site_node_id", "site_xy",
             "site_keypoints", "site_branches", "site_reason")  # fmt: skip
    members = {n: np.asarray(getattr(db, n)) for n in names}
    members["meta"] = np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)
    buf = io.BytesIO()
    np.savez(buf, **members)
    path.write_bytes(buf.getvalue())
    return path


def _rewrite(path, tmp_path, edit):
    """Copy of a schema-1 archive with its members passed through ``edit(dict) -> dict``."""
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


def test_schema1_files_are_still_read(db: Database, tmp_path):
    old = load_database(_schema1(db, tmp_path / "old.npz"))
    assert old.schema_version == 1 and old.info()["schema"] == "1"
    for name in ("node_id", "xy", "bits", "site_reason"):
        assert np.array_equal(getattr(old, name), getattr(db, name))
    q = db.bits[3]
    assert [c.index for c in Matcher(old).query(q, top_n=3)] == [
        c.index for c in Matcher(db).query(q, top_n=3)
    ]
    again = load_database(old.save(tmp_path / "new.ikdb"))  # saving writes the current schema
    assert again.schema_version == SCHEMA_VERSION == 2


def test_schema2_is_memory_mapped_with_its_search_layout(db: Database, tmp_path):
    back = load_database(db.save(tmp_path / "db.ikdb"))
    assert not back.bits.flags.writeable and not back.bits.flags.owndata
    index = back.search_index()
    assert index is back.search and not index.blocks.flags.writeable
    assert index.n_cols == db.search_index().n_cols and np.array_equal(index.perm, db.search_index().perm)
    assert back.info()["grid_cell_m"] == "250" and back.info()["tiles"].startswith("none")


def test_bad_files_are_refused_naming_the_file(db: Database, tmp_path):
    from interkey.formats.arrays import read_arrays, write_arrays

    good = db.save(tmp_path / "good.ikdb")
    data = good.read_bytes()
    cases = {}
    cases["truncated"] = tmp_path / "truncated.ikdb"
    cases["truncated"].write_bytes(data[: len(data) // 2])
    corrupt = bytearray(data)  # a byte of the descriptors: their checksum catches it
    corrupt[data.index(db.bits.tobytes()[:16]) + 3] ^= 0xFF
    cases["corrupt"] = tmp_path / "corrupt.ikdb"
    cases["corrupt"].write_bytes(bytes(corrupt))
    cases["text"] = tmp_path / "notes.txt"
    cases["text"].write_text("not a database\n")
    cases["empty"] = tmp_path / "empty.npz"
    cases["empty"].write_bytes(b"")
    cases["foreign npz"] = tmp_path / "foreign.npz"
    np.savez(cases["foreign npz"], a=np.arange(3))
    cases["missing"] = tmp_path / "absent.npz"
    old = _schema1(db, tmp_path / "old.npz")
    cases["truncated schema 1"] = tmp_path / "old_truncated.npz"
    cases["truncated schema 1"].write_bytes(old.read_bytes()[:-100])
    for path in cases.values():
        with pytest.raises(DatabaseError, match=re.escape(path.name)):
            load_database(path)

    def rewritten(edit_meta=None, **arrays):
        """The good file rewritten with valid checksums but edited content."""
        meta, members = read_arrays(good)
        members = {k: np.array(v) for k, v in members.items()} | arrays
        members = {k: v for k, v in members.items() if v is not None}
        out = tmp_path / f"edited{len(list(tmp_path.glob('edited*')))}.ikdb"
        return write_arrays(out, {**meta, **(edit_meta or {})}, members)

    refusals = {
        "schema version 99": rewritten({"schema_version": 99}),
        "not an interkey database": rewritten({"format": "something else"}),
        "missing array 'bits'": rewritten(bits=None),
        "'yaw' has": rewritten(yaw=db.yaw[:-1]),
        "not a permutation": rewritten(search_perm=np.zeros(len(db), np.int64)),
        "wrong grid cells": rewritten(grid_cell_key=db.search_index().cell_key + 1),
        "positions differ": rewritten(search_xy=db.search_index().pxy + 1.0),
    }
    for message, path in refusals.items():
        with pytest.raises(DatabaseError, match=re.escape(message)):
            load_database(path)
    with pytest.raises(DatabaseError, match="schema version 99"):
        load_database(_rewrite(old, tmp_path, _meta_edit(schema_version=99)))
    with pytest.raises(DatabaseError, match="missing array 'bits'"):
        load_database(_rewrite(old, tmp_path, lambda m: {k: v for k, v in m.items() if k != "bits"}))
    # A zip that is an npz of objects would need pickle: refused, never unpickled.
    obj = tmp_path / "pickled.npz"
    with zipfile.ZipFile(obj, "w") as zf:
        zf.writestr("meta.npy", b"\x93NUMPY garbage")
    with pytest.raises(DatabaseError, match=r"pickled\.npz"):
        load_database(obj)


def test_every_mutated_byte_is_refused(db: Database, tmp_path):
    """Random single-byte mutations and truncations of a schema-2 file: DatabaseError, never
    another exception (the reliability fuzzing goes further)."""
    import random

    data = db.save(tmp_path / "good.ikdb").read_bytes()
    rng = random.Random(1)
    target = tmp_path / "mutated.ikdb"
    for trial in range(300):
        b = bytearray(data)
        if trial % 2:
            b = b[: rng.randrange(len(b))]
        else:
            i = rng.randrange(len(b))
            b[i] = (b[i] + rng.randrange(1, 256)) % 256
        target.write_bytes(bytes(b))
        with pytest.raises(DatabaseError, match=r"mutated\.ikdb"):
            load_database(target)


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
    # One keypoint per branch: 8 four-way junctions x 4 + 31 T and Y junctions x 3.
    assert described.sum() == 39 and len(db) == 128
    paper = build_database(data, Config(describe=DescribeConfig(map_orientations="characteristic")))
    # The paper's rule: 9 symmetric four-way junctions x 4 keypoints, 30 x 1. With the paper's
    # branch lines on the map (map_line_reach_m: null) one four-way junction's refined point lies
    # 0.23 m off its node, not 0.17 m: its summary vector then exceeds tau^s (63 keypoints).
    assert len(paper) == 66
    assert db.info()["symmetric_share"] == "0.231"
    # Refined points stay within R^i of their OSM node.
    node_of = dict(zip(db.site_node_id.tolist(), db.site_xy, strict=True))
    off = np.array([np.linalg.norm(xy - node_of[int(n)]) for n, xy in zip(db.node_id, db.xy, strict=True)])
    assert off.max() <= Config().describe.inner_radius_m + 1e-6
