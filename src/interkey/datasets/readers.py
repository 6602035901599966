"""Which reader opens a path: every input format, told apart by what is on disk.

=========== ============================================== ===========================================
format      what it is                                     recognised by
=========== ============================================== ===========================================
``kitti``   KITTI odometry / SemanticKITTI sequence folder a ``velodyne/`` folder
``kitti360`` a KITTI-360 drive, ``data_3d_raw/DRIVE``      a ``velodyne_points/data/`` folder
``pcd``     a folder of PCD scans with a label field       ``*.pcd`` files in the folder
``ply``     a folder of PLY scans with a label field       ``*.ply`` files in the folder
``rosbag``  ROS 2 bag folder, ``.mcap`` or ROS 1 ``.bag``  ``metadata.yaml``, or the file's suffix
=========== ============================================== ===========================================

:func:`open_sequence` opens any of them with the options that apply to it; an option that does not
apply to the format is refused, not ignored, so a user never believes a flag did something.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from pathlib import Path
from typing import TYPE_CHECKING, Literal

from ..errors import InputFileError, InterkeyError

if TYPE_CHECKING:
    from ..types import ScanSequence

Format = Literal["kitti", "kitti360", "pcd", "ply", "rosbag"]
FORMATS: tuple[Format, ...] = ("kitti", "kitti360", "pcd", "ply", "rosbag")
BAG_SUFFIXES = (".bag", ".mcap", ".db3")


@dataclass(frozen=True)
class SequenceOptions:
    """What a user may say about an input beyond its path (``None``: the reader's default).

    * ``labels`` -- folder of SemanticKITTI ``.label`` files (kitti, kitti360), or ``"auto"``:
      every scan segmented by the shipped model (:mod:`interkey.segment`; every format, no labels
      read).
    * ``label_map`` -- a label map (preset name or YAML file) translating the labels' ids to
      SemanticKITTI raw ids (every format; :mod:`interkey.segment.label_maps`).
    * ``odometry`` -- pose file or ``"ground-truth"`` (kitti, kitti360, pcd, ply).
    * ``odometry_frame`` -- ``"camera"`` or ``"lidar"``: convention of 12-column odometry
      (kitti: camera by default; kitti360, pcd, ply: lidar).
    * ``label_field`` -- name of the per-point label field (pcd, ply, rosbag; default ``label``).
    * ``cloud_topic``, ``odometry_topic``, ``ground_truth_topic`` -- topics of a bag (rosbag).
    * ``georef`` -- a ``georef.json`` (kitti, rosbag).
    """

    labels: Path | None = None
    odometry: str | None = None
    odometry_frame: Literal["camera", "lidar"] | None = None
    label_field: str | None = None
    cloud_topic: str | None = None
    odometry_topic: str | None = None
    ground_truth_topic: str | None = None
    georef: Path | None = None
    label_map: str | None = None


_APPLIES: dict[Format, tuple[str, ...]] = {
    "kitti": ("labels", "odometry", "odometry_frame", "georef"),
    "kitti360": ("labels", "odometry", "odometry_frame"),
    "pcd": ("odometry", "odometry_frame", "label_field"),
    "ply": ("odometry", "odometry_frame", "label_field"),
    "rosbag": ("label_field", "cloud_topic", "odometry_topic", "ground_truth_topic", "georef"),
}


def detect_format(path: str | Path) -> Format:
    """The format of ``path`` (see the module docstring), or :class:`InputFileError` saying what
    was expected."""
    p = Path(path)
    if p.is_file():
        if p.suffix.lower() in BAG_SUFFIXES:
            return "rosbag"
        raise InputFileError(p, f"not a sequence: a file that is not a ROS bag ({', '.join(BAG_SUFFIXES)})")
    if not p.is_dir():
        raise InputFileError(p, "sequence not found")
    if (p / "metadata.yaml").is_file():
        return "rosbag"
    if (p / "velodyne").is_dir():
        return "kitti"
    if (p / "velodyne_points" / "data").is_dir():
        return "kitti360"
    suffixes = {f.suffix.lower() for f in p.iterdir() if f.suffix.lower() in (".pcd", ".ply")}
    if len(suffixes) == 1:
        return "pcd" if ".pcd" in suffixes else "ply"
    if suffixes:
        raise InputFileError(p, "holds both .pcd and .ply scans; pass --format pcd or --format ply")
    raise InputFileError(
        p,
        "not a sequence folder: expected velodyne/ (KITTI), velodyne_points/data/ (KITTI-360), "
        "*.pcd or *.ply scans, or a ROS 2 bag (metadata.yaml)",
    )


def open_sequence(
    path: str | Path, *, format: Format | None = None, options: SequenceOptions | None = None
) -> ScanSequence:
    """Open ``path`` with the reader of ``format`` (default: :func:`detect_format`)."""
    fmt = format or detect_format(path)
    if fmt not in FORMATS:
        raise InterkeyError(f"unknown input format {fmt!r} (known: {', '.join(FORMATS)})")
    opts = options or SequenceOptions()
    if (opts.labels is not None and str(opts.labels) == "auto") or opts.label_map is not None:
        from ..segment.sequence import relabelled

        return relabelled(lambda o: open_sequence(path, format=fmt, options=o), opts)
    given = {f.name: getattr(opts, f.name) for f in fields(opts) if getattr(opts, f.name) is not None}
    stray = [k for k in given if k not in _APPLIES[fmt]]
    if stray:
        raise InterkeyError(f"--{stray[0].replace('_', '-')} does not apply to {fmt} input ({path})")
    if fmt == "kitti":
        from .kitti import KittiSequence

        return KittiSequence(
            path,
            labels_dir=opts.labels,
            odometry=opts.odometry,
            odometry_frame=opts.odometry_frame or "camera",
            georef=opts.georef,
        )
    if fmt == "kitti360":
        from .kitti360 import Kitti360Sequence

        return Kitti360Sequence(
            path,
            labels_dir=opts.labels,
            odometry=opts.odometry,
            odometry_frame=opts.odometry_frame or "lidar",
        )
    if fmt in ("pcd", "ply"):
        from .pointfiles import PointFolderSequence

        return PointFolderSequence(
            path,
            format=fmt,
            label_field=opts.label_field or "label",
            odometry=opts.odometry,
            odometry_frame=opts.odometry_frame or "lidar",
        )
    from .rosbag import RosbagSequence

    return RosbagSequence(
        path,
        cloud_topic=opts.cloud_topic,
        odometry_topic=opts.odometry_topic,
        ground_truth_topic=opts.ground_truth_topic,
        label_field=opts.label_field or "label",
        georef=opts.georef,
    )
