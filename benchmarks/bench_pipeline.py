"""Per-keyframe time of the whole localizer, stage by stage, on one core.

A drive through the embedded town is simulated first (not timed) and its keyframe scans held in
memory, so the numbers are those of a system that receives scans from a sensor: for each window,
accumulate (one new keyframe enters the cache, as in steady state), imprint (rasterise, close /
open, thin, prune), detect, describe (every branch orientation, the default, each turned by the
orientation refinement's turns, all of them with the offset search's building shifts), query
(top-10 over all of them against the town's database, in one pass; its pool of
``match.verify_pool`` with geometric verification), verify (the geometric verification of that
pool, ``match.verify_geometry``: a rough fit of every candidate, the registration of the best
few), register (the window's centreline and building points thinned and aligned with the map
around the true pose, ``register.enabled``; the Kalman update after it is a few 3 x 3 products
and not timed).

    python -m benchmarks.bench_pipeline [--length 1500] [--seed 0] [--yaw-search DEG] [--shift M]
        [--no-verify] [--default-allocator]

As the ``interkey`` command does, the process keeps freed memory in its heap
(:func:`interkey.allocator.keep_freed_memory`); ``--default-allocator`` leaves glibc's defaults,
for comparison.

Prints the median and the 90th percentile of each stage and of their sum, and the machine; then
one ``stage_ms: <stage> <median>`` line per stage and for the total, for scripts to read (the
stages as the issue names them: ``imprints`` is the table's ``imprint``, ``match`` its ``query``;
``recentre``, the imprints re-made around a far detection, is part of detection and has its own
line).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import time
from collections.abc import Callable
from pathlib import Path
from tempfile import TemporaryDirectory

# One core: set before numpy, OpenCV and numba start their thread pools.
os.environ.setdefault("NUMBA_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

import numpy as np

from benchmarks.bench_sim import machine
from interkey.allocator import keep_freed_memory
from interkey.config import Config
from interkey.database.ikdb import build_database
from interkey.datasets.sim import SimulatedSequence
from interkey.evaluation.accuracy import ground_truth_in
from interkey.geo import SE2
from interkey.lidar.accumulate import KeyframeCache, accumulate
from interkey.lidar.detect import detect, recentred_site
from interkey.lidar.imprint import make_imprints
from interkey.lidar.keyframes import select_keyframes, windows
from interkey.matching.landmark_memory import remember
from interkey.matching.match import Matcher, SiteMatch, building_shifts, yaw_turns
from interkey.matching.verify import verifier_for
from interkey.osm.read import read_map
from interkey.pipeline import wants_map_geometry
from interkey.query import window_points
from interkey.sim.town import write_town
from interkey.track.register import MapGeometry, register
from interkey.types import Scan


class _Recorded:
    """A sequence whose keyframe scans were simulated beforehand and are served from memory."""

    def __init__(self, seq: SimulatedSequence, frames: np.ndarray) -> None:
        self.name = seq.name
        self._seq = seq
        self._scans: dict[int, Scan] = {int(k): seq.scan(int(k)) for k in frames}

    def __len__(self) -> int:
        return len(self._seq)

    odometry = property(lambda self: self._seq.odometry)
    ground_truth = property(lambda self: self._seq.ground_truth)
    georef = property(lambda self: self._seq.georef)
    times = property(lambda self: self._seq.times)

    def scan(self, k: int) -> Scan:
        return self._scans[int(k)]


_STAGE_NAMES = {"imprint": "imprints", "query": "match"}
"""The issue's names of the table's stages, for the ``stage_ms`` lines."""


def _timed(fn: Callable[[], object], into: list[float]) -> object:
    t = time.perf_counter()
    out = fn()
    into.append((time.perf_counter() - t) * 1000.0)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--length", type=float, default=1500.0, help="drive length, metres")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--yaw-search", type=float, default=None, help="match.yaw_search_deg (default: the configuration's)"
    )
    ap.add_argument(
        "--shift", type=float, default=None, help="match.building_shift_m (default: the configuration's)"
    )
    ap.add_argument("--no-verify", action="store_true", help="match.verify_geometry off")
    ap.add_argument("--default-allocator", action="store_true", help="glibc's own mmap and trim thresholds")
    args = ap.parse_args()
    kept = False if args.default_allocator else keep_freed_memory()
    import cv2

    cv2.setNumThreads(1)
    cfg = Config()
    if args.yaw_search is not None:
        cfg = cfg.replace(match=dataclasses.replace(cfg.match, yaw_search_deg=args.yaw_search))
    if args.shift is not None:
        cfg = cfg.replace(match=dataclasses.replace(cfg.match, building_shift_m=args.shift))
    if args.no_verify:
        cfg = cfg.replace(match=dataclasses.replace(cfg.match, verify_geometry=False))
    with TemporaryDirectory() as tmp:
        data = read_map(write_town(Path(tmp) / "town.osm", seed=args.seed))
    db = build_database(data, cfg)
    matcher = Matcher(db, cfg)
    method = matcher.method
    # As the pipeline does: the query in every branch orientation (or eq. 6's only), each turned
    # by the orientation refinement's turns and made with the offset search's building shifts,
    # top-10 over all of them in one pass.
    policy = "every-branch" if cfg.match.query_orientations == "every-branch" else "smallest-angle"
    turns = yaw_turns(cfg.match)
    shifts = building_shifts(cfg.match)
    sim = SimulatedSequence.random(data, args.length, cfg.sim)
    keyframes = select_keyframes(sim.odometry, cfg.keyframes)
    seq = _Recorded(sim, keyframes)
    cache = KeyframeCache(seq, cfg)
    geometry = MapGeometry.build(data, cfg.register) if wants_map_geometry(cfg) else None
    verifier = verifier_for(method, geometry, cfg)
    # With geometric verification the query retrieves its pool, and the verifier keeps the top-10.
    pool = verifier.pool if verifier is not None else cfg.match.top_n
    gt = ground_truth_in(sim, db.projection)
    names = ("accumulate", "imprint", "detect", "recentre", "describe", "query", "verify", "register")
    stages: dict[str, list[float]] = {k: [] for k in names}
    totals = []
    remembered: list[tuple] = []  # (site, verified match, query, centre) for the landmark memory
    for win in windows(keyframes, cfg.keyframes):
        before = {k: len(v) for k, v in stages.items()}
        cloud = _timed(lambda w=win: accumulate(seq, w, cfg, cache=cache), stages["accumulate"])
        imprints = _timed(lambda c=cloud: make_imprints(c, cfg), stages["imprint"])
        detection = _timed(lambda i=imprints: detect(i, cfg), stages["detect"])
        site = _timed(lambda c=cloud, d=detection: recentred_site(c, d, cfg), stages["recentre"])
        if site is not None:
            desc = _timed(
                lambda s=site: method.describe(s, symmetric_policy=policy, turns=turns, shifts=shifts),
                stages["describe"],
            )
            if desc.ok:
                bits = np.stack([kp.bits for kp in desc.keypoints])
                found = _timed(lambda b=bits: matcher.query_keypoints(b, top_n=pool), stages["query"])
                if verifier is not None:
                    cands, which = found  # type: ignore[misc]
                    match = SiteMatch(
                        keypoint=desc.keypoints[int(which[0])],
                        keypoints=desc.keypoints,
                        candidates=tuple(cands),
                        sources=tuple(int(w) for w in which),
                    )
                    pts = window_points(imprints, cfg)
                    verified = _timed(lambda s=site, m=match, p=pts: verifier(s, m, p), stages["verify"])
                    remembered.append((site, verified, win.index, win.centre))
        if geometry is not None and cfg.register.enabled:

            def registered(i=imprints, c=win.centre) -> object:
                pts = window_points(i, cfg)
                return register(pts, geometry, SE2(*gt[c]), cfg.register)

            _timed(registered, stages["register"])
        totals.append(sum(v[-1] for k, v in stages.items() if len(v) > before[k]))
    print(f"machine: {machine()}, one thread used")
    print(f"allocator: {'freed memory kept (interkey.allocator)' if kept else 'the C library defaults'}")
    print(f"drive {args.length:.0f} m, {len(totals)} windows, database {len(db)} keypoints")
    print(f"orientation refinement: {cfg.match.yaw_search_deg:g} degrees, {len(turns)} turns per orientation")
    print(f"offset search: {cfg.match.building_shift_m:g} m, {len(shifts)} building shifts per description")
    if verifier is not None:
        m = cfg.match
        print(f"geometric verification: pool {pool}, {m.verify_registrations} registrations per query")
    print(f"{'stage':<12}{'median ms':>11}{'p90 ms':>9}{'n':>6}")
    for k, v in stages.items():
        if v:
            print(f"{k:<12}{np.median(v):>11.1f}{np.percentile(v, 90):>9.1f}{len(v):>6}")
    print(f"{'total':<12}{np.median(totals):>11.1f}{np.percentile(totals, 90):>9.1f}{len(totals):>6}")
    for k, v in stages.items():
        if v:
            print(f"stage_ms: {_STAGE_NAMES.get(k, k)} {np.median(v):.1f}")
    print(f"stage_ms: total {np.median(totals):.1f}")
    if verifier is not None and cfg.match.landmark_memory and remembered:
        # The landmark memory reads every query of the drive at once (landmark_memory.remember):
        # its time per verified query, not in the stages or the total above.
        sites, matches, queries, centres = (list(col) for col in zip(*remembered, strict=True))
        t0 = time.perf_counter()
        remember(sites, matches, queries, centres, sim.odometry, cfg.match, verifier.threshold)
        per = (time.perf_counter() - t0) * 1e3 / len(remembered)
        print(f"landmark memory: {per:.2f} ms per verified query ({len(remembered)} queries)")


if __name__ == "__main__":
    main()
