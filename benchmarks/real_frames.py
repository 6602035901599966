"""Descriptor distances at the real KITTI 00 frames against the simulator's same window.

The only real labelled scans here are KITTI 00 frames 0-2 (``real_kitti/``, SOURCES.md section
11): one junction, three nearly identical sweeps. This script makes one window of those frames
from the real scans and from the simulator at the same poses (each seed its own world), and for
every descriptor method reports, on the descriptor alone (``match.verify_geometry`` off, so the
map's fits do not re-rank): the rank of the true junction among distinct intersections, its
distance, the best distance of any other intersection, and the margin between the two, each as
a share of the descriptor's bits so that the methods compare. It answers "is the simulator
kinder or harsher to a method than the real scans are", at the one junction where both exist;
it says nothing about junctions it does not see.

    python -m benchmarks.real_frames [--data ../shared/data] [--seeds 0,1,2,3,4,5] [--frames 0,1,2]
        [--json FILE]
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from interkey.config import Config, with_overrides
from interkey.datasets.kitti import KittiSequence
from interkey.datasets.sim import SimulatedSequence
from interkey.evaluation import accuracy
from interkey.evaluation.accuracy import MapBundle
from interkey.evaluation.evaluate import judge_query
from interkey.evaluation.spread import mean_std
from interkey.match import Candidate, Matcher
from interkey.methods import METHODS, descriptor_bits
from interkey.pipeline import few_frames_config, frames_window, query_window
from interkey.types import ScanSequence

SEQUENCE = "00"


@dataclass(frozen=True)
class Margin:
    """One method's descriptor distances at one window, in bits and as shares of ``bits``.

    ``rank``: 1-based rank of the true junction among the candidates (None: not among them);
    ``true_bits`` its distance; ``other_bits`` the smallest distance of any other candidate;
    ``margin`` = (other - true) / bits, positive when the true junction is nearest."""

    rank: int | None
    true_bits: int | None
    other_bits: int | None
    bits: int

    @property
    def true_share(self) -> float:
        return float("nan") if self.true_bits is None else self.true_bits / self.bits

    @property
    def margin(self) -> float:
        if self.true_bits is None or self.other_bits is None:
            return float("nan")
        return (self.other_bits - self.true_bits) / self.bits


def margin_of(candidates: Sequence[Candidate], true_rank: int | None, bits: int) -> Margin:
    """The :class:`Margin` of ``candidates`` (best first, distinct intersections) whose true
    junction sits at ``true_rank`` (1-based; None when absent)."""
    if true_rank is None:
        best = min((c.distance for c in candidates), default=None)
        return Margin(rank=None, true_bits=None, other_bits=best, bits=bits)
    true = candidates[true_rank - 1].distance
    others = [c.distance for k, c in enumerate(candidates) if k != true_rank - 1]
    return Margin(rank=true_rank, true_bits=true, other_bits=min(others, default=None), bits=bits)


def descriptor_config(base: Config) -> Config:
    """``base`` with every intersection of the map listed and the verification off: the
    descriptor's own ranking."""
    return with_overrides(base, {"match": {"top_n": 1000, "verify_geometry": False}})


def window_margins(
    seq: ScanSequence, ground_truth_G: np.ndarray, bundle: MapBundle, cfg: Config, frames: Sequence[int]
) -> dict[str, Margin]:
    """Each method's :class:`Margin` for one window of ``frames`` of ``seq`` (``ground_truth_G``
    (N, 3) x, y, yaw in the map's frame G), on the databases of ``bundle``."""
    cfg, _ = few_frames_config(cfg, len(frames))
    window = frames_window(frames)
    out = {}
    for method, db in bundle.databases.items():
        rec = query_window(seq, window, Matcher(db, cfg), cfg).record
        rank = judge_query(rec, ground_truth_G, cfg.evaluation).true_rank if rec.candidates else None
        out[method] = margin_of(rec.candidates, rank, descriptor_bits(method, cfg))
    return out


def _pm(ms: tuple[float, float | None], *, sign: bool = False) -> str:
    """``mean ± std`` of :func:`mean_std`'s pair (the std left out when there is none)."""
    mean, std = ms
    head = f"{mean:+.3f}" if sign else f"{mean:.3f}"
    return head if std is None else f"{head} ± {std:.3f}"


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, default=Path("../shared/data"))
    ap.add_argument("--seeds", default="0,1,2,3,4,5")
    ap.add_argument("--frames", default="0,1,2")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    seeds = [int(s) for s in args.seeds.split(",")]
    frames = [int(f) for f in args.frames.split(",")]
    cfg = descriptor_config(Config())
    data = accuracy.load_benchmark_map(args.data, SEQUENCE)
    bundle = accuracy.prepare_map(data, cfg, METHODS)
    real = KittiSequence(args.data / "real_kitti" / "sequences" / SEQUENCE, odometry="ground-truth")
    rows = {
        "real": window_margins(
            real, real.georef.poses_in(data.projection, real.ground_truth), bundle, cfg, frames
        )
    }
    for seed in seeds:
        c = accuracy.with_seed(cfg, seed)
        seq = SimulatedSequence.kitti(data, args.data, SEQUENCE, c.sim, name=SEQUENCE)
        rows[f"simulated, seed {seed}"] = window_margins(
            seq, accuracy.ground_truth_in(seq, data.projection), bundle, c, frames
        )
    print(
        f"KITTI {SEQUENCE} frames {args.frames}, descriptor alone: "
        "rank / true distance / margin (shares of the bits)"
    )
    for name, by_method in rows.items():
        cells = [f"{m} {v.rank} / {v.true_share:.3f} / {v.margin:+.3f}" for m, v in by_method.items()]
        print(f"  {name:20s} " + " | ".join(cells))
    sims = [by for name, by in rows.items() if name != "real"]
    cells = []
    for m in bundle.databases:
        true = _pm(mean_std([by[m].true_share for by in sims]))
        margin = _pm(mean_std([by[m].margin for by in sims]), sign=True)
        cells.append(f"{m} {true} / {margin}")
    print(f"  {'simulated, mean':20s} " + " | ".join(cells))
    if args.json is not None:
        out = {name: {m: asdict(v) for m, v in by.items()} for name, by in rows.items()}
        args.json.write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
