"""The map cut into tiles, for a database build that runs on many processes or machines.

How a map is tiled (``docs/scale.md``):

* **Tiles** are cells of a grid in latitude and longitude (``tile_deg`` degrees a side, cells
  aligned to multiples of it, so a tile's key does not depend on the map): the grid is known
  before the map is read, whereas frame G (centred on the map's bounding box) is known only
  after a whole pass.
* **Ownership**: an intersection node belongs to the tile whose half-open cell holds its
  latitude and longitude -- exactly one tile.
* **Overlap**: a tile also receives everything within ``overlap_m`` metres around its cell
  (converted to degrees conservatively at the cell's pole-ward edge), and every record whole:
  a highway way with any node there comes with all its nodes, a polygon with any vertex there
  comes with all its rings. An owned node's road imprint reaches edges of nodes within the
  imprint's half size (60 m in frame G, whose axes turn against the meridians by at most a few
  degrees: ``overlap_m`` must be at least 1.1 times that), and its building imprint the
  buildings with a vertex there, so every owned intersection is imprinted as in the whole map.
* **Split once**: :func:`split_records` streams the map's records (one pass of pyosmium over an
  OSM file, or the GeoJSON reader) into one spill file per tile, so no worker reads the map.
* **Merge**: tile results are concatenated and ordered by node id, the order of the one-process
  build, and every value is computed by the same functions from the same inputs in frame G of the
  whole map (its projection comes from the same pass), so the database has the same bytes
  whatever the number of workers.
"""

from __future__ import annotations

import json
import logging
import math
import os
import pickle
import re
import resource
import shutil
import socket
import sys
import tempfile
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..config import Config
from ..errors import InterkeyError, MapError
from ..geo import Projection, map_projection
from ..progress import ProgressFn

log = logging.getLogger(__name__)

_DEG_LAT_M = 110_000.0
"""A conservative (short) length of one degree of latitude, metres (it is 110 574 m or more)."""
_DEG_LON_EQ_M = 111_320.0
_MAX_LAT = 85.0
_FLUSH_RECORDS = 50_000


@dataclass(frozen=True)
class TileGrid:
    """The tiling of the world: cells of ``tile_deg`` degrees, ``overlap_m`` metres around each."""

    tile_deg: float
    overlap_m: float

    @staticmethod
    def from_metres(tile_m: float, overlap_m: float, *, image_half_m: float) -> TileGrid:
        """Square-degree cells about ``tile_m`` metres high; ``overlap_m`` at least 1.1 times the
        imprint's half size ``image_half_m`` (module docstring), else an :class:`InterkeyError`."""
        if not tile_m > 0:
            raise InterkeyError(f"tile size must be positive, got {tile_m} m")
        if not overlap_m >= 1.1 * image_half_m:
            raise InterkeyError(
                f"tile overlap {overlap_m} m is less than 1.1 x the imprint's half size ({image_half_m} m)"
            )
        return TileGrid(round(tile_m / _DEG_LAT_M, 9), float(overlap_m))

    def key(self, lat: np.ndarray, lon: np.ndarray) -> np.ndarray:
        """(N, 2) int64 (row, col) = (floor(lat / d), floor(lon / d)) of the owning cells."""
        d = self.tile_deg
        return np.column_stack((np.floor(np.asarray(lat) / d), np.floor(np.asarray(lon) / d))).astype(
            np.int64
        )

    def keys_near(self, lat: np.ndarray, lon: np.ndarray) -> set[tuple[int, int]]:
        """The cells whose extended region (cell + overlap) holds any of the points (degrees),
        or a few more: a record whose bounding box, extended, spans at most 2 x 2 cells gets all
        of them (most records are buildings; more data in a tile changes none of its owned
        intersections), a larger one the cells near each of its points."""
        lat = np.asarray(lat, dtype=np.float64)
        lon = np.asarray(lon, dtype=np.float64)
        if lat.size == 0:
            return set()
        d = self.tile_deg
        dlat = self.overlap_m / _DEG_LAT_M
        lat_lo, lat_hi, lon_lo, lon_hi = (
            float(lat.min()),
            float(lat.max()),
            float(lon.min()),
            float(lon.max()),
        )
        # Metres per degree of longitude at the pole-ward edge of any cell the record may reach.
        edge = min(max(abs(lat_lo), abs(lat_hi)) + d + dlat, _MAX_LAT)
        dlon = self.overlap_m / (_DEG_LON_EQ_M * math.cos(math.radians(edge)) * 0.99)
        r0, r1 = math.floor((lat_lo - dlat) / d), math.floor((lat_hi + dlat) / d)
        c0, c1 = math.floor((lon_lo - dlon) / d), math.floor((lon_hi + dlon) / d)
        if (r1 - r0 + 1) * (c1 - c0 + 1) <= 4:
            return {(r, c) for r in range(r0, r1 + 1) for c in range(c0, c1 + 1)}
        rows0 = np.floor((lat - dlat) / d).astype(np.int64).tolist()
        rows1 = np.floor((lat + dlat) / d).astype(np.int64).tolist()
        cols0 = np.floor((lon - dlon) / d).astype(np.int64).tolist()
        cols1 = np.floor((lon + dlon) / d).astype(np.int64).tolist()
        out: set[tuple[int, int]] = set()
        for a, b, c, e in set(zip(rows0, rows1, cols0, cols1, strict=True)):
            out.update((r, col) for r in range(a, b + 1) for col in range(c, e + 1))
        return out

    def to_dict(self) -> dict[str, float]:
        return {"tile_deg": self.tile_deg, "overlap_m": self.overlap_m}


# ---------------------------------------------------------------------------------------------
# Split
# ---------------------------------------------------------------------------------------------


@dataclass
class Split:
    """The result of :func:`split_records`: one spill file per non-empty tile.

    ``files`` maps a tile key (row, col) to its file; ``lat_range`` / ``lon_range`` are the
    (min, max) degrees of every located node of every record (what frame G is centred on);
    ``roads`` and ``records`` count the highway records and all records read."""

    files: dict[tuple[int, int], Path] = field(default_factory=dict)
    lat_range: tuple[float, float] = (math.inf, -math.inf)
    lon_range: tuple[float, float] = (math.inf, -math.inf)
    roads: int = 0
    records: int = 0

    def projection(self, source: str) -> Projection:
        """Frame G of the whole map: the projection the one-process reader would choose."""
        if not math.isfinite(self.lat_range[0]):
            raise MapError(f"{source}: no node of the map has a location")
        return map_projection(self.lat_range, self.lon_range, source=source)


def record_latlon(record: Any) -> np.ndarray:
    """(N, 2) float64 (lat, lon) of every node of a raw road or polygon record."""
    if hasattr(record, "latlon"):
        return record.latlon
    rings = [r for ext, inners in record.parts for r in (ext, *inners)]
    return np.concatenate(rings) if rings else np.zeros((0, 2))


def split_records(
    records: Iterable[Any], grid: TileGrid, out_dir: Path, *, progress: ProgressFn | None = None
) -> Split:
    """Stream raw map records (:mod:`interkey.osm.read`'s roads and polygons, in reading order)
    into one pickle spill file per tile under ``out_dir``: each record goes, whole, to every tile
    whose extended region holds one of its nodes. Memory is bounded by the flush size.
    ``progress(done, 0)`` counts records, at every flush."""
    split = Split()
    pending: dict[tuple[int, int], list[Any]] = {}
    n_pending = 0
    lat_lo, lat_hi, lon_lo, lon_hi = math.inf, -math.inf, math.inf, -math.inf
    for rec in records:
        ll = record_latlon(rec)
        good = ll[np.isfinite(ll).all(axis=1)]  # what the reader centres frame G on
        if len(good):
            lat_lo, lat_hi = min(lat_lo, float(good[:, 0].min())), max(lat_hi, float(good[:, 0].max()))
            lon_lo, lon_hi = min(lon_lo, float(good[:, 1].min())), max(lon_hi, float(good[:, 1].max()))
        split.records += 1
        if hasattr(rec, "node_ids"):
            split.roads += 1
        for key in grid.keys_near(good[:, 0], good[:, 1]):
            pending.setdefault(key, []).append(rec)
            n_pending += 1
        if n_pending >= _FLUSH_RECORDS:
            _flush(pending, split, out_dir)
            n_pending = 0
            if progress is not None:
                progress(split.records, 0)
    _flush(pending, split, out_dir)
    split.lat_range, split.lon_range = (lat_lo, lat_hi), (lon_lo, lon_hi)
    return split


def _flush(pending: dict[tuple[int, int], list[Any]], split: Split, out_dir: Path) -> None:
    for key, recs in pending.items():
        path = split.files.setdefault(key, out_dir / f"tile_{key[0]}_{key[1]}.pkl")
        try:
            with open(path, "ab") as fh:
                pickle.dump(recs, fh, protocol=pickle.HIGHEST_PROTOCOL)
        except OSError as exc:
            # A write error carries no file name (ENOSPC, EFBIG under `ulimit -f`: Python ignores
            # SIGXFSZ): name the file, and where to split instead.
            raise InterkeyError(
                f"{path}: cannot write the map's tile ({exc.strerror or exc}); free space in "
                f"{out_dir.parent} or give another folder with --work-dir"
            ) from None
    pending.clear()


# ---------------------------------------------------------------------------------------------
# The spill folder: ours, removed on every way out, and found again after a SIGKILL
# ---------------------------------------------------------------------------------------------

SPILL_PREFIX = ".interkey-tiles-"
SPILL_MARKER = "interkey-tiles.json"
"""The file in every spill folder that says whose it is: ``{"kind": "interkey-tiles", "pid",
"host", "start"}`` (``start``: the process's start time in clock ticks since boot, from
``/proc/PID/stat``, so that a reused pid is not taken for the writer)."""
_SPILL_FILE = re.compile(r"tile_-?[0-9]+_-?[0-9]+\.pkl")


@contextmanager
def spill_folder(work_dir: str | Path | None) -> Iterator[Path]:
    """A new spill folder ``.interkey-tiles-XXXX`` in ``work_dir`` (default: the system's
    temporary folder) holding :data:`SPILL_MARKER`, removed when the block ends however it ends
    (an exception, Ctrl-C, SIGTERM, SIGHUP). Folders that earlier builds killed with SIGKILL
    left there are removed first (:func:`remove_stale_spills`)."""
    parent = Path(work_dir) if work_dir is not None else Path(tempfile.gettempdir())
    remove_stale_spills(parent)
    tmp = Path(tempfile.mkdtemp(prefix=SPILL_PREFIX, dir=parent))
    try:
        marker = {"kind": "interkey-tiles", "pid": os.getpid(), "host": socket.gethostname()}
        marker["start"] = _process_start(os.getpid())
        try:
            (tmp / SPILL_MARKER).write_text(json.dumps(marker), encoding="utf-8")
        except OSError as exc:  # a write error names no file (ENOSPC, EFBIG)
            raise InterkeyError(
                f"{tmp / SPILL_MARKER}: cannot write ({exc.strerror or exc}); free space in {parent} "
                "or give another folder with --work-dir"
            ) from None
        yield tmp
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def remove_stale_spills(parent: Path) -> list[Path]:
    """Remove the spill folders in ``parent`` that are provably ours and stale, with one warning
    each; returns them. A folder is removed only when its marker says it was written by an interkey
    build on this host whose process no longer runs (no such pid, or a pid of a process started at
    another time) and it holds nothing but the marker and tile files; anything else is left."""
    removed = []
    try:
        candidates = [p for p in parent.iterdir() if p.name.startswith(SPILL_PREFIX)]
    except OSError:
        return removed
    for folder in candidates:
        owner = _stale_owner(folder)
        if owner is None:
            continue
        shutil.rmtree(folder, ignore_errors=True)
        log.warning(
            "removed %s: the tile folder of an interkey build (pid %d) that no longer runs", folder, owner
        )
        removed.append(folder)
    return removed


def _stale_owner(folder: Path) -> int | None:
    """The pid of the dead build that wrote ``folder``, or None unless that is certain."""
    try:
        if folder.is_symlink() or not folder.is_dir():
            return None
        names = [p.name for p in folder.iterdir()]
        marker = json.loads((folder / SPILL_MARKER).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(marker, dict) or marker.get("kind") != "interkey-tiles":
        return None
    pid, start = marker.get("pid"), marker.get("start")
    if type(pid) is not int or pid <= 0 or marker.get("host") != socket.gethostname():
        return None
    if any(n != SPILL_MARKER and not _SPILL_FILE.fullmatch(n) for n in names):
        return None
    if _process_alive(pid) and (start is None or _process_start(pid) in (None, start)):
        return None
    return pid


def _process_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # another user's process: alive
        return True
    return True


def _process_start(pid: int) -> int | None:
    """Start time of process ``pid`` in clock ticks since boot (Linux ``/proc``), or None."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    # The command name (field 2) is in parentheses and may hold spaces; field 22 is the start.
    fields = stat[stat.rfind(")") + 2 :].split()
    return int(fields[19]) if len(fields) > 19 and fields[19].isdigit() else None


def read_spill(path: Path) -> Iterator[Any]:
    """The records of one spill file, in the order they were split."""
    with open(path, "rb") as fh:
        while True:
            try:
                yield from pickle.load(fh)
            except EOFError:
                return


# ---------------------------------------------------------------------------------------------
# One tile (runs on a worker)
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class TileResult:
    """The owned intersections of one tile, in ascending node id, and their keypoints (rows of
    :data:`interkey.database` tables, keypoints of a site consecutive and in description order).
    ``peak_rss_mb`` is the peak resident memory of the process ``worker`` (its id) after the tile."""

    key: tuple[int, int]
    sites: dict[str, np.ndarray]
    keypoints: dict[str, np.ndarray]
    peak_rss_mb: float
    worker: int


TileFn = Callable[[tuple[int, int], Path], TileResult]


def peak_rss_mb() -> float:
    """Peak resident memory of this process, MiB (``ru_maxrss`` is KiB on Linux, bytes on macOS)."""
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return rss / (1024.0 * 1024.0) if sys.platform == "darwin" else rss / 1024.0


def describe_tile(
    key: tuple[int, int],
    path: Path,
    *,
    grid: TileGrid,
    projection: Projection,
    cfg: Config,
    method: str,
    source: str,
) -> TileResult:
    """Imprint and describe the intersections that tile ``key`` owns, from its spill file."""
    from ..osm.imprint import MapImprinter
    from ..osm.read import assemble_records
    from .ikdb import describe_sites

    records = list(read_spill(path))
    roads = [r for r in records if hasattr(r, "node_ids")]
    owned = np.empty(0, dtype=np.int64)
    imprinter = None
    if roads:
        try:
            imprinter = MapImprinter(assemble_records(records, projection, source=source), cfg)
        except MapError:
            imprinter = None  # no road segment, no drivable road or no intersection in this tile
    if imprinter is not None:
        ids = imprinter.node_ids
        lat, lon = _node_latlon(roads, ids)
        mine = (grid.key(lat, lon) == np.asarray(key)).all(axis=1)
        owned = np.sort(ids[mine])
    sites, kps = describe_sites(
        imprinter.sites(owned.tolist()) if len(owned) else iter(()), cfg, method, source
    )
    return TileResult(key, sites, kps, peak_rss_mb(), os.getpid())


def _node_latlon(roads: list[Any], node_ids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(lat, lon) degrees of ``node_ids`` as the reader takes them: the first occurrence in the
    roads ordered by OSM id (every road through an owned node is in its tile, so each tile that
    holds a node finds the same value)."""
    roads = sorted(roads, key=lambda r: r.osm_id)
    ids = np.concatenate([r.node_ids for r in roads])
    ll = np.concatenate([r.latlon for r in roads])
    ok = np.isfinite(ll).all(axis=1)
    uniq, first = np.unique(ids[ok], return_index=True)
    pos = np.searchsorted(uniq, node_ids)
    ll = ll[ok][first[pos]]
    return ll[:, 0], ll[:, 1]
