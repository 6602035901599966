"""Database build speed: the same region map built on one process and on two ``dask.distributed``
workers; both databases must be the same bytes.

Writes a seeded region of ``--tiles`` towns (``interkey town --tiles``; cached in the work folder),
then times ``build_tiled`` with 1 and with 2 workers (wall clock, map split and merge included)
and prints ``key: value`` lines: ``intersections``, ``seconds_1_worker``, ``seconds_2_workers``,
``speedup``, ``peak_rss_mb_per_worker`` (the largest peak resident memory of a worker process in
the 2-worker build), ``identical``, and the machine.

    .venv/bin/python -m benchmarks.bench_build [--tiles 8x8] [--tile-m 2000] [--work DIR]
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

from interkey.config import Config, DatabaseConfig
from interkey.database.build import build_tiled
from interkey.sim.region import parse_tiles, write_region


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tiles", default="8x8", help="towns, ROWSxCOLS (45x45: ~110 000 intersections)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--tile-m", type=float, default=DatabaseConfig().tile_m)
    ap.add_argument("--work", type=Path, default=Path(tempfile.gettempdir()) / "interkey-bench-build")
    args = ap.parse_args()
    rows, cols = parse_tiles(args.tiles)
    args.work.mkdir(parents=True, exist_ok=True)
    region = args.work / f"region_{rows}x{cols}_seed{args.seed}.osm.pbf"
    if not region.is_file():
        write_region(region, (rows, cols), args.seed)
    cfg = Config(database=DatabaseConfig(tile_m=args.tile_m))
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"load {os.getloadavg()[0]:.2f}")  # fmt: skip
    print(f"map: {region} ({region.stat().st_size / 1e6:.1f} MB)")
    timings, dbs, reports = {}, {}, {}
    for workers in (1, 2):
        t0 = time.perf_counter()
        dbs[workers], reports[workers] = build_tiled(region, cfg, workers=workers)
        timings[workers] = time.perf_counter() - t0
        out = args.work / f"db_{workers}.ikdb"
        dbs[workers].save(out)
    same = (args.work / "db_1.ikdb").read_bytes() == (args.work / "db_2.ikdb").read_bytes()
    print(f"tiles: {reports[1].tiles}")
    print(f"records: {reports[1].records}")
    print(f"split_seconds: {reports[1].split_seconds:.1f}")
    print(f"intersections: {len(dbs[1].site_node_id)}")
    print(f"keypoints: {len(dbs[1])}")
    print(f"seconds_1_worker: {timings[1]:.1f}")
    print(f"seconds_2_workers: {timings[2]:.1f}")
    print(f"speedup: {timings[1] / timings[2]:.2f}")
    print(f"peak_rss_mb_per_worker: {max(reports[2].peak_rss_mb.values()):.0f}")
    print(f"peak_rss_mb_1_worker: {max(reports[1].peak_rss_mb.values()):.0f}")
    print(f"intersections_per_second_1_worker: {len(dbs[1].site_node_id) / timings[1]:.1f}")
    print(f"identical: {same}")
    print(f"load_after: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
