"""Description speed at the paper's size (750 x 750 px imprints), one core.

Times each step of InterKey (mitigation = branches + refined point + refined road + ray casting,
then orientation + encoding) and each method's whole ``describe`` on synthetic junctions, and on
the KITTI 00 map's 39 intersections when the shared data is present. Prints medians.

    .venv/bin/python benchmarks/bench_describe.py [--repeats 30]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from interkey.config import Config
from interkey.describe import describe_mitigated, mitigate_site
from interkey.methods import METHODS, get_method

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests"))
sys.path.insert(0, str(REPO / "benchmarks"))
from synthetic import synthetic_site  # noqa: E402
from timing import median_ms  # noqa: E402

KITTI00 = REPO.parent / "shared" / "data" / "osm" / "osm_context_geojson" / "kitti00_roads.geojson"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=30)
    args = ap.parse_args()
    cfg = Config()
    sites = {
        "T": synthetic_site(np.radians([0, 90, 180])),
        "four-way": synthetic_site(np.radians([0, 80, 180, 270])),
        "plus (4 keypoints)": synthetic_site(np.radians([0, 90, 180, 270])),
    }
    print(f"synthetic junctions, {cfg.image.pixels} px imprints; median of {args.repeats} runs (ms)")
    for name, site in sites.items():
        mit = mitigate_site(site, cfg.describe)
        t_mit = median_ms(lambda site=site: mitigate_site(site, cfg.describe), args.repeats)
        t_enc = median_ms(lambda mit=mit: describe_mitigated(mit, cfg.describe, "all"), args.repeats)
        methods = {m: get_method(m, cfg) for m in METHODS}
        whole = {m: median_ms(lambda x=x, s=site: x.describe(s), args.repeats) for m, x in methods.items()}
        cols = "  ".join(f"{m} {t:6.2f}" for m, t in whole.items())
        print(f"  {name:20s} mitigation {t_mit:6.2f}  orientation+encoding {t_enc:6.2f}  | whole: {cols}")

    if not KITTI00.is_file():
        print(f"(KITTI 00 map not found at {KITTI00})")
        return
    from interkey.database.ikdb import build_database
    from interkey.osm.imprint import map_sites
    from interkey.osm.read import read_map

    data = read_map(KITTI00)
    real = map_sites(data, cfg)
    print(f"KITTI 00 map: {len(real)} intersections")
    for m in METHODS:
        method = get_method(m, cfg)
        reps = max(args.repeats // 10, 3)
        per_site = [median_ms(lambda s=s, method=method: method.describe(s), reps) for s in real]
        t = time.perf_counter()
        db = build_database(data, cfg, method=m)
        total = time.perf_counter() - t
        print(
            f"  {m:12s} describe median {statistics.median(per_site):6.2f} ms/site; "
            f"build_database (imprint + describe) {total:5.2f} s, {len(db)} keypoints"
        )


if __name__ == "__main__":
    main()
