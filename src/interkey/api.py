"""The Python API: a program's whole job in a few calls, the same functions the command line
runs (``docs/api.md``)::

    import interkey
    cfg = interkey.Config()
    db = interkey.build_database(interkey.read_map("town.osm"), cfg)
    seq = interkey.read_sequence("sequence/")          # a KITTI-layout folder
    result = interkey.localize(seq, db, cfg)
    print(result.poses[-1])                            # x, y (metres, frame G), yaw (rad)

The package's ``__init__`` re-exports every name of :data:`__all__` lazily (PEP 562), so that
``import interkey`` loads none of the stages. This module is the top layer beside
:mod:`interkey.cli` (``docs/architecture.md``): it imports the stages, and no module of the
package imports it but that lazy ``__init__``. The functions here only supply the defaults of a
program (``cfg=None``: :class:`Config`'s defaults, the Table II values); the work is the stages'.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Literal

import numpy as np

from .config import Config
from .database import ikdb
from .database.ikdb import Database, load_database
from .datasets.readers import Format, SequenceOptions, open_sequence
from .osm.read import read_map
from .pipeline import RunResult, run
from .progress import ProgressFn
from .types import MapData, ScanSequence

__all__ = [
    "Config",
    "Database",
    "MapData",
    "RunResult",
    "ScanSequence",
    "build_database",
    "load_database",
    "localize",
    "read_map",
    "read_sequence",
]


def build_database(
    map_data: MapData,
    cfg: Config | None = None,
    *,
    method: str = "interkey",
    progress: ProgressFn | None = None,
) -> Database:
    """Describe every intersection of ``map_data`` (the drivable roads of ``cfg.roads``) with
    ``method`` (``interkey``, ``scan-context``, ``brisk``) in this process: the keypoints of
    ``interkey build-db``, which builds the same tile by tile from the file (and records the file's
    hash), in memory; :meth:`Database.save` writes it. ``progress(done, total)`` counts
    intersections."""
    return ikdb.build_database(map_data, Config() if cfg is None else cfg, method=method, progress=progress)


def read_sequence(
    path: str | Path,
    format: Format | None = None,
    *,
    labels: str | Path | None = None,
    odometry: str | Path | None = None,
    odometry_frame: Literal["camera", "lidar"] | None = None,
    label_field: str | None = None,
    cloud_topic: str | None = None,
    odometry_topic: str | None = None,
    ground_truth_topic: str | None = None,
    georef: str | Path | None = None,
) -> ScanSequence:
    """Open the LiDAR sequence at ``path`` as ``interkey localize --sequence PATH`` does:
    ``format`` one of ``kitti``, ``kitti360``, ``pcd``, ``ply``, ``rosbag`` (default: detected
    from what is on disk, :func:`interkey.datasets.readers.detect_format`), and the reader's
    options of the same names as the command's (:class:`~interkey.datasets.readers.SequenceOptions`;
    ``odometry="ground-truth"`` uses the ground truth, ``odometry="kiss-icp"`` computes it from
    the scans first, :func:`interkey.datasets.scan_odometry.with_kiss_icp`). An option that does
    not apply to the format is refused, not ignored. Scans are read lazily, when the localizer asks
    for them."""
    options = SequenceOptions(
        labels=None if labels is None else Path(labels),
        odometry=None if odometry is None else str(odometry),
        odometry_frame=odometry_frame,
        label_field=label_field,
        cloud_topic=cloud_topic,
        odometry_topic=odometry_topic,
        ground_truth_topic=ground_truth_topic,
        georef=None if georef is None else Path(georef),
    )
    if options.odometry == "kiss-icp":
        from .datasets.scan_odometry import with_kiss_icp

        return with_kiss_icp(
            lambda odo: open_sequence(path, format=format, options=dataclasses.replace(options, odometry=odo))
        )
    return open_sequence(path, format=format, options=options)


def localize(
    sequence: ScanSequence,
    database: Database,
    cfg: Config | None = None,
    *,
    prior_xy: np.ndarray | None = None,
    map_data: MapData | None = None,
    progress: ProgressFn | None = None,
) -> RunResult:
    """Localize ``sequence`` on ``database``: :func:`interkey.pipeline.run`, the loop of
    ``interkey localize``. ``cfg``'s describe settings must be the database's (others are refused,
    naming the keys). ``prior_xy``: (2,) float64 metres, frame G, a rough position (it needs
    ``cfg.match.prior_radius_m``); ``map_data``: the map the registration aligns with (default:
    the database's source file, read again). ``progress(done, total)`` counts keyframe windows.

    The result's ``poses`` are (N, 3) float64 x, y (metres, frame G of the database's
    projection), yaw (radians) per frame, NaN before the first accepted match; ``queries`` one
    record per keyframe window; ``source`` (N,) the query behind each pose, -1 for none."""
    return run(
        sequence,
        database,
        Config() if cfg is None else cfg,
        prior_xy=prior_xy,
        map_data=map_data,
        progress=progress,
    )
