"""KISS-ICP odometry from the scans: its drift on simulated KITTI routes beside the simulator's
own drifting odometry model, its error on the real KITTI windows, and the localization figures
with each odometry (docs/studies/kiss_icp.md).

* Drift: the real KITTI ground-truth route of each sequence (its first ``--frames`` frames) over
  the sequence's real OSM map, scans simulated by ``interkey.sim``; KISS-ICP on those scans, and
  ``sim.odometry`` on the same route, against the ground truth: the KITTI odometry metric
  (translation error in %, rotation error in deg per 100 m, averaged over all sub-trajectories
  of 100, 200, ... 800 m that fit, a start every 10 frames) and the final drift (position
  error at the last frame, m and % of the distance travelled; heading error, deg).
* Real windows: KISS-ICP on the 10 real scans of each ``real_kitti/sequences/NN`` (frames 0-9),
  against ``poses.txt``: the position error at frame 9 (m, % of the distance) and the largest
  frame-to-frame step error (m).
* Localization: InterKey on the simulated route (``evaluation.accuracy.benchmark_sequence``, its
  database of the sequence's map) with the simulator's odometry, then with KISS-ICP's: Recall@5 m,
  the first fix (frame, metres travelled) and the accepted matches.

Run: ``nice -n 10 .venv/bin/python benchmarks/kiss_icp_drift.py --frames 07:1101,00:1500``
(``--json FILE`` keeps the numbers; ``--no-localize`` only the drift).
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import math
import time
from pathlib import Path

import numpy as np

from benchmarks.bench_sim import machine
from interkey import config as cfgmod
from interkey.datasets.kitti import KittiSequence
from interkey.datasets.points import frame_stamps, scan_points
from interkey.datasets.sim import SimulatedSequence
from interkey.evaluation import accuracy as bm
from interkey.odometry.kiss import KissOptions, kiss_icp_odometry
from interkey.sim.odometry import segment_error

SEGMENTS_M = (100.0, 200.0, 300.0, 400.0, 500.0, 600.0, 700.0, 800.0)
"""The KITTI odometry benchmark's sub-trajectory lengths."""


def kitti_errors(T_gt: np.ndarray, T_est: np.ndarray, *, step: int = 10) -> dict[str, float]:
    """The KITTI odometry metric of ``T_est`` against ``T_gt`` (both (N, 4, 4), any origins):
    mean translation error (% of the length) and rotation error (deg per 100 m) over every
    sub-trajectory of :data:`SEGMENTS_M` starting at every ``step``-th frame that fits, and the
    segment lengths used."""
    dist = np.concatenate(([0.0], np.cumsum(np.linalg.norm(np.diff(T_gt[:, :3, 3], axis=0), axis=1))))
    t_err, r_err, used = [], [], set()
    for i in range(0, len(T_gt), step):
        for length in SEGMENTS_M:
            j = int(np.searchsorted(dist, dist[i] + length))
            if j >= len(T_gt):
                continue
            err = segment_error(T_gt, T_est, i, j)
            angle = math.acos(max(-1.0, min(1.0, (np.trace(err[:3, :3]) - 1.0) / 2.0)))
            t_err.append(np.linalg.norm(err[:3, 3]) / length)
            r_err.append(angle / length)
            used.add(length)
    return {
        "t_err_pct": 100.0 * float(np.mean(t_err)) if t_err else float("nan"),
        "r_err_deg_per_100m": 100.0 * math.degrees(float(np.mean(r_err))) if r_err else float("nan"),
        "segments_m": sorted(used),
    }


def final_drift(T_gt: np.ndarray, T_est: np.ndarray) -> dict[str, float]:
    """Position (m, % of the distance) and heading (deg) error at the last frame, the estimate
    started at the ground truth's first pose."""
    est = T_gt[0] @ np.linalg.solve(T_est[0], T_est)  # (4, 4) broadcast over the N poses
    dist = float(np.linalg.norm(np.diff(T_gt[:, :3, 3], axis=0), axis=1).sum())
    err = float(np.linalg.norm(est[-1, :3, 3] - T_gt[-1, :3, 3]))
    R = est[-1, :3, :3].T @ T_gt[-1, :3, :3]
    heading = math.degrees(abs(math.atan2(R[1, 0], R[0, 0])))
    return {
        "final_m": err,
        "final_pct": 100.0 * err / dist if dist else float("nan"),
        "final_heading_deg": heading,
        "length_m": dist,
    }


class WithOdometry:
    """A sequence with another odometry ``T`` (N, 4, 4) ``T_O_Lk``; everything else its own."""

    def __init__(self, seq: object, T: np.ndarray) -> None:
        self._seq = seq
        self.odometry = T

    def __getattr__(self, name: str) -> object:
        return getattr(self._seq, name)

    def __len__(self) -> int:
        return len(self._seq)  # type: ignore[arg-type]

    def scan(self, k: int) -> object:
        return self._seq.scan(k)  # type: ignore[attr-defined]


def localization(seq: object, bundle: bm.MapBundle, cfg: cfgmod.Config) -> dict[str, float | int | None]:
    """InterKey on ``seq``: Recall@5 m, the first fix and the accepted matches."""
    runs = bm.benchmark_sequence(seq, bundle, cfg)  # type: ignore[arg-type]
    mr = runs["interkey"]
    ev = mr.evaluation
    fixed = np.flatnonzero(np.isfinite(ev.errors))
    dist = np.concatenate(([0.0], np.cumsum(np.linalg.norm(np.diff(ev.gt_xy, axis=0), axis=1))))
    return {
        "recall_5m": float(ev.recall_km.get(5.0, float("nan"))),
        "first_fix_frame": int(fixed[0]) if fixed.size else None,
        "first_fix_m": float(dist[fixed[0]]) if fixed.size else None,
        "accepted": int(sum(r.accepted for r in mr.run.queries)),
        "queries": int(ev.queries),
        "rmse_m": float(ev.to_dict()["position_rmse_m"]),
    }


def simulated(data_dir: Path, sequence: str, frames: int, cfg: cfgmod.Config, *, localize: bool) -> dict:
    data = bm.load_benchmark_map(data_dir, sequence)
    full = SimulatedSequence.kitti(data, data_dir, sequence, cfg.sim, name=sequence)
    n = min(frames, len(full))
    seq = SimulatedSequence(full.world, full.poses[:n], full.times[:n], cfg.sim, name=sequence)
    gt = np.asarray(seq.ground_truth)
    start = time.perf_counter()
    res = kiss_icp_odometry(lambda k: np.asarray(seq.scan(k).points[:, :3], dtype=np.float64), seq.times)
    wall = time.perf_counter() - start
    kiss = gt[0] @ res.T  # O = W at frame 0, as the simulator's odometry
    out = {
        "frames": n,
        "kiss_s_per_frame_incl_sim": wall / n,
        "kiss_failed": len(res.failed),
        "kiss": {**kitti_errors(gt, kiss), **final_drift(gt, kiss)},
        "sim_odometry": {
            **kitti_errors(gt, np.asarray(seq.odometry)),
            **final_drift(gt, np.asarray(seq.odometry)),
        },
    }
    if localize:
        bundle = bm.prepare_map(data, cfg, ("interkey",))
        out["localize_sim_odometry"] = localization(seq, bundle, cfg)
        out["localize_kiss"] = localization(WithOdometry(seq, kiss), bundle, cfg)
    return out


def real_windows(root: Path, *, kitti_correction: bool) -> dict[str, dict[str, float]]:
    out = {}
    for folder in sorted(p for p in (root / "sequences").iterdir() if (p / "velodyne").is_dir()):
        seq = KittiSequence(folder, odometry="from-scans")
        n = 10
        res = kiss_icp_odometry(
            lambda k, s=seq: scan_points(s, k),
            frame_stamps(seq)[:n],
            options=KissOptions(kitti_correction=kitti_correction),
        )
        gt = np.asarray(seq.ground_truth)[:n]
        gt = np.linalg.solve(gt[0], gt)  # in the LiDAR frame of frame 0, as the odometry
        step_err = np.linalg.norm(np.diff(res.T[:, :3, 3], axis=0) - np.diff(gt[:, :3, 3], axis=0), axis=1)
        out[folder.name] = {
            **final_drift(gt, res.T),
            "max_step_err_m": float(step_err.max()),
            "failed": len(res.failed),
        }
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, default=Path("../shared/data"))
    ap.add_argument(
        "--frames", default="07:1101,00:1500", help="SEQ:FRAMES,... (the first FRAMES of each route)"
    )
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-localize", action="store_true")
    ap.add_argument("--no-real", action="store_true")
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    cfg = cfgmod.load(None)
    cfg = bm.with_seed(cfg, args.seed)
    results: dict = {
        "machine": machine(),
        "date": dt.datetime.now(dt.UTC).isoformat(timespec="minutes"),
        "seed": args.seed,
    }
    if not args.no_real:
        root = args.data / "real_kitti"
        results["real"] = real_windows(root, kitti_correction=False)
        results["real_kitti_correction"] = real_windows(root, kitti_correction=True)
        print(
            json.dumps(
                {"real": results["real"], "real_kitti_correction": results["real_kitti_correction"]}, indent=1
            ),
            flush=True,
        )
    for item in args.frames.split(","):
        if not item.strip():
            continue
        seqname, frames = item.split(":")
        results[seqname] = simulated(args.data, seqname, int(frames), cfg, localize=not args.no_localize)
        print(seqname, json.dumps(results[seqname], indent=1), flush=True)
        if args.json:
            args.json.write_text(json.dumps(results, indent=1))
    if args.json:
        args.json.write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
