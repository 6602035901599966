"""The map intersection database (Sec. III-D1): every map intersection described once, saved to one
file.

:func:`build_database` imprints every intersection node of a map (:mod:`interkey.osm.imprint`),
describes it with one descriptor method (:mod:`interkey.methods`; symmetric intersections
give one keypoint per branch) and keeps, per keypoint, its descriptor and its pose in the map
frame G, ``T_G_Y = T_G_S T_S_K``. Intersections without a keypoint are kept in the per-intersection
table with their reason, so a user can see why a node is missing.

File format (schema 2): one file of memory-mapped, checksummed arrays (:mod:`interkey.formats.arrays`),
written atomically. Arrays: the keypoint table ``node_id`` (K,) int64, ``xy`` (K, 2) float64,
``latlon`` (K, 2) float64, ``yaw`` (K,) float64, ``bits`` (K, nbytes) uint8, ``symmetric`` (K,)
bool; the intersection table ``site_node_id`` (I,) int64, ``site_xy`` (I, 2) float64 (node
position in G), ``site_keypoints`` (I,) int32, ``site_branches`` (I,) int32, ``site_reason`` (I,)
unicode ('' when described); and the search layout of :class:`~interkey.database.search.SearchIndex`:
``search_blocks`` (ceil(K / B), W, B) uint64, ``search_perm`` (K,) int64, ``search_xy`` (K, 2)
float64, ``grid_cell_key`` (C,) int64, ``grid_cell_start`` (C + 1,) int64. The header's metadata:
``format`` ("interkey-database"), ``schema_version`` (2), ``method``, ``descriptor_bytes``,
``source``, ``projection`` (:meth:`Projection.to_dict`), ``config`` (:func:`interkey.config.to_dict`
of the resolved configuration), ``grid`` (``cell_m``, ``origin``, ``n_cols``), ``tiles`` (how a
tiled build cut the map, or null), ``map`` (``buildings``: the number of building polygons of the
map, ``sha256``: the SHA-256 of its file(s) at build time; either may be null, and files written
before interkey recorded them have no ``map``: both read as unknown) and ``interkey_version``.
Opening maps the file: the descriptors are read from disk as a query touches them, never loaded
whole. Every structural field and every checksum is checked on opening, and the search layout
against the tables, so a corrupt, truncated or mutated file is a
:class:`~interkey.errors.DatabaseError` naming it.

Schema 1 (one ``.npz`` archive of the two tables and a ``meta`` member, interkey 0.1) is still
read; its search layout is built in memory when the database is opened.
"""

from __future__ import annotations

import json
import logging
import math
import re
from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from .. import __version__
from .. import config as cfgmod
from ..config import Config
from ..errors import DatabaseError, InputFileError, InterkeyError, brief, clip
from ..formats.arrays import is_array_file, read_arrays, write_arrays
from ..formats.npz import read_npz
from ..geo import Projection
from ..methods import METHODS, get_method
from ..osm.read import map_files, map_sha256
from ..progress import ProgressFn
from ..types import MapData, Site
from .search import DEFAULT_CELL_M, SearchIndex, grid_keys

log = logging.getLogger(__name__)

SCHEMA_VERSION = 2
FORMAT = "interkey-database"

_KEYPOINT_ARRAYS = {
    "node_id": (np.int64, 1),
    "xy": (np.float64, 2),
    "latlon": (np.float64, 2),
    "yaw": (np.float64, 1),
    "bits": (np.uint8, 2),
    "symmetric": (np.bool_, 1),
}
_SITE_ARRAYS = {
    "site_node_id": (np.int64, 1),
    "site_xy": (np.float64, 2),
    "site_keypoints": (np.int32, 1),
    "site_branches": (np.int32, 1),
    "site_reason": (np.str_, 1),
}


@dataclass(frozen=True, eq=False)
class Database:
    """Descriptors of the map keypoints of one map and one method.

    Keypoint arrays (K rows, one per keypoint; a symmetric intersection has several):

    * ``node_id`` (K,) int64 -- OSM id of the intersection node.
    * ``xy`` (K, 2) float64 -- refined intersection position, metres, frame G.
    * ``latlon`` (K, 2) float64 -- the same position as WGS84 latitude, longitude (degrees).
    * ``yaw`` (K,) float64 -- characteristic orientation, radians, frame G (0 for Scan Context).
    * ``bits`` (K, nbytes) uint8 -- packed descriptors.
    * ``symmetric`` (K,) bool -- the intersection was judged symmetric (eq. 6).

    Intersection arrays (I rows, one per intersection node of the map): ``site_node_id`` (I,)
    int64, ``site_xy`` (I, 2) float64 node position in G, ``site_keypoints`` (I,) int32,
    ``site_branches`` (I,) int32, ``site_reason`` (I,) str ('' when described).

    ``tiles`` says how a tiled build cut the map (``count``, ``tile_deg``, ``overlap_m``; None for
    a build in one piece); ``map_buildings`` is the number of building polygons of the map and
    ``map_sha256`` the SHA-256 (hex) of its file(s) at build time (None: not known, e.g. a file of
    an older interkey, or a database built from map data in memory, which has no file hash);
    ``search`` is the search layout (:meth:`search_index`).
    """

    method: str
    node_id: np.ndarray
    xy: np.ndarray
    latlon: np.ndarray
    yaw: np.ndarray
    bits: np.ndarray
    symmetric: np.ndarray
    site_node_id: np.ndarray
    site_xy: np.ndarray
    site_keypoints: np.ndarray
    site_branches: np.ndarray
    site_reason: np.ndarray
    projection: Projection
    config: dict[str, Any]
    source: str
    schema_version: int = SCHEMA_VERSION
    tiles: dict[str, Any] | None = None
    map_buildings: int | None = None
    map_sha256: str | None = None
    map_paths: tuple[str, ...] | None = None
    search: SearchIndex | None = field(default=None, repr=False)

    def __len__(self) -> int:
        return len(self.node_id)

    @property
    def nbytes(self) -> int:
        """Bytes per descriptor."""
        return int(self.bits.shape[1])

    def search_index(self) -> SearchIndex:
        """The search layout of the descriptors: the file's, or built (once) for a database made
        in memory or read from a schema-1 file."""
        if self.search is None:
            # A cache on a frozen dataclass: the layout is a function of bits, xy and the config.
            cell = float(self.config.get("database", {}).get("grid_cell_m", DEFAULT_CELL_M))
            object.__setattr__(self, "search", SearchIndex.build(self.bits, self.xy, cell_m=cell))
        assert self.search is not None
        return self.search

    def resolved_config(self) -> Config:
        """The configuration the database was built with."""
        return cfgmod.from_dict(self.config, source=f"{self.source} (database config)")

    def no_keypoint_counts(self) -> dict[str, int]:
        """Intersections without a keypoint, by reason (most frequent first)."""
        reasons = [str(r) for r in self.site_reason if str(r)]
        return dict(Counter(reasons).most_common())

    def map_inputs(self) -> tuple[Path, Path | None] | None:
        """The map file (and the buildings file) to read this database's map from again, or None
        when it is not there: the absolute paths `interkey build-db` recorded (``map_paths``), so
        that a database built with a relative map path finds its map from any folder; for a file
        of an older interkey, ``source`` (relative to the current folder, as it was given). Either
        way :meth:`check_map` then proves the file is the one the database was built from."""
        if self.map_paths:
            files = [Path(p) for p in self.map_paths]
        elif self.source:
            files = [Path(self.source)]
        else:
            return None
        if not files[0].is_file():
            return None
        return files[0], (files[1] if len(files) > 1 else None)

    def check_map(self, path: str | Path, *, buildings: str | Path | None = None) -> None:
        """Refuse the map ``path`` (with its ``buildings`` file, or its GeoJSON sibling) when this
        database recorded the SHA-256 of the map it was built from and these files differ from it:
        a map regenerated after the build, or another map given as ``--map``, would silently change
        the verification and the pictures. A database without the hash (built in memory, or by an
        older version) accepts any map."""
        if self.map_sha256 is None:
            return
        files = map_files(path, buildings=buildings)
        if map_sha256(files) != self.map_sha256:
            raise DatabaseError(
                f"{path}: not the map this database was built from (its SHA-256 differs from the one "
                f"recorded at build time, sha256:{self.map_sha256[:12]}…); rebuild the database with "
                "`interkey build-db` or give the map it was built from"
            )

    def info(self) -> dict[str, str]:
        """Summary as ``key -> value`` strings (what ``interkey db info`` prints).

        ``symmetric_share`` is the share of described intersections judged symmetric (each gives
        one keypoint per branch); ``symmetric_keypoints`` counts their keypoints; ``no_keypoint``
        is the number of intersections without a keypoint, with the counts by reason;
        ``buildings``, ``map_hash`` (``sha256:<hex>``) and ``map_files`` (absolute paths) are the
        map's at build time, ``unknown`` where the file does not say; ``describe.<key>`` the
        describe settings it was built with."""
        n_sites = len(self.site_node_id)
        described = int(np.count_nonzero(self.site_keypoints > 0))
        sym_sites = len(np.unique(self.node_id[self.symmetric]))
        no_kp = self.no_keypoint_counts()
        no_kp_text = ", ".join(f"{k}: {v}" for k, v in no_kp.items()) if no_kp else "none"
        return {
            "method": self.method,
            "schema": str(self.schema_version),
            "source": self.source,
            "intersections": str(n_sites),
            "described": str(described),
            "keypoints": str(len(self)),
            "buildings": "unknown" if self.map_buildings is None else str(self.map_buildings),
            "map_hash": "unknown" if self.map_sha256 is None else f"sha256:{self.map_sha256}",
            "map_files": "unknown" if not self.map_paths else ", ".join(self.map_paths),
            "descriptor_bytes": str(self.nbytes),
            "symmetric_share": f"{sym_sites / described:.3f}" if described else "0.000",
            "symmetric_keypoints": str(int(np.count_nonzero(self.symmetric))),
            "no_keypoint": f"{n_sites - described} ({no_kp_text})",
            "projection": self.projection.proj_string,
            "road_preset": str(self.config.get("roads", {}).get("preset", "")),
            "tiles": _tiles_text(self.tiles),
            "grid_cell_m": f"{self.search_index().cell_m:g}",
            **{f"describe.{k}": _setting_text(v) for k, v in _section(self.config, "describe").items()},
        }

    # -----------------------------------------------------------------------------------------

    def save(self, path: str | Path) -> Path:
        """Write the database to ``path`` atomically, as schema 2 (module docstring); returns the
        path."""
        index = self.search_index()
        meta = {
            "format": FORMAT,
            "schema_version": SCHEMA_VERSION,
            "method": self.method,
            "descriptor_bytes": self.nbytes,
            "source": self.source,
            "projection": self.projection.to_dict(),
            "config": self.config,
            "grid": {"cell_m": index.cell_m, "origin": list(index.origin), "n_cols": index.n_cols},
            "tiles": self.tiles,
            "map": {
                "buildings": self.map_buildings,
                "sha256": self.map_sha256,
                "paths": None if self.map_paths is None else list(self.map_paths),
            },
            "interkey_version": __version__,
        }
        arrays = {name: np.asarray(getattr(self, name)) for name in (*_KEYPOINT_ARRAYS, *_SITE_ARRAYS)}
        arrays["site_reason"] = np.asarray(self.site_reason, dtype=np.str_)
        arrays.update(
            search_blocks=index.blocks,
            search_perm=index.perm,
            search_xy=index.pxy,
            grid_cell_key=index.cell_key,
            grid_cell_start=index.cell_start,
        )
        return write_arrays(path, meta, arrays)


def _section(config: dict[str, Any], name: str) -> dict[str, Any]:
    """One section of a stored configuration ({} where the file has none, or not an object)."""
    section = config.get(name)
    return section if isinstance(section, dict) else {}


def _setting_text(value: Any) -> str:
    """A configuration value as ``interkey config dump`` writes it (YAML scalars)."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, float):
        return f"{value:g}"
    return str(value)


def _tiles_text(tiles: dict[str, Any] | None) -> str:
    if not tiles:
        return "none (built in one piece)"
    return (
        f"{tiles['count']} of {tiles['tile_deg']:g} deg (about {tiles['tile_deg'] * 110_000:.0f} m), "
        f"overlap {tiles['overlap_m']:g} m"
    )


_SEARCH_ARRAYS = ("search_blocks", "search_perm", "search_xy", "grid_cell_key", "grid_cell_start")


def load_database(path: str | Path, *, verify: bool = True) -> Database:
    """Open a database file (schema 2, memory-mapped; or schema 1); a missing, corrupt,
    truncated, mutated or foreign file, or one of another schema version, is a
    :class:`~interkey.errors.DatabaseError` naming the file. ``verify=False`` skips the
    checksums of the arrays (a country's database opens without reading it whole)."""
    p = Path(path)
    if not p.is_file():
        raise DatabaseError(f"{p}: no such database file")
    if not is_array_file(p):
        return _load_schema1(p)
    meta, arrays = read_arrays(p, verify=verify)
    if meta.get("format") != FORMAT:
        raise DatabaseError(f"{p}: not an interkey database")
    if meta.get("schema_version") != SCHEMA_VERSION:
        version = brief(meta.get("schema_version"))
        raise DatabaseError(
            f"{p}: database schema version {version}, this interkey reads versions 1 "
            f"and {SCHEMA_VERSION} (rebuild it with `interkey build-db`)"
        )
    missing = sorted((set(_KEYPOINT_ARRAYS) | set(_SITE_ARRAYS) | set(_SEARCH_ARRAYS)) - set(arrays))
    if missing:
        raise DatabaseError(f"{p}: corrupt database, missing array {missing[0]!r}")
    try:
        db = _assemble(meta, arrays, p)
        search = _search_layout(meta, arrays, db, p)
        tiles = meta.get("tiles")
        if tiles is not None:
            tiles = {"count": int(tiles["count"]), "tile_deg": float(tiles["tile_deg"]),
                     "overlap_m": float(tiles["overlap_m"])}  # fmt: skip
    except _CORRUPT as exc:
        raise DatabaseError(f"{p}: corrupt database ({type(exc).__name__}: {clip(str(exc))})") from exc
    except InterkeyError as exc:  # e.g. a projection centre that is not a latitude, longitude
        raise DatabaseError(f"{p}: corrupt database ({exc})") from exc
    object.__setattr__(db, "search", search)
    object.__setattr__(db, "tiles", tiles)
    return db


# What a well-formed file of nonsense values raises while it is assembled (a metadata value of the
# wrong type, a number beyond a float, an array of the wrong shape).
_CORRUPT = (KeyError, TypeError, ValueError, IndexError, AttributeError, OverflowError)


def _search_layout(meta: dict[str, Any], arrays: dict[str, np.ndarray], db: Database, p: Path) -> SearchIndex:
    """The stored search layout, checked against the tables: the kernels index with it unchecked."""
    grid = meta["grid"]
    cell_m, n_cols = float(grid["cell_m"]), grid["n_cols"]
    origin = (float(grid["origin"][0]), float(grid["origin"][1]))
    n, nbytes = len(db), db.nbytes
    blocks, perm, pxy = arrays["search_blocks"], arrays["search_perm"], arrays["search_xy"]
    keys, start = arrays["grid_cell_key"], arrays["grid_cell_start"]

    def bad(what: str) -> DatabaseError:
        return DatabaseError(f"{p}: corrupt database, search layout: {what}")

    if not (math.isfinite(cell_m) and cell_m > 0 and all(map(math.isfinite, origin))):
        raise bad("grid cell size or origin")
    if type(n_cols) is not int or not 1 <= n_cols < 1 << 31:
        raise bad("grid width")
    w = max(-(-nbytes // 8), 1)
    if blocks.dtype != np.uint64 or blocks.ndim != 3 or blocks.shape[1] != w or blocks.shape[2] < 1:
        raise bad(f"blocks of shape {blocks.shape} dtype {blocks.dtype}")
    if blocks.shape[0] != -(-n // blocks.shape[2]):
        raise bad(f"{blocks.shape[0]} blocks for {n} keypoints")
    if perm.dtype != np.int64 or perm.shape != (n,) or pxy.dtype != np.float64 or pxy.shape != (n, 2):
        raise bad("permutation or positions of the wrong shape")
    if n and (perm.min() < 0 or perm.max() >= n or np.bincount(perm, minlength=n).max() != 1):
        raise bad("the row permutation is not a permutation")
    if not np.array_equal(pxy, db.xy[perm]):
        raise bad("positions differ from the keypoint table")
    if keys.dtype != np.int64 or start.dtype != np.int64 or keys.ndim != 1 or start.shape != (len(keys) + 1,):
        raise bad("grid cells of the wrong shape")
    if start[0] != 0 or start[-1] != n or np.any(np.diff(start) <= 0) or np.any(np.diff(keys) <= 0):
        raise bad("grid cells out of order")
    if n and (keys[0] < 0 or keys[-1] >= n_cols * (1 << 31)):
        raise bad("grid cell keys out of range")
    if not np.array_equal(grid_keys(pxy, origin, cell_m, n_cols), np.repeat(keys, np.diff(start))):
        raise bad("keypoints filed in the wrong grid cells")
    return SearchIndex(nbytes, blocks, perm, pxy, keys, start, origin, cell_m, n_cols)


def _load_schema1(p: Path) -> Database:
    """A schema-1 ``.npz`` database (interkey 0.1)."""
    try:
        members = read_npz(p)
    except InputFileError as exc:
        raise DatabaseError(f"{p}: not a readable interkey database ({exc.problem})") from None
    if "meta" not in members:
        raise DatabaseError(f"{p}: not an interkey database (no metadata)")
    meta = _decode_meta(members["meta"], p)
    version = meta.get("schema_version")
    if version != 1:
        raise DatabaseError(
            f"{p}: database schema version {brief(version)}, this interkey reads versions 1 "
            f"and {SCHEMA_VERSION} (rebuild it with `interkey build-db`)"
        )
    missing = sorted((set(_KEYPOINT_ARRAYS) | set(_SITE_ARRAYS)) - set(members))
    if missing:
        raise DatabaseError(f"{p}: corrupt database, missing array {missing[0]!r}")
    arrays = {name: members[name] for name in (*_KEYPOINT_ARRAYS, *_SITE_ARRAYS)}
    try:
        return _assemble(meta, arrays, p)
    except _CORRUPT as exc:
        raise DatabaseError(f"{p}: corrupt database ({type(exc).__name__}: {clip(str(exc))})") from exc
    except InterkeyError as exc:  # e.g. a projection centre that is not a latitude, longitude
        raise DatabaseError(f"{p}: corrupt database ({exc})") from exc


def _decode_meta(raw: np.ndarray, p: Path) -> dict[str, Any]:
    if raw.dtype != np.uint8 or raw.ndim != 1:
        raise DatabaseError(f"{p}: corrupt database metadata (not a byte array)")
    try:
        meta = json.loads(raw.tobytes().decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
        raise DatabaseError(f"{p}: corrupt database metadata ({clip(str(exc))})") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise DatabaseError(f"{p}: not an interkey database")
    return meta


def _assemble(meta: dict[str, Any], arrays: dict[str, np.ndarray], p: Path) -> Database:
    method = meta["method"]
    if method not in METHODS:
        raise DatabaseError(f"{p}: unknown descriptor method {brief(method)} (known: {', '.join(METHODS)})")
    out: dict[str, np.ndarray] = {}
    for table in (_KEYPOINT_ARRAYS, _SITE_ARRAYS):
        rows = None
        for name, (dtype, ndim) in table.items():
            a = arrays[name]
            if a.ndim != ndim or (np.dtype(dtype).kind != a.dtype.kind):
                raise DatabaseError(
                    f"{p}: corrupt database, array {name!r} has shape {a.shape} dtype {a.dtype}"
                )
            if rows is None:
                rows = len(a)
            elif len(a) != rows:
                raise DatabaseError(
                    f"{p}: corrupt database, array {name!r} has {len(a)} rows, expected {rows}"
                )
            out[name] = a.astype(dtype, copy=False)
    if out["xy"].shape[1:] != (2,) or out["latlon"].shape[1:] != (2,) or out["site_xy"].shape[1:] != (2,):
        raise DatabaseError(f"{p}: corrupt database, positions are not (N, 2)")
    nbytes = meta["descriptor_bytes"]
    if out["bits"].shape[1] != nbytes or isinstance(nbytes, bool):
        raise DatabaseError(
            f"{p}: corrupt database, descriptors have {out['bits'].shape[1]} bytes, not {brief(nbytes)}"
        )
    if not isinstance(meta["config"], dict) or not isinstance(meta["projection"], dict):
        raise DatabaseError(f"{p}: corrupt database metadata (config or projection is not an object)")
    map_buildings, map_sha256, map_paths = _map_meta(meta.get("map"))
    return Database(
        method=method,
        projection=Projection.from_dict(meta["projection"], source="its metadata"),
        config=dict(meta["config"]),
        source=str(meta["source"]),
        schema_version=int(meta["schema_version"]),
        map_buildings=map_buildings,
        map_sha256=map_sha256,
        map_paths=map_paths,
        **out,
    )


_SHA256 = re.compile(r"[0-9a-f]{64}")


def _map_meta(entry: Any) -> tuple[int | None, str | None, tuple[str, ...] | None]:
    """``(buildings, sha256, paths)`` of the metadata's ``map`` entry; absent or null: unknown
    (the caller turns the ``ValueError`` of a malformed entry into a corrupt-database error)."""
    if entry is None:
        return None, None, None
    buildings = entry.get("buildings") if isinstance(entry, dict) else None
    sha256 = entry.get("sha256") if isinstance(entry, dict) else None
    paths = entry.get("paths") if isinstance(entry, dict) else None
    if (
        not isinstance(entry, dict)
        or not (buildings is None or (type(buildings) is int and buildings >= 0))
        or not (sha256 is None or (isinstance(sha256, str) and _SHA256.fullmatch(sha256)))
        or not (paths is None or (isinstance(paths, list) and 1 <= len(paths) <= 2))
        or not all(isinstance(p, str) and p for p in paths or ())
    ):
        raise ValueError(f"map metadata {brief(entry)} is not a building count, a SHA-256 and paths")
    return buildings, sha256, None if paths is None else tuple(paths)


# ---------------------------------------------------------------------------------------------
# Building
# ---------------------------------------------------------------------------------------------


def build_database(
    data: MapData, cfg: Config, *, method: str = "interkey", progress: ProgressFn | None = None
) -> Database:
    """Describe every intersection node of ``data`` (the drivable graph of ``cfg.roads``) with
    ``method`` and collect the keypoints. ``progress(done, total)`` counts intersections. The
    database records the map's building count; map data in memory has no file hash
    (``map_sha256`` None: `interkey build-db` records it)."""
    from ..osm.imprint import MapImprinter  # the map side is needed only to build

    imprinter = MapImprinter(data, cfg)
    log.info("%s: describing %d intersections with %s", data.source, len(imprinter.nodes), method)
    # The imprinter streams the sites (two M x M images each) and reports progress per site.
    db = build_database_from_sites(
        imprinter.sites(None, progress=progress),
        cfg,
        projection=data.projection,
        source=data.source,
        method=method,
    )
    return replace(db, map_buildings=len(data.buildings))


def build_database_from_sites(
    sites: Iterable[Site],
    cfg: Config,
    *,
    projection: Projection,
    source: str,
    method: str = "interkey",
    progress: ProgressFn | None = None,
    total: int | None = None,
) -> Database:
    """The database of already imprinted map sites (``T_ref_S`` = T_G_S, ``node_id`` set).

    ``progress(done, total)`` is called after each site when given (``total`` may be unknown: 0)."""
    site_rows, kp_rows = describe_sites(sites, cfg, method, source, progress=progress, total=total)
    return database_from_tables(site_rows, kp_rows, cfg, projection=projection, source=source, method=method)


def describe_sites(
    sites: Iterable[Site],
    cfg: Config,
    method: str,
    source: str,
    *,
    progress: ProgressFn | None = None,
    total: int | None = None,
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """The intersection table and the keypoint table (without ``latlon``) of map sites, one row
    per site and one per keypoint, in the order of ``sites`` (a tile of a tiled build, or the
    whole map)."""
    desc_method = get_method(method, cfg)
    kp_rows: dict[str, list[Any]] = {k: [] for k in _KEYPOINT_ARRAYS if k != "latlon"}
    site_rows: dict[str, list[Any]] = {k: [] for k in _SITE_ARRAYS}
    for done, site in enumerate(sites, start=1):
        if site.node_id is None:
            raise DatabaseError(f"{source}: a map site has no node id")
        desc = desc_method.describe(site)
        site_rows["site_node_id"].append(int(site.node_id))
        site_rows["site_xy"].append(site.T_ref_S.apply(site.position)[0])
        site_rows["site_keypoints"].append(len(desc.keypoints))
        site_rows["site_branches"].append(desc.branches)
        site_rows["site_reason"].append("" if desc.ok else (desc.reason or "no keypoint"))
        for kp in desc.keypoints:
            T_G_Y = site.T_ref_S @ kp.pose
            kp_rows["node_id"].append(int(site.node_id))
            kp_rows["xy"].append((T_G_Y.x, T_G_Y.y))
            kp_rows["yaw"].append(T_G_Y.yaw)
            kp_rows["bits"].append(np.asarray(kp.bits, dtype=np.uint8))
            kp_rows["symmetric"].append(bool(kp.symmetric))
        if progress is not None:
            progress(done, total or 0)
    kps = {
        "node_id": np.asarray(kp_rows["node_id"], dtype=np.int64),
        "xy": np.asarray(kp_rows["xy"], dtype=np.float64).reshape(-1, 2),
        "yaw": np.asarray(kp_rows["yaw"], dtype=np.float64),
        "bits": np.asarray(kp_rows["bits"], dtype=np.uint8).reshape(-1, desc_method.nbytes),
        "symmetric": np.asarray(kp_rows["symmetric"], dtype=bool),
    }
    table = {
        "site_node_id": np.asarray(site_rows["site_node_id"], dtype=np.int64),
        "site_xy": np.asarray(site_rows["site_xy"], dtype=np.float64).reshape(-1, 2),
        "site_keypoints": np.asarray(site_rows["site_keypoints"], dtype=np.int32),
        "site_branches": np.asarray(site_rows["site_branches"], dtype=np.int32),
        "site_reason": np.asarray(site_rows["site_reason"], dtype=np.str_).reshape(-1),
    }
    return table, kps


def database_from_tables(
    sites: dict[str, np.ndarray],
    kps: dict[str, np.ndarray],
    cfg: Config,
    *,
    projection: Projection,
    source: str,
    method: str,
    tiles: dict[str, Any] | None = None,
    map_buildings: int | None = None,
    map_sha256: str | None = None,
) -> Database:
    """The :class:`Database` of the two tables of :func:`describe_sites` (``latlon`` from ``xy``;
    the other keywords as the fields of :class:`Database`)."""
    xy = kps["xy"]
    if len(xy):
        lat, lon = projection.inverse(xy)
        latlon = np.column_stack((lat, lon))
    else:
        latlon = np.zeros((0, 2))
    return Database(
        method=method, latlon=latlon, projection=projection, config=cfgmod.to_dict(cfg), source=source,
        tiles=tiles, map_buildings=map_buildings, map_sha256=map_sha256, **kps, **sites,
    )  # fmt: skip
