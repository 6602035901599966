"""`interkey realism`: check the simulator against real scans, real building profiles and
SemanticKITTI's class distribution (:mod:`interkey.evaluation.realism`)."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import typer

from .. import config as cfgmod
from ..errors import InterkeyError
from ..fileio import atomic_dir
from .app import (
    BuildingsOption,
    ConfigOption,
    ForceOption,
    MapArgument,
    app,
    console,
    err_console,
    load_config,
    out_option,
    progress_bar,
)
from .map_cmds import load_map


@app.command("realism")
def realism_cmd(
    map_path: Path = MapArgument,
    sequence: str = typer.Option(
        ...,
        "--sequence",
        help="KITTI odometry sequence whose poses place the scans on MAP.",
        show_default=False,
    ),
    scans: Path | None = typer.Option(
        None,
        "--scans",
        help="KITTI-layout folder of real scans (velodyne/NNNNNN.bin, optional labels/NNNNNN.label; "
        "names are frame indices): each is compared with the simulator at its ground-truth pose.",
    ),
    profiles: Path | None = typer.Option(
        None,
        "--profiles",
        help="Building-range profiles in the layout of OSM Context's full LiDAR descriptors "
        "(row k = frame k, 360 values, metres): compared with simulated scans' profiles.",
    ),
    step: int = typer.Option(
        10,
        "--step",
        min=1,
        help="--profiles: simulate every N-th frame (1: also how often a building is seen in one "
        "sweep only).",
    ),
    classes: bool = typer.Option(
        False,
        "--classes",
        help="Also compare the class shares along the sequence's keyframes with SemanticKITTI's "
        "distribution (semantickitti/semantic-kitti.yaml under --data), and the simulated "
        "segmentation's per-class IoU with RangeNet++'s.",
    ),
    data: Path = typer.Option(
        Path("../shared/data"), "--data", help="The shared data folder (KITTI poses and georeference)."
    ),
    seed: int | None = typer.Option(None, "--seed", min=0, help="Simulator seed (overrides sim.seed)."),
    out: Path = out_option("Folder for realism.json, tables.md and config.yaml."),
    buildings: Path | None = BuildingsOption,
    config: Path | None = ConfigOption,
    force: bool = ForceOption,
) -> None:
    """Compare the simulator with reality: real scans at the same poses (--scans), building
    profiles along a whole sequence (--profiles), class shares along its keyframes (--classes)."""
    from ..datasets.sim import SimulatedSequence
    from ..evaluation import realism
    from ..evaluation.report import write_results_json

    if scans is None and profiles is None and not classes:
        raise InterkeyError("realism: nothing to compare; give --scans DIR, --profiles FILE or --classes")
    cfg = load_config(config)
    if seed is not None:
        cfg = cfg.replace(sim=dataclasses.replace(cfg.sim, seed=seed))
    content = None
    if classes:
        content = realism.read_semantickitti_content(data / "semantickitti" / "semantic-kitti.yaml")
    data_map = load_map(map_path, buildings)
    results: dict[str, Any] = {
        "meta": {
            "map": str(map_path),
            "sequence": sequence,
            "scans": None if scans is None else str(scans),
            "profiles": None if profiles is None else str(profiles),
            "seed": cfg.sim.seed,
        }
    }
    tables: list[str] = []
    if scans is not None:
        with progress_bar("comparing real scans") as progress:
            frames = realism.compare_scans(data_map, data, sequence, scans, cfg.sim, progress=progress)
        results["frames"] = frames
        tables.append(realism.table_scans(frames, fmt="markdown"))
        console.print(realism.table_scans(frames), soft_wrap=True)
    if profiles is not None or classes:
        with err_console.status("building the world", spinner="dots"):
            seq = SimulatedSequence.kitti(data_map, data, sequence, cfg.sim, name=f"kitti{sequence}-sim")
        if profiles is not None:
            real = realism.read_profiles(profiles, frames=len(seq))
            with progress_bar("building profiles") as progress:
                p = realism.compare_profiles(seq, real, step=step, progress=progress)
            results["profiles"] = p
            tables.append(realism.table_profiles(p, fmt="markdown"))
            console.print(realism.table_profiles(p), soft_wrap=True)
        if content is not None:
            with progress_bar("keyframe class shares") as progress:
                shares = realism.keyframe_shares(seq, cfg.keyframes, progress=progress)
            shares["semantickitti"] = {n: content[k] for n, k in realism.SEMANTICKITTI_CLASSES.items()}
            results["classes"] = shares
            tables += [
                realism.table_classes(shares, content, fmt="markdown"),
                realism.table_iou(shares["iou"], fmt="markdown"),
            ]
            console.print(realism.table_classes(shares, content), soft_wrap=True)
            console.print(realism.table_iou(shares["iou"]), soft_wrap=True)
    inputs = (map_path, scans, profiles, buildings, config)
    with atomic_dir(out, marker="realism.json", inputs=inputs, force=force) as tmp:
        write_results_json(tmp / "realism.json", results)
        (tmp / "tables.md").write_text("\n".join(tables), encoding="utf-8")
        (tmp / "config.yaml").write_text(cfgmod.dump_yaml(cfg), encoding="utf-8")
    console.print(f"realism report written to {out}")
