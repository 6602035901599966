"""InterKey with and without the registration between intersections, on town drives.

For each seed: the procedural town of that seed, a random drive of ``--length`` metres through
it (the simulator seeded by the same number, default world settings), InterKey's database; the
sites are detected and matched once and localized in every variant of :data:`VARIANTS`: the
paper (every accepted match a fix, odometry between fixes), the pairwise consistency check
(``localize.verification: pairs``) or the sequential one (``sequence``), each with and without
the registration between intersections (``register.enabled``). Prints per seed and mean ± std
(ddof 1) over the seeds: Recall@Top1, Recall@2 m, Recall@5 m, the share of frames with an
estimate, and fix precision (the share of frames with an estimate within 10 m of the truth).

    python -m benchmarks.tracking_onoff [--seeds 100,101,102] [--length 2000] [--cache DIR]
                                        [--preset paper|drive]

``--preset`` is the road preset of the database (``roads.preset``, default ``drive``; issue 12's
direction 2): the towns' unnamed ``service`` roads make junctions that only ``drive`` holds.

Use seeds >= 100 (the tuning towns); the benchmark's KITTI sequences are never used here.
"""

from __future__ import annotations

import argparse
import dataclasses
import pickle
import tempfile
from pathlib import Path

import numpy as np

from interkey.config import Config, with_overrides
from interkey.database.ikdb import build_database
from interkey.datasets.sim import SimulatedSequence
from interkey.evaluation.accuracy import ground_truth_in, matchable_xy, with_seed
from interkey.evaluation.evaluate import evaluate_run
from interkey.matching.match import Matcher
from interkey.matching.verify import verifier_for
from interkey.osm.read import read_map
from interkey.pipeline import localize_frames, tracking_for
from interkey.query import detect_queries, match_queries
from interkey.sim.town import write_town
from interkey.track.register import MapGeometry

KEYS = ("top1", "recall_2m", "recall_5m", "estimated", "fix_precision")

VARIANTS: dict[str, dict[str, dict[str, object]]] = {
    "paper": {"localize": {"min_agreeing": 1}, "register": {"enabled": False}},
    "pairs": {"register": {"enabled": False}},
    "pairs+register at once": {"register": {"restart_after_m": 0.0}},
    "pairs+register never lost": {"register": {"lost_after": 0}},
    "pairs+register": {},
    "sequence": {"localize": {"verification": "sequence"}, "register": {"enabled": False}},
    "sequence+register": {"localize": {"verification": "sequence"}},
}
"""Each variant's changes to the default configuration (section -> key -> value)."""


def prepare(seed: int, length: float, cfg: Config, cache: Path | None) -> dict:
    """The drive of ``seed``, detected and matched once (kept in ``cache`` when given)."""
    tag = f"_{cfg.roads.preset}"
    path = cache / f"seed{seed}_{length:.0f}{tag}.pkl" if cache else None
    if path is not None and path.is_file():
        return pickle.loads(path.read_bytes())
    cfg = with_seed(cfg, seed)
    with tempfile.TemporaryDirectory() as tmp:
        data = read_map(write_town(Path(tmp) / f"town{seed}.osm", seed=seed))
    db = build_database(data, cfg)
    seq = SimulatedSequence.random(data, length, cfg.sim, name=f"town{seed}")
    on = cfg.replace(register=dataclasses.replace(cfg.register, enabled=True))
    sites = detect_queries(seq, on)
    matcher = Matcher(db, cfg)
    verifier = verifier_for(matcher.method, MapGeometry.build(data, cfg.register), cfg)
    out = {
        "name": seq.name,
        "records": match_queries(sites, matcher, cfg.match, verifier=verifier, odometry=seq.odometry),
        "sites": sites,
        "odometry": np.asarray(seq.odometry),
        "gt": ground_truth_in(seq, db.projection),
        "matchable": matchable_xy(db),
        "nbytes": db.nbytes,
        "data": data,
    }
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(pickle.dumps(out))
    return out


def one_seed(seed: int, length: float, cfg: Config, cache: Path | None = None) -> dict[str, dict[str, float]]:
    """Every variant's figures on the drive of ``seed``."""
    d = prepare(seed, length, cfg, cache)
    out = {}
    for name, changes in VARIANTS.items():
        vc = with_overrides(cfg, changes)
        geometry = MapGeometry.build(d["data"], vc.register)
        tracking = tracking_for(d["sites"], geometry, vc.register)
        poses, _ = localize_frames(
            d["records"], d["odometry"], vc.localize, tracking=tracking, junctions_xy=geometry.junctions
        )
        ev = evaluate_run(
            d["records"], poses, d["gt"], d["matchable"], vc.evaluation, sequence=d["name"],
            method="interkey", descriptor_bytes=d["nbytes"],
        )  # fmt: skip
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
    ap.add_argument("--cache", type=Path, default=None, help="keep each drive's matched sites here")
    ap.add_argument("--preset", choices=("paper", "drive"), default=None, help="the database's road preset")
    args = ap.parse_args()
    cfg = Config() if args.preset is None else with_overrides(Config(), {"roads": {"preset": args.preset}})
    seeds = [int(s) for s in args.seeds.split(",")]
    rows: dict[str, list[dict[str, float]]] = {name: [] for name in VARIANTS}
    print(f"database road preset: {cfg.roads.preset}")
    print(f"{'variant':<28} changes to the defaults")
    for name, changes in VARIANTS.items():
        print(f"{name:<28} {changes}")
    print(f"{'seed':<6}{'variant':<28}" + "".join(f"{k:>15}" for k in KEYS), flush=True)
    for seed in seeds:
        res = one_seed(seed, args.length, cfg, args.cache)
        for name, r in res.items():
            rows[name].append(r)
            print(f"{seed:<6}{name:<28}" + "".join(f"{r[k]:>15.2f}" for k in KEYS), flush=True)
    for name, rs in rows.items():
        cells = []
        for k in KEYS:
            v = np.array([r[k] for r in rs])
            std = v.std(ddof=1) if len(v) > 1 else float("nan")
            cells.append(f"{v.mean():>8.2f} ± {std:<4.2f}")
        print(f"{'mean':<6}{name:<28}" + "".join(f"{c:>15}" for c in cells))


if __name__ == "__main__":
    main()
