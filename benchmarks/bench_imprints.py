"""Throughput of the map side: intersections imprinted per second (target: >= 200 /s on one core
for the KITTI 00 map).

Run ``python -m benchmarks.bench_imprints`` (or ``python benchmarks/bench_imprints.py``) from the
repository root. It times, over ``--repeats`` runs, ``map_sites`` on a map already read (drivable
graph, indices and both imprints of every intersection) and, separately, reading the map; prints
the medians and the machine. Uses the KITTI 00 GeoJSON of ../shared/data when present, else a
procedural town.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
KITTI00 = REPO.parent / "shared" / "data" / "osm" / "osm_context_geojson" / "kitti00_roads.geojson"


def _single_thread() -> None:
    """One core: numerical libraries and OpenCV must not spread over the others."""
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    import cv2

    cv2.setNumThreads(1)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "map", nargs="?", type=Path, default=None, help="map file (default: KITTI 00 or a town)"
    )
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args(argv)
    _single_thread()
    from interkey.config import Config
    from interkey.osm.imprint import map_sites
    from interkey.osm.read import read_map
    from interkey.sim.town import write_town

    path = args.map
    tmp = None
    if path is None:
        if KITTI00.is_file():
            path = KITTI00
        else:
            tmp = tempfile.TemporaryDirectory()
            path = write_town(Path(tmp.name) / "town.osm", seed=0)
    cfg = Config()

    read_times, site_times = [], []
    n = 0
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        data = read_map(path)
        t1 = time.perf_counter()
        n = len(map_sites(data, cfg))
        t2 = time.perf_counter()
        read_times.append(t1 - t0)
        site_times.append(t2 - t1)
    med = statistics.median(site_times)
    print(f"machine: {platform.node()}  {platform.processor() or platform.machine()}  "
          f"{os.cpu_count()} cpus  python {platform.python_version()}  (1 thread)")  # fmt: skip
    print(f"map: {path}  ({n} intersections, M = {cfg.image.pixels} px, {len(data.buildings)} buildings)")
    print(f"read_map: median {statistics.median(read_times) * 1e3:.1f} ms over {args.repeats} runs")
    print(f"map_sites: median {med * 1e3:.1f} ms = {n / med:.0f} intersections/s over {args.repeats} runs")
    if tmp is not None:
        tmp.cleanup()


if __name__ == "__main__":
    main()
