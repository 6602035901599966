"""`interkey sim`: simulate a semantic LiDAR sequence on a map and write it in the KITTI layout."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import TYPE_CHECKING

import typer

from ..bounds import check_route_length
from ..config import SimConfig
from ..errors import InterkeyError
from .app import (
    BuildingsOption,
    ConfigOption,
    ForceOption,
    MapArgument,
    app,
    err_console,
    load_config,
    out_option,
    progress_bar,
)
from .map_cmds import load_map

if TYPE_CHECKING:
    from ..datasets.sim import SimulatedSequence
    from ..types import MapData


def build_sequence(
    data: MapData, route: str, sim: SimConfig, *, length_m: float, sequence: str, data_dir: Path
) -> SimulatedSequence:
    """The simulated sequence of a ``--route`` value: ``random``, ``kitti`` or a CSV file."""
    from ..datasets.sim import SimulatedSequence

    if route == "random":
        return SimulatedSequence.random(data, length_m, sim)
    if route == "kitti":
        return SimulatedSequence.kitti(data, data_dir, sequence, sim)
    path = Path(route)
    if path.suffix.lower() != ".csv":
        raise InterkeyError(f"--route: expected 'random', 'kitti' or a .csv file, got {route!r}")
    if not path.is_file():
        raise InterkeyError(f"{path}: trajectory file not found")
    return SimulatedSequence.from_csv(data, path, sim)


@app.command("sim")
def sim(
    map_path: Path = MapArgument,
    out: Path = out_option("Sequence folder to write (replaced if it exists)."),
    route: str = typer.Option(
        "random",
        "--route",
        help="random (a drive on the map), kitti (a real KITTI trajectory) or FILE.csv (time,lat,lon,yaw).",
    ),
    length: float = typer.Option(
        1000.0, "--length", min=1.0, help="--route random: length of the drive, metres."
    ),
    seed: int | None = typer.Option(
        None, "--seed", min=0, help="Seed of world, route, sensor and odometry (overrides sim.seed)."
    ),
    sequence: str = typer.Option("00", "--sequence", help="--route kitti: KITTI odometry sequence."),
    data: Path = typer.Option(
        Path("../shared/data"),
        "--data",
        help="--route kitti: the shared data folder (holds kitti_odometry/).",
    ),
    keyframes_only: bool = typer.Option(
        False,
        "--keyframes-only",
        help="Write scans only for the keyframes (D^p / D^h rule on the odometry); poses for all frames.",
    ),
    buildings: Path | None = BuildingsOption,
    config: Path | None = ConfigOption,
    force: bool = ForceOption,
) -> None:
    """Simulate a semantic LiDAR sequence on MAP and write it as a KITTI / SemanticKITTI folder.

    An HDL-64E-like sensor, SemanticKITTI labels with a segmentation model's errors, drifting
    odometry."""
    import numpy as np

    from ..fileio import claim_output
    from ..lidar.keyframes import select_keyframes
    from ..sim.export import EXPORT_MARKER, write_kitti

    cfg = load_config(config)
    if route == "random":
        check_route_length(length)
    if seed is not None:
        cfg = cfg.replace(sim=dataclasses.replace(cfg.sim, seed=seed))
    route_file = Path(route) if route not in ("random", "kitti") else None
    inputs = (map_path, buildings, config, route_file, data if route == "kitti" else None)
    # Claimed before the world is built, not after.
    with claim_output(out, marker=EXPORT_MARKER, inputs=inputs, force=force):
        data_map = load_map(map_path, buildings)
        with err_console.status("building the world", spinner="dots"):
            seq = build_sequence(data_map, route, cfg.sim, length_m=length, sequence=sequence, data_dir=data)
        keys = select_keyframes(np.asarray(seq.odometry), cfg.keyframes) if keyframes_only else None
        with progress_bar("simulating scans") as progress:
            written = write_kitti(seq, out, keyframes=keys, progress=progress)
    n_scans = len(seq) if keys is None else len(keys)
    gt = seq.ground_truth
    travelled = float(np.linalg.norm(np.diff(gt[:, :2, 3], axis=0), axis=1).sum())
    typer.echo(
        f"frames: {len(seq)}  scans: {n_scans}  length_m: {travelled:.0f}  "
        f"duration_s: {seq.times[-1]:.1f}  out: {written}"
    )
