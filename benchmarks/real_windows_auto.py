"""The real KITTI windows with the segmenter's labels beside the ground-truth labels.

Three runs of :func:`interkey.evaluation.real_windows.run_windows` (every method, both modes, no
simulator): the SemanticKITTI ground-truth labels; the segmenter's labels with, for each window,
the leave-one-sequence-out model that did NOT train on the window's sequence (the fold models
``benchmarks/segmenter_loso.py`` keeps); and the shipped model's labels, which was trained on all
five sequences, so on these very scans (not an honest figure; shown for what a user of the shipped
model gets on them). Each scan is segmented once, into a copy of the sequence folders whose
``labels/`` are the model's (the scans and poses linked, not copied): the same labels as
``--labels auto`` gives, without segmenting a scan again for every mode.

    nice -n 10 .venv/bin/python -m benchmarks.real_windows_auto --models out/segmenter_loso
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Callable
from pathlib import Path

from benchmarks.bench_sim import machine
from interkey.config import Config
from interkey.evaluation import real_windows as rw
from interkey.formats import kitti as kf
from interkey.segment.model import Segmenter, cached_model, shipped_model


def cell(r: rw.WindowRecord | None) -> str:
    if r is None:
        return ""
    if not r.detected:
        return "no det."
    rank = "-" if r.true_rank is None else str(r.true_rank)
    err = "" if r.position_error_m is None else f"{r.position_error_m:.1f}m"
    return f"{rank} {'A' if r.accepted else '.'} {err}"


def segmented_root(real: Path, out: Path, model_for: Callable[[str], Segmenter]) -> Path:
    """``out/NN/`` for every sequence folder of ``real``: links to its scans and text files and a
    ``labels/`` of ``model_for(NN)``'s labels of every labelled frame."""
    for folder in rw.sequence_folders(real):
        dst = out / folder.name
        (dst / "labels").mkdir(parents=True, exist_ok=True)
        for item in folder.iterdir():
            if item.name != "labels" and not (dst / item.name).exists():
                (dst / item.name).symlink_to(item.resolve())
        model = model_for(folder.name)
        for k in rw.labelled_frames(folder):
            points = kf.read_points(folder / "velodyne" / kf.scan_file(k))
            model.label_scan(points).tofile(dst / "labels" / kf.label_file(k))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--real", type=Path, default=Path("../shared/data/real_kitti/sequences"))
    ap.add_argument("--data", type=Path, default=Path("../shared/data"))
    ap.add_argument("--models", type=Path, default=Path("out/segmenter_loso"))
    ap.add_argument("--json", type=Path, default=Path("out/real_windows_auto.json"))
    ap.add_argument("--work", type=Path, default=Path("out/real_windows_auto"))
    args = ap.parse_args()
    specs = rw.default_windows(args.real)
    runs = {
        "true": None,
        "auto-loso": lambda w: cached_model(str(args.models / f"fold_{w.sequence}.npz")),
        "auto-shipped": lambda w: shipped_model(),
    }
    records: dict[str, list[rw.WindowRecord]] = {}
    for name, segmenter in runs.items():
        t = time.perf_counter()
        records[name] = rw.run_windows(
            args.real, args.data, specs, Config(), seeds=(), segmenter=segmenter
        ).records
        print(f"{name}: {time.perf_counter() - t:.0f} s", flush=True)
    key = lambda r: (r.sequence, r.frames, r.method, r.mode)  # noqa: E731
    by = {n: {key(r): r for r in rs} for n, rs in records.items()}
    print(
        "| window | method | mode | near_m (true) | true labels | auto (LOSO fold) "
        "| auto (shipped, trained on these scans) |"
    )
    print("|---|---|---|---|---|---|---|")
    for k, r in by["true"].items():
        if r.method == rw.OSM_CONTEXT:
            continue
        near = "-" if r.near_m is None else f"{r.near_m:.1f}"
        label = rw.WindowSpec(r.sequence, r.frames).label
        print(f"| {label} | {r.method} | {r.mode} | {near} | {cell(r)} | {cell(by['auto-loso'].get(k))} "
              f"| {cell(by['auto-shipped'].get(k))} |")  # fmt: skip
    for n, rs in records.items():
        c = {m: rw.counts(rs, m) for m in rw.MODES}
        print(n, json.dumps(c))
        osm = [r for r in rs if r.method == rw.OSM_CONTEXT and r.mode == "defaults"]
        good = sum(r.position_error_m is not None and r.position_error_m <= 5.0 for r in osm)
        print(f"  {n}: OSM Context frames within 5 m (defaults): {good}/{len(osm)}")
    print(f"machine: {machine()}")
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps({n: [r.to_dict() for r in rs] for n, rs in records.items()}, indent=1))


if __name__ == "__main__":
    main()
