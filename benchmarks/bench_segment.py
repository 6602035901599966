"""Speed of the segmenter on the real KITTI scans (~120 k points), one core: median CPU ms per scan
(``time.process_time``: on a machine shared with other work, the time this process had a core; on
an idle one, the wall time) of the features, of the exported trees (numba) and of scikit-learn's
own ``predict`` on the same model, over every labelled real scan.

    NUMBA_NUM_THREADS=1 OMP_NUM_THREADS=1 nice -n 10 .venv/bin/python -m benchmarks.bench_segment
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import numpy as np

from benchmarks.bench_sim import machine
from interkey.segment.features import scan_features
from interkey.segment.model import load_model, shipped_model_path
from interkey.segment.train import SEQUENCES, fit, labelled_scans, training_set


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--real", type=Path, default=Path("../shared/data/real_kitti/sequences"))
    ap.add_argument("--scans", type=int, default=0, help="time only N scans spread over all (0: all)")
    ap.add_argument(
        "--sklearn", type=int, default=5, help="scans to time scikit-learn's predict on (0: none)"
    )
    args = ap.parse_args()
    if os.environ.get("OMP_NUM_THREADS") != "1" or os.environ.get("NUMBA_NUM_THREADS") != "1":
        print("note: set OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1 for one-core figures")
    model = load_model(shipped_model_path())
    scans = labelled_scans(args.real, list(SEQUENCES))
    scans = scans[:: max(1, len(scans) // args.scans)] if args.scans else scans
    pts0, _ = scans[0].read()
    model.label_scan(pts0)  # compile
    feat_ms, tree_ms, scan_ms, n_points = [], [], [], []
    for s in scans:
        pts, _ = s.read()
        t = time.process_time()
        X = scan_features(pts)
        t1 = time.process_time()
        model.predict(X)
        t2 = time.process_time()
        model.label_scan(pts)  # what --labels auto runs: one prediction per 0.2 m voxel
        t3 = time.process_time()
        feat_ms.append(1e3 * (t1 - t))
        tree_ms.append(1e3 * (t2 - t1))
        scan_ms.append(1e3 * (t3 - t2))
        n_points.append(len(pts))
    print(f"{len(scans)} real scans, median {np.median(n_points):.0f} points; {model.n_trees} trees")
    print(f"features                     median {np.median(feat_ms):7.1f} ms/scan")
    print(f"trees (numba), every point   median {np.median(tree_ms):7.1f} ms/scan")
    print(
        f"label_scan (features + trees per 0.2 m voxel) median {np.median(scan_ms):7.1f} ms/scan (goal 30 ms)"
    )
    print(f"load average during the run: {os.getloadavg()[0]:.1f}")
    if args.sklearn:
        # The library's predict on the same model: refit it (its trees are those exported).
        X, y = training_set(labelled_scans(args.real, list(SEQUENCES)))
        clf = fit(X, y, model.meta.get("params"))
        sk_ms = []
        for s in scans[: args.sklearn]:
            pts, _ = s.read()
            X = scan_features(pts)
            t = time.process_time()
            pred = clf.predict(X)
            sk_ms.append(1e3 * (time.process_time() - t))
            same = np.mean(model.class_ids[pred] == model.predict(X))
        print(f"scikit-learn predict, all points, median {np.median(sk_ms):.1f} ms/scan, {len(sk_ms)} scans; "
              f"agrees with the exported trees on {same:.4%} of the last scan")  # fmt: skip
    print(f"machine: {machine()}")


if __name__ == "__main__":
    main()
