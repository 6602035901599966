"""The run folder of ``interkey localize``: written atomically, read back by ``interkey evaluate``.

A run folder holds::

    config.yaml      the resolved configuration of the run
    poses.txt        per frame the vehicle pose in G as a KITTI 3 x 4 pose line
                     (:mod:`interkey.formats.kitti`), 12 ``nan`` where there is no estimate
    trajectory.csv   frame, time, x, y, lat, lon, yaw_deg, query, node_id (empty cells: no estimate)
    queries.jsonl    one JSON object per keyframe window (:func:`record_to_json`)
    run.json         sequence, frame count, window counts (windows, detected, queries:
                     :class:`~interkey.query.WindowCounts`), method, projection, database path (a
                     localization baseline without a database: the map path instead)

:func:`write_run` and :func:`read_run` are each other's inverse; a new output file of a run is
written and read here, and nowhere else.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import yaml

from . import config as cfgmod
from .config import Config
from .database.ikdb import Database, load_database
from .errors import InputFileError, brief, clip
from .exports import write_run_files
from .fileio import atomic_dir
from .formats import kitti
from .geo import SE2, Projection
from .matching.match import Candidate
from .methods import LOCALIZERS
from .pipeline import RunResult
from .query import QueryRecord, WindowCounts
from .types import ScanSequence

RUN_MARKER = "run.json"
"""The file that makes a folder a run folder (:func:`interkey.fileio.atomic_dir` replaces only those)."""

RUN_FILES = ("config.yaml", "poses.txt", "trajectory.csv", "queries.jsonl", RUN_MARKER)


def write_run(
    out_dir: str | Path,
    result: RunResult,
    cfg: Config,
    db: Database | None,
    seq: ScanSequence,
    *,
    db_path: str | Path | None = None,
    projection: Projection | None = None,
    map_path: str | Path | None = None,
    extra_files: Mapping[str, str] | None = None,
) -> Path:
    """Write a run folder atomically: ``config.yaml`` (resolved config), ``poses.txt`` (KITTI
    format 3x4 poses in G, one line per frame, ``nan`` where no estimate), ``trajectory.csv``
    (frame, time, x, y, lat, lon, yaw_deg, query, node_id), ``queries.jsonl``, ``run.json``, and
    the evo- and map-ready files of :func:`interkey.exports.write_run_files` (``poses_tum.txt``,
    ``trajectory.geojson``, ``trajectory.gpx``, ``matches.geojson``).

    A run of a localization baseline without a database (OSM Context) passes ``db=None``, the
    ``projection`` of its frame G and the ``map_path`` it localized on; its ``queries.jsonl`` is
    empty and the ``query`` column of ``trajectory.csv`` is the keyframe behind each pose.
    ``extra_files`` (name -> text) are written beside them (the odometry KISS-ICP computed,
    ``odometry.txt``)."""
    if db is None and projection is None:
        raise ValueError("write_run needs the database or the projection of the run's frame G")
    projection = db.projection if db is not None else projection
    with atomic_dir(out_dir, marker=RUN_MARKER) as tmp:
        (tmp / "config.yaml").write_text(
            yaml.safe_dump(cfgmod.to_dict(cfg), sort_keys=False), encoding="utf-8"
        )
        _write_kitti_poses(tmp / "poses.txt", result.poses)
        _write_trajectory(tmp / "trajectory.csv", result, projection, seq.times)
        with open(tmp / "queries.jsonl", "w", encoding="utf-8") as fh:
            for rec in result.queries:
                fh.write(json.dumps(record_to_json(rec)) + "\n")
        meta = {
            "sequence": seq.name,
            "frames": len(seq),
            "method": result.method,
            **asdict(WindowCounts.of(result.queries)),
            "accepted": int(sum(r.accepted for r in result.queries)),
            "localized_frames": int(np.isfinite(result.poses[:, 0]).sum()),
            "non_finite_points_dropped": int(result.non_finite_points),
            "projection": projection.to_dict(),
            "database": None if db_path is None else str(Path(db_path).resolve()),
            "map": None if map_path is None else str(Path(map_path).resolve()),
        }
        (tmp / RUN_MARKER).write_text(json.dumps(meta, indent=2), encoding="utf-8")
        write_run_files(tmp, result, projection, seq.times, name=seq.name)
        for name, text in (extra_files or {}).items():
            (tmp / name).write_text(text, encoding="utf-8")
    return Path(out_dir)


def _write_kitti_poses(path: Path, poses: np.ndarray) -> None:
    T = np.full((len(poses), 3, 4), np.nan)
    for k, (x, y, yaw) in enumerate(poses):
        if math.isfinite(x):
            c, s = math.cos(yaw), math.sin(yaw)
            T[k] = ((c, -s, 0.0, x), (s, c, 0.0, y), (0.0, 0.0, 1.0, 0.0))
    path.write_text(kitti.format_poses(T, digits=9), encoding="utf-8")


def _write_trajectory(path: Path, result: RunResult, projection: Projection, times: np.ndarray) -> None:
    ok = np.isfinite(result.poses[:, 0])
    lat = np.full(len(ok), np.nan)
    lon = np.full(len(ok), np.nan)
    if ok.any():
        lat[ok], lon[ok] = projection.inverse(result.poses[ok, :2])
    node_of = {r.index: r.candidates[0].node_id for r in result.queries if r.accepted and r.candidates}
    lines = ["frame,time,x,y,lat,lon,yaw_deg,query,node_id"]
    for k in range(len(ok)):
        if not ok[k]:
            lines.append(f"{k},{times[k]:.3f},,,,,,,")
            continue
        q = int(result.source[k])
        x, y, yaw = result.poses[k]
        lines.append(
            f"{k},{times[k]:.3f},{x:.3f},{y:.3f},{lat[k]:.8f},{lon[k]:.8f},{math.degrees(yaw):.3f},"
            f"{q},{node_of.get(q, '')}"
        )
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")


@dataclass(frozen=True)
class SavedRun:
    """A run folder read back: the result, the database it was matched against (``None`` for a
    localization baseline's run, which names its ``map`` in ``meta`` instead) and its frame G."""

    result: RunResult
    database: Database | None
    meta: dict[str, object]
    projection: Projection


def read_run(run_dir: str | Path, *, db: str | Path | None = None) -> SavedRun:
    """Read a folder written by :func:`write_run`; ``db`` overrides the database it names (it
    must have the same projection as the run, else the positions would mix two frames G)."""
    root = Path(run_dir)
    for name in RUN_FILES:
        if not (root / name).is_file():
            raise InputFileError(root / name, "missing: not a run folder written by `interkey localize`")
    try:
        meta = json.loads((root / "run.json").read_text(encoding="utf-8"))
        records = [
            _record_from_json(json.loads(line))
            for line in (root / "queries.jsonl").read_text(encoding="utf-8").splitlines()
            if line.strip()
        ]
        poses = _read_kitti_poses(root / "poses.txt")
        source = _read_sources(root / "trajectory.csv", len(poses))
        projection = Projection.from_dict(meta["projection"], source=f"{root / RUN_MARKER} projection")
        db_file = db if db is not None else meta.get("database")
        method = str(meta.get("method", ""))
    except (ValueError, KeyError, TypeError, IndexError, AttributeError, RecursionError) as exc:
        raise InputFileError(root, f"corrupt run folder ({type(exc).__name__}: {clip(str(exc))})") from exc
    n = len(poses)
    bad = next((r for r in records if not (0 <= r.centre < n and 0 <= r.available < n)), None)
    if bad is not None:
        raise InputFileError(
            root / "queries.jsonl", f"query {bad.index} refers to frame {bad.centre} of a run of {len(poses)}"
        )
    if np.any(source < -1):
        raise InputFileError(root / "trajectory.csv", f"frame {int(np.argmax(source < -1))} names query < -1")
    if not db_file and method in LOCALIZERS:
        result = RunResult(queries=tuple(records), poses=poses, source=source, method=method)
        return SavedRun(result, None, meta, projection)
    if not db_file:
        raise InputFileError(root / RUN_MARKER, "names no database; pass --db")
    if not isinstance(db_file, (str, Path)):
        raise InputFileError(root / RUN_MARKER, f"'database' is not a path but {brief(db_file)}")
    bad_source = np.flatnonzero(source >= max(len(records), 1))
    if bad_source.size:
        raise InputFileError(
            root / "trajectory.csv", f"frame {int(bad_source[0])} names query {int(source[bad_source[0]])}"
        )
    database = load_database(db_file)
    if database.projection != projection:
        raise InputFileError(
            db_file, f"was built on another map frame than the run {root} (projection differs)"
        )
    result = RunResult(queries=tuple(records), poses=poses, source=source, method=method or database.method)
    return SavedRun(result, database, meta, projection)


def record_to_json(rec: QueryRecord) -> dict[str, object]:
    """One line of ``queries.jsonl``: positions in metres, angles in radians."""
    cands = []
    for c in rec.candidates:
        entry: dict[str, object] = {
            "rank": c.rank,
            "index": int(c.index),
            "node_id": int(c.node_id),
            "distance": int(c.distance),
            "x": float(c.xy[0]),
            "y": float(c.xy[1]),
            "yaw": float(c.pose.yaw),
            "fit": None if c.fit is None else float(c.fit),
        }
        cands.append(entry)
    out: dict[str, object] = {
        "query": rec.index,
        "keyframe": rec.centre,
        "available_frame": rec.available,
        "detected_L": None if rec.detected is None else [float(v) for v in rec.detected],
        "refined_L": None if rec.T_Lc_I is None else [rec.T_Lc_I.x, rec.T_Lc_I.y],
        "yaw_L": None if rec.T_Lc_I is None else rec.T_Lc_I.yaw,
        "symmetric": rec.symmetric,
        "accepted": rec.accepted,
        "reason": rec.reason,
        "pose_G": None if rec.T_G_Lc is None else [rec.T_G_Lc.x, rec.T_G_Lc.y, rec.T_G_Lc.yaw],
        "candidates": cands,
    }
    return out


def _se2(v: list | None) -> SE2 | None:
    return None if v is None else SE2(float(v[0]), float(v[1]), float(v[2]))


def _record_from_json(d: dict) -> QueryRecord:
    cands = tuple(
        Candidate(
            rank=int(c["rank"]),
            index=int(c["index"]),
            node_id=int(c["node_id"]),
            distance=int(c["distance"]),
            xy=np.array([c["x"], c["y"]], dtype=float),
            pose=SE2(float(c["x"]), float(c["y"]), float(c["yaw"])),
            fit=None if c.get("fit") is None else float(c["fit"]),
        )
        for c in d["candidates"]
    )
    refined = d["refined_L"]
    T_Lc_I = None if refined is None else SE2(float(refined[0]), float(refined[1]), float(d["yaw_L"]))
    detected = None if d["detected_L"] is None else np.asarray(d["detected_L"], dtype=float)
    return QueryRecord(
        index=int(d["query"]),
        centre=int(d["keyframe"]),
        available=int(d["available_frame"]),
        detected=detected,
        T_Lc_I=T_Lc_I,
        symmetric=bool(d["symmetric"]),
        candidates=cands,
        accepted=bool(d["accepted"]),
        T_G_Lc=_se2(d["pose_G"]),
        reason=d["reason"],
    )


def _read_sources(path: Path, n: int) -> np.ndarray:
    """(N,) int64 producing query of every frame from ``trajectory.csv`` (-1: no estimate)."""
    lines = path.read_text(encoding="utf-8").splitlines()[1:]
    if len(lines) != n:
        raise InputFileError(path, f"has {len(lines)} frames, poses.txt {n}")
    cells = [line.split(",")[7] for line in lines]
    return np.array([int(c) if c else -1 for c in cells], dtype=np.int64)


def _read_kitti_poses(path: Path) -> np.ndarray:
    """(N, 3) x, y, yaw from a poses.txt written by :func:`_write_kitti_poses` (NaN rows kept)."""
    T = kitti.read_kitti_poses(path, nan_rows=True)
    return np.column_stack((T[:, 0, 3], T[:, 1, 3], np.arctan2(T[:, 1, 0], T[:, 0, 0])))
