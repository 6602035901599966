"""Matching variants on town drives: the SAME detected sites of each drive matched under several
``match`` settings, every descriptor method, mean ± std over the seeds.

For each seed, a procedural town (``interkey town --seed SEED``) and a random drive through it
(``SimulatedSequence.random``, simulator seed = town seed, the default world) are simulated once;
each variant then only re-matches and re-localizes the detected sites (a variant that changes
``match`` alone cannot change what is detected). Not the KITTI benchmark sequences: choices made
here are checked there afterwards.

    python -m benchmarks.town_variants [--seeds 100,101,102] [--length 3000] [--json FILE]

Prints, per method, Top-1 / Top-10 / near Top-1 (%), Recall@2 / 5 m (%), the share of frames
with an estimate that lie within 10 m of the truth (fix precision) and the map-error floor.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path
from tempfile import TemporaryDirectory
from typing import Any

import numpy as np

from interkey.config import Config
from interkey.datasets.sim import SimulatedSequence
from interkey.evaluation import accuracy
from interkey.evaluation.spread import mean_std
from interkey.methods import METHODS
from interkey.osm.read import read_map
from interkey.pipeline import detect_queries
from interkey.sim.town import write_town

VARIANTS: dict[str, dict[str, Any]] = {
    "yaw search off (paper)": {"yaw_search_deg": 0.0},
    "yaw search 2.8 deg, 2 steps": {"yaw_search_deg": 2.8, "yaw_search_steps": 2},
    "yaw search 5.6 deg, 4 steps": {"yaw_search_deg": 5.6, "yaw_search_steps": 4},
}
"""Variant name -> the ``match`` keys it sets (on top of the defaults)."""

KEYS = ("recall_top1", "recall_top10", "recall_near_top1", "recall_2m", "recall_5m", "fix_precision_10m")


def fix_precision(errors: np.ndarray, radius_m: float = 10.0) -> float:
    """Share of the frames WITH an estimate whose error is below ``radius_m`` (NaN: none)."""
    e = np.asarray(errors, dtype=float)
    e = e[np.isfinite(e)]
    return float((e < radius_m).mean()) if len(e) else float("nan")


def run_seed(seed: int, length_m: float, variants: dict[str, dict[str, Any]]) -> dict[str, dict[str, dict]]:
    """variant -> method -> figures (fractions) of one town drive."""
    cfg = accuracy.with_seed(Config(), seed)
    with TemporaryDirectory() as tmp:
        data = read_map(write_town(Path(tmp) / "town.osm", seed=seed))
    bundle = accuracy.prepare_map(data, cfg, METHODS)
    seq = SimulatedSequence.random(data, length_m, cfg.sim)
    sites = detect_queries(seq, cfg)
    floor = accuracy.map_floor(seq, bundle.projection, cfg.evaluation.recall_radii_m)
    out: dict[str, dict[str, dict]] = {}
    for name, keys in variants.items():
        vcfg = cfg.replace(match=dataclasses.replace(cfg.match, **keys))
        for method, mr in accuracy.evaluate_sites(seq, sites, bundle, vcfg, extra=floor).items():
            figures = mr.evaluation.to_dict()
            figures["fix_precision_10m"] = fix_precision(mr.evaluation.errors)
            out.setdefault(name, {})[method] = figures
    return out


def table(per_seed: dict[int, dict[str, dict[str, dict]]], method: str) -> str:
    """Markdown rows ``variant | mean ± std`` of :data:`KEYS` (percent) for one method."""
    lines = ["| variant | " + " | ".join(KEYS) + " |", "|---" + "|---:" * len(KEYS) + "|"]
    first = next(iter(per_seed.values()))
    for name in first:
        cells = []
        for key in KEYS:
            m, s = mean_std([100.0 * per_seed[seed][name][method][key] for seed in per_seed])
            cells.append(f"{m:.1f}" + ("" if s is None else f" ± {s:.1f}"))
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="100,101,102", help="town and simulator seeds, comma separated")
    ap.add_argument("--length", type=float, default=3000.0, help="drive length, metres")
    ap.add_argument("--json", type=Path, default=None, help="also write every figure here")
    args = ap.parse_args()
    seeds = [int(s) for s in args.seeds.split(",")]
    per_seed = {}
    for seed in seeds:
        start = time.perf_counter()
        per_seed[seed] = run_seed(seed, args.length, VARIANTS)
        print(f"seed {seed}: {time.perf_counter() - start:.0f} s", flush=True)
    for method in METHODS:
        print(f"\n{method}, town drives of {args.length:.0f} m, seeds {args.seeds}\n")
        print(table(per_seed, method))
    floors = [100.0 * next(iter(per_seed[s].values()))["interkey"]["map_floor_2m"] for s in seeds]
    m, s = mean_std(floors)
    print(f"\nmap-error floor at 2 m: {m:.1f} ± {s or 0.0:.1f} % ({', '.join(f'{f:.1f}' for f in floors)})")
    if args.json is not None:
        args.json.write_text(json.dumps({str(k): v for k, v in per_seed.items()}, indent=1, default=float))


if __name__ == "__main__":
    main()
