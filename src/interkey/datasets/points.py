"""What a sequence's scans are without their labels: the points and the frame stamps that
odometry from the scans needs (:mod:`interkey.odometry.kiss`), for sequences that have no labels
yet.

A reader's :meth:`~interkey.types.ScanSequence.scan` refuses a frame without labels; these read
the points only. Readers that name their scan files (KITTI, KITTI-360: ``scan_path``; PCD and PLY
folders: ``files``) are read directly; any other sequence (the simulator, a ROS bag) through its
``scan``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import SequenceError
from ..formats import kitti as kf
from ..types import ScanSequence


def scan_points(seq: ScanSequence, k: int) -> np.ndarray:
    """Frame ``k``'s points, (P, 3) float64 x, y, z, metres, frame L_k, finite ones only; labels
    are neither read nor needed. Raises :class:`SequenceError` when the frame has no scan."""
    scan_path = getattr(seq, "scan_path", None)
    files = getattr(seq, "files", None)
    if scan_path is not None:
        path = Path(scan_path(k))
        if not path.is_file():
            raise SequenceError(f"{path}: no scan for frame {k} of sequence {seq.name}")
        xyz = kf.read_points(path)[:, :3].astype(np.float64)
    elif files is not None and getattr(seq, "format", None) in ("pcd", "ply"):
        from .pointfiles import read_pcd, read_ply

        path = Path(files[int(k)])
        fields = read_pcd(path) if path.suffix.lower() == ".pcd" else read_ply(path)
        missing = [a for a in "xyz" if a not in fields]
        if missing:
            raise SequenceError(f"{path}: no field {missing[0]!r} (fields: {', '.join(fields) or 'none'})")
        xyz = np.column_stack([np.asarray(fields[a], dtype=np.float64).ravel() for a in "xyz"])
    else:
        xyz = np.asarray(seq.scan(k).points[:, :3], dtype=np.float64)
    return xyz[np.isfinite(xyz).all(axis=1)]


def has_scan(seq: ScanSequence, k: int) -> bool:
    """Whether frame ``k`` has a scan (every frame, for a sequence that does not say)."""
    has = getattr(seq, "has_scan", None)
    return True if has is None else bool(has(k))


def frame_stamps(seq: ScanSequence) -> np.ndarray:
    """(N,) float64 seconds: the frame times in the clock a TUM odometry file of the sequence is
    matched in (a reader's ``stamps``: KITTI's ``times.txt`` as written, KITTI-360's Unix
    seconds), else the sequence's ``times`` (seconds since the first frame)."""
    stamps = getattr(seq, "stamps", None)
    return np.asarray(seq.times if stamps is None else stamps, dtype=float)
