"""InterKey with and without the registration between intersections, on town drives.

For each seed: the procedural town of that seed, a random drive of ``--length`` metres through
it (the simulator seeded by the same number, default world settings), InterKey's database; the
sites are detected once and localized twice, with ``register.enabled`` off (the paper's odometry
between fixes) and on. Prints per seed and mean ± std (ddof 1) over the seeds: Recall@Top1,
Recall@2 m, Recall@5 m, the share of frames with an estimate, and fix precision (the share of
frames with an estimate within 10 m of the truth).

    python -m benchmarks.tracking_onoff [--seeds 100,101,102] [--length 2000]

Use seeds >= 100 (the tuning towns); the benchmark's KITTI sequences are never used here.
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
from pathlib import Path

import numpy as np

from interkey.config import Config
from interkey.database import build_database
from interkey.datasets.sim import SimulatedSequence
from interkey.evaluation.accuracy import ground_truth_in, matchable_xy, with_seed
from interkey.evaluation.evaluate import evaluate_run
from interkey.match import Matcher
from interkey.osm.read import read_map
from interkey.pipeline import detect_queries, localize_frames, match_queries, tracking_for
from interkey.sim.town import write_town
from interkey.track.register import MapGeometry

KEYS = ("top1", "recall_2m", "recall_5m", "estimated", "fix_precision")


def one_seed(seed: int, length: float, cfg: Config) -> dict[str, dict[str, float]]:
    """Both variants' figures on the drive of ``seed``."""
    cfg = with_seed(cfg, seed)
    with tempfile.TemporaryDirectory() as tmp:
        data = read_map(write_town(Path(tmp) / f"town{seed}.osm", seed=seed))
    db = build_database(data, cfg)
    seq = SimulatedSequence.random(data, length, cfg.sim, name=f"town{seed}")
    on = cfg.replace(register=dataclasses.replace(cfg.register, enabled=True))
    sites = detect_queries(seq, on)
    records = match_queries(sites, Matcher(db, cfg), cfg.match)
    gt = ground_truth_in(seq, db.projection)
    geometry = MapGeometry.build(data, on.register)
    out = {}
    for name, tracking in (("off", None), ("on", tracking_for(sites, geometry, on.register))):
        poses, _ = localize_frames(records, seq.odometry, cfg.localize, tracking=tracking)
        ev = evaluate_run(
            records,
            poses,
            gt,
            matchable_xy(db),
            cfg.evaluation,
            sequence=seq.name,
            method="interkey",
            descriptor_bytes=db.nbytes,
        )
        err = np.asarray(ev.errors, dtype=float)
        has = np.isfinite(err)
        out[name] = {
            "top1": 100.0 * float(ev.recall_topn[0]),
            "recall_2m": 100.0 * float(ev.recall_km[2.0]),
            "recall_5m": 100.0 * float(ev.recall_km[5.0]),
            "estimated": 100.0 * float(has.mean()),
            "fix_precision": 100.0 * float((err[has] <= 10.0).mean()) if has.any() else float("nan"),
        }
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="100,101,102")
    ap.add_argument("--length", type=float, default=2000.0, help="drive length, metres")
    args = ap.parse_args()
    seeds = [int(s) for s in args.seeds.split(",")]
    rows: dict[str, list[dict[str, float]]] = {"off": [], "on": []}
    print(f"{'seed':<6}{'variant':<9}" + "".join(f"{k:>15}" for k in KEYS), flush=True)
    for seed in seeds:
        res = one_seed(seed, args.length, Config())
        for name, r in res.items():
            rows[name].append(r)
            print(f"{seed:<6}{name:<9}" + "".join(f"{r[k]:>15.2f}" for k in KEYS), flush=True)
    for name, rs in rows.items():
        cells = []
        for k in KEYS:
            v = np.array([r[k] for r in rs])
            std = v.std(ddof=1) if len(v) > 1 else float("nan")
            cells.append(f"{v.mean():>8.2f} ± {std:<4.2f}")
        print(f"{'mean':<6}{name:<9}" + "".join(f"{c:>15}" for c in cells))


if __name__ == "__main__":
    main()
