"""InterKey on town drives with the defaults, the paper mode, and the paper mode with the building
persistence filter: what a change of the simulated world does to each, away from the KITTI maps.

For each seed, a procedural town (``interkey town --seed SEED``) and a random drive through it
(simulator seed = town seed, the world of the current defaults) are simulated once; each variant
detects, matches and localizes on it (:func:`interkey.evaluation.accuracy.benchmark_sequence`).

    python -m benchmarks.town_drives [--seeds 100,101,102] [--length 3000] [--json FILE]

Prints, per variant, the mean ± population std over the seeds of Recall@Top1 and Top10 over all
queries and of Recall@5 m over all frames (%), and the mean query and near-query counts.
"""

from __future__ import annotations

import argparse
import json
import statistics
from pathlib import Path

from interkey.config import Config, paper_mode, with_overrides
from interkey.evaluation import accuracy

from .town_variants import town_drive

VARIANTS = ("defaults", "paper", "paper + building persistence")


def variant_config(name: str, base: Config) -> Config:
    """The configuration of one of :data:`VARIANTS` on top of ``base`` (which holds the seed)."""
    if name == "defaults":
        return base
    paper = paper_mode(base)
    if name == "paper":
        return paper
    return with_overrides(paper, {"lidar": {"building_min_keyframes": 3}})


def run_seed(seed: int, length_m: float) -> dict[str, dict[str, float]]:
    """variant -> figures (fractions; counts as such) of one town drive."""
    base, data, seq = town_drive(seed, length_m)
    out = {}
    for name in VARIANTS:
        cfg = variant_config(name, base)
        bundle = accuracy.prepare_map(data, cfg, ("interkey",))
        e = accuracy.benchmark_sequence(seq, bundle, cfg)["interkey"].evaluation
        out[name] = {
            "top1": float(e.recall_topn[0]),
            "top10": float(e.recall_topn[9]),
            "recall_5m": float(e.recall_km[5.0]),
            "queries": int(e.queries),
            "near": int(e.queries_near),
        }
    return out


def table(per_seed: dict[int, dict[str, dict[str, float]]]) -> str:
    """Markdown rows ``variant | Top-1 | Top-10 | Recall@5 m | queries | near`` over the seeds."""

    def cell(values: list[float]) -> str:
        return f"{100 * statistics.mean(values):.1f} ± {100 * statistics.pstdev(values):.1f}"

    lines = ["| variant | Top-1 | Top-10 | Recall@5 m | queries | near |", "|---|---:|---:|---:|---:|---:|"]
    for name in VARIANTS:
        rows = [fig[name] for fig in per_seed.values()]
        lines.append(
            f"| {name} | {cell([r['top1'] for r in rows])} | {cell([r['top10'] for r in rows])} | "
            f"{cell([r['recall_5m'] for r in rows])} | {statistics.mean(r['queries'] for r in rows):.0f} | "
            f"{statistics.mean(r['near'] for r in rows):.0f} |"
        )
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", default="100,101,102", help="comma-separated town (and simulator) seeds")
    ap.add_argument("--length", type=float, default=3000.0, help="drive length, metres")
    ap.add_argument("--json", type=Path, default=None, help="write every seed's figures to this file")
    args = ap.parse_args()
    per_seed = {int(s): run_seed(int(s), args.length) for s in args.seeds.split(",")}
    if args.json is not None:
        args.json.write_text(json.dumps(per_seed, indent=1))
    print(table(per_seed))


if __name__ == "__main__":
    main()
