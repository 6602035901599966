"""`interkey segment`: per-point labels from the scans themselves, written as SemanticKITTI
``.label`` files (one uint32 per point, lower 16 bits the raw semantic id), so that any command
can then read them with ``--labels DIR`` (or segment on the fly with ``--labels auto``)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import typer

from ..errors import InterkeyError
from .app import ForceOption, app, console, out_option, progress_bar
from .run_cmds import FormatOption, SequenceOption

if TYPE_CHECKING:
    from ..types import ScanSequence

LABELS_MARKER = "interkey_labels.json"
"""The marker file of a labels folder ``interkey segment`` wrote (:mod:`interkey.fileio`)."""


def label_names(seq: ScanSequence) -> list[tuple[int, str]]:
    """(frame, label file name) of every frame of ``seq`` that has a scan: the scan file's stem
    with ``.label`` (KITTI ``000042.label``, KITTI-360 ``0000000042.label``, a PCD/PLY file's
    name), else the frame index on six digits (bags)."""
    from ..datasets.points import has_scan

    scan_path = getattr(seq, "scan_path", None)
    files = getattr(seq, "files", None)
    out = []
    for k in range(len(seq)):
        if not has_scan(seq, k):
            continue
        if scan_path is not None:
            stem = Path(scan_path(k)).stem
        elif files is not None:
            stem = Path(files[k]).stem
        else:
            stem = f"{k:06d}"
        out.append((k, f"{stem}.label"))
    return out


@app.command("segment")
def segment(
    sequence: Path = SequenceOption,
    out: Path = out_option("Folder of .label files to write (one per scan, named after it)."),
    fmt: str | None = FormatOption,
    model: Path | None = typer.Option(
        None,
        "--model",
        help="Segmentation model file (.npz with its .json manifest); default: the shipped one.",
    ),
    force: bool = ForceOption,
) -> None:
    """Label every scan of SEQUENCE with the shipped segmenter (road, parking, sidewalk, other
    ground, terrain, building, vegetation, trunk, pole, fence, car, other; SemanticKITTI raw ids).

    Writes OUT/NNNNNN.label for every scan (SemanticKITTI format), atomically: a failed run leaves
    no half-written folder. The labels need no labels in the input (PCD/PLY/bag clouds without a
    label field, a KITTI folder without labels/)."""
    import numpy as np

    from ..datasets.readers import open_sequence
    from ..fileio import atomic_dir
    from ..segment.model import cached_model, shipped_model_path
    from ..segment.sequence import unlabelled_scan

    if fmt is not None:
        from ..datasets.readers import FORMATS

        if fmt not in FORMATS:
            raise InterkeyError(f"--format: unknown format {fmt!r} (choose from {', '.join(FORMATS)})")
    seq = open_sequence(sequence, format=fmt, options=_no_odometry(sequence, fmt))  # type: ignore[arg-type]
    segmenter = cached_model(str(model if model is not None else shipped_model_path()))
    frames = label_names(seq)
    if not frames:
        raise InterkeyError(f"{sequence}: no scan to segment")
    scans_dir = getattr(seq, "velodyne_dir", None)
    inputs = (scans_dir if scans_dir is not None else sequence, model)
    with (
        atomic_dir(out, marker=LABELS_MARKER, inputs=inputs, force=force) as tmp,
        progress_bar("segmenting") as progress,
    ):
        for done, (k, name) in enumerate(frames, start=1):
            labels = segmenter.label_scan(unlabelled_scan(seq, k).points)
            (tmp / name).write_bytes(labels.astype(np.uint32).tobytes())
            progress(done, len(frames))
    console.print(f"labels of {len(frames)} scans written to {out}")


def _no_odometry(sequence: Path, fmt: str | None) -> object:
    """Reader options that need no odometry file (segmentation reads the scans only): the
    readers' "odometry from the scans" placeholder; bags carry their own odometry topic."""
    from ..datasets.odometry import FROM_SCANS
    from ..datasets.readers import SequenceOptions, detect_format

    kind = fmt or detect_format(sequence)
    return SequenceOptions(odometry=FROM_SCANS) if kind != "rosbag" else SequenceOptions()
