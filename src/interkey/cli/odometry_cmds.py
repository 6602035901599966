"""`interkey odometry`: odometry from a sequence's scans by KISS-ICP, written as a TUM file the
readers accept (LiDAR axes, the sequence's stamps); and ``--odometry kiss-icp`` of the commands
that read a sequence (:func:`with_kiss_icp`)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import typer

from ..errors import InterkeyError
from .app import app, console, progress_bar

if TYPE_CHECKING:
    from ..types import ScanSequence

OnFailureOption = typer.Option(
    "coast",
    "--on-failure",
    help="KISS-ICP odometry: on a frame it fails on (too few points, a jump no vehicle makes), coast "
    "(constant velocity, the frame flagged in the odometry file) or stop (exit 2, naming the frame, "
    "writing nothing).",
)


def with_kiss_icp(open_with: Callable[[str], ScanSequence], *, on_failure: str = "coast") -> ScanSequence:
    """:func:`interkey.datasets.scan_odometry.with_kiss_icp` with a progress bar."""
    from ..datasets.scan_odometry import with_kiss_icp as opened

    with progress_bar("KISS-ICP odometry") as progress:
        return opened(open_with, on_failure=on_failure, progress=progress)


def _is_odometry_file(path: Path) -> bool:
    from ..datasets.scan_odometry import HEADER

    with open(path, "rb") as fh:
        head = fh.read(64)
    return head.startswith(HEADER.encode()) or head.startswith(b"# timestamp tx ty tz qx qy qz qw")


@app.command("odometry")
def odometry(
    sequence: Path = typer.Option(
        ...,
        "--sequence",
        help="The LiDAR sequence: a KITTI folder, a KITTI-360 drive, a folder of .pcd or .ply scans "
        "(labels are not needed).",
        show_default=False,
    ),
    out: Path = typer.Option(
        ..., "-o", "--out", help="TUM file to write (t x y z qx qy qz qw, LiDAR axes).", show_default=False
    ),
    fmt: str | None = typer.Option(
        None, "--format", help="Input format (default: detected from --sequence)."
    ),
    on_failure: str = OnFailureOption,
    max_range: float = typer.Option(
        100.0, "--max-range", min=1.0, help="Points farther than this are dropped, metres."
    ),
    min_range: float = typer.Option(
        0.0, "--min-range", min=0.0, help="Points nearer than this are dropped, metres."
    ),
    voxel_size: float | None = typer.Option(
        None, "--voxel-size", min=0.01, help="Voxel of the local map, metres (default: max range / 100)."
    ),
    kitti_correction: bool = typer.Option(
        False,
        "--kitti-correction",
        help="Correct real KITTI scans' 0.205° vertical-angle bias (as KISS-ICP does for KITTI); "
        "not for other sensors or simulated scans.",
    ),
) -> None:
    """Compute odometry from a sequence's scans with KISS-ICP and write it as a TUM file.

    The poses are the LiDAR's in the LiDAR frame of frame 0, stamped with the sequence's own
    frame times, so that `--odometry FILE` of `interkey localize` reads them for the same
    sequence. Needs the extra: pip install 'interkey\\[odometry]'."""
    from ..datasets.odometry import FROM_SCANS
    from ..datasets.readers import FORMATS, SequenceOptions, open_sequence
    from ..datasets.scan_odometry import kiss_odometry
    from ..fileio import atomic_write_text, check_output_file
    from ..odometry.kiss import ON_FAILURE, KissOptions, require_kiss_icp

    if on_failure not in ON_FAILURE:  # before the work (kiss_odometry checks it again, for localize)
        raise InterkeyError(f"--on-failure: expected {' or '.join(ON_FAILURE)}, got {on_failure!r}")
    if fmt is not None and fmt not in FORMATS:
        raise InterkeyError(f"--format: unknown format {fmt!r} (choose from {', '.join(FORMATS)})")
    check_output_file(out, sequence, kind="an odometry file interkey wrote", accept=_is_odometry_file)
    require_kiss_icp()
    if max_range <= min_range:
        raise InterkeyError(f"--max-range {max_range:g} must exceed --min-range {min_range:g}")
    seq = open_sequence(sequence, format=fmt, options=SequenceOptions(odometry=FROM_SCANS))  # type: ignore[arg-type]
    options = KissOptions(
        max_range_m=max_range,
        min_range_m=min_range,
        voxel_size_m=voxel_size,
        kitti_correction=kitti_correction,
    )
    with progress_bar("KISS-ICP odometry") as progress:
        text, result = kiss_odometry(seq, options=options, on_failure=on_failure, progress=progress)
    atomic_write_text(out, text)
    import numpy as np

    length = float(np.linalg.norm(np.diff(result.T[:, :3, 3], axis=0), axis=1).sum())
    console.print(f"odometry written to {out}")
    typer.echo(
        f"frames: {len(result.T)}  registered: {len(result.T) - len(result.failed) - len(result.unscanned)}  "
        f"failed: {len(result.failed)}  without_scan: {len(result.unscanned)}  length_m: {length:.1f}"
    )
