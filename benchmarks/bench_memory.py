"""Peak memory of ``interkey localize`` against the length of the drive: the resident set must not
grow with the sequence beyond what the run keeps as its outputs.

A random drive of each length through the embedded town is simulated and written as a KITTI
folder (keyframe scans only, as ``interkey sim --keyframes-only``; not measured), and
``interkey localize`` runs on it in a child process of its own, every default on. Prints, per
length, the frames and keyframe windows, the child's peak resident set (``ru_maxrss`` of that
child alone, from ``os.wait4``), its wall time and the size of the run folder it wrote; then the
growth of the peak per 1000 frames between the shortest and the longest drive, and the machine.

    .venv/bin/python -m benchmarks.bench_memory [--lengths 1000,2000,4000] [--seed 0] [--keep DIR]

The lengths are metres of drive (about 0.8 frames per metre at the simulator's speeds). With
``--keep DIR`` the drives written there are reused by the next run (only ``localize`` runs again:
the way to compare two versions of the code on the same drives).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from benchmarks.bench_sim import machine
from interkey.config import Config
from interkey.database.ikdb import build_database
from interkey.datasets.sim import SimulatedSequence
from interkey.lidar.keyframes import select_keyframes
from interkey.osm.read import read_map
from interkey.sim.export import EXPORT_MARKER, write_kitti
from interkey.sim.town import write_town


def _folder_bytes(path: Path) -> int:
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file())


def localize_peak(db: Path, seq: Path, out: Path) -> tuple[int, float]:
    """Run ``interkey localize`` in a child process; its own peak RSS (bytes) and wall time (s)."""
    cmd = [sys.executable, "-m", "interkey", "localize", "--db", str(db), "--sequence", str(seq)]
    cmd += ["--out", str(out), "--quiet"]
    env = dict(os.environ, NUMBA_NUM_THREADS="1", OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
    t0 = time.perf_counter()
    child = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL)
    _, status, usage = os.wait4(child.pid, 0)
    child.returncode = os.waitstatus_to_exitcode(status)
    if child.returncode != 0:
        raise SystemExit(f"localize failed on {seq} (exit {child.returncode})")
    # Linux reports ru_maxrss in KiB.
    return int(usage.ru_maxrss) * 1024, time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--lengths", default="1000,2000,4000", help="drive lengths, metres, comma-separated")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--keep", type=Path, default=None, help="work in DIR and keep it (default: a temporary one)"
    )
    args = ap.parse_args()
    lengths = sorted(float(v) for v in args.lengths.split(","))
    cfg = Config()
    with tempfile.TemporaryDirectory() as tmp:
        work = args.keep if args.keep is not None else Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        town = write_town(work / "town.osm", seed=args.seed)
        data = read_map(town)
        db = build_database(data, cfg).save(work / "town.ikdb")
        rows = []
        for length in lengths:
            folder = work / f"seq_{int(length)}"
            seq = SimulatedSequence.random(data, length, cfg.sim)
            keys = select_keyframes(np.asarray(seq.odometry), cfg.keyframes)
            if not (folder / EXPORT_MARKER).is_file():  # a --keep folder's drive is simulated once
                write_kitti(seq, folder, keyframes=keys)
            out = work / f"run_{int(length)}"
            peak, wall = localize_peak(db, folder, out)
            windows = sum(1 for _ in (out / "queries.jsonl").open())
            rows.append((length, len(seq), len(keys), windows, peak, wall, _folder_bytes(out)))
            del seq
    print(f"machine: {machine()}")
    head = ("drive m", "frames", "keyframes", "windows", "peak MiB", "wall s", "out MiB")
    print("".join(f"{h:>10}" for h in head))
    for length, frames, keys, windows, peak, wall, out_b in rows:
        cells = (
            f"{length:.0f}",
            frames,
            keys,
            windows,
            f"{peak / 2**20:.1f}",
            f"{wall:.1f}",
            f"{out_b / 2**20:.2f}",
        )
        print("".join(f"{c:>10}" for c in cells))
    for row in rows:
        print(f"peak_rss_mib: {row[1]} frames {row[4] / 2**20:.1f}")
    first, last = rows[0], rows[-1]
    if last[1] > first[1]:
        thousands = (last[1] - first[1]) / 1000
        per = (last[4] - first[4]) / 2**20 / thousands
        outs = (last[6] - first[6]) / 2**20 / thousands
        print(f"growth_mib_per_1000_frames: {per:.1f} (outputs written: {outs:.2f} MiB per 1000 frames)")
    print(json.dumps({"frames": [r[1] for r in rows], "peak_rss_bytes": [r[4] for r in rows]}))


if __name__ == "__main__":
    main()
