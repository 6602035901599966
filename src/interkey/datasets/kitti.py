"""KITTI odometry / SemanticKITTI sequences on disk, as a :class:`~interkey.types.ScanSequence`.

A sequence folder has the layout of SemanticKITTI's ``sequences/NN`` (and of the simulator's
export); :mod:`interkey.formats.kitti` describes that layout and reads every file of it,
:mod:`interkey.formats.tum` reads TUM odometry. This module decides what the files mean.

Conventions (all poses returned are 4 x 4 float64 in the LiDAR frame):

* Ground truth ``T_W_Lk = Tr^-1 . P_k . Tr`` with ``P_k`` the camera pose of ``poses.txt`` and
  ``Tr = T_cam0_velo``: W is the pose file's world with LiDAR axes. For real KITTI, where
  ``P_0`` is the identity, W is the Velodyne frame of frame 0; the simulator writes its map frame
  G this way, so there W = G. Where the folder has no
  ``poses.txt``, the KITTI odometry layout ``dataset/poses/NN.txt`` beside ``dataset/sequences/NN``
  is used; with neither, the sequence has no ground truth.
* Odometry in KITTI format is in the camera convention by default (converted with ``Tr`` exactly
  like the ground truth); pass ``odometry_frame="lidar"`` for 12-column files already in the LiDAR
  frame. TUM format (``t tx ty tz qx qy qz qw``, ``#`` comments allowed) is always in the LiDAR
  frame; its stamps are matched to ``times.txt`` (same clock, as written in the file) by the
  nearest stamp within half a frame period, else :class:`~interkey.errors.SequenceError`.
* Without any odometry file the loader refuses to guess: pass ``odometry="ground-truth"`` to use
  the ground truth as (perfect) odometry.
* Predicted labels (e.g. RangeNet++) in the same format can be read from another folder:
  ``labels_dir``.

Constructing a sequence reads only the small text files; scans are read by :meth:`KittiSequence.scan`.
Scans may exist for only some frames (the simulator's ``--keyframes-only`` export):
:meth:`KittiSequence.has_scan` tells which.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Literal

import numpy as np

from ..errors import InputFileError, SequenceError
from ..fileio import not_a_file
from ..formats import kitti as kf
from ..geo import Georeference
from ..types import Scan
from .odometry import DEFAULT_PERIOD_S, GROUND_TRUTH, load_odometry, match_by_time
from .stored import StoredPoses

__all__ = ["DEFAULT_PERIOD_S", "GROUND_TRUTH", "KittiSequence", "match_by_time"]

log = logging.getLogger(__name__)

_ORTHO_TOL = 1e-2


class KittiSequence(StoredPoses):
    """One KITTI / SemanticKITTI sequence folder; implements :class:`~interkey.types.ScanSequence`.

    Parameters
    ----------
    path
        The sequence folder (see the module docstring for its layout).
    labels_dir
        Folder of ``NNNNNN.label`` files to use instead of ``path/labels`` (predicted labels).
    odometry
        Pose file of the odometry (KITTI or TUM format, told apart by the number of columns: 12 or
        8); default ``path/odometry.txt``. The string ``"ground-truth"`` uses the ground truth.
    georef
        A ``georef.json`` path or a :class:`~interkey.geo.Georeference`; default
        ``path/georef.json`` where present, else none.
    name
        Sequence name; default the folder name.
    odometry_frame
        Frame convention of a 12-column odometry file: ``"camera"`` (KITTI's, converted with
        ``Tr``) or ``"lidar"``.

    Raises
    ------
    InputFileError
        A file is missing, unreadable or malformed (the message names it, with the line number).
    SequenceError
        The files disagree (frame counts, timestamps).
    """

    def __init__(
        self,
        path: str | Path,
        *,
        labels_dir: str | Path | None = None,
        odometry: str | Path | None = None,
        georef: str | Path | Georeference | None = None,
        name: str | None = None,
        odometry_frame: Literal["camera", "lidar"] = "camera",
    ) -> None:
        self.path = Path(path)
        if not self.path.is_dir():
            raise InputFileError(self.path, "sequence folder not found")
        self.name = name if name is not None else self.path.resolve().name
        self.velodyne_dir = self.path / kf.VELODYNE_DIR
        self.labels_dir = Path(labels_dir) if labels_dir is not None else self.path / kf.LABELS_DIR
        if labels_dir is not None and not self.labels_dir.is_dir():
            raise InputFileError(self.labels_dir, "labels folder not found")
        if odometry_frame not in ("camera", "lidar"):
            raise ValueError(f"odometry_frame must be 'camera' or 'lidar', got {odometry_frame!r}")
        self.odometry_frame = odometry_frame

        self._calib_path = self.path / kf.CALIB
        self._Tr: np.ndarray | None = None

        times_path = self.path / kf.TIMES
        raw_times = kf.read_times(times_path)
        n = len(raw_times)

        gt_path = self._ground_truth_path()
        self._ground_truth: np.ndarray | None = None
        if gt_path is not None:
            P = kf.read_kitti_poses(gt_path)
            _check_count(gt_path, len(P), times_path, n)
            self._ground_truth = kf.camera_to_lidar(P, self._tr())
        self.ground_truth_path = gt_path

        self._odometry, self.odometry_path = self._load_odometry(
            odometry, raw_times, times_path, odometry_frame
        )
        self._times = raw_times - raw_times[0]
        self.stamps = raw_times  # the clock of TUM odometry: times.txt as written
        self._georef = self._load_georef(georef)

    # -- ScanSequence protocol ---------------------------------------------------------------

    def __len__(self) -> int:
        return len(self._times)

    def scan_path(self, k: int) -> Path:
        return self.velodyne_dir / kf.scan_file(self._index(k))

    def label_path(self, k: int) -> Path:
        return self.labels_dir / kf.label_file(self._index(k))

    def has_scan(self, k: int) -> bool:
        """Whether frame k's scan file exists (its labels are checked only by :meth:`scan`)."""
        return self.scan_path(k).is_file()

    def unreadable_scans(self) -> dict[int, str]:
        """Frames whose scan entry exists but is no scan file, and what it is (``"a folder"``,
        ``"a FIFO"``, ``"a symlink loop"``, ``"a dangling link"``, ...: :func:`~interkey.fileio.not_a_file`);
        :func:`~interkey.lidar.keyframes.sequence_keyframes` says so, since such a frame is taken
        as a frame without a scan."""
        out = {}
        for k in range(len(self)):
            what = not_a_file(self.scan_path(k))
            if what is not None:
                out[k] = what
        return out

    def scan(self, k: int) -> Scan:
        """Read frame k's points and labels.

        Raises :class:`SequenceError` when the scan or its label file is missing or the counts
        disagree, :class:`InputFileError` when a file is truncated."""
        bin_path = self.scan_path(k)
        if not bin_path.is_file():
            raise SequenceError(f"{bin_path}: no scan for frame {k} of sequence {self.name}")
        points = kf.read_points(bin_path)
        label_path = self.label_path(k)
        if not label_path.is_file():
            raise SequenceError(f"{label_path}: no labels for frame {k} (scan {bin_path.name})")
        labels = kf.read_labels(label_path)
        if len(labels) != len(points):
            raise SequenceError(f"{label_path}: {len(labels)} labels but {bin_path} has {len(points)} points")
        return Scan(points=points, labels=labels)

    def __repr__(self) -> str:
        return f"KittiSequence({str(self.path)!r}, frames={len(self)}, name={self.name!r})"

    # -- internals ------------------------------------------------------------------------------

    def _index(self, k: int) -> int:
        k = int(k)
        if not 0 <= k < len(self):
            raise IndexError(f"frame {k} out of range for sequence {self.name} of {len(self)} frames")
        return k

    def _tr(self) -> np.ndarray:
        if self._Tr is None:
            self._Tr = kf.read_calib_tr(self._calib_path)
        return self._Tr

    def _ground_truth_path(self) -> Path | None:
        own = self.path / kf.POSES
        if own.is_file():
            return own
        # KITTI odometry layout: dataset/sequences/NN/ and dataset/poses/NN.txt.
        beside = self.path.resolve().parent.parent / "poses" / f"{self.path.resolve().name}.txt"
        return beside if beside.is_file() else None

    def _load_odometry(
        self,
        odometry: str | Path | None,
        raw_times: np.ndarray,
        times_path: Path,
        frame: str,
    ) -> tuple[np.ndarray, Path | None]:
        def rows(T: np.ndarray, path: Path) -> np.ndarray:
            _check_count(path, len(T), times_path, len(raw_times))
            return T

        return load_odometry(
            odometry,
            default=self.path / kf.ODOMETRY,
            ground_truth=self._ground_truth,
            times=raw_times,
            frame=frame,
            tr=self._tr,
            owner=self.path,
            rows=rows,
            ground_truth_file=kf.POSES,
        )

    def _load_georef(self, georef: str | Path | Georeference | None) -> Georeference | None:
        if isinstance(georef, Georeference):
            return georef
        if georef is None:
            default = self.path / kf.GEOREF
            return kf.read_georef(default) if default.is_file() else None
        return kf.read_georef(Path(georef))


def _check_count(path: Path, n: int, times_path: Path, n_times: int) -> None:
    if n != n_times:
        raise SequenceError(
            f"{path}: {n} poses but {times_path} has {n_times} frames (missing or extra frames)"
        )
