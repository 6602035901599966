"""`interkey calibrate-thresholds`: every method's decision threshold by one rule, on drives that
are not the benchmark's."""

from __future__ import annotations

import math
from pathlib import Path

import typer
import yaml

from .app import ConfigOption, app, console, load_config, progress_bar


@app.command("calibrate-thresholds")
def calibrate_thresholds(
    drives: int = typer.Option(3, "--drives", min=1, help="Number of calibration drives (towns)."),
    seed: int = typer.Option(
        100, "--seed", min=0, help="Seed of the first town and its drive; the others count on from it."
    ),
    length: float = typer.Option(3000.0, "--length", min=200.0, help="Length of each drive, metres."),
    precision: float | None = typer.Option(
        None,
        "--precision",
        min=0.0,
        max=1.0,
        help="Target Top-1 precision (default: InterKey's at its tau^h on the same drives).",
    ),
    z: float | None = typer.Option(
        None,
        "--z",
        min=0.0,
        help="Tolerance: a threshold qualifies while the one-sided Wilson upper bound of its precision "
        "at this normal quantile reaches the target (default: 95 %; 0: the precision itself must).",
    ),
    workers: int = typer.Option(0, "--workers", min=0, help="Worker processes; 0: one per CPU core."),
    out: Path | None = typer.Option(
        None, "-o", "--out", help="YAML file with the thresholds found (a --config override)."
    ),
    config: Path | None = ConfigOption,
) -> None:
    """Set each method's decision threshold by one rule: the same Top-1 precision as InterKey's.

    Random drives through procedural towns (seeds SEED, SEED+1, ...; never the benchmark's maps),
    every method on the same detected sites; the target is InterKey's Top-1 precision at the
    paper's tau^h, and each baseline's threshold is the largest distance at which its own Top-1
    precision is not significantly below that (the Wilson upper bound at --z reaches it)."""
    from ..bounds import check_route_length
    from ..evaluation.calibration import CONFIDENCE_Z, Top1, calibrate, calibration_drive, top1_of
    from ..evaluation.parallel import map_jobs
    from ..fileio import check_output_file
    from ..methods import METHODS
    from .eval_cmds import worker_count

    if out is not None:
        check_output_file(out, config)  # the YAML written would replace the config it was run with
    cfg = load_config(config)
    check_route_length(length)
    z = CONFIDENCE_Z if z is None else z
    seeds = list(range(seed, seed + drives))
    n = worker_count(workers, len(seeds))
    with progress_bar(f"{drives} calibration drives on {n} worker(s)") as progress:
        runs = map_jobs(
            calibration_drive, seeds, workers=n, shared={"length_m": length, "cfg": cfg}, progress=progress
        )
    top1 = {m: Top1.concat([top1_of(r[m]) for r in runs]) for m in METHODS}
    target, found = calibrate(top1, cfg, target=precision, z=z)
    console.print(
        f"calibration: {drives} drives of {length:g} m through towns {seeds[0]}..{seeds[-1]}, "
        f"target Top-1 precision {target:.4f}"
        + (" (given)" if precision is not None else f" (InterKey at tau^h = {cfg.match.threshold})")
        + f"; a threshold qualifies while its precision's Wilson upper bound at z = {z:g} reaches it"
    )
    console.print(
        f"{'method':<14}{'threshold':>10}{'bits':>6}{'precision':>11}{'accepted':>10}{'recall':>8}{'top1':>8}{'queries':>9}"
    )
    for c in found.values():
        tau = "none" if c.threshold is None else str(c.threshold)
        console.print(
            f"{c.method:<14}{tau:>10}{c.bits:>6}{_f(c.precision):>11}{_f(c.accepted):>10}"
            f"{_f(c.recall):>8}{_f(c.top1):>8}{c.queries:>9}"
        )
    keys = {
        "scan-context": "scan_context_threshold",
        "brisk": "brisk_threshold",
        "brisk-cv": "brisk_cv_threshold",
    }
    values = {keys[m]: c.threshold for m, c in found.items() if m in keys and c.threshold is not None}
    if out is not None:
        from ..fileio import atomic_write_text

        header = (
            f"# interkey calibrate-thresholds --drives {drives} --seed {seed} --length {length:g} --z {z:g}: "
            f"Top-1 precision {target:.4f}\n"
        )
        atomic_write_text(out, header + yaml.safe_dump({"match": values}, sort_keys=False))
        console.print(f"wrote {out}")


def _f(v: float) -> str:
    return "-" if not math.isfinite(v) else f"{v:.4f}"
