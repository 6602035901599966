"""The database build of a whole map, tile by tile, on one process or on ``dask.distributed`` workers.

:func:`build_tiled` splits the map once (:func:`interkey.database.tiles.split_records`), describes every
tile's owned intersections -- in this process for one worker, on a ``LocalCluster`` of N worker
processes, or on an existing cluster given by its scheduler address -- and merges the tiles by
node id into the :class:`~interkey.database.Database` the one-process build makes, byte for byte
(``docs/scale.md``). Workers of an existing cluster must see the folder the tiles are split into
(``work_dir``, by default beside the output): a shared file system.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, replace
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from ..config import Config
from ..errors import DatabaseError, MapError
from ..geo import Projection
from ..methods import get_method
from ..osm.read import is_building_record, iter_map_records, map_files, map_sha256, no_buildings_message
from ..progress import ProgressFn
from .ikdb import _SITE_ARRAYS, Database, database_from_tables
from .tiles import Split, TileGrid, TileResult, describe_tile, spill_folder, split_records

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class BuildReport:
    """How a tiled build went: ``tiles`` non-empty tiles, ``records`` map records split (roads and
    polygons, counted once), ``split_seconds`` the wall time of the split, ``workers`` processes
    that described the tiles and the peak resident memory of each (MiB, by process id)."""

    tiles: int
    records: int
    split_seconds: float
    workers: int
    peak_rss_mb: dict[int, float]


# ---------------------------------------------------------------------------------------------
# The tiled build
# ---------------------------------------------------------------------------------------------


def build_tiled(
    map_path: str | Path,
    cfg: Config,
    *,
    method: str = "interkey",
    buildings: str | Path | None = None,
    workers: int = 1,
    scheduler: str | None = None,
    work_dir: str | Path | None = None,
    progress: ProgressFn | None = None,
    split_progress: ProgressFn | None = None,
    require_buildings: bool = False,
) -> tuple[Database, BuildReport]:
    """Describe every intersection of the map at ``map_path`` tile by tile (module docstring).

    ``workers`` processes (1: this one, no Dask), or the cluster at ``scheduler``;
    ``cfg.database`` sets the tiling (``overlap_m`` null: 1.25 x the imprint's half size); the
    tiles are split into a temporary folder in ``work_dir`` (default: the system's).
    ``progress(done, total)`` counts tiles, ``split_progress(done, 0)`` the records split.

    The database records the map's building count, the SHA-256 of its file(s)
    (:func:`interkey.osm.read.map_sha256`) and their absolute paths (``map_paths``). A map without
    buildings is built with the warning of :func:`interkey.osm.read.no_buildings_message` (logged
    once the build succeeded), or with
    ``require_buildings`` refused with a :class:`MapError` right after the split, before any tile
    is described."""
    path = Path(map_path)
    source = str(path)
    get_method(method, cfg)
    half = cfg.image.size_m / 2.0
    overlap = 1.25 * half if cfg.database.overlap_m is None else cfg.database.overlap_m
    grid = TileGrid.from_metres(cfg.database.tile_m, overlap, image_half_m=half)
    files = map_files(path, buildings=buildings)
    buildings_file = files[1] if len(files) > 1 else None
    n_buildings = 0
    map_warnings: list[str] = []  # the direct reader's, logged once the build succeeded

    def counted(records: Iterable[Any]) -> Iterator[Any]:
        nonlocal n_buildings
        for rec in records:
            n_buildings += is_building_record(rec)
            yield rec

    with spill_folder(work_dir) as tmp:
        t0 = time.perf_counter()
        records = counted(iter_map_records(path, buildings=buildings, warnings=map_warnings))
        split = split_records(records, grid, Path(tmp), progress=split_progress)
        split_seconds = time.perf_counter() - t0
        if split.roads == 0:
            raise MapError(f"{path}: the map has no roads (no highway ways)")
        if n_buildings == 0 and require_buildings:
            raise MapError(no_buildings_message(path, buildings_file, required=True))
        sha256 = map_sha256(files)
        projection = split.projection(source)
        task = partial(describe_tile, grid=grid, projection=projection, cfg=cfg, method=method, source=source)
        keys = sorted(split.files)
        log.info("%s: %d tiles of %.4f deg, %d worker(s)", source, len(keys), grid.tile_deg, workers)
        results = _run(task, keys, split, workers=workers, scheduler=scheduler, progress=progress)
    db = merge_tiles(
        results, cfg, grid=grid, projection=projection, source=source, method=method,
        map_buildings=n_buildings, map_sha256=sha256,
    )  # fmt: skip
    # Absolute: the map is found again from any folder (Database.map_inputs), ``source`` stays as given.
    db = replace(db, map_paths=tuple(str(f.resolve()) for f in files))
    for text in map_warnings:
        log.warning("%s", text)
    if n_buildings == 0:
        log.warning("%s", no_buildings_message(path, buildings_file))
    peak: dict[int, float] = {}
    for r in results:
        peak[r.worker] = max(peak.get(r.worker, 0.0), r.peak_rss_mb)
    report = BuildReport(len(keys), split.records, split_seconds, workers=len(peak), peak_rss_mb=peak)
    return db, report


def _run(
    task: Any,
    keys: list[tuple[int, int]],
    split: Split,
    *,
    workers: int,
    scheduler: str | None,
    progress: ProgressFn | None,
) -> list[TileResult]:
    paths = [split.files[k] for k in keys]
    if scheduler is None and workers <= 1:
        out = []
        for done, (k, p) in enumerate(zip(keys, paths, strict=True), start=1):
            out.append(task(k, p))
            if progress is not None:
                progress(done, len(keys))
        return out
    from dask.distributed import as_completed

    from ..cluster import cluster_client

    with cluster_client(workers, scheduler=scheduler) as client:
        futures = client.map(task, keys, paths, pure=False)
        out = []
        for done, fut in enumerate(as_completed(futures), start=1):
            out.append(fut.result())
            if progress is not None:
                progress(done, len(keys))
        return out


def merge_tiles(
    results: list[TileResult],
    cfg: Config,
    *,
    grid: TileGrid,
    projection: Projection,
    source: str,
    method: str,
    map_buildings: int | None = None,
    map_sha256: str | None = None,
) -> Database:
    """One database of the tiles' rows, in the one-process order: intersections by node id, the
    keypoints of each in description order (``map_buildings``, ``map_sha256``: the map's, for the
    metadata). A map none of whose tiles has an intersection is a :class:`MapError`, as in the
    one-process build."""
    sites = {k: np.concatenate([r.sites[k] for r in results]) for k in _SITE_ARRAYS} if results else {}
    kps = (
        {k: np.concatenate([r.keypoints[k] for r in results]) for k in results[0].keypoints}
        if results
        else {}
    )
    if not results or len(sites["site_node_id"]) == 0:
        raise MapError(
            f"{source}: the road graph has no intersections (nodes with >= 3 edges) "
            f"with the '{cfg.roads.preset}' road preset"
        )
    sites = {k: np.concatenate([r.sites[k] for r in results]) for k in results[0].sites}
    kps = {k: np.concatenate([r.keypoints[k] for r in results]) for k in results[0].keypoints}
    order = np.argsort(sites["site_node_id"], kind="stable")
    if np.any(np.diff(sites["site_node_id"][order]) == 0):
        raise DatabaseError(f"{source}: an intersection was described by two tiles")  # a tiling bug
    sites = {k: v[order] for k, v in sites.items()}
    korder = np.argsort(kps["node_id"], kind="stable")
    kps = {k: v[korder] for k, v in kps.items()}
    tiles = {"count": len(results), "tile_deg": grid.tile_deg, "overlap_m": grid.overlap_m}
    return database_from_tables(
        sites, kps, cfg, projection=projection, source=source, method=method, tiles=tiles,
        map_buildings=map_buildings, map_sha256=map_sha256,
    )  # fmt: skip
