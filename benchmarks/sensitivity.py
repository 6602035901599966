"""Accuracy sensitivity on the KITTI-on-OSM benchmark (not a speed measurement): InterKey's
Recall@TopN and Recall@K m against each discrepancy and noise parameter of the simulated world
(off / default / twice the default), and what each of the project's additions to the paper is
worth (each set back to the paper's behaviour alone, and all of them together).

    .venv/bin/python -m benchmarks.sensitivity --study world|additions [--sequences 00,02,...]
        [--seed 0] [--methods interkey] [--workers 2] [--out DIR] [--resume]

Protocol (say it next to the numbers): one simulator seed (``--seed``), the benchmark's eight
sequences (``--sequences``), InterKey only unless ``--methods`` says otherwise, everything else
the defaults. The databases are built once per distinct describe configuration; the jobs
(variant x sequence) run on ``--workers`` processes. Writes ``DIR/<study>.json`` (every
variant's per-sequence and averaged figures) and ``DIR/<study>.md`` (the table) and prints the
table. Nothing here is tuned: the study measures the defaults, it does not choose them. Every
finished job is kept beside ``DIR/<study>`` until the study completes; ``--resume`` after an
interrupt runs only the missing ones (:mod:`benchmarks.resumable`).
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from interkey import config as cfgmod
from interkey.config import Config, SimConfig
from interkey.evaluation import accuracy as bm
from interkey.evaluation import metrics, report
from interkey.evaluation.jobcache import job_key
from interkey.fileio import atomic_write_text
from interkey.sim.world.discrepancy import DISCREPANCY_KEYS

from .bench_sim import machine
from .resumable import finished, map_resumable, settings_digest

REPO = Path(__file__).resolve().parents[1]

WORLD = (
    *DISCREPANCY_KEYS,
    "label_error_scale",
    "label_error_persistence",
    "range_noise_m",
    "odometry_drift",
    "odometry_heading_walk_deg",
)
"""The world's discrepancy and noise parameters (``sim.*``) that the world study varies, where
the configuration has them."""

SPACINGS = ("driveway_spacing_m",)
"""Parameters where "twice" means twice as many (half the spacing) and "off" is 0."""

ADDITIONS = (
    ("junction radius", {"lidar": {"junction_radius_m": None}}),
    ("junction refinement", {"lidar": {"refine_outer_m": None}}),
    ("spur pruning", {"lidar": {"spur_length_m": 0.0}}),
    ("3 m opening", {"lidar": {"opening_radius_m": 1.0}}),
    ("ground veto", {"lidar": {"veto_labels": ()}}),
    ("hole filling", {"lidar": {"hole_area_m2": 0.0}}),
    ("building height filter", {"lidar": {"building_min_height_m": None}}),
    ("building persistence", {"lidar": {"building_min_keyframes": 1}}),
    ("footprint fill", {"lidar": {"fill_footprint": False}}),
    ("imprints re-made around a far detection", {"lidar": {"recentre_beyond_m": None}}),
    ("map keypoints in every branch orientation", {"describe": {"map_orientations": "characteristic"}}),
    ("every-branch query", {"match": {"query_orientations": "characteristic"}}),
    ("orientation refinement", {"match": {"yaw_search_deg": 0.0}}),
    ("offset search", {"match": {"building_shift_m": 0.0}}),
    ("distinct candidates", {"match": {"distinct_candidates": False}}),
    ("ratio test", {"match": {"ratio": None}}),
    ("geometric verification", {"match": {"verify_geometry": False}}),
    ("landmark memory", {"match": {"landmark_memory": 0}}),
    ("agreeing fixes", {"localize": {"min_agreeing": 1}}),
    ("registration between intersections", {"register": {"enabled": False}}),
    ("drive-preset database", {"roads": {"preset": "paper"}}),
    ("road within 20 m", {"describe": {"road_reach_m": None}}),
    ("branches run outward", {"describe": {"branch_max_angle_deg": None}}),
    ("eq. 3 only where lines cross", {"describe": {"min_crossing_angle_deg": 0.0}}),
    ("eq. 3's map lines through the branches' first 25 m", {"describe": {"map_line_reach_m": None}}),
)
"""Each addition to the paper and the setting that restores the paper's behaviour."""

DB_SECTIONS = ("image", "roads", "describe", "baselines", "database")
"""Sections that decide the databases: variants that change them get their own."""


def merged(base: Mapping[str, Any], overrides: Mapping[str, Mapping[str, Any]]) -> Config:
    """``base`` (a config dict) with ``overrides`` (section -> key -> value) applied."""
    d = {k: dict(v) if isinstance(v, Mapping) else v for k, v in base.items()}
    for section, kv in overrides.items():
        d[section].update(kv)
    return cfgmod.from_dict(d, source="sensitivity variant")


def world_variants(base: Config) -> list[tuple[str, dict[str, dict[str, Any]]]]:
    """``default``, then per world parameter ``<key> off`` and ``<key> x2``."""
    sim = base.sim
    fields = {f.name: f for f in dataclasses.fields(SimConfig)}
    out: list[tuple[str, dict[str, dict[str, Any]]]] = [("default", {})]
    for key in WORLD:
        if key not in fields:
            continue
        value = getattr(sim, key)
        top = fields[key].metadata.get("max", float("inf"))
        twice = value / 2 if key in SPACINGS else min(2 * value, top)
        out.append((f"{key} off", {"sim": {key: 0.0 if isinstance(value, float) else 0}}))
        out.append((f"{key} x2", {"sim": {key: twice}}))
    return out


def addition_variants() -> list[tuple[str, dict[str, dict[str, Any]]]]:
    """``all additions (defaults)``, each addition alone set to the paper's, and all of them."""
    paper: dict[str, dict[str, Any]] = {}
    for _, o in ADDITIONS:
        for section, kv in o.items():
            paper.setdefault(section, {}).update(kv)
    return [
        ("all additions (defaults)", {}),
        *((f"without {name}", o) for name, o in ADDITIONS),
        ("paper (all additions off)", paper),
    ]


def _job(job: tuple[str, str], *, bundles: dict, configs: dict, data_dir: Path, seed: int) -> dict:
    """One (variant, sequence): every method's per-sequence figures (``to_dict``)."""
    variant, sequence = job
    cfg = configs[variant]
    runs = bm.benchmark_job((sequence, seed), bundles=bundles[variant], data_dir=data_dir, cfg=cfg)
    return {m: r.evaluation.to_dict() for m, r in runs.items()}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--study", default="world", help="world, additions")
    p.add_argument("--sequences", default=",".join(bm.PAPER_SEQUENCES))
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--methods", default="interkey")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--data", type=Path, default=REPO.parent / "shared" / "data")
    p.add_argument("--out", type=Path, default=Path("out/sensitivity"))
    p.add_argument(
        "--resume",
        action="store_true",
        help="reuse the (variant, sequence) jobs an interrupted run of the same study kept",
    )
    args = p.parse_args()
    base = Config()
    base_dict = cfgmod.to_dict(base)
    variants = world_variants(base) if args.study == "world" else addition_variants()
    sequences = [s for s in args.sequences.split(",") if s]
    methods = tuple(m for m in args.methods.split(",") if m)
    root = bm.check_data_dir(args.data, sequences)
    print(machine())
    start = time.perf_counter()
    configs = {name: merged(base_dict, o) for name, o in variants}
    maps = {s: bm.load_benchmark_map(root, s) for s in sequences}
    bundles: dict[str, dict[str, bm.MapBundle]] = {}
    built: dict[str, dict[str, bm.MapBundle]] = {}
    for name, cfg in configs.items():
        key = repr([getattr(cfg, s, None) for s in DB_SECTIONS])
        if key not in built:
            by_map: dict[str, bm.MapBundle] = {}
            built[key] = {}
            for s in sequences:
                m = bm.SEQUENCE_MAP[s]
                if m not in by_map:
                    by_map[m] = bm.prepare_map(maps[s], cfg, methods)
                built[key][s] = by_map[m]
        bundles[name] = built[key]
    jobs = [(name, s) for name, _ in variants for s in sequences]
    print(
        f"{len(variants)} variants x {len(sequences)} sequences = {len(jobs)} jobs on {args.workers} workers"
    )
    settings = (args.study, args.seed, methods, [(name, cfgmod.to_dict(c)) for name, c in configs.items()])
    key = {**job_key(base, methods=methods, data_dir=root), "variants": settings_digest(settings)}
    done = map_resumable(
        _job, jobs, out=args.out / args.study, key=key, resume=args.resume, workers=args.workers,
        shared={"bundles": bundles, "configs": configs, "data_dir": root, "seed": args.seed},
        progress=lambda d, t: print(f"  {d}/{t} jobs, {time.perf_counter() - start:.0f} s", flush=True),
    )  # fmt: skip
    per: dict[str, dict[str, dict[str, dict]]] = {}
    for (name, s), figures in zip(jobs, done, strict=True):
        for m, d in figures.items():
            per.setdefault(name, {}).setdefault(m, {})[s] = d
    results: dict[str, Any] = {"study": args.study, "seed": args.seed, "sequences": sequences, "variants": {}}
    for name, o in variants:
        results["variants"][name] = {"overrides": o, "methods": {}}
        for m, by_seq in per[name].items():
            avg = metrics.average_matching(by_seq)
            avg.update(metrics.average_localization(by_seq))
            results["variants"][name]["methods"][m] = {"average": avg, "sequences": by_seq}
    wall = time.perf_counter() - start
    results["wall_s"] = round(wall, 1)
    table = render(results, methods)
    args.out.mkdir(parents=True, exist_ok=True)
    report.write_results_json(args.out / f"{args.study}.json", results)
    head = (
        f"{args.study} study: seed {args.seed}, sequences {', '.join(sequences)}, "
        f"{len(jobs)} jobs in {bm.format_seconds(wall)} on {args.workers} workers\n\n"
    )
    atomic_write_text(args.out / f"{args.study}.md", head + table)
    finished(args.out / args.study)
    print(head + table)


def render(results: Mapping[str, Any], methods: tuple[str, ...]) -> str:
    """The study as a Markdown table: per variant and method the averages (%) and the change of
    Recall@Top1 and Recall@5 m against the first variant (the defaults)."""
    variants = results["variants"]
    first = next(iter(variants))
    rows = []
    for name, v in variants.items():
        for m in methods:
            a = v["methods"][m]["average"]
            ref = variants[first]["methods"][m]["average"]
            rows.append([
                name, m,
                *(report.pct(a.get(k)) for k in ("recall_top1", "recall_top5", "recall_top10")),
                *(report.pct(a.get(k)) for k in ("recall_2m", "recall_5m", "recall_10m")),
                _delta(a.get("recall_top1"), ref.get("recall_top1")),
                _delta(a.get("recall_5m"), ref.get("recall_5m")),
                str(int(a.get("queries", 0))),
            ])  # fmt: skip
    header = [
        "variant",
        "method",
        "Top 1",
        "Top 5",
        "Top 10",
        "2 m",
        "5 m",
        "10 m",
        "Δ Top 1",
        "Δ 5 m",
        "queries",
    ]
    return report.render_table(header, rows, align="ll" + "r" * 9)


def _delta(v: float | None, ref: float | None) -> str:
    if v is None or ref is None:
        return report.MISSING
    return f"{100.0 * (v - ref):+.2f}"


if __name__ == "__main__":
    main()
