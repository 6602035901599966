"""The start-up case measured: windows of a few frames at the real KITTI junctions, with the
building persistence filter kept (the defaults, ``query.few_frames_config``) and with the earlier
share rule, real scans and simulator.

A drive starts with a vehicle that has seen one junction from a few metres: a window of 3-10
scans instead of the ``keyframes.window`` keyframes (≈ 100 m). ``kept`` (the defaults) asks the
building persistence filter for its ``lidar.building_min_keyframes`` frames (3), capped at the
window's frame count; ``share`` is the rule this replaced, the same *share* of the frames as of
K keyframes (3 of 21 -> 1 of 3-10). This script measures both, for windows of 3, 5 and 10 frames
from frame 0 of every real sequence with a junction in view (00, 05, 08; and 02, 06 where none is
near), every descriptor method, the defaults: from the real scans (SemanticKITTI labels) and from
the simulator at the same poses (``--seeds``). Results: ``docs/real_windows.md``.

    python -m benchmarks.few_frames [--real ../shared/data/real_kitti/sequences]
        [--data ../shared/data] [--lengths 3,5,10] [--seeds 0,1,2] [--json FILE]

Prints one line per window, variant and method: the real record (rank, accepted, error) and the
simulated one (Top-1 seeds of all, accepted seeds, true share mean ± std).
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from interkey.config import Config
from interkey.evaluation import real_windows as rw
from interkey.methods import METHODS

VARIANTS = ("kept", "share")
"""``kept``: the defaults (``few_frames_config``); ``share``: the earlier share rule."""


def share_rule(cfg: Config, n_frames: int) -> tuple[Config, list[tuple[str, object, object]]]:
    """The rule ``few_frames_config`` replaced: the building filter asks for the same share of
    ``n_frames`` as of ``keyframes.window`` keyframes, rounded, at least 1."""
    k = cfg.keyframes.window
    min_kf = cfg.lidar.building_min_keyframes
    relaxed = max(1, min(min_kf, round(min_kf * n_frames / k))) if n_frames < k else min_kf
    if relaxed == min_kf:
        return cfg, []
    out = cfg.replace(lidar=dataclasses.replace(cfg.lidar, building_min_keyframes=relaxed))
    return out, [("lidar.building_min_keyframes", min_kf, relaxed)]


@contextlib.contextmanager
def building_filter(variant: str) -> Iterator[None]:
    """Within the block, windows are built with the defaults (``kept``) or the earlier share rule
    (``share``)."""
    original = rw.few_frames_config
    if variant == "share":
        rw.few_frames_config = share_rule  # type: ignore[assignment]
    try:
        yield
    finally:
        rw.few_frames_config = original


def windows_of(root: Path, lengths: list[int]) -> list[rw.WindowSpec]:
    """Windows of each length from the first labelled frame of every folder under ``root``
    (those long enough)."""
    out = []
    for spec in rw.default_windows(root):
        for n in lengths:
            if n <= len(spec.frames):
                out.append(rw.WindowSpec(spec.sequence, spec.frames[:n]))
    return out


def line(records: list[rw.WindowRecord], spec: rw.WindowSpec, method: str) -> str:
    """One window and method: the real record and the simulated seeds' summary."""
    mine = [
        r for r in records if r.sequence == spec.sequence and r.frames == spec.frames and r.method == method
    ]
    real = next(r for r in mine if r.source == "real")
    sims = [r for r in mine if r.source == "sim"]
    if not real.detected:
        head = "real: no detection"
    else:
        err = "-" if real.position_error_m is None else f"{real.position_error_m:.1f} m"
        head = (
            f"real: near {real.near_m} m, rank {real.true_rank or '-'}, {'A' if real.accepted else '.'} {err}"
        )
    top1 = sum(r.true_rank == 1 for r in sims)
    acc = sum(r.accepted and (r.position_error_m or 1e9) <= 5.0 for r in sims)
    shares = [r.true_share for r in sims if r.true_share is not None]
    share = f"{np.mean(shares):.3f} ± {np.std(shares):.3f}" if shares else "-"
    return f"{head:<44} sim: Top-1 {top1}/{len(sims)}, accepted ≤5 m {acc}/{len(sims)}, true share {share}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--real", type=Path, default=Path("../shared/data/real_kitti/sequences"))
    ap.add_argument("--data", type=Path, default=Path("../shared/data"))
    ap.add_argument("--lengths", default="3,5,10")
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()
    lengths = [int(x) for x in args.lengths.split(",")]
    seeds = [int(x) for x in args.seeds.split(",") if x.strip()]
    specs = windows_of(args.real, lengths)
    start = time.perf_counter()
    out: dict[str, list[dict[str, object]]] = {}
    for variant in VARIANTS:
        with building_filter(variant):
            result = rw.run_windows(
                args.real, args.data, specs, Config(), methods=METHODS, modes=("defaults",), seeds=seeds
            )
        out[variant] = [r.to_dict() for r in result.records]
        print(f"== {variant} ({'few_frames_config' if variant == 'kept' else 'the share rule'})")
        for spec in specs:
            for m in METHODS:
                label = f"{spec.sequence} f{spec.frames[0]}-{spec.frames[-1]} {m:<12}"
                print(f"{label} {line(result.records, spec, m)}")
    print(f"wall {time.perf_counter() - start:.0f} s")
    if args.json:
        args.json.write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
