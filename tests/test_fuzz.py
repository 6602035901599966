"""Fuzzing every reader of user input: mutated valid files and generated junk, each read with the
invariant "a result or the project's error (one line, naming the file), never another exception".

One property per reader (the table of ``docs/reliability.md`` names them). ``make test`` runs a
bounded, deterministic budget; ``make fuzz`` runs many more examples with random seeds and prints
hypothesis' statistics (how many examples each reader got). The seeds are small valid files
written once per session by the project's own writers.
"""

from __future__ import annotations

import bz2
import gzip
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import osmium
import pytest
from hypothesis import given
from hypothesis import strategies as st

from catalogue import write_sequence
from fuzzing import budget, files_of, json_replaced, mutated, result_or_error
from interkey import config as cfgmod
from interkey.database.ikdb import build_database, load_database
from interkey.datasets import kitti360
from interkey.datasets.kitti import KittiSequence
from interkey.datasets.odometry import read_pose_file
from interkey.datasets.pointfiles import read_pcd, read_ply, scan_from_fields
from interkey.datasets.rosbag import RosbagSequence
from interkey.errors import InputFileError
from interkey.formats import kitti as kf
from interkey.formats.kitti_odometry import kitti_georeference
from interkey.formats.npz import read_npz
from interkey.formats.tum import read_tum
from interkey.geo import Projection
from interkey.lidar.accumulate import keyframe_points
from interkey.osm.read import read_map
from interkey.pipeline import RunResult
from interkey.query import QueryRecord
from interkey.run_folder import RUN_FILES, read_run, write_run
from interkey.sim.routes import csv_route
from interkey.types import Scan
from sensorfiles import drive_poses, scans, tum_lines, write_bag
from synthetic import write_tiny_map
from test_database import _schema1
from test_osm_read import PLUS_NODES, PLUS_RELATIONS, PLUS_WAYS, osm_xml
from test_readers import write_pcd, write_ply

CFG = cfgmod.Config()
N_FRAMES = 4


@dataclass(frozen=True, repr=False)
class Seeds:
    """Valid files of every format read, as bytes, and the folders they came from."""

    def __repr__(self) -> str:  # hypothesis prints the arguments of a failing example
        return f"Seeds({self.root})"

    def _repr_pretty_(self, p: object, cycle: bool) -> None:
        p.text(repr(self))  # type: ignore[attr-defined]

    root: Path
    osm: bytes
    pbf: bytes
    roads: bytes
    buildings: bytes
    database: bytes
    database1: bytes
    config: bytes
    georef: bytes
    times: bytes
    poses: bytes
    calib: bytes
    tum: bytes
    scan_bin: bytes
    labels: bytes
    pcd: bytes
    ply_ascii: bytes
    ply_binary: bytes
    mcap: bytes
    sequence: Path
    run: Path
    route_csv: bytes
    opal: bytes


@pytest.fixture(scope="session")
def seeds(tmp_path_factory: pytest.TempPathFactory) -> Seeds:
    root = tmp_path_factory.mktemp("fuzz_seeds")
    osm = root / "plus.osm"
    osm.write_text(osm_xml(PLUS_NODES, PLUS_WAYS, PLUS_RELATIONS), encoding="utf-8")
    pbf = root / "plus.osm.pbf"
    with osmium.SimpleWriter(str(pbf)) as writer:
        for obj in osmium.FileProcessor(str(osm)):
            writer.add(obj)
    roads, buildings, _ = write_tiny_map(root)
    db_path = root / "tiny.npz"
    build_database(read_map(roads), CFG).save(db_path)
    db1_path = _schema1(load_database(db_path), root / "tiny1.npz")
    sc = scans(1, points=40)[0]
    pcd, ply_a, ply_b = root / "s.pcd", root / "a.ply", root / "b.ply"
    write_pcd(pcd, sc, "binary")
    write_ply(ply_a, sc, text=True)
    write_ply(ply_b, sc, text=False)
    stamps = 100.0 + np.arange(3) * 0.1
    mcap = write_bag(root / "bag", stamps, scans(3, points=20), drive_poses(3), storage="mcap")
    (mcap_file,) = mcap.glob("*.mcap")
    sequence = write_sequence(root / "seq", frames=N_FRAMES, points=60)
    run = _run(root / "run", db_path, sequence)
    opal = root / "opal.npz"
    np.savez(opal, world_lla=np.array([49.0, 8.4, 110.0]), T_w_velo=np.tile(np.eye(4), (2, 1, 1)))
    return Seeds(
        root=root,
        osm=osm.read_bytes(),
        pbf=pbf.read_bytes(),
        roads=roads.read_bytes(),
        buildings=buildings.read_bytes(),
        database=db_path.read_bytes(),
        database1=db1_path.read_bytes(),
        config=b"match:\n  threshold: 40\n  ratio: 0.8\nlidar:\n  road_labels: [40, 44]\n",
        georef=(sequence / kf.GEOREF).read_bytes(),
        times=(sequence / kf.TIMES).read_bytes(),
        poses=(sequence / kf.POSES).read_bytes(),
        calib=(sequence / kf.CALIB).read_bytes(),
        tum=tum_lines(np.arange(N_FRAMES) * 0.1, drive_poses(N_FRAMES)).encode(),
        scan_bin=(sequence / kf.VELODYNE_DIR / kf.scan_file(0)).read_bytes(),
        labels=(sequence / kf.LABELS_DIR / kf.label_file(0)).read_bytes(),
        pcd=pcd.read_bytes(),
        ply_ascii=ply_a.read_bytes(),
        ply_binary=ply_b.read_bytes(),
        mcap=mcap_file.read_bytes(),
        sequence=sequence,
        run=run,
        route_csv=b"time,lat,lon,yaw\n0,49.0,8.4,0\n1,49.0001,8.4001,45\n2,49.0002,8.4002,90\n",
        opal=opal.read_bytes(),
    )


def _run(out: Path, db_path: Path, sequence: Path) -> Path:
    """A run folder of a sequence (two queries, one accepted) written by write_run."""
    db = load_database(db_path)
    seq = KittiSequence(sequence)
    poses = np.full((N_FRAMES, 3), np.nan)
    poses[2:] = [[1.0, 2.0, 0.1], [2.0, 3.0, 0.2]]
    records = (
        QueryRecord(index=0, centre=1, available=2, reason="no intersection detected"),
        QueryRecord(index=1, centre=2, available=3, detected=np.array([1.0, 2.0]), accepted=True),
    )
    result = RunResult(queries=records, poses=poses, source=np.array([-1, -1, 1, 1]), method="interkey")
    return write_run(out, result, CFG, db, seq, db_path=db_path)


def _write(folder: Path, name: str, data: bytes) -> Path:
    path = folder / name
    path.write_bytes(data)
    return path


# ---------------------------------------------------------------------------------------------
# Maps
# ---------------------------------------------------------------------------------------------


@budget(60)
@given(data=st.data())
def test_fuzz_osm_xml(seeds: Seeds, data: st.DataObject) -> None:
    path = _write(seeds.root, "m.osm", data.draw(files_of(seeds.osm)))
    result_or_error(lambda: read_map(path), names=path)


@budget(25)
@given(data=st.data())
def test_fuzz_osm_compressed(seeds: Seeds, data: st.DataObject) -> None:
    """bzip2 and gzip: mutations of the compressed bytes and of the XML inside."""
    kind = data.draw(st.sampled_from(["bz2", "gz"]))
    pack = bz2.compress if kind == "bz2" else gzip.compress
    outer = data.draw(st.booleans())
    raw = data.draw(mutated(pack(seeds.osm))) if outer else pack(data.draw(mutated(seeds.osm)))
    path = _write(seeds.root, f"m.osm.{kind}", raw)
    result_or_error(lambda: read_map(path), names=path)


@budget(50)
@given(data=st.data())
def test_fuzz_osm_pbf(seeds: Seeds, data: st.DataObject) -> None:
    path = _write(seeds.root, "m.osm.pbf", data.draw(files_of(seeds.pbf)))
    result_or_error(lambda: read_map(path), names=path)


@budget(50)
@given(data=st.data())
def test_fuzz_geojson(seeds: Seeds, data: st.DataObject) -> None:
    """Byte mutations and structured ones (any JSON value anywhere), of roads and buildings."""
    which = data.draw(st.sampled_from(["roads", "buildings"]))
    seed = seeds.roads if which == "roads" else seeds.buildings
    if data.draw(st.booleans()):
        raw = data.draw(files_of(seed))
    else:
        raw = json.dumps(data.draw(json_replaced(json.loads(seed)))).encode()
    folder = seeds.root / "gj"
    folder.mkdir(exist_ok=True)
    roads = _write(folder, "t_roads.geojson", raw if which == "roads" else seeds.roads)
    _write(folder, "t_buildings.geojson", raw if which == "buildings" else seeds.buildings)
    result_or_error(lambda: read_map(roads))


# ---------------------------------------------------------------------------------------------
# The database and the configuration
# ---------------------------------------------------------------------------------------------


@budget(60)
@given(data=st.data())
def test_fuzz_database(seeds: Seeds, data: st.DataObject) -> None:
    """Schema 2 (the memory-mapped array file) and schema 1 (.npz), byte-mutated."""
    seed = seeds.database if data.draw(st.booleans()) else seeds.database1
    path = _write(seeds.root, "m.npz", data.draw(files_of(seed, junk_size=2000)))

    def read() -> None:
        db = load_database(path)
        db.info()
        db.resolved_config()

    result_or_error(read, names=path)


@budget(25)
@given(data=st.data())
def test_fuzz_database_members(seeds: Seeds, data: st.DataObject) -> None:
    """Every member of a valid archive rewritten with a mutated ``.npy`` (headers included),
    the zip's CRCs made right, so that the checks behind the CRC are reached."""
    import io
    import zipfile

    src = zipfile.ZipFile(io.BytesIO(seeds.database1))
    names = src.namelist()
    victim = data.draw(st.sampled_from(names))
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as out:
        for n in names:
            member = src.read(n)
            out.writestr(n, data.draw(mutated(member[:400])) + member[400:] if n == victim else member)
    path = _write(seeds.root, "members.npz", buf.getvalue())
    result_or_error(lambda: load_database(path), names=path)


@budget(40)
@given(data=st.data())
def test_fuzz_database_header(seeds: Seeds, data: st.DataObject) -> None:
    """Schema 2 with one value of its JSON header (metadata or array table) replaced by any JSON
    value and the header's CRC made right, so that the checks behind the checksum are reached."""
    import struct
    import zlib

    from interkey.formats.arrays import MAGIC

    raw = seeds.database
    _, hlen, _ = struct.unpack("<8sQI", raw[:20])
    doc = json.loads(raw[20 : 20 + hlen])
    header = json.dumps(data.draw(json_replaced(doc)), separators=(",", ":")).encode()
    # The arrays stay where they were: pad or cut the header back to its length when possible.
    header = header.ljust(hlen) if len(header) <= hlen else header
    out = struct.pack("<8sQI", MAGIC, len(header), zlib.crc32(header)) + header + raw[20 + hlen :]
    path = _write(seeds.root, "header.npz", out)
    result_or_error(lambda: load_database(path), names=path)


@budget(60)
@given(data=st.data())
def test_fuzz_config(seeds: Seeds, data: st.DataObject) -> None:
    raw = data.draw(
        st.one_of(
            files_of(seeds.config),
            st.text(max_size=300).map(str.encode),
            st.lists(
                st.sampled_from(
                    [
                        "a:",
                        " &x",
                        " *x",
                        " [",
                        "]",
                        "{",
                        "}",
                        "- ",
                        "\n",
                        "  ",
                        "match:",
                        " threshold:",
                        " 1e309",
                        " !!binary",
                        " ?",
                        ":",
                        "'",
                        '"',
                        "\t",
                    ]
                ),
                max_size=40,
            ).map(lambda t: "".join(t).encode()),
        )
    )
    path = _write(seeds.root, "c.yaml", raw)
    result_or_error(lambda: cfgmod.load(path), names=path)


# ---------------------------------------------------------------------------------------------
# The KITTI layout, TUM, the georeference and the run folder
# ---------------------------------------------------------------------------------------------


@budget(40)
@given(data=st.data())
def test_fuzz_kitti_text_files(seeds: Seeds, data: st.DataObject) -> None:
    """times.txt, poses.txt, calib.txt, odometry (KITTI or TUM) and TUM files, each read alone."""
    name, seed, read = data.draw(
        st.sampled_from(
            [
                ("times.txt", seeds.times, kf.read_times),
                ("poses.txt", seeds.poses, kf.read_kitti_poses),
                ("calib.txt", seeds.calib, kf.read_calib_tr),
                ("odometry.txt", seeds.poses, read_pose_file),
                ("odometry_tum.txt", seeds.tum, read_pose_file),
                ("traj.tum", seeds.tum, read_tum),
            ]
        )
    )
    path = _write(seeds.root, name, data.draw(files_of(seed)))
    result_or_error(lambda: read(path), names=path)


@budget(40)
@given(data=st.data())
def test_fuzz_georef(seeds: Seeds, data: st.DataObject) -> None:
    if data.draw(st.booleans()):
        raw = data.draw(files_of(seeds.georef))
    else:
        raw = json.dumps(data.draw(json_replaced(json.loads(seeds.georef)))).encode()
    path = _write(seeds.root, "georef.json", raw)

    def read() -> None:
        geo = kf.read_georef(path)
        geo.poses_in(Projection(49.0, 8.4), drive_poses(2))

    result_or_error(read, names=path)


@budget(40)
@given(data=st.data())
def test_fuzz_scan_files(seeds: Seeds, data: st.DataObject) -> None:
    """A scan's .bin and .label: read, then masked and thinned as the pipeline does."""
    scan_bin = _write(seeds.root, "s.bin", data.draw(files_of(seeds.scan_bin)))
    label = _write(seeds.root, "s.label", data.draw(files_of(seeds.labels)))

    def read() -> None:
        points, labels = kf.read_points(scan_bin), kf.read_labels(label)
        n = min(len(points), len(labels))
        keyframe_points(Scan(points=points[:n], labels=labels[:n]), CFG)

    result_or_error(read)


@budget(40)
@given(data=st.data())
def test_fuzz_kitti_sequence(seeds: Seeds, data: st.DataObject) -> None:
    """One file of a valid sequence folder mutated; the folder opened and every scan read."""
    import shutil

    folder = seeds.root / "seq_m"
    shutil.rmtree(folder, ignore_errors=True)
    shutil.copytree(seeds.sequence, folder)
    files = sorted(p.relative_to(folder) for p in folder.rglob("*") if p.is_file())
    victim = folder / data.draw(st.sampled_from(files))
    victim.write_bytes(data.draw(files_of(victim.read_bytes())))

    def read() -> None:
        seq = KittiSequence(folder)
        for k in range(len(seq)):
            if seq.has_scan(k):
                keyframe_points(seq.scan(k), CFG)

    result_or_error(read)


@budget(30)
@given(data=st.data())
def test_fuzz_run_folder(seeds: Seeds, data: st.DataObject) -> None:
    """One file of a valid run folder mutated (bytes, or a JSON value of run.json replaced)."""
    import shutil

    folder = seeds.root / "run_m"
    shutil.rmtree(folder, ignore_errors=True)
    shutil.copytree(seeds.run, folder)
    victim = folder / data.draw(st.sampled_from(RUN_FILES))
    if victim.name == "run.json" and data.draw(st.booleans()):
        victim.write_text(json.dumps(data.draw(json_replaced(json.loads(victim.read_text())))))
    else:
        victim.write_bytes(data.draw(files_of(victim.read_bytes())))
    db = json.loads((seeds.run / "run.json").read_text())["database"]
    result_or_error(lambda: read_run(folder, db=db if data.draw(st.booleans()) else None))


@budget(30)
@given(data=st.data())
def test_fuzz_route_csv(seeds: Seeds, data: st.DataObject) -> None:
    path = _write(seeds.root, "route.csv", data.draw(files_of(seeds.route_csv)))
    result_or_error(lambda: csv_route(path, Projection(49.0, 8.4)), names=path)


@budget(25)
@given(data=st.data())
def test_fuzz_opal_georeference(seeds: Seeds, data: st.DataObject) -> None:
    folder = seeds.root / "opal"
    folder.mkdir(exist_ok=True)
    path = _write(folder, "opal_gps_00.npz", data.draw(files_of(seeds.opal)))
    result_or_error(lambda: kitti_georeference(folder, "00"), names=path)


# ---------------------------------------------------------------------------------------------
# The sensor readers of the ecosystem: PCD, PLY, ROS bags / MCAP, KITTI-360's text files
# ---------------------------------------------------------------------------------------------


@budget(40)
@given(data=st.data())
def test_fuzz_pcd(seeds: Seeds, data: st.DataObject) -> None:
    path = _write(seeds.root, "m.pcd", data.draw(files_of(seeds.pcd)))
    result_or_error(lambda: scan_from_fields(read_pcd(path), label_field="label", source=path), names=path)


@budget(40)
@given(data=st.data())
def test_fuzz_ply(seeds: Seeds, data: st.DataObject) -> None:
    seed = seeds.ply_ascii if data.draw(st.booleans()) else seeds.ply_binary
    path = _write(seeds.root, "m.ply", data.draw(files_of(seed)))
    result_or_error(lambda: scan_from_fields(read_ply(path), label_field="label", source=path), names=path)


@budget(30)
@given(data=st.data())
def test_fuzz_mcap(seeds: Seeds, data: st.DataObject) -> None:
    path = _write(seeds.root, "m.mcap", data.draw(files_of(seeds.mcap, junk_size=2000)))

    def read() -> None:
        seq = RosbagSequence(path)
        for k in range(len(seq)):
            seq.scan(k)

    # rosbags reads the lengths an MCAP file claims inside its records; a read beyond memory is
    # refused at once (nothing is filled) and reported in one line.
    result_or_error(read, names=path, refused_reads=True)


KITTI360_TEXT = {
    "timestamps.txt": (
        b"2013-05-28 08:46:02.901492010\n2013-05-28 08:46:03.005033010\n",
        kitti360.read_datetimes,
    ),
    "calib_cam_to_velo.txt": (
        " ".join(["1", "0", "0", "0.1", "0", "1", "0", "0.2", "0", "0", "1", "0.3"]).encode(),
        lambda p: kitti360.read_matrix_line(p, key=None),
    ),
    "calib_cam_to_pose.txt": (
        b"image_00: 1 0 0 0.1 0 1 0 0.2 0 0 1 0.3\n",
        lambda p: kitti360.read_matrix_line(p, key="image_00"),
    ),
    "poses.txt": (
        b"3 1 0 0 1.5 0 1 0 2.5 0 0 1 0.1\n7 1 0 0 2.5 0 1 0 3.5 0 0 1 0.1\n",
        kitti360.read_kitti360_poses,
    ),
    "oxts.txt": (b"48.98 8.39 116.4 0.01 0.02 1.5 " + b"0 " * 24, kitti360.read_oxts_latlon),
}


@budget(40)
@given(data=st.data())
def test_fuzz_kitti360_files(seeds: Seeds, data: st.DataObject) -> None:
    name = data.draw(st.sampled_from(sorted(KITTI360_TEXT)))
    seed, read = KITTI360_TEXT[name]
    path = _write(seeds.root, name, data.draw(files_of(seed)))
    result_or_error(lambda: read(path), names=path)


def test_npz_reader_refuses_a_header_that_claims_more_than_the_member_holds(tmp_path: Path) -> None:
    """The check behind the fuzzer's database cases: a header claiming 10^12 float64 is refused
    before anything is allocated (np.load would try to allocate 8 TB), and so is a member that is
    not an array (np.load would return its bytes)."""
    import io
    import zipfile

    header = io.BytesIO()
    np.lib.format.write_array_header_1_0(header, {"descr": "<f8", "fortran_order": False, "shape": (10**12,)})
    path = tmp_path / "big.npz"
    with zipfile.ZipFile(path, "w") as zf:
        zf.writestr("a.npy", header.getvalue() + np.zeros(4).tobytes())
    with pytest.raises(InputFileError, match=r"big.npz: member 'a.npy': its header says \(1000000000000,\)"):
        read_npz(path)
    with zipfile.ZipFile(path, "w") as zf:
        zf.writestr("meta.npy", b"not an array at all")
    with pytest.raises(InputFileError, match=r"big\.npz: not a readable NumPy archive"):
        read_npz(path)


@budget(30)
@given(data=st.data())
def test_fuzz_raster_metadata(seeds: Seeds, data: st.DataObject) -> None:
    """The OrienterNet rasters' metadata.json (the realism engineer's reader): bytes and structure."""
    from interkey.osm.rasters import RASTER_DIR, read_raster_info

    doc = {
        "groups": {"areas": ["parking", "grass"], "nodes": ["tree"], "ways": ["tree_row"]},
        "sequences": {
            "00": {
                "file": "osm_raster_00.png",
                "ref_latlonalt": [49.0, 8.4, 110.0],
                "bbox_enu_m": [-100.0, -100.0, 100.0, 100.0],
                "ppm": 2.0,
            }
        },
    }
    seed = json.dumps(doc).encode()
    if data.draw(st.booleans()):
        raw = data.draw(files_of(seed))
    else:
        raw = json.dumps(data.draw(json_replaced(doc))).encode()
    folder = seeds.root / "rasters" / RASTER_DIR
    folder.mkdir(parents=True, exist_ok=True)
    path = _write(folder, "metadata.json", raw)
    result_or_error(lambda: read_raster_info(seeds.root / "rasters", "00"), names=path)


# -- issue 37: what the readers ask for, and where a map may lie ------------------------------------


@budget(40)
@given(
    long=st.integers(0, 300_000),
    repeats=st.integers(0, 12_000),
    nested=st.booleans(),
    keys=st.lists(st.sampled_from(["match", "image", "sim", "a", "b"]), min_size=1, max_size=4),
)
def test_fuzz_config_expansion_and_keys(
    seeds: Seeds, long: int, repeats: int, nested: bool, keys: list[str]
) -> None:
    """YAML with an anchored string of any length repeated by any number of aliases (in a list,
    or in lists of lists) and top-level keys that may repeat: a config, or one line; what is read
    never holds more than the bounds' text and values, and a repeated key is always refused."""
    from interkey.config import YAML_MAX_EXPANDED_CHARS, YAML_MAX_NODES, safe_yaml

    aliases = ",".join(["*a"] * repeats)
    body = f"[[{aliases}]]" if nested else f"[{aliases}]"
    lines = [f"anchor: &a {'x' * long or 'x'}", f"list: {body}", *(f"{k}: 1" for k in keys)]
    text = "\n".join(lines) + "\n"
    data = result_or_error(lambda: safe_yaml(text, source="f.yaml"), names="f.yaml")
    if data is None:
        return
    assert len(set(keys)) == len(keys), "a repeated key was read"
    flat = data["list"][0] if nested else data["list"]
    assert sum(len(v) for v in flat) + len(data["anchor"]) <= YAML_MAX_EXPANDED_CHARS
    assert len(flat) <= YAML_MAX_NODES


@budget(40)
@given(
    lat=st.floats(-89.0, 89.0),
    lon=st.floats(-180.0, 180.0),
    dlat=st.floats(0.0, 30.0),
    dlon=st.floats(0.0, 360.0),
)
def test_fuzz_map_anywhere_on_the_globe(
    seeds: Seeds, lat: float, lon: float, dlat: float, dlon: float
) -> None:
    """Two junctions anywhere (across the antimeridian, continents apart, near a pole): a map in
    the projection's stated accuracy, or one line naming the file."""
    from interkey.geo import MAP_MAX_HALF_WIDTH_M

    lat2, lon2 = min(lat + dlat, 89.0), ((lon + dlon + 180.0) % 360.0) - 180.0
    feats = []
    for x, y in ((lon, lat), (lon2, lat2)):
        d = 0.0005
        for arm in ([[x - d, y], [x, y], [x + d, y]], [[x, y - d], [x, y], [x, y + d]]):
            arm = [[max(-180.0, min(180.0, a)), max(-90.0, min(90.0, b))] for a, b in arm]
            geom = {"type": "LineString", "coordinates": arm}
            feats.append({"type": "Feature", "properties": {"highway": "residential"}, "geometry": geom})
    path = seeds.root / "globe_roads.geojson"
    path.write_text(json.dumps({"type": "FeatureCollection", "features": feats}))
    data = result_or_error(lambda: read_map(path), names=path)
    if data is not None:
        assert np.abs(data.roads.xy[:, 0]).max() <= MAP_MAX_HALF_WIDTH_M * 1.01
