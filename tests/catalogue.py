"""The hostile-input catalogue of issue 10 and more: every bad input a careless or hostile user
may hand the command line, what the user must get, and a driver that checks it.

Each :class:`Case` writes its inputs into a folder of its own and names the command to run. The
checks are the same for every case: the exit code (2 for bad input), exactly one line on stderr
(``error: ...``; a case may expect warnings instead), no traceback, and nothing overwritten:
every file that existed before the command (the shared inputs and the case's own) is unchanged
after it, and no temporary folder or lock file is left behind.

``tests/test_catalogue.py`` runs every case in-process (``make test``); ``make catalogue`` runs
this module, which starts the real ``interkey`` script for every case (and the signal cases:
SIGTERM during ``sim``, SIGINT at start-up, a second writer of one folder) and prints the table.
"""

from __future__ import annotations

import hashlib
import json
import os
import random
import shutil
import signal
import subprocess
import sys
import time
import zipfile
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np

TESTS = Path(__file__).resolve().parent
if str(TESTS) not in sys.path:  # run as a script by `make catalogue`
    sys.path.insert(0, str(TESTS))

from sensorfiles import drive_poses, scans  # noqa: E402
from synthetic import write_tiny_map  # noqa: E402
from test_osm_read import PLUS_NODES, PLUS_RELATIONS, PLUS_WAYS, osm_xml  # noqa: E402

N_FRAMES = 8


class World:
    """The valid inputs the cases start from, written once into ``root/shared``: a GeoJSON map, an
    OSM map, its database, a KITTI sequence with ground truth and a georeference, a run folder of
    it, and a config that makes every frame a keyframe (so that a short sequence has queries)."""

    def __init__(self, root: Path) -> None:
        self.root = root
        self.shared = root / "shared"
        self.shared.mkdir(parents=True, exist_ok=True)

    @cached_property
    def roads(self) -> Path:
        roads, _, _ = write_tiny_map(self.shared)
        return roads

    @cached_property
    def osm(self) -> Path:
        path = self.shared / "plus.osm"
        path.write_text(osm_xml(PLUS_NODES, PLUS_WAYS, PLUS_RELATIONS), encoding="utf-8")
        return path

    @cached_property
    def db(self) -> Path:
        from interkey.config import Config
        from interkey.database.ikdb import build_database
        from interkey.osm.read import read_map

        path = self.shared / "tiny.npz"
        build_database(read_map(self.roads), Config()).save(path)
        return path

    @cached_property
    def db1(self) -> Path:
        """The same database as interkey 0.1 wrote it (schema 1, an .npz archive)."""
        from interkey.database.ikdb import load_database
        from test_database import _schema1

        return _schema1(load_database(self.db), self.shared / "tiny1.npz")

    @cached_property
    def config(self) -> Path:
        path = self.shared / "short.yaml"
        path.write_text("keyframes: {window: 3, distance_m: 0.0}\n", encoding="utf-8")
        return path

    @cached_property
    def sequence(self) -> Path:
        return write_sequence(self.shared / "seq")

    @cached_property
    def run(self) -> Path:
        from clihelp import run_cli

        out = self.shared / "run"
        code = run_cli(
            [
                "localize",
                "--db",
                self.db,
                "--sequence",
                self.sequence,
                "--out",
                out,
                "--config",
                self.config,
                "-q",
            ],
        )
        assert code == 0, f"the catalogue's run folder could not be written (exit {code})"
        return out

    @cached_property
    def region(self) -> Path:
        """A 2 x 2 region of towns (about 100 intersections): a tiled build with workers of some
        seconds, for the signal rows. Outside ``shared``: written only when a signal row runs."""
        from interkey.sim.region import write_region

        return write_region(self.root / "region.osm.pbf", (2, 2), 0)

    def prepare(self) -> None:
        """Write every shared input (so that the snapshot before a case covers them)."""
        for name in ("roads", "osm", "db", "db1", "config", "sequence", "run"):
            getattr(self, name)


def write_sequence(folder: Path, *, frames: int = N_FRAMES, points: int = 200) -> Path:
    """A KITTI sequence folder of ``frames`` frames written with the project's own format
    writers: random labelled scans of ``points`` points, ground truth (a left arc near the tiny
    map's origin), odometry, calib, times and a georeference."""
    from interkey.formats import kitti as kf
    from interkey.geo import Georeference

    T = drive_poses(frames)
    folder.mkdir(parents=True)
    (folder / kf.VELODYNE_DIR).mkdir()
    (folder / kf.LABELS_DIR).mkdir()
    for k, s in enumerate(scans(frames, points=points)):
        kf.write_scan(
            s, folder / kf.VELODYNE_DIR / kf.scan_file(k), folder / kf.LABELS_DIR / kf.label_file(k)
        )
    (folder / kf.CALIB).write_text(kf.format_calib())
    (folder / kf.TIMES).write_text(kf.format_times(np.arange(frames) * 0.1))
    (folder / kf.POSES).write_text(kf.format_poses(kf.lidar_to_camera(T)))
    (folder / kf.ODOMETRY).write_text(kf.format_poses(kf.lidar_to_camera(T)))
    (folder / kf.GEOREF).write_text(kf.format_georef(Georeference(49.0, 8.4, 0.0, "tmerc", np.eye(4))))
    return folder


# ---------------------------------------------------------------------------------------------
# The cases
# ---------------------------------------------------------------------------------------------

Build = Callable[[World, Path], list[object]]


@dataclass(frozen=True)
class Case:
    """One bad input: ``build(world, folder)`` writes it into ``folder`` and returns the command's
    arguments. ``code`` is the exit code expected, ``stderr`` a text the one error line (or
    ``warning``, for a case that succeeds) must contain; ``mutations`` > 0 makes the case run
    that many seeded mutations of its input (``build`` is then called with the mutation's seed in
    ``folder.name``)."""

    row: str
    command: str
    what: str
    user_gets: str
    build: Build
    stderr: str = ""
    code: int = 2
    warning: bool = False
    mutations: int = 0
    tags: tuple[str, ...] = field(default=())


def _text(folder: Path, name: str, text: str | bytes) -> Path:
    path = folder / name
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(text if isinstance(text, bytes) else text.encode("utf-8"))
    return path


OSM_HEAD = '<?xml version="1.0" encoding="UTF-8"?>\n<osm version="0.6" generator="t">\n'


def _osm(nodes: str, extra: str = "", key: str = "highway") -> str:
    return (
        OSM_HEAD
        + extra
        + '<node id="1" version="1" lat="49.0" lon="8.4"/>\n'
        + nodes
        + '<node id="3" version="1" lat="49.001" lon="8.4"/>\n'
        + f'<way id="10" version="1"><nd ref="1"/><nd ref="2"/><nd ref="3"/><tag k="{key}" v="residential"/>'
        + '<tag k="name" v="A"/></way>\n</osm>\n'
    )


GOOD_NODE2 = '<node id="2" version="1" lat="49.0" lon="8.401"/>\n'


def _build_db(name: str, text: str | bytes) -> Build:
    def build(w: World, f: Path) -> list[object]:
        return ["build-db", _text(f, name, text), "-o", f / "out.npz"]

    return build


def _geojson(features: object) -> str:
    return json.dumps({"type": "FeatureCollection", "features": features})


def _line(coords: list[list[float]], **props: object) -> dict:
    return {
        "type": "Feature",
        "properties": {"highway": "residential", "name": "A", **props},
        "geometry": {"type": "LineString", "coordinates": coords},
    }


def _mutate(seed_bytes: bytes, rng: random.Random) -> bytes:
    """1..4 random byte edits (set, delete, insert), the issue's fuzzer's kind."""
    b = bytearray(seed_bytes)
    for _ in range(rng.randint(1, 4)):
        pos = rng.randrange(len(b))
        op = rng.random()
        if op < 0.4:
            b[pos] = rng.randrange(256)
        elif op < 0.7:
            del b[pos : pos + rng.randint(1, 10)]
        else:
            b[pos:pos] = bytes(rng.randrange(256) for _ in range(rng.randint(1, 5)))
    return bytes(b)


def _mutated_osm(w: World, f: Path) -> list[object]:
    rng = random.Random(int(f.name.rsplit("-", 1)[-1]))
    path = _text(f, "m.osm", _mutate(w.osm.read_bytes(), rng))
    return ["build-db", path, "-o", f / "out.npz"]


def _mutated_db(w: World, f: Path) -> list[object]:
    seed = int(f.name.rsplit("-", 1)[-1])
    rng = random.Random(seed)
    path = _text(f, "m.npz", _mutate((w.db if seed % 2 else w.db1).read_bytes(), rng))
    return ["localize", "--db", path, "--sequence", w.sequence, "--out", f / "run", "--config", w.config]


def _localize(
    w: World,
    f: Path,
    *,
    db: Path | None = None,
    sequence: Path | None = None,
    config: Path | None = None,
    out: Path | None = None,
    extra: tuple = (),
) -> list[object]:
    return [
        "localize",
        "--db",
        db or w.db,
        "--sequence",
        sequence or w.sequence,
        "--out",
        out or f / "run",
        "--config",
        config or w.config,
        *extra,
    ]


def _copy_sequence(w: World, f: Path) -> Path:
    dst = f / "seq"
    shutil.copytree(w.sequence, dst)
    return dst


def _seq_with(edit: Callable[[Path], None], *, extra: tuple[str, ...] = ()) -> Build:
    """A copy of the shared sequence, edited; localized on the shared database, or with ``extra``
    (``--method osm-context --map``, the map appended) on the shared map."""

    def build(w: World, f: Path) -> list[object]:
        seq = _copy_sequence(w, f)
        edit(seq)
        if extra:
            return ["localize", "--sequence", seq, "--out", f / "run", "--config", w.config, *extra, w.roads]
        return _localize(w, f, sequence=seq)

    return build


def _empty_velodyne(seq: Path) -> None:
    for p in (seq / "velodyne").iterdir():
        p.unlink()


def _no_velodyne(seq: Path) -> None:
    shutil.rmtree(seq / "velodyne")


def _loop_velodyne(seq: Path) -> None:
    shutil.rmtree(seq / "velodyne")
    (seq / "velodyne").symlink_to(seq / "velodyne")


def _nan_points(
    fraction_bad: float, values: tuple[float, ...] = (np.nan, np.inf, -np.inf, 1e30)
) -> Callable[[Path], None]:
    """Set x of the first ``fraction_bad`` of every scan's points to ``values`` in turn."""

    def edit(seq: Path) -> None:
        for p in sorted((seq / "velodyne").iterdir()):
            pts = np.fromfile(p, dtype=np.float32).reshape(-1, 4)
            n_bad = round(fraction_bad * len(pts))
            bad = np.array(values, dtype=np.float32)
            pts[:n_bad, 0] = bad[np.arange(n_bad) % len(bad)]
            pts.tofile(p)

    return edit


def _evaluate(
    w: World, f: Path, *, run: Path | None = None, sequence: Path | None = None, out: Path | None = None
) -> list[object]:
    return ["evaluate", run or w.run, "--sequence", sequence or w.sequence, "--out", out or f / "report"]


def _user_folder(f: Path) -> Path:
    """A folder of the user's own files (what a mistyped --out points at)."""
    d = f / "mine"
    _text(d, "config.yaml", "my: settings\n")
    _text(d, "tables.md", "| my | table |\n")
    return d


def _run_copy(w: World, f: Path, edit: Callable[[Path], None]) -> Path:
    run = f / "run_copy"
    shutil.copytree(w.run, run)
    edit(run)
    return run


def _big_header_db(w: World, f: Path) -> list[object]:
    import io

    src = zipfile.ZipFile(w.db1)
    header = io.BytesIO()
    np.lib.format.write_array_header_1_0(header, {"descr": "<f8", "fortran_order": False, "shape": (10**12,)})
    path = f / "big.npz"
    with zipfile.ZipFile(path, "w") as out:
        for n in src.namelist():
            out.writestr(n, header.getvalue() + b"\0" * 8 if n == "xy.npy" else src.read(n))
    return _localize(w, f, db=path)


def _db_meta(meta_edit: Callable[[dict], None]) -> Build:
    def build(w: World, f: Path) -> list[object]:
        src = zipfile.ZipFile(w.db1)
        import io

        meta = json.loads(np.load(io.BytesIO(src.read("meta.npy"))).tobytes())
        meta_edit(meta)
        path = f / "edited.npz"
        buf = io.BytesIO()
        np.save(buf, np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8))
        with zipfile.ZipFile(path, "w") as out:
            for n in src.namelist():
                out.writestr(n, buf.getvalue() if n == "meta.npy" else src.read(n))
        return ["db", "info", path]

    return build


def _georef(text: str) -> Callable[[Path], None]:
    return lambda seq: _text(seq, "georef.json", text) and None  # type: ignore[func-returns-value]


def _deep_json(n: int) -> str:
    return '{"type": "FeatureCollection", "features": ' + "[" * n + "]" * n + "}"


def _bomb() -> str:
    """The YAML "billion laughs": 8 levels of 9 aliases, 9^8 = 43 million strings from 330 bytes."""
    lines = ['a: &a ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]']
    for prev, name in zip("abcdefg", "bcdefgh", strict=True):
        lines.append(f"{name}: &{name} [" + ", ".join([f"*{prev}"] * 9) + "]")
    return "\n".join([*lines, "match: {threshold: *h}", ""])


BOMB = _bomb()


def _points_folder(suffix: str, data: bytes) -> Build:
    def build(w: World, f: Path) -> list[object]:
        d = f / "scans"
        for k in range(3):
            _text(d, f"{k:06d}.{suffix}", data)
        _text(
            d,
            "odometry.txt",
            "".join(" ".join(f"{v:.6f}" for v in T[:3].ravel()) + "\n" for T in drive_poses(3)),
        )
        return _localize(w, f, sequence=d)

    return build


def _pcd_garbage() -> bytes:
    return b"# .PCD v0.7\nVERSION 0.7\nFIELDS x y z label\nSIZE 4 4 4 4\nTYPE F F F U\nCOUNT 1 1 1\nWIDTH 9\n"


def _bits_offset(db: Path) -> int:
    """The first byte of the descriptors in a schema-2 file (from its array table)."""
    import struct

    raw = db.read_bytes()
    (hlen,) = struct.unpack("<Q", raw[8:16])
    table = json.loads(raw[20 : 20 + hlen])["arrays"]
    return next(a["offset"] for a in table if a["name"] == "bits")


def _flipped(src: Path, dst: Path, at: int) -> Path:
    """A copy of ``src`` with the byte at ``at`` inverted."""
    b = bytearray(src.read_bytes())
    b[at] ^= 0xFF
    dst.parent.mkdir(parents=True, exist_ok=True)
    dst.write_bytes(bytes(b))
    return dst


def _npz(path: Path, **arrays: np.ndarray) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez(path, **arrays)  # type: ignore[arg-type]
    return path


def _georef_seq(w: World, f: Path) -> Path:
    seq = _copy_sequence(w, f)
    _text(
        seq,
        "georef.json",
        json.dumps({"lat0": 1000, "lon0": 8.4, "convention": "tmerc", "T_local_W": np.eye(4).tolist()}),
    )
    return seq


def _report_folder(f: Path) -> Path:
    d = f / "report"
    _text(d, "interkey_report.json", "{}")
    _text(d, "results.json", "{}")
    return d


def _far_query(run: Path) -> None:
    lines = (run / "queries.jsonl").read_text().splitlines()
    first = json.loads(lines[0])
    first["keyframe"] = 1_000_000
    (run / "queries.jsonl").write_text("\n".join([json.dumps(first), *lines[1:]]) + "\n")


LOCK_HOLDER = """\
import sys, time
from interkey.fileio import output_lock
try:
    with output_lock(sys.argv[1]):
        print("held", flush=True)
        time.sleep(float(sys.argv[2]))
except KeyboardInterrupt:
    pass
"""


def _locked_out(w: World, f: Path) -> list[object]:
    """``--out`` held by another process (what a first ``localize`` to it does while it runs)."""
    out = f / "run"
    proc = subprocess.Popen(
        [sys.executable, "-c", LOCK_HOLDER, str(out), "60"],
        stdout=subprocess.PIPE,
        text=True,
        preexec_fn=default_sigint,
    )
    assert proc.stdout is not None and proc.stdout.readline().strip() == "held"
    _HOLDERS.append(proc)
    return _localize(w, f, out=out)


_HOLDERS: list[subprocess.Popen[str]] = []


def default_sigint() -> None:
    """In a child before exec: SIGINT back to its default (a shell's background job, ``make``
    run with ``&``, starts its children with SIGINT ignored, and Python then never sees it)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def release_holders() -> None:
    """End the processes :func:`_locked_out` started (by their own handles)."""
    while _HOLDERS:
        proc = _HOLDERS.pop()
        proc.send_signal(signal.SIGINT)  # it leaves its lock as an interrupted interkey does
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=30)


CASES: list[Case] = [
    # -- the table ---------------------------------------------------------------------
    Case(
        "osm-lat-1000",
        "build-db",
        'OSM node with `lat="1000"`',
        "the file and osmium's reason",
        _build_db("lat.osm", _osm('<node id="2" version="1" lat="1000" lon="8.401"/>\n')),
        "not a readable OSM file (wrong format for coordinate: '1000')",
        tags=("issue",),
    ),
    Case(
        "osm-bounds-lon-348",
        "build-db",
        "OSM `<bounds>` with lon 348",
        "the file and osmium's reason",
        _build_db(
            "bounds.osm", _osm(GOOD_NODE2, '<bounds minlat="49" minlon="348" maxlat="50" maxlon="349"/>\n')
        ),
        "wrong format for coordinate: '348'",
        tags=("issue",),
    ),
    Case(
        "osm-id-abc",
        "build-db",
        'OSM node with `id="abc"`',
        "the file and the illegal id",
        _build_db("id.osm", _osm('<node id="abc" version="1" lat="49.0" lon="8.401"/>\n')),
        "illegal id: 'abc'",
        tags=("issue",),
    ),
    Case(
        "osm-bad-version",
        "build-db",
        "OSM node with an illegal version",
        "the file and the version",
        _build_db("v.osm", _osm('<node id="2" version="-5" lat="49.0" lon="8.401"/>\n')),
        "illegal version: '-5'",
        tags=("issue",),
    ),
    Case(
        "osm-long-key",
        "build-db",
        "OSM tag key of 2000 characters",
        "the file and osmium's reason",
        _build_db("k.osm", _osm(GOOD_NODE2, key="k" * 2000)),
        "OSM tag key is too long",
        tags=("issue",),
    ),
    Case(
        "osm-mutations",
        "build-db",
        "200 byte mutations of a small valid `.osm`",
        "a map (some mutations are harmless) or one error line each",
        _mutated_osm,
        code=-1,
        mutations=200,
        tags=("issue",),
    ),
    Case(
        "geojson-roads-lat-1000",
        "build-db",
        "GeoJSON road with latitude 1000",
        "the file, feature and position",
        _build_db("r.geojson", _geojson([_line([[8.4, 1000.0], [8.41, 49.0]])])),
        "feature 0: position 0 [8.4, 1000.0] is not a longitude within +-180",
        tags=("issue",),
    ),
    Case(
        "geojson-buildings-lat-1000",
        "build-db",
        "GeoJSON building with latitude 1000",
        "the buildings file, feature and position",
        lambda w, f: [
            "build-db",
            w.roads,
            "--buildings",
            _text(
                f,
                "b.geojson",
                _geojson(
                    [
                        {
                            "type": "Feature",
                            "properties": {"building": "yes"},
                            "geometry": {
                                "type": "Polygon",
                                "coordinates": [[[8.4, 49.0], [8.41, 1000.0], [8.41, 49.0], [8.4, 49.0]]],
                            },
                        }
                    ]
                ),
            ),
            "-o",
            f / "out.npz",
        ],
        "b.geojson: not valid GeoJSON: feature 0: position 1",
        tags=("issue",),
    ),
    Case(
        "geojson-features-junk",
        "build-db",
        'GeoJSON `"features": [1, "x", null]`',
        "the file and feature 0",
        _build_db("j.geojson", _geojson([1, "x", None])),
        "feature 0: not an object but 1",
        tags=("issue",),
    ),
    Case(
        "db-mutations",
        "localize",
        "200 byte mutations of a valid database",
        "a database error naming the file (or a run, for a harmless mutation)",
        _mutated_db,
        code=-1,
        mutations=200,
        tags=("issue",),
    ),
    Case(
        "config-latin1",
        "localize",
        "config that is not UTF-8 (`# caf\\xe9`)",
        "the file and the byte",
        lambda w, f: _localize(w, f, config=_text(f, "c.yaml", b"# caf\xe9\nmatch: {threshold: 3}\n")),
        "not UTF-8 text (byte 0xe9 at offset 5)",
        tags=("issue",),
    ),
    Case(
        "config-alias-bomb",
        "config dump",
        f"{len(BOMB)}-byte YAML alias bomb bound to a known key",
        "refused before expansion, nothing printed whole",
        lambda w, f: ["config", "dump", "--config", _text(f, "bomb.yaml", BOMB)],
        "refused: the YAML expands to more than 10000 values",
        tags=("issue",),
    ),
    Case(
        "evaluate-into-user-folder",
        "evaluate",
        "`evaluate --out` an existing folder holding the user's `config.yaml` and `tables.md`",
        "refused, the user's files untouched",
        lambda w, f: _evaluate(w, f, out=_user_folder(f)),
        "exists and holds other files, not an earlier output of this command",
        tags=("issue",),
    ),
    Case(
        "georef-lat0-1000",
        "localize",
        "georeference with `lat0: 1000`",
        "the georef.json and the latitude",
        _seq_with(
            _georef(
                json.dumps(
                    {
                        "lat0": 1000,
                        "lon0": 8.4,
                        "alt0": 0,
                        "convention": "tmerc",
                        "T_local_W": np.eye(4).tolist(),
                    }
                )
            )
        ),
        "georef.json: not a valid georeference (georeference origin: (1000.0, 8.4) is not a latitude",
        tags=("issue",),
    ),
    Case(
        "georef-lat0-1000-evaluate",
        "evaluate",
        "georeference with `lat0: 1000`, at evaluation",
        "the georef.json and the latitude",
        lambda w, f: _evaluate(w, f, sequence=_georef_seq(w, f)),
        "not a valid georeference",
        tags=("issue",),
    ),
    Case(
        "sequence-empty-velodyne",
        "localize",
        "a sequence with an empty `velodyne/`",
        "no run: the folder named",
        _seq_with(_empty_velodyne),
        "none of the 8 frames has a scan",
        tags=("issue",),
    ),
    Case(
        "sequence-no-velodyne",
        "localize",
        "a sequence without `velodyne/`",
        "no run: the folder named",
        _seq_with(_no_velodyne),
        "not a sequence folder: expected velodyne/",
        tags=("issue",),
    ),
    Case(
        "sequence-velodyne-loop",
        "localize",
        "`velodyne/` a symlink loop",
        "no run: the folder named",
        _seq_with(_loop_velodyne),
        "not a sequence folder: expected velodyne/",
        tags=("issue",),
    ),
    Case(
        "scans-non-finite-some",
        "localize",
        "scans with NaN / +-inf / 1e30 coordinates (a quarter of the points)",
        "a run; one warning with the count, also in run.json",
        _seq_with(_nan_points(0.25)),
        "points with non-finite coordinates (NaN or infinite)",
        code=0,
        warning=True,
        tags=("issue",),
    ),
    Case(
        "scans-non-finite-all",
        "localize",
        "scans whose every point is NaN / inf",
        "no run: the folder named",
        _seq_with(_nan_points(1.0, (np.nan, np.inf, -np.inf))),
        "holds a point with finite coordinates",
        tags=("issue",),
    ),
    Case(
        "yaml-syntax",
        "localize",
        "a YAML syntax error",
        "one line: file, line, column, problem",
        lambda w, f: _localize(w, f, config=_text(f, "s.yaml", "match:\n  threshold: [1, 2\n  top_n: 3\n")),
        "s.yaml: not valid YAML (line 3, column 8: expected ',' or ']', but got ':')",
        tags=("issue",),
    ),
    Case(
        "geojson-warning-then-error",
        "build-db",
        "GeoJSON without roads and without a buildings file",
        "one error line (no warning before it)",
        _build_db(
            "x_roads.geojson",
            _geojson(
                [
                    {
                        "type": "Feature",
                        "properties": {"name": "x"},
                        "geometry": {"type": "Point", "coordinates": [8.4, 49]},
                    }
                ]
            ),
        ),
        "the map has no roads",
        tags=("issue",),
    ),
    # -- maps -------------------------------------------------------------------------------------
    Case(
        "map-missing",
        "build-db",
        "a map file that does not exist",
        "the file, 'no such file'",
        lambda w, f: ["build-db", f / "nope.osm", "-o", f / "o.npz"],
        "no such file",
    ),
    Case(
        "map-suffix",
        "build-db",
        "a map of an unknown format (`.txt`)",
        "the file and the formats read",
        _build_db("map.txt", "hello"),
        "unsupported map format",
    ),
    Case(
        "osm-empty",
        "build-db",
        "an empty `.osm` file",
        "the file and osmium's reason",
        _build_db("e.osm", ""),
        "not a readable OSM file",
    ),
    Case(
        "osm-not-bz2",
        "build-db",
        "`.osm.bz2` that is not bzip2",
        "the file and osmium's reason",
        _build_db("n.osm.bz2", "plain text"),
        "not a readable OSM file",
    ),
    Case(
        "osm-pbf-junk",
        "build-db",
        "`.osm.pbf` of random bytes",
        "the file and osmium's reason",
        _build_db("j.osm.pbf", bytes(random.Random(1).randrange(256) for _ in range(300))),
        "not a readable OSM file",
    ),
    Case(
        "osm-no-roads",
        "build-db",
        "valid OSM without highways",
        "the file: no roads",
        _build_db("nr.osm", OSM_HEAD + '<node id="1" version="1" lat="49" lon="8"/>\n</osm>\n'),
        "the map has no roads",
    ),
    Case(
        "geojson-not-json",
        "build-db",
        "GeoJSON that is not JSON",
        "the file and the parser's reason",
        _build_db("n.geojson", "{not json"),
        "not valid GeoJSON",
    ),
    Case(
        "geojson-deep",
        "build-db",
        "GeoJSON nested 100 000 levels deep",
        "the file: nested too deeply",
        _build_db("d.geojson", _deep_json(100_000)),
        "nested too deeply",
    ),
    Case(
        "geojson-short-position",
        "build-db",
        "GeoJSON position of one number",
        "feature and position",
        _build_db("s.geojson", _geojson([_line([[8.4], [8.41, 49.0]])])),
        "position 0 is not [longitude, latitude]",
    ),
    Case(
        "geojson-osm-id",
        "build-db",
        'GeoJSON `osm_id: "abc"`',
        "feature and id",
        _build_db("i.geojson", _geojson([_line([[8.4, 49.0], [8.41, 49.0]], osm_id="abc")])),
        "osm_id 'abc' is not a 64-bit integer",
    ),
    Case(
        "build-db-onto-map",
        "build-db",
        "`build-db map.osm -o map.osm` (output = input)",
        "refused before the map is read",
        lambda w, f: ["build-db", (p := _text(f, "m.osm", w.osm.read_bytes())), "-o", p],
        "is also an input of this command",
    ),
    # -- the database -----------------------------------------------------------------------------
    Case(
        "db-missing",
        "localize",
        "a database that does not exist",
        "the file",
        lambda w, f: _localize(w, f, db=f / "no.npz"),
        "no such database file",
    ),
    Case(
        "db-text",
        "db info",
        "a database that is a text file",
        "the file: not readable",
        lambda w, f: ["db", "info", _text(f, "t.npz", "hello")],
        "not a readable interkey database",
    ),
    Case(
        "db-truncated",
        "localize",
        "a database cut in half",
        "the file: not readable",
        lambda w, f: _localize(w, f, db=_text(f, "h.npz", w.db.read_bytes()[: w.db.stat().st_size // 2])),
        "truncated or corrupt database",
    ),
    Case(
        "db-huge-header",
        "localize",
        "a database member whose header claims 10^12 elements",
        "refused before allocating",
        _big_header_db,
        "its header says (1000000000000,)",
    ),
    Case(
        "db-foreign-npz",
        "db info",
        "an `.npz` of other arrays",
        "the file: no metadata",
        lambda w, f: ["db", "info", _npz(f / "o.npz", a=np.zeros(3))],
        "not an interkey database (no metadata)",
    ),
    Case(
        "db2-bit-flip",
        "localize",
        "a schema-2 database with one byte of its descriptors inverted",
        "the file and the array whose checksum fails",
        lambda w, f: _localize(w, f, db=_flipped(w.db, f / "flip.npz", _bits_offset(w.db))),
        "checksum mismatch",
    ),
    Case(
        "db2-header-flip",
        "db info",
        "a schema-2 database with a byte of its header changed",
        "the file: header checksum",
        lambda w, f: ["db", "info", _flipped(w.db, f / "head.npz", 40)],
        "header checksum mismatch",
    ),
    Case(
        "db-schema-99",
        "db info",
        "a database of schema version 99",
        "the versions and what to do",
        _db_meta(lambda m: m.update(schema_version=99)),
        "database schema version 99",
    ),
    Case(
        "db-projection-lat",
        "db info",
        "a database whose projection centre has latitude 1000",
        "the file: corrupt",
        _db_meta(lambda m: m["projection"].update(lat0=1000)),
        "not a valid projection",
    ),
    # -- the configuration ------------------------------------------------------------------------
    Case(
        "config-unknown-key",
        "localize",
        "config with an unknown key",
        "the key and the known ones",
        lambda w, f: _localize(w, f, config=_text(f, "u.yaml", "match: {treshold: 3}\n")),
        "unknown key 'match.treshold'",
    ),
    Case(
        "config-wrong-type",
        "localize",
        'config `threshold: "x"`',
        "the key and the value",
        lambda w, f: _localize(w, f, config=_text(f, "t.yaml", "match: {threshold: x}\n")),
        "'match.threshold' must be an integer, got 'x'",
    ),
    Case(
        "config-huge-int",
        "config dump",
        "config `ratio: 10^400`",
        "the key, the value cut short",
        lambda w, f: ["config", "dump", "--config", _text(f, "h.yaml", f"match: {{ratio: {10**400}}}\n")],
        "'match.ratio' must be a number, got 1000000000",
    ),
    Case(
        "config-recursive-alias",
        "config dump",
        "config with a recursive alias `&a [*a]`",
        "refused",
        lambda w, f: ["config", "dump", "--config", _text(f, "r.yaml", "match: &a [*a]\n")],
        "recursive structure",
    ),
    Case(
        "config-deep",
        "config dump",
        "config nested 10 000 levels deep",
        "refused",
        lambda w, f: [
            "config",
            "dump",
            "--config",
            _text(f, "d.yaml", "a: " + "[" * 10000 + "]" * 10000 + "\n"),
        ],
        "nested too deeply",
    ),
    Case(
        "config-python-tag",
        "config dump",
        "config with `!!python/object` tag",
        "refused by the safe loader",
        lambda w, f: [
            "config",
            "dump",
            "--config",
            _text(f, "p.yaml", "match: !!python/object:os.system x\n"),
        ],
        "could not determine a constructor",
    ),
    Case(
        "config-missing",
        "config dump",
        "a config file that does not exist",
        "the file",
        lambda w, f: ["config", "dump", "--config", f / "none.yaml"],
        "cannot read config file",
    ),
    # -- the sequence -----------------------------------------------------------------------------
    Case(
        "times-not-numbers",
        "localize",
        "`times.txt` with a word in it",
        "the file and line",
        _seq_with(lambda s: _text(s, "times.txt", "0.0\nabc\n")),
        "times.txt: line 2: not a list of numbers",
    ),
    Case(
        "poses-columns",
        "localize",
        "`poses.txt` with 11 numbers on a line",
        "the file and line",
        _seq_with(lambda s: _text(s, "poses.txt", "1 0 0 0 0 1 0 0 0 0 1\n")),
        "poses.txt: line 1: 11 numbers",
    ),
    Case(
        "calib-missing",
        "localize",
        "a sequence without `calib.txt`",
        "the file and why it is needed",
        _seq_with(lambda s: (s / "calib.txt").unlink()),
        "calib.txt not found",
    ),
    Case(
        "scan-truncated",
        "localize",
        "a `.bin` scan cut mid-point",
        "the file: truncated",
        _seq_with(lambda s: _text(s, "velodyne/000000.bin", b"\0" * 18)),
        "000000.bin: truncated scan",
    ),
    Case(
        "labels-count",
        "localize",
        "labels of another point count than the scan",
        "both files",
        _seq_with(lambda s: _text(s, "labels/000000.label", b"\0" * 8)),
        "2 labels but",
    ),
    Case(
        "odometry-zero-quaternion",
        "localize",
        "TUM odometry with a zero quaternion",
        "the file and line",
        _seq_with(lambda s: _text(s, "odometry.txt", "0 0 0 0 0 0 0 0\n")),
        "line 1: zero quaternion",
    ),
    Case(
        "georef-not-json",
        "localize",
        "`georef.json` that is not JSON",
        "the file",
        _seq_with(_georef("{lat0: 49")),
        "georef.json: not valid JSON",
    ),
    Case(
        "georef-deep",
        "localize",
        "`georef.json` nested 100 000 levels deep",
        "the file: nested too deeply",
        _seq_with(_georef("[" * 100_000 + "]" * 100_000)),
        "georef.json: not valid JSON (nested too deeply)",
    ),
    Case(
        "sequence-file",
        "localize",
        "`--sequence` a file that is no bag",
        "the file",
        lambda w, f: _localize(w, f, sequence=_text(f, "seq.txt", "x")),
        "not a sequence",
    ),
    Case(
        "pcd-garbage",
        "localize",
        "a folder of broken `.pcd` scans",
        "the first scan's file",
        _points_folder("pcd", _pcd_garbage()),
        "000000.pcd: not a readable PCD file",
    ),
    Case(
        "ply-garbage",
        "localize",
        "a folder of broken `.ply` scans",
        "the first scan's file",
        _points_folder("ply", b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nend_header\n1\n"),
        "000000.ply",
    ),
    Case(
        "mcap-garbage",
        "localize",
        "an `.mcap` bag of random bytes",
        "the file: not a readable bag",
        lambda w, f: _localize(w, f, sequence=_text(f, "b.mcap", b"\x89MCAP0\r\n" + bytes(200))),
        "not a readable ROS bag",
    ),
    Case(
        "osm-context-empty-velodyne",
        "localize",
        "`--method osm-context` on a sequence with an empty `velodyne/`",
        "no run: the folder named",
        _seq_with(_empty_velodyne, extra=("--method", "osm-context", "--map")),
        "none of the 8 frames has a scan",
    ),
    Case(
        "osm-context-nan-scans",
        "localize",
        "`--method osm-context` on scans with NaN / +-inf / 1e30 coordinates",
        "a run, no numpy warning",
        _seq_with(_nan_points(0.25), extra=("--method", "osm-context", "--map")),
        code=0,
    ),
    Case(
        "osm-context-map-lat-1000",
        "localize",
        "`--method osm-context --map` a GeoJSON with latitude 1000",
        "the map file, feature and position",
        lambda w, f: [
            "localize",
            "--method",
            "osm-context",
            "--sequence",
            w.sequence,
            "--out",
            f / "run",
            "--map",
            _text(f, "r.geojson", _geojson([_line([[8.4, 1000.0], [8.41, 49.0]])])),
        ],
        "r.geojson: not valid GeoJSON: feature 0: position 0",
    ),
    Case(
        "query-frames-words",
        "query",
        "`query --frames a,b`",
        "the option and what it takes",
        lambda w, f: ["query", "--db", w.db, "--sequence", w.sequence, "--frames", "a,b"],
        "--frames",
    ),
    Case(
        "query-frames-beyond",
        "query",
        "`query --frames` beyond the sequence",
        "the frame and the sequence's length",
        lambda w, f: ["query", "--db", w.db, "--sequence", w.sequence, "--frames", "100,101,102"],
        "is beyond sequence",
    ),
    Case(
        "query-db-text",
        "query",
        "`query --db` a text file",
        "the file: not readable",
        lambda w, f: ["query", "--db", _text(f, "t.npz", "x"), "--sequence", w.sequence, "--frames", "0,1,2"],
        "not a readable interkey database",
    ),
    Case(
        "query-out-onto-db",
        "query",
        "`query -o` the database itself",
        "refused before the database is read",
        lambda w, f: [
            "query",
            "--db",
            (p := _text(f, "d.npz", w.db.read_bytes())),
            "--sequence",
            w.sequence,
            "--frames",
            "0,1,2",
            "-o",
            p,
        ],
        "is also an input of this command",
    ),
    Case(
        "calibrate-onto-config",
        "calibrate-thresholds",
        "`calibrate-thresholds --config c.yaml -o c.yaml`",
        "refused before the drives",
        lambda w, f: [
            "calibrate-thresholds",
            "--config",
            (p := _text(f, "c.yaml", "match: {threshold: 50}\n")),
            "-o",
            p,
        ],
        "is also an input of this command",
    ),
    Case(
        "prior-out-of-range",
        "localize",
        "`--prior 91,8`",
        "the option and the value",
        lambda w, f: _localize(w, f, extra=("--prior", "91,8")),
        "--prior",
    ),
    # -- output folders ---------------------------------------------------------------------------
    Case(
        "localize-out-user-folder",
        "localize",
        "`--out` a folder of the user's files",
        "refused, untouched",
        lambda w, f: _localize(w, f, out=_user_folder(f)),
        "exists and holds other files",
    ),
    Case(
        "localize-out-file",
        "localize",
        "`--out` an existing file",
        "refused, untouched",
        lambda w, f: _localize(w, f, out=_text(f, "afile", "x")),
        "exists and is not a folder",
    ),
    Case(
        "localize-out-report",
        "localize",
        "`--out` an earlier evaluation report",
        "refused: another kind",
        lambda w, f: _localize(w, f, out=_report_folder(f)),
        "holds another kind of interkey output",
    ),
    Case(
        "localize-out-locked",
        "localize",
        "two `localize` runs to one `--out`",
        "the second refused at once, naming the first's pid",
        _locked_out,
        "is being written by another interkey process",
        tags=("issue",),
    ),
    Case(
        "sim-out-user-folder",
        "sim",
        "`sim --out` a folder of the user's files",
        "refused before the world is built",
        lambda w, f: ["sim", w.roads, "-o", _user_folder(f), "--length", "50"],
        "exists and holds other files",
    ),
    Case(
        "imprints-out-user-folder",
        "imprints",
        "`imprints --out` a folder of the user's files",
        "refused, untouched",
        lambda w, f: ["imprints", w.roads, "-o", _user_folder(f)],
        "exists and holds other files",
    ),
    Case(
        "demo-out-user-folder",
        "demo",
        "`demo --out` a folder of the user's files",
        "refused, untouched",
        lambda w, f: ["demo", "--out", _user_folder(f)],
        "exists and holds other files",
    ),
    Case(
        "benchmark-out-user-folder",
        "benchmark",
        "`benchmark --out` a folder of the user's files",
        "refused, untouched",
        lambda w, f: [
            "benchmark",
            "--data",
            TESTS.parent.parent / "shared" / "data",
            "--sequences",
            "00",
            "--out",
            _user_folder(f),
        ],
        "exists and holds other files",
    ),
    # -- run folders ------------------------------------------------------------------------------
    Case(
        "run-missing-file",
        "evaluate",
        "a run folder without `run.json`",
        "the missing file",
        lambda w, f: _evaluate(w, f, run=_run_copy(w, f, lambda r: (r / "run.json").unlink())),
        "run.json: missing: not a run folder",
    ),
    Case(
        "run-queries-garbage",
        "evaluate",
        "`queries.jsonl` of garbage",
        "the folder: corrupt",
        lambda w, f: _evaluate(w, f, run=_run_copy(w, f, lambda r: _text(r, "queries.jsonl", "{\n"))),
        "corrupt run folder",
    ),
    Case(
        "run-frame-out-of-range",
        "evaluate",
        "a query naming frame 10^6",
        "the file and query",
        lambda w, f: _evaluate(w, f, run=_run_copy(w, f, _far_query)),
        "refers to frame 1000000",
    ),
]


# ---------------------------------------------------------------------------------------------
# Issue 37: bounds, geography, the tiled build's warnings, unrelated maps (rows 92-)
# ---------------------------------------------------------------------------------------------


def _yaml_text_bomb() -> str:
    """A 147 kB YAML whose aliases stay under the 10 000-value budget (7000 of them) but repeat a
    126 kB string into 880 MB of text."""
    return f"a: &a {'x' * 126_000}\nmatch: [" + ",".join(["*a"] * 7000) + "]\n"


def _big_yaml_list(f: Path) -> Path:
    """A 50 MB YAML list (what took 140 s and 2.7 GB before it was refused)."""
    path = f / "big.yaml"
    with open(path, "w", encoding="utf-8") as fh:
        fh.write("match:\n")
        chunk = "- 1\n" * 250_000
        for _ in range(50):
            fh.write(chunk)
    return path


def _roads_geojson(lonlat: list[tuple[float, float]], **extra: object) -> str:
    """A GeoJSON of a plus-shaped junction per position (lon, lat): four 60 m arms."""
    feats = []
    for lon, lat in lonlat:
        d_lat, d_lon = 0.00054, 0.00054 / max(np.cos(np.radians(lat)), 1e-3)
        c = (lon, lat)  # shared by both lines: the junction node
        arms = [(lon - d_lon, lat), c, (lon + d_lon, lat)], [(lon, lat - d_lat), c, (lon, lat + d_lat)]
        feats += [_line([list(map(float, p)) for p in arm], highway="residential", name="A") for arm in arms]
    return json.dumps({"type": "FeatureCollection", "features": feats, **extra})


def _plus_osm_with(edit: Callable[[str], str]) -> str:
    text = osm_xml(PLUS_NODES, PLUS_WAYS, PLUS_RELATIONS)
    edited = edit(text)
    assert edited != text
    return edited


def _lat_91(text: str) -> str:
    """Node 14 (end of the footway 104) at latitude 91: a location pyosmium takes as missing."""
    import re

    return re.sub(r'(<node id="14" [^>]*lat=")[^"]*"', r'\g<1>91"', text)


def _node_twice(text: str) -> str:
    """Node 13 given a second time, elsewhere (a concatenated or hand-edited XML file)."""
    again = '<node id="13" version="1" timestamp="2020-01-01T00:00:00Z" lat="49.1" lon="8.5"/>\n'
    return text.replace('<node id="14"', again + '<node id="14"', 1)


def _far_map(w: World, f: Path) -> Path:
    """The shared GeoJSON map moved 1 degree north (111 km): a map of somewhere else."""
    out = None
    for src in (w.roads, w.roads.with_name(w.roads.name.replace("_roads", "_buildings"))):
        data = json.loads(src.read_text())
        for feat in data["features"]:
            geom = feat.get("geometry") or {}
            geom["coordinates"] = _moved(geom.get("coordinates"))
        dst = f / src.name.replace("tiny", "far")
        dst.write_text(json.dumps(data))
        out = out or dst
    assert out is not None
    return out


def _moved(c: object) -> object:
    if isinstance(c, list) and c and isinstance(c[0], (int, float)):
        return [c[0], c[1] + 1.0, *c[2:]]
    return [_moved(v) for v in c] if isinstance(c, list) else c


def _far_db(w: World, f: Path) -> Path:
    from interkey.config import Config
    from interkey.database.ikdb import build_database
    from interkey.osm.read import read_map

    path = f / "far.ikdb"
    build_database(read_map(_far_map(w, f)), Config()).save(path)
    return path


def _off_map_run(w: World, f: Path) -> list[object]:
    """The shared run as if localized on a database of another map: its one query matched to an
    intersection of that map (what such a database gives, with confidence)."""
    from interkey.database.ikdb import load_database

    far = _far_db(w, f)
    db = load_database(far)

    def edit(run: Path) -> None:
        meta = json.loads((run / "run.json").read_text())
        meta.update(database=str(far), projection=db.projection.to_dict())
        (run / "run.json").write_text(json.dumps(meta))
        lines = (run / "queries.jsonl").read_text().splitlines()
        first = json.loads(lines[0])
        x, y = (float(v) for v in db.xy[0])
        cand = {"rank": 1, "index": 0, "node_id": int(db.node_id[0]), "distance": 12}
        cand.update(x=x, y=y, yaw=0.0, fit=None)
        first.update(detected_L=[0.0, 0.0], refined_L=[0.0, 0.0], yaw_L=0.0, candidates=[cand])
        (run / "queries.jsonl").write_text("\n".join([json.dumps(first), *lines[1:]]) + "\n")

    return _evaluate(w, f, run=_run_copy(w, f, edit))


def _odd_scans(n: int) -> Callable[[Path], None]:
    """The first ``n`` scans replaced by a FIFO, a folder and a symlink loop, in turn."""

    def edit(seq: Path) -> None:
        velodyne = seq / "velodyne"
        for k, scan in enumerate(sorted(velodyne.glob("*.bin"))[:n]):
            scan.unlink()
            if k % 3 == 0:
                os.mkfifo(scan)
            elif k % 3 == 1:
                scan.mkdir()
            else:
                os.symlink(scan.name, scan)  # a link to itself: a loop

    return edit


CASES += [
    # -- bounds ------------------------------------------------------------------------------------
    Case(
        "config-imprint-pixels",
        "config dump",
        "`image.size_m: 1000` with `resolution: 0.01` (10^10 pixels per imprint) *(issue 37)*",
        "refused before anything is allocated, naming the keys and the bound",
        lambda w, f: [
            "config",
            "dump",
            "--config",
            _text(f, "c.yaml", "image: {size_m: 1000, resolution: 0.01}\n"),
        ],
        "asks for 100000 x 100000 = 1e+10 pixels per imprint, above the bound of 4e+07",
    ),
    Case(
        "config-alias-text-bomb",
        "config dump",
        "147 kB YAML whose 7000 aliases repeat a 126 kB string (880 MB of text) *(issue 37)*",
        "refused before construction, at once",
        lambda w, f: ["config", "dump", "--config", _text(f, "t.yaml", _yaml_text_bomb())],
        "refused: the YAML expands to more than 1000000 characters of text",
    ),
    Case(
        "config-50mb-list",
        "config dump",
        "a 50 MB YAML list *(issue 37)*",
        "refused before parsing (1 MB read)",
        lambda w, f: ["config", "dump", "--config", _big_yaml_list(f)],
        "refused: a config file of more than 1000000 bytes",
    ),
    Case(
        "config-duplicate-key",
        "localize",
        "a config that gives `match` twice *(issue 37)*",
        "refused naming the key and both lines",
        lambda w, f: _localize(
            w,
            f,
            config=_text(f, "d.yaml", "match: {ratio: 1.0}\nkeyframes: {window: 3}\nmatch: {top_n: 3}\n"),
        ),
        "gives the key 'match' twice (lines 1 and 3)",
    ),
    Case(
        "sim-length-inf",
        "sim",
        "`sim --length inf` *(issue 37)*",
        "refused before the map is read",
        lambda w, f: ["sim", w.roads, "-o", f / "seq", "--length", "inf"],
        "--length: inf m is not a drive length within (0, 20000] metres",
    ),
    Case(
        "sim-length-1e9",
        "sim",
        "`sim --length 1e9` *(issue 37)*",
        "refused before the map is read",
        lambda w, f: ["sim", w.roads, "-o", f / "seq", "--length", "1e9"],
        "is not a drive length within (0, 20000] metres",
    ),
    Case(
        "town-tiles-huge",
        "town",
        "`town --tiles 100000x100000` *(issue 37)*",
        "refused before any town is generated",
        lambda w, f: ["town", "--tiles", "100000x100000", "-o", f / "r.osm.pbf"],
        "--tiles: 100000x100000 = 10000000000 towns, above the bound of 10000",
    ),
    Case(
        "build-db-workers-10000",
        "build-db",
        "`build-db --workers 10000` *(issue 37)*",
        "refused before the map is read, naming the cores",
        lambda w, f: ["build-db", w.roads, "-o", f / "db.ikdb", "--workers", "10000"],
        "--workers: 10000 worker processes is more than 4 x the",
    ),
    Case(
        "calibrate-workers-10000",
        "calibrate-thresholds",
        "`calibrate-thresholds --workers 10000` *(issue 37)*",
        "refused before any drive",
        lambda w, f: ["calibrate-thresholds", "--workers", "10000"],
        "--workers: 10000 worker processes is more than 4 x the",
    ),
    Case(
        "build-db-scheduler-garbage",
        "build-db",
        "`build-db --scheduler garbage` *(issue 37)*",
        "refused before the map is read",
        lambda w, f: ["build-db", w.roads, "-o", f / "db.ikdb", "--scheduler", "garbage"],
        "--scheduler: 'garbage' is not a scheduler address such as tcp://head:8786",
    ),
    Case(
        "build-db-scheduler-unreachable",
        "build-db",
        "`build-db --scheduler tcp://127.0.0.1:1` (no scheduler there) *(issue 37)*",
        "one line, no Dask traceback",
        lambda w, f: ["build-db", w.roads, "-o", f / "db.ikdb", "--scheduler", "tcp://127.0.0.1:1"],
        "--scheduler tcp://127.0.0.1:1: cannot connect",
    ),
    # -- geography ---------------------------------------------------------------------------------
    Case(
        "geojson-antimeridian",
        "build-db",
        "a map across the antimeridian (junctions at 179.999 and -179.999) *(issue 37)*",
        "refused, naming the longitudes",
        _build_db("fiji_roads.geojson", _roads_geojson([(179.999, -17.0), (-179.999, -17.0)])),
        "the map crosses the antimeridian",
    ),
    Case(
        "geojson-antimeridian-imprints",
        "imprints",
        "the same map, through the direct reader *(issue 37)*",
        "the same refusal",
        lambda w, f: [
            "imprints",
            _text(f, "fiji_roads.geojson", _roads_geojson([(179.999, -17.0), (-179.999, -17.0)])),
            "-o",
            f / "imp",
        ],
        "the map crosses the antimeridian",
    ),
    Case(
        "geojson-continent",
        "build-db",
        "a map from 8 to 20 degrees east at 49 north (875 km) *(issue 37)*",
        "refused, naming the width and the bound",
        _build_db("wide_roads.geojson", _roads_geojson([(8.0, 49.0), (20.0, 49.0)])),
        "km wide east-west",
    ),
    Case(
        "geojson-crs-3857",
        "build-db",
        "GeoJSON whose `crs` member names EPSG:3857 *(issue 37)*",
        "refused: coordinates are read as WGS84 only",
        _build_db(
            "m_roads.geojson",
            _roads_geojson([(8.4, 49.0)], crs={"type": "name", "properties": {"name": "EPSG:3857"}}),
        ),
        "its 'crs' member names 'EPSG:3857'",
    ),
    Case(
        "osm-lat-91-tiled",
        "build-db",
        'OSM node with `lat="91"` through the tiled build *(issue 37)*',
        "built; the direct reader's warning",
        _build_db("p91.osm", _plus_osm_with(_lat_91)),
        "1 way nodes have no location in the extract",
        code=0,
        warning=True,
    ),
    Case(
        "osm-node-twice",
        "build-db",
        "OSM XML giving node 13 twice, at two places *(issue 37)*",
        "built; a warning naming the id",
        _build_db("p2.osm", _plus_osm_with(_node_twice)),
        "node id 13 is given more than once",
        code=0,
        warning=True,
    ),
    Case(
        "buildings-file-empty",
        "build-db",
        "`--buildings` a file with no buildings *(issue 37)*",
        "built; a warning naming the file",
        lambda w, f: [
            "build-db",
            w.roads,
            "--buildings",
            _text(f, "none.geojson", _geojson([])),
            "-o",
            f / "db.ikdb",
        ],
        "none.geojson holds no building polygons",
        code=0,
        warning=True,
    ),
    # -- sequences and maps that do not belong together ---------------------------------------------
    Case(
        "scans-not-files",
        "localize",
        "scan entries that are a FIFO, a folder and a symlink loop *(issue 37)*",
        "a run; one warning naming the first and the count",
        _seq_with(_odd_scans(3)),
        "3 scan entries are no scan files",
        code=0,
        warning=True,
    ),
    Case(
        "scans-all-not-files",
        "localize",
        "every scan entry a FIFO, a folder or a symlink loop *(issue 37)*",
        "one error line saying what they are",
        _seq_with(_odd_scans(N_FRAMES)),
        "none of the 8 frames has a scan (8 scan entries are no scan files",
    ),
    Case(
        "localize-unrelated-map",
        "localize",
        "a database of a map 111 km away from the georeferenced drive *(issue 37)*",
        "a run, with a warning that the drive is not on the map",
        lambda w, f: _localize(w, f, db=_far_db(w, f)),
        "its georeference puts the drive's start 111.2 km from the map",
        code=0,
        warning=True,
    ),
    Case(
        "evaluate-unrelated-map",
        "evaluate",
        "a run matched against a database of another map *(issue 37)*",
        "a report, with a warning: 0 near queries, the drive not on the map",
        _off_map_run,
        "none of the 1 queries lies within 5 m of a map intersection, and the drive comes no nearer",
        code=0,
        warning=True,
    ),
]


# ---------------------------------------------------------------------------------------------
# Checking one case
# ---------------------------------------------------------------------------------------------


def snapshot(*roots: Path) -> dict[Path, str]:
    """SHA-256 of every file under ``roots`` (symlinks not followed)."""
    out: dict[Path, str] = {}
    for root in roots:
        for dirpath, _, files in os.walk(root):
            for name in files:
                p = Path(dirpath) / name
                if name.startswith(".") and name.endswith(".lock"):
                    continue  # another writer's lock (localize-out-locked), not a user's file
                if p.is_file() and not p.is_symlink():
                    out[p] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out


def leftovers(*roots: Path) -> list[Path]:
    """Temporary output folders and lock files under ``roots``."""
    found = []
    for root in roots:
        for dirpath, dirs, files in os.walk(root):
            for name in dirs + files:
                if ".tmp-" in name or ".old-" in name or name.endswith(".lock"):
                    found.append(Path(dirpath) / name)
    return found


@dataclass
class Outcome:
    """What one run of a case gave, and what is wrong with it (empty: the case holds)."""

    code: int
    stderr: str
    problems: list[str]


def judge(
    case: Case, code: int, stderr: str, before: dict[Path, str], after: dict[Path, str], left: list[Path]
) -> list[str]:
    """The problems of one run of ``case`` (empty when it behaved)."""
    problems = []
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    if case.code != -1 and code != case.code:
        problems.append(f"exit {code}, expected {case.code}")
    if case.code == -1 and code not in (0, 2):
        problems.append(f"exit {code}, expected 0 or 2")
    if "Traceback" in stderr:
        problems.append("a traceback")
    if "RuntimeWarning" in stderr:
        problems.append("a numpy RuntimeWarning leaked")
    if code == 2 and (len(lines) != 1 or not lines[0].startswith("error: ")):
        problems.append(f"{len(lines)} lines on stderr, expected one 'error:' line: {lines[:4]}")
    if case.warning and not any(ln.startswith("warning: ") and case.stderr in ln for ln in lines):
        problems.append(f"no warning containing {case.stderr!r}: {lines[:4]}")
    if code == 2 and case.stderr and case.stderr not in stderr:
        problems.append(f"the error does not say {case.stderr!r}: {lines[:1]}")
    changed = [p for p, h in before.items() if after.get(p) != h]
    if changed:
        problems.append(f"changed or removed: {[str(p) for p in changed[:3]]}")
    if left:
        problems.append(f"left behind: {[str(p) for p in left[:3]]}")
    return problems


def case_folders(case: Case, root: Path) -> list[Path]:
    if case.mutations:
        return [root / case.row / f"m-{i}" for i in range(case.mutations)]
    return [root / case.row]


# ---------------------------------------------------------------------------------------------
# `make catalogue`: every case through the real `interkey` script, and the signal cases
# ---------------------------------------------------------------------------------------------


def run_script(args: list[object], cwd: Path, timeout: float = 300.0) -> tuple[int, str]:
    exe = Path(sys.executable).with_name("interkey")
    res = subprocess.run(
        [str(exe), *map(str, args)], cwd=cwd, capture_output=True, text=True, timeout=timeout
    )
    return res.returncode, res.stderr


def sigterm_during_sim(w: World, f: Path) -> Outcome:
    """SIGTERM once the export's temporary folder exists: exit 143, nothing left beside --out."""
    exe = Path(sys.executable).with_name("interkey")
    f.mkdir(parents=True)
    proc = subprocess.Popen(
        [str(exe), "sim", str(w.roads), "-o", str(f / "seq"), "--length", "200"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline and not list(f.glob(".seq.tmp-*")) and proc.poll() is None:
        time.sleep(0.05)
    seen = bool(list(f.glob(".seq.tmp-*")))
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    problems = [] if seen else ["the export finished before the signal"]
    if proc.returncode != 143:
        problems.append(f"exit {proc.returncode}, expected 143")
    if "Traceback" in err:
        problems.append("a traceback")
    problems += [f"left behind: {p.name}" for p in leftovers(f)] + (
        ["--out written"] if (f / "seq").exists() else []
    )
    return Outcome(proc.returncode, err, problems)


def _session(sid: int) -> list[int]:
    """The pids of the processes of session ``sid`` (Linux /proc; [] elsewhere)."""
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            text = stat.read_text()
        except OSError:
            continue
        fields = text[text.rfind(")") + 2 :].split()
        if len(fields) > 3 and fields[3] == str(sid):
            out.append(int(stat.parent.name))
    return out


def _workers_up(pid: int) -> bool:
    """Whether ``pid`` has two Dask worker processes (multiprocessing's spawned children)."""
    n = 0
    for p in _session(pid):
        try:
            if b"spawn_main" in Path(f"/proc/{p}/cmdline").read_bytes():
                n += 1
        except OSError:
            pass
    return n >= 2


def signal_during_tiled_build(w: World, f: Path, sig: int) -> Outcome:
    """``sig`` to the whole process group of ``build-db --workers 2`` while its workers describe
    the tiles (a Ctrl-C in a terminal reaches every process of the group): one line, exit 128 +
    sig, no spill folder, no output, no process of the build left. SIGKILL (nothing can be
    caught): the spill folder stays, and the next build removes it with one warning."""
    exe = Path(sys.executable).with_name("interkey")
    f.mkdir(parents=True)
    cmd = [str(exe), "build-db", str(w.region), "-o", str(f / "db.ikdb"), "--workers", "2"]
    proc = subprocess.Popen(
        [*cmd, "--work-dir", str(f)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
        preexec_fn=default_sigint,
    )
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline and proc.poll() is None and not _workers_up(proc.pid):
        time.sleep(0.05)
    time.sleep(1.5)  # the cluster handed over: its workers ignore the group's signals from here
    running = proc.poll() is None
    os.killpg(proc.pid, sig)
    _, err = proc.communicate(timeout=120)
    problems = [] if running else ["the build finished before the signal"]
    expected = {
        signal.SIGINT: "interrupted",
        signal.SIGHUP: "terminated (hang-up)",
        signal.SIGTERM: "terminated",
    }
    lines = [ln for ln in err.splitlines() if ln.strip()]
    if sig == signal.SIGKILL:
        if proc.returncode != -signal.SIGKILL:
            problems.append(f"exit {proc.returncode}, expected -9")
    else:
        if proc.returncode != 128 + sig:
            problems.append(f"exit {proc.returncode}, expected {128 + sig}")
        if lines != [expected[sig]]:
            problems.append(f"stderr {lines[:4]}, expected [{expected[sig]!r}]")
    for _ in range(100):  # the workers end once their parent has gone
        if not _session(proc.pid):
            break
        time.sleep(0.1)
    else:
        problems.append(f"processes of the build left: {_session(proc.pid)}")
    spills = sorted(f.glob(".interkey-tiles-*"))
    if (f / "db.ikdb").exists():
        problems.append("the database was written")
    if sig != signal.SIGKILL:
        problems += [f"left behind: {p.name}" for p in spills]
        return Outcome(proc.returncode, err, problems)
    if len(spills) != 1:
        return Outcome(proc.returncode, err, [*problems, f"spill folders after SIGKILL: {spills}"])
    # The next build (of another map, into the same folder) finds the dead build's folder.
    code, err2 = run_script(["build-db", w.roads, "-o", f / "next.ikdb", "--work-dir", f], cwd=f)
    said = [ln for ln in err2.splitlines() if ln.startswith("warning: removed")]
    if code != 0 or len(said) != 1 or spills[0].name not in said[0] or "no longer runs" not in said[0]:
        problems.append(f"the next build: exit {code}, {said or err2.splitlines()[:3]}")
    if spills[0].exists():
        problems.append(f"{spills[0].name} not removed by the next build")
    return Outcome(code, err2, problems)


def _mapped(pid: int, marker: str, argv_tail: bytes) -> bool:
    """Whether process ``pid`` runs the command (between fork and exec it is still a copy of
    this process, whose maps hold everything) and has ``marker`` mapped."""
    try:
        proc = Path(f"/proc/{pid}")
        return (proc / "cmdline").read_bytes().endswith(argv_tail) and marker in (proc / "maps").read_text()
    except OSError:
        return False


STARTUP_MARKERS = ("interkey/__init__", "_yaml", "_multiarray_umath")
"""What the process has loaded when SIGINT is sent: (a file of) the interkey package, PyYAML's C
extension and numpy's core, i.e. the moments while the command line imports its libraries
(/proc/PID/maps shows shared libraries; for the package itself a fixed delay is used)."""


def sigint_at_startup(delays: tuple[float, ...] = (0.1, 0.2, 0.3)) -> Outcome:
    """SIGINT while `python -m interkey` and the script import their libraries: never a
    traceback, exit 130 (or 0 when the command was already done)."""
    problems, codes, errs = [], [], []
    commands = (
        [sys.executable, "-m", "interkey", "config", "dump"],
        [str(Path(sys.executable).with_name("interkey")), "config", "dump"],
    )
    moments: list[tuple[str, float]] = [(m, 0.0) for m in STARTUP_MARKERS[1:]] + [("", d) for d in delays]
    for cmd in commands:
        for marker, delay in moments:
            proc = subprocess.Popen(
                cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, preexec_fn=default_sigint
            )
            if marker and Path("/proc").is_dir():
                deadline = time.monotonic() + 30
                tail = b"config\0dump\0"
                while not _mapped(proc.pid, marker, tail) and time.monotonic() < deadline:
                    if proc.poll() is not None:
                        break
                    time.sleep(0.002)
            else:
                time.sleep(delay)
            proc.send_signal(signal.SIGINT)
            _, err = proc.communicate(timeout=60)
            codes.append(proc.returncode)
            errs.append(err)
            when = f"at {marker}" if marker else f"after {delay} s"
            if "Traceback" in err or "KeyboardInterrupt" in err:
                problems.append(f"{cmd[-3]} {when}: {err.strip().splitlines()[-1:]}")
            # -2 (killed by SIGINT: before Python installed its handler, or Python re-raising the
            # signal at exit) is what a shell reports as 130 too.
            if proc.returncode not in (0, 130, -signal.SIGINT):
                problems.append(f"{cmd[-3]} {when}: exit {proc.returncode} {err[-300:]!r}")
    return Outcome(max(codes), errs[-1], problems)


MUTATIONS_BY_SCRIPT = 20
"""Mutation cases start the script for this many of their mutations (2-3 s each on the shared
machine); the test runs all of them in-process."""


def main() -> int:
    import tempfile

    root = Path(tempfile.mkdtemp(prefix="interkey-catalogue-"))
    world = World(root)
    world.prepare()
    rows: list[tuple[str, str, str]] = []
    failed = 0
    try:
        for case in CASES:
            start = time.perf_counter()
            results = []
            for folder in case_folders(case, root)[:MUTATIONS_BY_SCRIPT]:
                folder.mkdir(parents=True)
                args = case.build(world, folder)
                before = snapshot(world.shared, folder)
                code, err = run_script(args, cwd=folder)
                release_holders()
                problems = judge(case, code, err, before, snapshot(world.shared, folder), leftovers(root))
                results.append(Outcome(code, err, problems))
            bad = [r for r in results if r.problems]
            failed += bool(bad)
            codes = sorted({r.code for r in results})
            verdict = "ok" if not bad else f"FAIL: {bad[0].problems}"
            first = next((ln for ln in results[0].stderr.splitlines() if ln.strip()), "")
            rows.append(
                (
                    case.row,
                    f"exit {','.join(map(str, codes))} ({len(results)} runs, "
                    f"{time.perf_counter() - start:.1f} s)",
                    f"{verdict} | {first[:110]}",
                )
            )
            print(f"{case.row:32s} {rows[-1][1]:28s} {rows[-1][2]}", flush=True)
        signal_rows = (
            ("sigterm-during-sim", lambda: sigterm_during_sim(world, root / "sigterm")),
            ("sigint-at-startup", sigint_at_startup),
            *(
                (
                    f"{s.name.lower()}-during-tiled-build",
                    lambda s=s: signal_during_tiled_build(world, root / s.name, s),
                )
                for s in (signal.SIGINT, signal.SIGHUP, signal.SIGTERM, signal.SIGKILL)
            ),
        )
        for name, run_row in signal_rows:
            outcome = run_row()
            failed += bool(outcome.problems)
            verdict = "ok" if not outcome.problems else f"FAIL: {outcome.problems}"
            print(f"{name:32s} exit {outcome.code:<23d} {verdict}", flush=True)
    finally:
        release_holders()
        shutil.rmtree(root, ignore_errors=True)
    print(f"{len(CASES) + len(signal_rows)} cases, {failed} failed")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
