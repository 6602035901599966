"""KITTI-360 drives on disk.

The folders of the KITTI-360 release that the reader uses (``DRIVE`` = ``2013_05_28_drive_0000_sync``)::

    KITTI-360/
      calibration/calib_cam_to_pose.txt     ``image_00: ...`` 3 x 4 T_pose_cam0 (camera 0 -> GPS/IMU)
      calibration/calib_cam_to_velo.txt     3 x 4 T_velo_cam0 (camera 0 -> Velodyne)
      data_3d_raw/DRIVE/velodyne_points/
        data/NNNNNNNNNN.bin                 float32 x, y, z, reflectance per point (frame L_k)
        timestamps.txt                      one ``YYYY-MM-DD hh:mm:ss.fffffffff`` per scan
      data_poses/DRIVE/poses.txt            ``frame r11 r12 r13 t1 ... t3``: T_W_pose (GPS/IMU -> world)
      data_poses/DRIVE/oxts/data/*.txt      optional: OXTS packets (lat, lon, alt, roll, pitch, yaw, ...)

The sequence is opened from ``data_3d_raw/DRIVE`` (or from the KITTI-360 root and a drive name).

Conventions:

* Frames: the scans that have a pose in ``poses.txt`` (KITTI-360 gives none for some scans, mostly
  while the car stands still); :attr:`Kitti360Sequence.frame_ids` maps frame k to its scan number.
  Without ``poses.txt`` (the test drives) every scan is a frame and there is no ground truth.
* Ground truth ``T_W_Lk = T_W_pose(k) . T_pose_cam0 . T_velo_cam0^-1``, LiDAR axes.
* Georeference: KITTI-360's world frame W is the OXTS convention of its devkit
  (``convertOxtsToPose``): KITTI's spherical Mercator with the scale of, and the origin at,
  48.9843445 N 8.4295857 E (x east, y north, z altitude). Where the drive's OXTS packets are
  present they are compared with the poses, and a disagreement of more than
  :data:`OXTS_TOLERANCE_M` is logged as a warning (a sign of mixed-up folders).
* Labels: KITTI-360 has no per-scan labels; they are read from a folder in SemanticKITTI's format
  (``labels_dir``, default ``DRIVE/labels``: one uint32 per point, lower 16 bits the raw semantic
  id), named like the scans (``0000000042.label``) or with six digits (``000042.label``).
* Odometry: a KITTI (12 columns) or TUM (8 columns) pose file as for
  :class:`~interkey.datasets.kitti.KittiSequence`, default ``DRIVE/odometry.txt``. A 12-column
  file has one line per scan (``timestamps.txt``) or per frame, in the LiDAR frame by default
  (``odometry_frame="camera"``: camera 0 of ``calib_cam_to_velo.txt``); TUM stamps are Unix
  seconds (the clock of ``timestamps.txt``) or seconds since the first scan.
  ``odometry="ground-truth"`` uses the ground truth.
"""

from __future__ import annotations

import logging
import math
from pathlib import Path
from typing import Literal

import numpy as np

from ..errors import InputFileError, SequenceError
from ..formats.kitti import read_labels, read_points
from ..geo import EARTH_RADIUS_M, Georeference
from ..types import Scan
from .odometry import load_odometry
from .stored import StoredPoses

log = logging.getLogger(__name__)

ORIGIN_LAT, ORIGIN_LON = 48.9843445, 8.4295857
"""Origin of KITTI-360's world frame (its devkit's ``convertOxtsToPose``: a lake in Karlsruhe)."""

GEOREFERENCE = Georeference(ORIGIN_LAT, ORIGIN_LON, 0.0, "mercator", np.eye(4))
"""KITTI-360's world frame W tied to WGS84 (the same for every drive)."""

ABSOLUTE_STAMP_S = 1e8
"""TUM stamps above this are Unix seconds (1973 onwards), below it seconds since the first scan."""

OXTS_TOLERANCE_M = 10.0
"""Median horizontal distance between OXTS fixes and ``poses.txt`` above which a warning is logged."""


class Kitti360Sequence(StoredPoses):
    """One KITTI-360 drive; implements :class:`~interkey.types.ScanSequence`.

    Parameters
    ----------
    path
        The drive's folder ``KITTI-360/data_3d_raw/DRIVE`` (see the module docstring).
    labels_dir
        Folder of SemanticKITTI-format ``.label`` files, default ``path/labels``.
    odometry
        Pose file of the odometry (KITTI or TUM format), default ``path/odometry.txt``;
        ``"ground-truth"`` uses the ground truth.
    odometry_frame
        Convention of a 12-column odometry file: ``"lidar"`` (default) or ``"camera"``.
    name
        Sequence name; default the drive's folder name.

    Raises
    ------
    InputFileError
        A file is missing, unreadable or malformed (the message names it).
    SequenceError
        The files disagree (frame numbers, counts).
    """

    def __init__(
        self,
        path: str | Path,
        *,
        labels_dir: str | Path | None = None,
        odometry: str | Path | None = None,
        odometry_frame: Literal["camera", "lidar"] = "lidar",
        name: str | None = None,
    ) -> None:
        self.path = Path(path)
        self.velodyne_dir = self.path / "velodyne_points" / "data"
        if not self.velodyne_dir.is_dir():
            raise InputFileError(
                self.velodyne_dir, "not found: expected a KITTI-360 drive folder data_3d_raw/DRIVE"
            )
        self.drive = self.path.resolve().name
        self.root = self.path.resolve().parent.parent
        self.name = name if name is not None else self.drive
        self.labels_dir = Path(labels_dir) if labels_dir is not None else self.path / "labels"
        if labels_dir is not None and not self.labels_dir.is_dir():
            raise InputFileError(self.labels_dir, "labels folder not found")
        if odometry_frame not in ("camera", "lidar"):
            raise ValueError(f"odometry_frame must be 'camera' or 'lidar', got {odometry_frame!r}")
        self.odometry_frame = odometry_frame

        stamps_path = self.path / "velodyne_points" / "timestamps.txt"
        scan_ns = read_datetimes(stamps_path)
        calib = self.root / "calibration"
        self._T_velo_cam0 = read_matrix_line(calib / "calib_cam_to_velo.txt", key=None)
        poses_path = self.root / "data_poses" / self.drive / "poses.txt"
        if poses_path.is_file():
            ids, T_W_pose = read_kitti360_poses(poses_path)
            beyond = ids >= len(scan_ns)
            if beyond.any():
                raise SequenceError(
                    f"{poses_path}: frame {int(ids[beyond][0])} has a pose but {stamps_path} lists "
                    f"{len(scan_ns)} scans"
                )
            T_pose_cam0 = read_matrix_line(calib / "calib_cam_to_pose.txt", key="image_00")
            T_pose_velo = T_pose_cam0 @ np.linalg.inv(self._T_velo_cam0)
            self.frame_ids = ids
            self._ground_truth: np.ndarray | None = T_W_pose @ T_pose_velo
            self.ground_truth_path: Path | None = poses_path
            self._check_oxts(ids, T_W_pose)
        else:
            self.frame_ids = np.arange(len(scan_ns), dtype=np.int64)
            self._ground_truth = None
            self.ground_truth_path = None
        frame_ns = scan_ns[self.frame_ids]
        self._times = (frame_ns - frame_ns[0]) / 1e9
        self.stamps = frame_ns / 1e9  # Unix seconds, one clock a TUM odometry file may use
        self._odometry, self.odometry_path = self._load_odometry(odometry, odometry_frame, scan_ns, frame_ns)

    # -- Sequence protocol ----------------------------------------------------------------------

    def __len__(self) -> int:
        return len(self.frame_ids)

    @property
    def georef(self) -> Georeference:
        return GEOREFERENCE

    def scan_path(self, k: int) -> Path:
        return self.velodyne_dir / f"{self._raw(k):010d}.bin"

    def label_path(self, k: int) -> Path:
        raw = self._raw(k)
        same = self.labels_dir / f"{raw:010d}.label"
        short = self.labels_dir / f"{raw:06d}.label"
        return short if not same.is_file() and short.is_file() else same

    def has_scan(self, k: int) -> bool:
        return self.scan_path(k).is_file()

    def scan(self, k: int) -> Scan:
        """Frame k's points (frame L_k) and labels."""
        bin_path = self.scan_path(k)
        if not bin_path.is_file():
            raise SequenceError(f"{bin_path}: no scan for frame {k} of drive {self.name}")
        points = read_points(bin_path)
        label_path = self.label_path(k)
        if not label_path.is_file():
            raise SequenceError(
                f"{label_path}: no labels for scan {bin_path.name} (KITTI-360 has none of its own: "
                "pass --labels DIR, a folder of SemanticKITTI-format .label files)"
            )
        labels = read_labels(label_path)
        if len(labels) != len(points):
            raise SequenceError(f"{label_path}: {len(labels)} labels but {bin_path} has {len(points)} points")
        return Scan(points=points, labels=labels)

    def __repr__(self) -> str:
        return f"Kitti360Sequence({str(self.path)!r}, frames={len(self)})"

    # -- internals ------------------------------------------------------------------------------

    def _raw(self, k: int) -> int:
        k = int(k)
        if not 0 <= k < len(self):
            raise IndexError(f"frame {k} out of range for drive {self.name} of {len(self)} frames")
        return int(self.frame_ids[k])

    def _tr(self) -> np.ndarray:
        """``Tr = T_cam0_velo`` for camera-convention odometry."""
        return np.linalg.inv(self._T_velo_cam0)

    def _load_odometry(
        self, odometry: str | Path | None, frame: str, scan_ns: np.ndarray, frame_ns: np.ndarray
    ) -> tuple[np.ndarray, Path | None]:
        """A TUM file's stamps are either clock (Unix seconds or since the first scan); a KITTI
        file has a line per scan or per frame."""

        def rows(T: np.ndarray, path: Path) -> np.ndarray:
            if len(T) == len(scan_ns):
                return T[self.frame_ids]
            if len(T) == len(self):
                return T
            raise SequenceError(
                f"{path}: {len(T)} poses, but the drive has {len(scan_ns)} scans and "
                f"{len(self)} frames with a pose"
            )

        return load_odometry(
            odometry,
            default=self.path / "odometry.txt",
            ground_truth=self._ground_truth,
            times=(frame_ns - scan_ns[0]) / 1e9,
            clock=lambda stamps: (frame_ns if stamps[0] > ABSOLUTE_STAMP_S else frame_ns - scan_ns[0]) / 1e9,
            frame=frame,
            tr=self._tr,
            owner=self.path,
            rows=rows,
        )

    def _check_oxts(self, ids: np.ndarray, T_W_pose: np.ndarray) -> None:
        """Compare the OXTS fixes, where present, with the poses in the world frame W."""
        for folder in (
            self.root / "data_poses" / self.drive / "oxts" / "data",
            self.root / "data_poses_oxts" / "data_poses" / self.drive / "oxts" / "data",
        ):
            if folder.is_dir():
                break
        else:
            return
        gaps = []
        for k in ids[:: max(1, len(ids) // 50)]:  # a sample of the drive is enough for a sanity check
            packet = folder / f"{int(k):010d}.txt"
            if packet.is_file():
                lat, lon = read_oxts_latlon(packet)
                xy = oxts_to_world(lat, lon)
                gaps.append(float(np.hypot(*(xy - T_W_pose[ids == k][0, :2, 3]))))
        if gaps and float(np.median(gaps)) > OXTS_TOLERANCE_M:
            log.warning(
                "%s: the OXTS fixes lie %.0f m (median) from poses.txt; are these folders of the same drive?",
                folder,
                float(np.median(gaps)),
            )


# ---------------------------------------------------------------------------------------------
# File readers
# ---------------------------------------------------------------------------------------------


def read_datetimes(path: Path) -> np.ndarray:
    """``timestamps.txt`` (``YYYY-MM-DD hh:mm:ss.fffffffff`` per line, UTC) -> (N,) int64
    nanoseconds since the Unix epoch."""
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except FileNotFoundError:
        raise InputFileError(path, "file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputFileError(path, f"cannot read ({exc})") from exc
    while lines and not lines[-1].strip():
        lines.pop()
    if not lines:
        raise InputFileError(path, "no timestamps (a drive needs at least one scan)")
    stamps = np.empty(len(lines), dtype="datetime64[ns]")
    for i, line in enumerate(lines):
        try:
            stamps[i] = np.datetime64(line.strip().replace(" ", "T"), "ns")
        except ValueError:
            raise InputFileError(path, f"line {i + 1}: not a date and time: {line.strip()[:40]!r}") from None
    t = stamps.astype(np.int64)
    back = np.flatnonzero(np.diff(t) < 0)
    if back.size:
        raise InputFileError(path, f"line {back[0] + 2}: time goes backwards")
    return t


def read_matrix_line(path: Path, *, key: str | None) -> np.ndarray:
    """A 3 x 4 matrix (row-major, 12 numbers) from a calibration file -> (4, 4) float64: the line
    ``key: ...``, or with ``key=None`` the first line of 12 numbers."""
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except FileNotFoundError:
        raise InputFileError(path, "calibration file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputFileError(path, f"cannot read ({exc})") from exc
    for lineno, line in enumerate(lines, start=1):
        name, sep, rest = line.partition(":")
        if key is not None and (not sep or name.strip() != key):
            continue
        text = rest if key is not None else line
        try:
            values = [float(v) for v in text.split()]
        except ValueError:
            raise InputFileError(path, f"line {lineno}: not a list of numbers") from None
        if len(values) != 12 or not all(math.isfinite(v) for v in values):
            raise InputFileError(
                path, f"line {lineno}: expected 12 finite numbers (3 x 4), got {len(values)}"
            )
        T = np.eye(4)
        T[:3, :] = np.reshape(values, (3, 4))
        return T
    raise InputFileError(path, f"no '{key}:' line" if key is not None else "no matrix")


def read_kitti360_poses(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """``poses.txt`` of ``data_poses`` -> (M,) int64 frame numbers and (M, 4, 4) float64 poses."""
    rows = []
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise InputFileError(path, f"cannot read ({exc})") from exc
    for lineno, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        try:
            values = [float(v) for v in line.split()]
        except ValueError:
            raise InputFileError(path, f"line {lineno}: not a list of numbers") from None
        if len(values) != 13 or not all(math.isfinite(v) for v in values):
            raise InputFileError(
                path, f"line {lineno}: {len(values)} numbers; expected a frame number and 12"
            )
        if not (values[0].is_integer() and 0 <= values[0] < 2**53):
            # checked before the cast to int64, which a number like 1e303 would overflow
            raise InputFileError(path, f"line {lineno}: frame number {values[0]:g} is not a frame index")
        rows.append(values)
    if not rows:
        raise InputFileError(path, "no poses")
    a = np.asarray(rows)
    ids = a[:, 0].astype(np.int64)
    if np.any(ids < 0) or np.any(np.diff(ids) <= 0):
        raise InputFileError(path, "frame numbers must be non-negative and increasing")
    T = np.tile(np.eye(4), (len(a), 1, 1))
    T[:, :3, :] = a[:, 1:].reshape(-1, 3, 4)
    return ids, T


def read_oxts_latlon(path: Path) -> tuple[float, float]:
    """Latitude and longitude (degrees) of one OXTS packet (the first two of its 30 values)."""
    try:
        values = path.read_text(encoding="utf-8").split()
        return float(values[0]), float(values[1])
    except (OSError, UnicodeDecodeError, ValueError, IndexError) as exc:
        raise InputFileError(path, f"not an OXTS packet ({exc})") from exc


def oxts_to_world(lat: float, lon: float) -> np.ndarray:
    """(2,) metres in KITTI-360's world frame of a WGS84 position (the devkit's Mercator)."""
    scale = math.cos(math.radians(ORIGIN_LAT))

    def mercator(la: float, lo: float) -> np.ndarray:
        return (
            scale
            * EARTH_RADIUS_M
            * np.array([math.radians(lo), math.log(math.tan(math.pi / 4 + math.radians(la) / 2))])
        )

    return mercator(lat, lon) - mercator(ORIGIN_LAT, ORIGIN_LON)
