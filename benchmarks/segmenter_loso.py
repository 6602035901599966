"""The segmenter, leave-one-sequence-out on the real labelled KITTI scans, beside RangeNet++.

For each of the five sequences of ``real_kitti`` (frames 0-9 each): train on the other four,
label every point of the fifth, per-class IoU; then the mean over the five folds. Both the model
of ``--kind`` (``mlp``: the network distilled from the trees) and the boosted trees (the shipped
kind, its teacher) are scored, on the same folds. A last row
trains on simulated scans alone (the simulator at the KITTI routes of the same five sequences,
true labels, ``--sim-frames`` frames spread over each route) and tests on all 50 real scans: the
simulator's realism at the point level. The fold models are kept (``--models DIR``) so that the
real windows can be run with labels from the model that did not see their sequence
(``benchmarks/real_windows_auto.py``).

    OMP_NUM_THREADS=1 nice -n 10 .venv/bin/python -m benchmarks.segmenter_loso --json out/segmenter_loso.json
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from benchmarks.bench_sim import machine
from interkey.segment.classes import CLASS_IDS, CLASS_NAMES, class_index
from interkey.segment.features import scan_features
from interkey.segment.model import export_sklearn, save_model
from interkey.segment.train import (
    POINTS_PER_SCAN,
    SEQUENCES,
    Confusion,
    distil,
    fit,
    labelled_scans,
    sample,
    score,
    train,
)

RANGENET = {"road": 91.8, "sidewalk": 75.2, "parking": 65.0, "terrain": 64.6, "building": 87.4,
            "vegetation": 80.5, "fence": 58.6, "trunk": 55.1, "pole": 47.9, "car": 91.4}  # fmt: skip
"""RangeNet++ (DarkNet53, KNN post-processing), SemanticKITTI test set, per-class IoU (%)."""

GOALS = {"road": 85.0, "building": 80.0, "sidewalk": 60.0, "vegetation": 70.0}


def sim_training_set(data: Path, sequences: list[str], frames: int, points_per_scan: int, seed: int = 0):
    """Features and class indices of ``frames`` simulated scans (true labels) per sequence,
    spread evenly over its KITTI route."""
    from interkey.config import Config
    from interkey.datasets.sim import SimulatedSequence
    from interkey.evaluation import accuracy

    cfg = accuracy.with_seed(Config(), seed)
    rng = np.random.default_rng(seed)
    X, y = [], []
    for s in sequences:
        seq = SimulatedSequence.kitti(accuracy.load_benchmark_map(data, s), data, s, cfg.sim, name=s)
        for k in np.linspace(0, len(seq) - 1, frames + 2)[1:-1].astype(int):
            scan = seq.true_scan(int(k))
            labels = class_index(scan.labels)
            idx = sample(labels, points_per_scan, rng)
            X.append(scan_features(scan.points)[idx])
            y.append(labels[idx])
    return np.concatenate(X), np.concatenate(y)


def row(name: str, iou: dict[str, float | None]) -> str:
    cells = " | ".join("–" if iou.get(c) is None else f"{iou[c]:.1f}" for c in CLASS_NAMES)
    return f"| {name} | {cells} |"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--real", type=Path, default=Path("../shared/data/real_kitti/sequences"))
    ap.add_argument("--data", type=Path, default=Path("../shared/data"))
    ap.add_argument("--models", type=Path, default=Path("out/segmenter_loso"))
    ap.add_argument("--sim-frames", type=int, default=8, help="simulated scans per sequence (0: no sim row)")
    ap.add_argument("--no-folds", action="store_true", help="only the sim-trained row")
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument(
        "--kind", choices=("mlp", "trees"), default="trees", help="mlp: also the trees it is from"
    )
    args = ap.parse_args()
    t0 = time.perf_counter()
    folds: dict[str, dict[str, float | None]] = {}
    tree_folds: dict[str, dict[str, float | None]] = {}
    total = Confusion.empty()
    for test in () if args.no_folds else SEQUENCES:
        t = time.perf_counter()
        model, teacher = train(labelled_scans(args.real, [s for s in SEQUENCES if s != test]),
                               kind=args.kind, meta={"loso_test_sequence": test})  # fmt: skip
        save_model(model, args.models / f"fold_{test}.npz")
        conf = score(model, labelled_scans(args.real, [test]))
        total.counts += conf.counts
        folds[test] = conf.iou()
        print(f"fold {test}: {time.perf_counter() - t:.0f} s  " + row(test, folds[test]), flush=True)
        if teacher is not model:
            tree_folds[test] = score(teacher, labelled_scans(args.real, [test])).iou()
            print(f"   trees {test}: " + row(test, tree_folds[test]), flush=True)
    mean = {c: _mean([folds[s][c] for s in folds]) for c in CLASS_NAMES}
    tree_mean = {c: _mean([tree_folds[s][c] for s in tree_folds]) for c in CLASS_NAMES}
    sim_iou = None
    if args.sim_frames:
        t = time.perf_counter()
        X, y = sim_training_set(args.data, list(SEQUENCES), args.sim_frames, POINTS_PER_SCAN)
        sim_model = export_sklearn(fit(X, y), CLASS_IDS, {"trained_on": "simulated scans"})
        if args.kind == "mlp":
            sim_model = distil(sim_model, X, meta={"trained_on": "simulated scans"})
        sim_iou = score(sim_model, labelled_scans(args.real, list(SEQUENCES))).iou()
        print(f"sim-trained: {time.perf_counter() - t:.0f} s  " + row("sim", sim_iou), flush=True)
    head = "| | " + " | ".join(CLASS_NAMES) + " |"
    lines = [head, "|" + "---|" * (len(CLASS_NAMES) + 1)]
    lines += [row(f"test {s} (train the other four)", folds[s]) for s in folds]
    lines.append(row(f"**mean over the 5 folds** ({args.kind})", mean))
    if tree_folds:
        lines += [row(f"trees (the teacher), test {s}", tree_folds[s]) for s in tree_folds]
        lines.append(row("trees (the teacher), mean over the 5 folds", tree_mean))
    lines.append(row("all folds' points pooled", total.iou()))
    if sim_iou is not None:
        lines.append(
            row(f"trained on simulated scans ({args.sim_frames}/sequence), tested on all 50 real", sim_iou)
        )
    lines.append(row("RangeNet++ (published, SemanticKITTI test)", RANGENET))  # type: ignore[arg-type]
    goals = ", ".join(f"{c} {mean[c]:.1f} (goal {g:.0f})" for c, g in GOALS.items() if mean[c] is not None)
    print("\n".join(lines))
    print("goals, mean over folds:", goals)
    print(f"machine: {machine()}; wall {time.perf_counter() - t0:.0f} s")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        result = {"kind": args.kind, "folds": folds, "mean": mean, "tree_folds": tree_folds,
                  "tree_mean": tree_mean, "pooled": total.iou(), "sim": sim_iou, "machine": machine(),
                  "table": lines}  # fmt: skip
        args.json.write_text(json.dumps(result, indent=1))


def _mean(v: list[float | None]) -> float | None:
    vals = [x for x in v if x is not None]
    return round(float(np.mean(vals)), 1) if vals else None


if __name__ == "__main__":
    main()
