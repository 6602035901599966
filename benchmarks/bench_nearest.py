"""The registration's pairing step, our compiled cells (``interkey.track.nearest``) against scipy's
k-d tree.

One pairing step, as each Gauss-Newton iteration of ``interkey.track.register`` does it for one
class: move a window's points by the current correction, pair each with its nearest map sample
within the gate, sum the normal equations. ``tree``: ``cKDTree.query(distance_upper_bound=gate)``
and the sums in numpy (the registration's code before the compiled cells); ``cells``:
:func:`~interkey.track.nearest.normal_equations`, one call. Both get the same points, and the
pairs they find are checked to agree: each point paired or not alike, at the same distance (of
samples at one distance, a vertex shared by two segments, the tree may take the other). The map
is the KITTI 00 OSM extract of ../shared/data when present, else the embedded town; the points
are map road samples near random poses, moved by up to 2 m, as many as a window gives
(``--points``, default 120).

    python -m benchmarks.bench_nearest [--repeats 2000] [--points 120] [--gate 3]

Prints the median microseconds of one step each way and the machine.
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import statistics
import time
from pathlib import Path
from tempfile import TemporaryDirectory

import numpy as np
from scipy.spatial import cKDTree

from interkey.config import Config
from interkey.geo import SE2
from interkey.osm.read import read_map
from interkey.sim.town import write_town
from interkey.track.nearest import normal_equations
from interkey.track.register import LineSamples, MapGeometry

REPO = Path(__file__).resolve().parents[1]
KITTI00 = REPO.parent / "shared" / "data" / "osm" / "osm_context_geojson" / "kitti00_roads.geojson"


def tree_step(
    tree: cKDTree, lines: LineSamples, pts0: np.ndarray, delta: np.ndarray, centre: np.ndarray, gate: float
) -> tuple[np.ndarray, np.ndarray, int]:
    """The pairing step with the k-d tree and numpy: (H (3, 3), g (3,), pairs)."""
    c, s = math.cos(delta[2]), math.sin(delta[2])
    d = pts0 - centre
    pts = np.column_stack((c * d[:, 0] - s * d[:, 1], s * d[:, 0] + c * d[:, 1])) + centre + delta[:2]
    dist, idx = tree.query(pts, distance_upper_bound=gate)
    hit = np.isfinite(dist)
    p, n = pts[hit], lines.normal[idx[hit]]
    r = np.einsum("ij,ij->i", n, p - lines.xy[idx[hit]])
    lever = p - centre
    J = np.column_stack((n[:, 0], n[:, 1], n[:, 1] * lever[:, 0] - n[:, 0] * lever[:, 1]))
    w = 1.0 / (1.0 + (r / 0.5) ** 2)
    return (J * w[:, None]).T @ J, (J * w[:, None]).T @ r, int(hit.sum())


def cells_step(
    lines: LineSamples, pts0: np.ndarray, delta: np.ndarray, centre: np.ndarray, gate: float
) -> tuple[np.ndarray, np.ndarray, int]:
    """The same step with the compiled cells."""
    motion = (math.cos(delta[2]), math.sin(delta[2]), delta[0], delta[1], centre[0], centre[1])
    idx = lines.index
    return normal_equations(pts0, motion, lines.normal, gate * gate, 0.5, 1.0, idx.arrays)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=2000)
    ap.add_argument("--points", type=int, default=120)
    ap.add_argument("--gate", type=float, default=3.0)
    args = ap.parse_args()
    cfg = Config()
    if KITTI00.is_file():
        data, where = read_map(KITTI00), "KITTI 00 OSM"
    else:
        with TemporaryDirectory() as tmp:
            data, where = read_map(write_town(Path(tmp) / "town.osm", seed=0)), "embedded town"
    lines = MapGeometry.build(data, cfg.register).roads
    tree = cKDTree(lines.xy)
    rng = np.random.default_rng(0)
    cases = []
    for _ in range(50):
        centre = lines.xy[rng.integers(len(lines))]
        near = lines.xy[np.hypot(*(lines.xy - centre).T) < 50.0]
        pts0 = near[rng.integers(0, len(near), args.points)] + rng.uniform(-2.0, 2.0, (args.points, 2))
        delta = np.array([*rng.normal(0.0, 0.5, 2), rng.normal(0.0, 0.02)])
        cases.append((np.ascontiguousarray(pts0), delta, centre))
    ties = 0
    for pts0, delta, centre in cases:  # the same pairs, and the compiled kernel loaded
        _, _, k_t = tree_step(tree, lines, pts0, delta, centre, args.gate)
        _, _, k_c = cells_step(lines, pts0, delta, centre, args.gate)
        moved = SE2(*delta[:2], delta[2]).apply(pts0 - centre) + centre
        dist, idx = tree.query(moved, distance_upper_bound=args.gate)
        ours = lines.index.nearest(moved, args.gate)
        hit = ours >= 0
        same = np.allclose(np.hypot(*(lines.xy[ours[hit]] - moved[hit]).T), dist[hit], rtol=1e-12, atol=1e-12)
        assert k_t == k_c and np.array_equal(hit, np.isfinite(dist)) and same, "the two pairings disagree"
        ties += int(np.count_nonzero(ours[hit] != idx[hit]))
    times: dict[str, list[float]] = {"tree (scipy cKDTree + numpy)": [], "cells (compiled)": []}
    for i in range(args.repeats):
        pts0, delta, centre = cases[i % len(cases)]
        t = time.perf_counter()
        tree_step(tree, lines, pts0, delta, centre, args.gate)
        times["tree (scipy cKDTree + numpy)"].append(time.perf_counter() - t)
        t = time.perf_counter()
        cells_step(lines, pts0, delta, centre, args.gate)
        times["cells (compiled)"].append(time.perf_counter() - t)
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, one thread used")
    print(f"map: {where}, {len(lines)} road samples; {args.points} points per step, gate {args.gate:g} m")
    print(
        f"pairs agree on {len(cases)} steps; {ties} points paired with another sample at the same "
        "distance (a vertex shared by two segments: the cells take the lowest index)"
    )
    for name, v in times.items():
        print(f"{name:32s} median {statistics.median(v) * 1e6:8.1f} us")


if __name__ == "__main__":
    main()
