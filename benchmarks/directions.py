"""Issue 12's directions on / off on the KITTI-on-OSM benchmark (accuracy, not speed): InterKey's
sites of each (sequence, seed) detected ONCE per distinct detection setting and then matched and
localized under every variant of :data:`VARIANTS` (each one direction set back to the paper's
behaviour, or an optional one switched on), so that the rows differ only by the setting they
name. Most variants share the defaults' sites; one that sets a section of
:data:`~benchmarks.town_variants.DETECTION_SECTIONS` (the road labels) gets its own.

    python -m benchmarks.directions [--sequences 00,02,...] [--seeds 0,1,2] [--workers 1]
        [--only TEXT ...] [--out DIR] [--resume]

``--only TEXT`` (repeatable) runs the defaults and the variants whose name contains one of the
texts, e.g. ``--only "eq. 3" --only "verification off"``: a few rows in a fraction of the time.
Every finished (sequence, seed) job is kept beside ``DIR`` until the study completes; ``--resume``
after an interrupt runs only the missing ones (:mod:`benchmarks.resumable`).

Protocol (say it next to the numbers): simulated LiDAR along the real KITTI poses over the real
OSM maps, the default (calibrated) world seeded by each ``--seeds`` value, InterKey only. Per
variant and seed: Recall@Top1 / Top10 (plain mean over sequences, as Table III), Recall@2 / 5 m
(frame-weighted, as Table IV) and the fix precision (frames with an estimate within 10 m of the
truth over all frames with an estimate, pooled over the sequences); then mean ± std (ddof 1) over
the seeds. Writes ``DIR/directions.json`` and ``DIR/directions.md``.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

import numpy as np

from interkey.config import Config, with_overrides
from interkey.datasets.sim import SimulatedSequence
from interkey.evaluation import accuracy as bm
from interkey.evaluation import metrics, report
from interkey.evaluation.jobcache import job_key
from interkey.evaluation.spread import mean_std
from interkey.fileio import atomic_write_text
from interkey.query import detect_queries

from .bench_sim import machine
from .resumable import finished, map_resumable, settings_digest
from .sensitivity import DB_SECTIONS, REPO
from .town_variants import DETECTION_SECTIONS, Variant

METHOD = "interkey"

DEFAULTS = "defaults (every direction kept)"
"""The row of the defaults, always run."""

VARIANTS: dict[str, Variant] = {
    DEFAULTS: {},
    "parking counts as road (before the parking change)": {"lidar": {"road_labels": (40, 44, 60)}},
    "geometric verification off (dir. 6)": {"match": {"verify_geometry": False}},
    "verification without the descriptor fallback": {"match": {"verify_fallback": False}},
    "landmark memory off (each window alone)": {"match": {"landmark_memory": 0}},
    "orientation refinement off (dir. 3)": {"match": {"yaw_search_deg": 0.0}},
    "offset search off (buildings not shifted against the road)": {"match": {"building_shift_m": 0.0}},
    "registration off (dir. 5)": {"register": {"enabled": False}},
    "lost-track rule off": {"register": {"lost_after": 0}},
    "hold rule off (restart at once)": {"register": {"restart_after_m": 0.0}},
    "sequential verification on (dir. 4)": {"localize": {"verification": "sequence"}},
    "road up to R^o = 40 m (dir. 1 off)": {"describe": {"road_reach_m": None}},
    "branches in any direction (eq. 3's, the paper)": {"describe": {"branch_max_angle_deg": None}},
    "eq. 3 along nearly parallel lines (the paper)": {"describe": {"min_crossing_angle_deg": 0.0}},
    "eq. 3's map lines through the whole branches' centroids (the paper)": {
        "describe": {"map_line_reach_m": None}
    },
    "road surface opened with a 1 m disk (before the driveway change)": {"lidar": {"opening_radius_m": 1.0}},
    "no ground veto (before the veto change)": {"lidar": {"veto_labels": ()}},
    "far detections on the vehicle's imprints (before the far-detection change)": {
        "lidar": {"recentre_beyond_m": None}
    },
    "paper-preset database (dir. 2 off)": {"roads": {"preset": "paper"}},
    "paper (preset, refinement, verification, registration, agreeing fixes off)": {
        "roads": {"preset": "paper"},
        "match": {"yaw_search_deg": 0.0, "building_shift_m": 0.0, "verify_geometry": False},
        "register": {"enabled": False},
        "localize": {"min_agreeing": 1},
    },
}
"""Each variant's changes to the defaults (section -> key -> value)."""

KEYS = ("recall_top1", "recall_top10", "recall_2m", "recall_5m", "fix_precision_10m", "estimated")


def selected(only: list[str] | None) -> dict[str, Variant]:
    """The variants to run: all of :data:`VARIANTS` when ``only`` is empty, else the defaults and
    every variant whose name contains one of the texts of ``only`` (case-sensitive). A text that
    names no variant is a ``ValueError`` naming it."""
    if not only:
        return dict(VARIANTS)
    for text in only:
        if not any(text in name for name in VARIANTS):
            raise ValueError(f"--only {text!r} names no variant of benchmarks.directions")
    return {n: v for n, v in VARIANTS.items() if n == DEFAULTS or any(t in n for t in only)}


def _job(
    job: tuple[str, int], *, maps: dict, data_dir: Path, variants: dict[str, Variant]
) -> dict[str, dict[str, Any]]:
    """One (sequence, seed): variant -> InterKey's per-sequence figures, plus the pooled counts
    ``frames_estimated`` and ``frames_within_10m``, for ``variants`` (:func:`selected`)."""
    sequence, seed = job
    base = bm.with_seed(Config(), seed)
    data = maps[sequence]
    seq = SimulatedSequence.kitti(data, data_dir, sequence, base.sim, name=sequence)
    floor = bm.map_floor(seq, data.projection, base.evaluation.recall_radii_m)
    bundles: dict[str, bm.MapBundle] = {}
    detected: dict[str, list] = {}  # one detection per distinct detection setting
    out: dict[str, dict[str, Any]] = {}
    for name, variant in variants.items():
        cfg = with_overrides(base, variant)
        key = repr([getattr(cfg, s, None) for s in DB_SECTIONS])
        if key not in bundles:
            bundles[key] = bm.prepare_map(data, cfg, (METHOD,))
        det_key = repr([getattr(cfg, s) for s in DETECTION_SECTIONS])
        if det_key not in detected:
            detected[det_key] = detect_queries(seq, cfg)
        run = bm.evaluate_sites(seq, detected[det_key], bundles[key], cfg, extra=floor)[METHOD]
        figures = run.evaluation.to_dict()
        err = np.asarray(run.evaluation.errors, dtype=float)
        figures["frames_estimated"] = int(np.isfinite(err).sum())
        figures["frames_within_10m"] = int((err[np.isfinite(err)] <= 10.0).sum())
        out[name] = figures
    return out


def seed_figures(by_seq: dict[str, dict[str, Any]]) -> dict[str, float]:
    """One variant's figures of one seed over its sequences (percent): Table III's plain mean of
    Recall@TopN, Table IV's frame-weighted Recall@K m, the pooled fix precision and the share of
    frames with an estimate."""
    match = metrics.average_matching(by_seq)
    loc = metrics.average_localization(by_seq)
    estimated = sum(r["frames_estimated"] for r in by_seq.values())
    within = sum(r["frames_within_10m"] for r in by_seq.values())
    frames = sum(int(r["frames"]) for r in by_seq.values())
    return {
        "recall_top1": 100.0 * match["recall_top1"],
        "recall_top10": 100.0 * match["recall_top10"],
        "recall_2m": 100.0 * loc["recall_2m"],
        "recall_5m": 100.0 * loc["recall_5m"],
        "fix_precision_10m": 100.0 * within / estimated if estimated else float("nan"),
        "estimated": 100.0 * estimated / frames if frames else float("nan"),
    }


def render(per_seed: dict[int, dict[str, dict[str, float]]]) -> str:
    """Markdown table: variant | mean ± std over the seeds of :data:`KEYS`."""
    lines = ["| variant | " + " | ".join(KEYS) + " |", "|---" + "|---:" * len(KEYS) + "|"]
    names = next(iter(per_seed.values())).keys() if per_seed else ()
    for name in [n for n in VARIANTS if n in names]:
        cells = []
        for k in KEYS:
            m, s = mean_std([per_seed[seed][name][k] for seed in per_seed])
            cells.append(f"{m:.1f}" + ("" if s is None else f" ± {s:.1f}"))
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--sequences", default=",".join(bm.PAPER_SEQUENCES))
    p.add_argument("--seeds", default="0,1,2")
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--data", type=Path, default=REPO.parent / "shared" / "data")
    p.add_argument("--out", type=Path, default=Path("out/directions"))
    p.add_argument("--only", action="append", help="run the defaults and the variants naming this text")
    p.add_argument(
        "--resume",
        action="store_true",
        help="reuse the (sequence, seed) jobs an interrupted run of the same variants kept",
    )
    args = p.parse_args()
    try:
        variants = selected(args.only)
    except ValueError as exc:
        p.error(str(exc))
    sequences = [s for s in args.sequences.split(",") if s]
    seeds = [int(s) for s in args.seeds.split(",") if s]
    root = bm.check_data_dir(args.data, sequences)
    print(machine(), flush=True)
    start = time.perf_counter()
    maps = {s: bm.load_benchmark_map(root, s) for s in sequences}
    # Longest drives first, so that no worker is left with a long one at the end.
    jobs = bm.longest_first([(s, seed) for seed in seeds for s in sequences], root)
    key = {**job_key(Config(), methods=(METHOD,), data_dir=root), "variants": settings_digest(variants)}
    done = map_resumable(
        _job, jobs, out=args.out, key=key, resume=args.resume, workers=args.workers,
        shared={"maps": maps, "data_dir": root, "variants": variants},
        progress=lambda d, t: print(f"  {d}/{t} jobs, {time.perf_counter() - start:.0f} s", flush=True),
    )  # fmt: skip
    raw: dict[int, dict[str, dict[str, dict[str, Any]]]] = {}
    for (s, seed), figures in zip(jobs, done, strict=True):
        for name, f in figures.items():
            raw.setdefault(seed, {}).setdefault(name, {})[s] = f
    per_seed = {seed: {name: seed_figures(by_seq) for name, by_seq in v.items()} for seed, v in raw.items()}
    wall = time.perf_counter() - start
    head = (
        f"directions on / off: InterKey, simulated LiDAR on the real OSM maps and KITTI poses, "
        f"calibrated world, seeds {args.seeds}, sequences {', '.join(sequences)}; mean ± std over "
        f"the seeds; {bm.format_seconds(wall)} on {args.workers} worker(s)\n\n"
    )
    table = render(per_seed)
    args.out.mkdir(parents=True, exist_ok=True)
    report.write_results_json(args.out / "directions.json", {"per_seed": per_seed, "raw": raw})
    atomic_write_text(args.out / "directions.md", head + table + "\n")
    finished(args.out)
    print(head + table)


if __name__ == "__main__":
    main()
