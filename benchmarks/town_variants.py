"""Retrieval variants on town drives: the SAME detected sites of each drive matched under several
settings of the map side and the matcher, every descriptor method, mean ± std over the seeds.

For each seed, a procedural town (``interkey town --seed SEED``) and a random drive through it
(``SimulatedSequence.random``, simulator seed = town seed, the default world) are simulated and
its sites detected once; each variant then re-matches and re-localizes them (a variant may set
``match``, ``localize`` and the map side's sections, whose databases are then built again; it
may not set what decides the detections). Not the KITTI benchmark sequences: choices made here
are checked there afterwards. Studies (``--study``):

* ``orientation``: the orientation refinement off (the paper) / ±2.8° in 2 steps / ±5.6° in 4;
* ``retrievability``: the database of the ``paper`` road preset / of the ``drive`` preset (every
  road a car may use); Recall@TopN over near and over all queries, and the map's intersections.
* ``visibility``: the refined road imprint up to R^o (the paper) / within 30, 25, 20 or 15 m of
  the refined point (``describe.road_reach_m``, both modalities).

    python -m benchmarks.town_variants [--study orientation] [--seeds 100,101,102] [--length 3000]
        [--json FILE]

Prints, per method, Top-1 / Top-10 over all and over near queries (%), Recall@2 / 5 m (%), the
share of frames with an estimate that lie within 10 m of the truth (fix precision), the near
queries and the map's intersections; and the map-error floor.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from tempfile import TemporaryDirectory
from typing import Any

import numpy as np

from interkey.config import Config, with_overrides
from interkey.datasets.sim import SimulatedSequence
from interkey.evaluation import accuracy
from interkey.evaluation.spread import mean_std
from interkey.methods import METHODS
from interkey.osm.read import read_map
from interkey.query import detect_queries
from interkey.sim.town import write_town
from interkey.types import MapData

from . import sensitivity

Variant = dict[str, dict[str, Any]]
"""Section -> key -> value set on top of the defaults."""

STUDIES: dict[str, dict[str, Variant]] = {
    "orientation": {
        "yaw search off (paper)": {"match": {"yaw_search_deg": 0.0}},
        "yaw search 2.8 deg, 2 steps": {"match": {"yaw_search_deg": 2.8, "yaw_search_steps": 2}},
        "yaw search 5.6 deg, 4 steps": {"match": {"yaw_search_deg": 5.6, "yaw_search_steps": 4}},
    },
    "offset": {
        "offset search off (paper)": {"match": {"building_shift_m": 0.0}},
        "buildings shifted 2 m, 8 directions": {"match": {"building_shift_m": 2.0}},
        "buildings shifted 3 m, 8 directions": {"match": {"building_shift_m": 3.0}},
        "buildings shifted 4 m, 8 directions": {"match": {"building_shift_m": 4.0}},
    },
    "retrievability": {
        "paper road preset": {"roads": {"preset": "paper"}},
        "drive road preset": {"roads": {"preset": "drive"}},
    },
    "visibility": {
        "road up to R^o (paper)": {"describe": {"road_reach_m": None}},
        "road within 30 m": {"describe": {"road_reach_m": 30.0}},
        "road within 25 m": {"describe": {"road_reach_m": 25.0}},
        "road within 20 m": {"describe": {"road_reach_m": 20.0}},
        "road within 15 m": {"describe": {"road_reach_m": 15.0}},
    },
}
"""Each study's variants, by name."""

DETECTION_SECTIONS = ("image", "keyframes", "lidar", "sim")
"""Sections that decide the detected sites: a variant may not set them (the sites are shared)."""

KEYS = (
    "recall_top1",
    "recall_top10",
    "recall_near_top1",
    "recall_near_top10",
    "recall_2m",
    "recall_5m",
    "fix_precision_10m",
)
COUNTS = ("queries_near", "intersections")


def fix_precision(errors: np.ndarray, radius_m: float = 10.0) -> float:
    """Share of the frames WITH an estimate whose error is below ``radius_m`` (NaN: none)."""
    e = np.asarray(errors, dtype=float)
    e = e[np.isfinite(e)]
    return float((e < radius_m).mean()) if len(e) else float("nan")


def with_variant(cfg: Config, variant: Variant) -> Config:
    """``cfg`` with the variant's keys set; refuses a variant that would change the detections."""
    for section in variant:
        if section in DETECTION_SECTIONS:
            raise ValueError(f"a variant may not set {section}.*: the detected sites are shared")
    return with_overrides(cfg, variant)


def town_drive(seed: int, length_m: float) -> tuple[Config, MapData, SimulatedSequence]:
    """The defaults seeded by ``seed``, the procedural town of ``seed`` and a random drive of
    ``length_m`` metres through it (simulated with those defaults)."""
    cfg = accuracy.with_seed(Config(), seed)
    with TemporaryDirectory() as tmp:
        data = read_map(write_town(Path(tmp) / "town.osm", seed=seed))
    return cfg, data, SimulatedSequence.random(data, length_m, cfg.sim)


def run_seed(seed: int, length_m: float, variants: dict[str, Variant]) -> dict[str, dict[str, dict]]:
    """variant -> method -> figures (fractions; counts as such) of one town drive."""
    cfg, data, seq = town_drive(seed, length_m)
    sites = detect_queries(seq, cfg)
    floor = accuracy.map_floor(seq, data.projection, cfg.evaluation.recall_radii_m)
    bundles: dict[str, accuracy.MapBundle] = {}  # one per distinct map-side configuration
    out: dict[str, dict[str, dict]] = {}
    for name, variant in variants.items():
        vcfg = with_variant(cfg, variant)
        key = repr([getattr(vcfg, s) for s in sensitivity.DB_SECTIONS])
        if key not in bundles:
            bundles[key] = accuracy.prepare_map(data, vcfg, METHODS)
        bundle = bundles[key]
        for method, mr in accuracy.evaluate_sites(seq, sites, bundle, vcfg, extra=floor).items():
            figures = mr.evaluation.to_dict()
            figures["fix_precision_10m"] = fix_precision(mr.evaluation.errors)
            figures["intersections"] = len(bundle.intersections_xy)
            out.setdefault(name, {})[method] = figures
    return out


def table(per_seed: dict[int, dict[str, dict[str, dict]]], method: str) -> str:
    """Markdown rows ``variant | mean ± std`` of :data:`KEYS` (percent) and :data:`COUNTS` for
    one method."""
    head = (*KEYS, *COUNTS)
    lines = ["| variant | " + " | ".join(head) + " |", "|---" + "|---:" * len(head) + "|"]
    first = next(iter(per_seed.values()))
    for name in first:
        cells = []
        for key in head:
            scale = 1.0 if key in COUNTS else 100.0
            m, s = mean_std([scale * per_seed[seed][name][method][key] for seed in per_seed])
            cells.append(f"{m:.1f}" + ("" if s is None else f" ± {s:.1f}"))
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--study", default="orientation", choices=tuple(STUDIES))
    ap.add_argument("--seeds", default="100,101,102", help="town and simulator seeds, comma separated")
    ap.add_argument("--length", type=float, default=3000.0, help="drive length, metres")
    ap.add_argument("--json", type=Path, default=None, help="also write every figure here")
    args = ap.parse_args()
    seeds = [int(s) for s in args.seeds.split(",")]
    per_seed = {}
    for seed in seeds:
        start = time.perf_counter()
        per_seed[seed] = run_seed(seed, args.length, STUDIES[args.study])
        print(f"seed {seed}: {time.perf_counter() - start:.0f} s", flush=True)
    for method in METHODS:
        print(f"\n{method}, {args.study}, town drives of {args.length:.0f} m, seeds {args.seeds}\n")
        print(table(per_seed, method))
    floors = [100.0 * next(iter(per_seed[s].values()))["interkey"]["map_floor_2m"] for s in seeds]
    m, s = mean_std(floors)
    print(f"\nmap-error floor at 2 m: {m:.1f} ± {s or 0.0:.1f} % ({', '.join(f'{f:.1f}' for f in floors)})")
    if args.json is not None:
        args.json.write_text(json.dumps({str(k): v for k, v in per_seed.items()}, indent=1, default=float))


if __name__ == "__main__":
    main()
