"""Matching speed at the memory-bandwidth limit: exact top-10 retrieval from a large random
database, opened from its (memory-mapped) file, one thread unless said.

Prints ``key: value`` lines: ``read_ms`` (one pass over the stored descriptor array, the limit),
``query_ms`` (``Matcher.query`` top-10, one orientation), ``query_over_read`` (the two timed in
turn, so that the ratio is of one load), ``query_4_orientations_ms`` (four query
keypoints in one pass), ``prior_1km_ms`` (a 1 km prior), ``faiss_ms`` (faiss ``IndexBinaryFlat``,
k = 10), ``scan_context_ms`` (its ring-key two-stage search, 50 candidates) and
``scan_context_exhaustive_ms`` (every shift of every keypoint), and more; medians over repeated
queries, with the machine and its load.

    .venv/bin/python -m benchmarks.bench_match [--keypoints 1000000] [--repeats 100]
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np
from numba import njit

from interkey.config import Config
from interkey.database.ikdb import Database, load_database
from interkey.describe.hamming import HammingIndex
from interkey.matching.match import Matcher
from interkey.methods import get_method

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from synthetic import keypoint_database
from timing import median_ms


def random_database(n: int, method: str, seed: int = 0) -> Database:
    """A database of ``n`` random descriptors for ``method`` (positions on a 10 km square)."""
    cfg = Config()
    nbytes = get_method(method, cfg).nbytes
    rng = np.random.default_rng(seed)
    xy = rng.uniform(-5000, 5000, (n, 2))
    return keypoint_database(
        rng.integers(0, 256, (n, nbytes), dtype=np.uint8),
        xy=xy,
        yaw=rng.uniform(-np.pi, np.pi, n),
        node_ids=np.arange(n),
        method=method,
        source="random",
    )


@njit(nogil=True, cache=True)
def _read_pass(flat: np.ndarray) -> int:
    """XOR of every word: one pass over the array, vectorised, nothing else."""
    acc = np.uint64(0)
    for i in range(flat.size):
        acc ^= flat[i]
    return acc


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--keypoints", type=int, default=1_000_000)
    ap.add_argument("--repeats", type=int, default=100)
    args = ap.parse_args()
    n, reps = args.keypoints, args.repeats
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"load {os.getloadavg()[0]:.2f}")  # fmt: skip
    rng = np.random.default_rng(1)
    with tempfile.TemporaryDirectory() as tmp:
        path = random_database(n, "interkey").save(Path(tmp) / "random.ikdb")
        t0 = time.perf_counter()
        db = load_database(path)
        print(f"open_ms: {1e3 * (time.perf_counter() - t0):.1f}")
        print(f"keypoints: {n}")
        print(f"descriptor_bytes: {db.nbytes}")
        blocks = db.search_index().blocks.reshape(-1)
        print(f"read_mb: {blocks.nbytes / 1e6:.1f}")
        print(f"read_ms: {median_ms(lambda: _read_pass(blocks), reps):.3f}")
        matcher = Matcher(db)
        q = rng.integers(0, 256, (4, db.nbytes), dtype=np.uint8)
        print(f"query_ms: {median_ms(lambda: matcher.query(q[0], top_n=10), reps):.3f}")
        # The ratio side by side: a read and a query in turn, so that both meet the same load.
        read_t, query_t = [], []
        for _ in range(reps):
            for fn, into in (
                (lambda: _read_pass(blocks), read_t),
                (lambda: matcher.query(q[0], top_n=10), query_t),
            ):
                t = time.perf_counter()
                fn()
                into.append(time.perf_counter() - t)
        ratio = statistics.median(query_t) / statistics.median(read_t)
        print(f"query_over_read: {ratio:.2f} (interleaved, read {1e3 * statistics.median(read_t):.3f} ms, "
              f"query {1e3 * statistics.median(query_t):.3f} ms)")  # fmt: skip
        four = median_ms(lambda: matcher.query_keypoints(q, top_n=10), reps)
        print(f"query_4_orientations_ms: {four:.3f}")
        near = median_ms(
            lambda: matcher.query(q[0], top_n=10, prior_xy=np.zeros(2), prior_radius_m=1000.0), reps
        )
        print(f"prior_1km_ms: {near:.3f}")
        index = HammingIndex(np.asarray(db.bits))
        print(f"hamming_index_distances_ms: {median_ms(lambda: index.distances(q[0]), reps):.3f}")
        try:
            import faiss

            faiss.omp_set_num_threads(1)
            fx = faiss.IndexBinaryFlat(db.nbytes * 8)
            fx.add(np.ascontiguousarray(db.bits))
            fq = q[:1].copy()
            print(f"faiss_ms: {median_ms(lambda: fx.search(fq, 10), reps):.3f}")
        except ImportError:
            print("faiss_ms: not installed (pip install -e '.[bench]')")
        batch = rng.integers(0, 256, (64, db.nbytes), dtype=np.uint8)
        for threads in (1, 2):
            t = median_ms(lambda threads=threads: matcher.query_batch(batch, top_n=10, threads=threads), 5)
            print(f"batch_64_ms_{threads}_thread{'s' if threads > 1 else ''}: {t:.1f}")
    sc = random_database(n, "scan-context")
    cfg = Config()
    two_stage = cfg.replace(match=dataclasses.replace(cfg.match, scan_context_search="ring-key"))
    mq = rng.integers(0, 256, sc.nbytes, dtype=np.uint8)
    m2 = Matcher(sc, two_stage)
    m2.query(mq)  # the ring keys are computed on the first query
    print(f"scan_context_ms: {median_ms(lambda: m2.query(mq, top_n=10), reps):.3f}")
    m1 = Matcher(sc)
    print(f"scan_context_exhaustive_ms: {median_ms(lambda: m1.query(mq, top_n=10), max(reps // 20, 3)):.1f}")
    br = random_database(n, "brisk")
    mb = Matcher(br)
    bq = rng.integers(0, 256, br.nbytes, dtype=np.uint8)
    print(f"brisk_query_ms: {median_ms(lambda: mb.query(bq, top_n=10), reps):.3f}")
    print(f"load_after: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
