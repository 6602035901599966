"""The segmenter's ground model against Patchwork++ (``pypatchworkpp``, not a dependency: install
it to run this) on the real labelled KITTI scans: how well each tells ground points (road,
parking, sidewalk, other ground, terrain, lane marking) from the rest, and its median ms per scan
on one core. Ours: a point is ground when its height above the opened 1 m grid of lowest points
(feature ``h``) is below 0.25 m.

    NUMBA_NUM_THREADS=1 OMP_NUM_THREADS=1 nice -n 10 .venv/bin/python -m benchmarks.bench_ground
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from benchmarks.bench_sim import machine
from interkey.formats import kitti as kf
from interkey.segment.features import FEATURE_NAMES, scan_features
from interkey.segment.train import SEQUENCES, labelled_scans

GROUND_IDS = (40, 44, 48, 49, 60, 72)
H_MAX_M = 0.25


def scores(pred: np.ndarray, truth: np.ndarray) -> tuple[int, int, int]:
    return int((pred & truth).sum()), int((pred & ~truth).sum()), int((~pred & truth).sum())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--real", type=Path, default=Path("../shared/data/real_kitti/sequences"))
    args = ap.parse_args()
    import pypatchworkpp

    params = pypatchworkpp.Parameters()
    params.sensor_height = 1.723
    pw = pypatchworkpp.patchworkpp(params)
    h = FEATURE_NAMES.index("h")
    tally = {"ours": np.zeros(3), "patchwork++": np.zeros(3)}
    ms: dict[str, list[float]] = {"ours": [], "patchwork++": []}
    scan_features(np.zeros((10, 4), np.float32))  # compile
    for s in labelled_scans(args.real, list(SEQUENCES)):
        points, _ = s.read()
        raw = kf.read_labels(s.folder / kf.LABELS_DIR / kf.label_file(s.k)) & 0xFFFF
        keep = raw > 1
        truth = np.isin(raw, GROUND_IDS)
        t = time.perf_counter()
        ours = scan_features(points)[:, h] < H_MAX_M
        ms["ours"].append(1e3 * (time.perf_counter() - t))
        t = time.perf_counter()
        pw.estimateGround(points.astype(np.float64))
        ms["patchwork++"].append(1e3 * (time.perf_counter() - t))
        theirs = np.zeros(len(points), bool)
        theirs[np.asarray(pw.getGroundIndices(), dtype=np.int64)] = True
        tally["ours"] += scores(ours[keep], truth[keep])
        tally["patchwork++"] += scores(theirs[keep], truth[keep])
    print("| ground model | precision | recall | IoU | median ms/scan |")
    print("|---|---|---|---|---|")
    for name, (tp, fp, fn) in tally.items():
        note = " (all the features)" if name == "ours" else ""
        p, r, iou = 100 * tp / (tp + fp), 100 * tp / (tp + fn), 100 * tp / (tp + fp + fn)
        print(f"| {name} | {p:.1f} | {r:.1f} | {iou:.1f} | {np.median(ms[name]):.1f}{note} |")
    print(f"machine: {machine()}")


if __name__ == "__main__":
    main()
