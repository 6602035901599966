"""Speed of the segmenter on the real KITTI scans (~120 k points), one core: median CPU ms per scan
(``time.process_time``: on a machine shared with other work, the time this process had a core; on
an idle one, the wall time) and median wall ms of what ``--labels auto`` runs on a scan, and of
its two stages: the features of one point per 0.25 m voxel, and the classifier on them (with
the vote of the 1.5 m context voxels).

    OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 NUMBA_NUM_THREADS=1 nice -n 10 \\
        .venv/bin/python -m benchmarks.bench_segment [--model PATH]

The thread variables keep numpy's matrix products (the network) and numba on one core.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import numpy as np

from benchmarks.bench_sim import machine
from interkey.segment.features import representative_features
from interkey.segment.model import load_model, shipped_model_path
from interkey.segment.train import SEQUENCES, labelled_scans

THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "NUMBA_NUM_THREADS")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--real", type=Path, default=Path("../shared/data/real_kitti/sequences"))
    ap.add_argument("--model", type=Path, default=shipped_model_path())
    ap.add_argument("--scans", type=int, default=0, help="time only N scans spread over all (0: all)")
    ap.add_argument("--repeat", type=int, default=3, help="timings per scan (the median is kept)")
    args = ap.parse_args()
    if any(os.environ.get(v) != "1" for v in THREAD_VARS):
        print(f"note: set {'=1 '.join(THREAD_VARS)}=1 for one-core figures")
    model = load_model(args.model)
    scans = labelled_scans(args.real, list(SEQUENCES))
    scans = scans[:: max(1, len(scans) // args.scans)] if args.scans else scans
    pts0, _ = scans[0].read()
    model.label_scan(pts0)  # compile
    rows: dict[str, list[float]] = {"features": [], "classifier": [], "label_scan": [], "wall": []}
    n_points, n_voxels = [], []
    load = [os.getloadavg()[0]]
    for s in scans:
        pts, _ = s.read()
        for _ in range(args.repeat):
            t = time.process_time()
            X, first, inverse = representative_features(pts)
            t1 = time.process_time()
            model.voxel_class_index(pts, X, first, inverse)[inverse]
            t2 = time.process_time()
            w = time.perf_counter()
            model.label_scan(pts)  # what --labels auto runs
            rows["wall"].append(1e3 * (time.perf_counter() - w))
            rows["label_scan"].append(1e3 * (time.process_time() - t2))
            rows["features"].append(1e3 * (t1 - t))
            rows["classifier"].append(1e3 * (t2 - t1))
        n_points.append(len(pts))
        n_voxels.append(len(X))
    load.append(os.getloadavg()[0])
    print(f"model {args.model.name}: kind {model.kind}, {model.summary()}")
    n, v = np.median(n_points), np.median(n_voxels)
    print(f"{len(scans)} real scans, median {n:.0f} points, {v:.0f} classified")
    print(f"features (one point per 0.25 m voxel)  median CPU {np.median(rows['features']):7.1f} ms/scan")
    print(f"classifier on them, context vote       median CPU {np.median(rows['classifier']):7.1f} ms/scan")
    print(
        f"label_scan (what --labels auto runs)   median CPU {np.median(rows['label_scan']):7.1f} ms/scan, "
        f"wall {np.median(rows['wall']):.1f} ms/scan (goal 30 ms)"
    )
    print(f"load average (1 min) at the start and the end: {load[0]:.1f}, {load[1]:.1f}")
    print(f"machine: {machine()}")


if __name__ == "__main__":
    main()
