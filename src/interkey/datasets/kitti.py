"""KITTI odometry / SemanticKITTI sequences on disk.

A sequence folder (the layout of SemanticKITTI's ``sequences/NN`` and of the simulator's export)::

    velodyne/NNNNNN.bin    float32 x, y, z, remission per point (frame L_k)
    labels/NNNNNN.label    uint32 per point; lower 16 bits = raw semantic id (road 40, building 50)
    calib.txt              line ``Tr: r11 r12 r13 t1 ... t3`` = T_cam0_velo (3 x 4, row-major)
    poses.txt              ground truth, KITTI camera convention: per line the 3 x 4 T_w_cam0
    times.txt              one timestamp (seconds) per frame
    odometry.txt           odometry, KITTI (12 columns) or TUM (8 columns) format
    georef.json            optional: a :class:`~interkey.geo.Georeference` of the ground truth frame W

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

import json
import logging
import math
from collections.abc import Sequence as Seq
from pathlib import Path
from typing import Literal

import numpy as np

from ..errors import InputFileError, SequenceError
from ..geo import Georeference
from .base import Scan

log = logging.getLogger(__name__)

GROUND_TRUTH = "ground-truth"
"""Value of ``odometry=`` that uses the ground truth poses as odometry."""

DEFAULT_PERIOD_S = 0.1
"""Frame period assumed for a single-frame sequence (KITTI's Velodyne spins at 10 Hz)."""

_ORTHO_TOL = 1e-2


class KittiSequence:
    """One KITTI / SemanticKITTI sequence folder; implements :class:`~interkey.datasets.base.Sequence`.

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
        self.velodyne_dir = self.path / "velodyne"
        self.labels_dir = Path(labels_dir) if labels_dir is not None else self.path / "labels"
        if labels_dir is not None and not self.labels_dir.is_dir():
            raise InputFileError(self.labels_dir, "labels folder not found")
        if odometry_frame not in ("camera", "lidar"):
            raise ValueError(f"odometry_frame must be 'camera' or 'lidar', got {odometry_frame!r}")

        self._calib_path = self.path / "calib.txt"
        self._Tr: np.ndarray | None = None

        times_path = self.path / "times.txt"
        raw_times = read_times(times_path)
        n = len(raw_times)

        gt_path = self._ground_truth_path()
        self._ground_truth: np.ndarray | None = None
        if gt_path is not None:
            P = read_kitti_poses(gt_path)
            _check_count(gt_path, len(P), times_path, n)
            self._ground_truth = _camera_to_lidar(P, self._tr())
        self.ground_truth_path = gt_path

        self._odometry, self.odometry_path = self._load_odometry(
            odometry, raw_times, times_path, odometry_frame
        )
        self._times = raw_times - raw_times[0]
        self._georef = self._load_georef(georef)

    # -- Sequence protocol ----------------------------------------------------------------------

    def __len__(self) -> int:
        return len(self._times)

    @property
    def odometry(self) -> np.ndarray:
        """(N, 4, 4) float64 ``T_O_Lk``: odometry poses of the LiDAR frames."""
        return self._odometry

    @property
    def ground_truth(self) -> np.ndarray | None:
        """(N, 4, 4) float64 ``T_W_Lk`` (see the module docstring for W), or ``None``."""
        return self._ground_truth

    @property
    def georef(self) -> Georeference | None:
        return self._georef

    @property
    def times(self) -> np.ndarray:
        """(N,) float64 seconds since the first frame."""
        return self._times

    def scan_path(self, k: int) -> Path:
        return self.velodyne_dir / f"{self._index(k):06d}.bin"

    def label_path(self, k: int) -> Path:
        return self.labels_dir / f"{self._index(k):06d}.label"

    def has_scan(self, k: int) -> bool:
        """Whether frame k's scan file exists (its labels are checked only by :meth:`scan`)."""
        return self.scan_path(k).is_file()

    def scan(self, k: int) -> Scan:
        """Read frame k's points and labels.

        Raises :class:`SequenceError` when the scan or its label file is missing or the counts
        disagree, :class:`InputFileError` when a file is truncated."""
        bin_path = self.scan_path(k)
        if not bin_path.is_file():
            raise SequenceError(f"{bin_path}: no scan for frame {k} of sequence {self.name}")
        points = read_points(bin_path)
        label_path = self.label_path(k)
        if not label_path.is_file():
            raise SequenceError(f"{label_path}: no labels for frame {k} (scan {bin_path.name})")
        labels = read_labels(label_path)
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
            self._Tr = read_calib_tr(self._calib_path)
        return self._Tr

    def _ground_truth_path(self) -> Path | None:
        own = self.path / "poses.txt"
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
        if isinstance(odometry, str) and odometry == GROUND_TRUTH:
            if self._ground_truth is None:
                raise SequenceError(
                    f"{self.path}: odometry='ground-truth' asked for, but the sequence has no poses.txt"
                )
            return self._ground_truth.copy(), None
        odo_path = Path(odometry) if odometry is not None else self.path / "odometry.txt"
        if not odo_path.is_file():
            if odometry is None:
                raise SequenceError(
                    f"{odo_path}: no odometry file; pass odometry=PATH (KITTI or TUM format) or "
                    f"odometry='ground-truth' to use the ground truth poses as odometry"
                )
            raise InputFileError(odo_path, "odometry file not found")
        rows = _read_numeric_rows(odo_path, comments=True)
        ncols = len(rows[0][1]) if rows else 0
        if ncols == 12:
            odo = _rows_to_kitti(odo_path, rows)
            _check_count(odo_path, len(odo), times_path, len(raw_times))
            if frame == "camera":
                odo = _camera_to_lidar(odo, self._tr())
            return odo, odo_path
        if ncols == 8:
            stamps, T = _rows_to_tum(odo_path, rows)
            return match_by_time(stamps, T, raw_times, source=odo_path), odo_path
        if not rows:
            raise InputFileError(odo_path, "empty odometry file")
        raise InputFileError(
            odo_path,
            f"line {rows[0][0]}: {ncols} columns; expected 12 (KITTI 3x4 pose) "
            "or 8 (TUM t x y z qx qy qz qw)",
        )

    def _load_georef(self, georef: str | Path | Georeference | None) -> Georeference | None:
        if isinstance(georef, Georeference):
            return georef
        if georef is None:
            default = self.path / "georef.json"
            return read_georef(default) if default.is_file() else None
        return read_georef(Path(georef))


# ---------------------------------------------------------------------------------------------
# File readers (public: the simulator's tests and the CLI use them too)
# ---------------------------------------------------------------------------------------------


def read_points(path: Path) -> np.ndarray:
    """A ``velodyne/*.bin`` file -> (P, 4) float32 x, y, z (metres, frame L_k), remission."""
    size = _file_size(path)
    if size % 16:
        raise InputFileError(
            path, f"truncated scan: {size} bytes is not a multiple of 16 (x, y, z, remission float32)"
        )
    return np.fromfile(path, dtype=np.float32).reshape(-1, 4)


def read_labels(path: Path) -> np.ndarray:
    """A ``*.label`` file -> (P,) uint32 (lower 16 bits: raw semantic id, upper: instance)."""
    size = _file_size(path)
    if size % 4:
        raise InputFileError(path, f"truncated label file: {size} bytes is not a multiple of 4 (uint32)")
    return np.fromfile(path, dtype=np.uint32)


def read_times(path: Path) -> np.ndarray:
    """``times.txt`` -> (N,) float64 seconds as written (one per line, non-decreasing)."""
    rows = _read_numeric_rows(path, comments=False)
    for lineno, values in rows:
        if len(values) != 1:
            raise InputFileError(path, f"line {lineno}: expected one timestamp, got {len(values)} values")
    if not rows:
        raise InputFileError(path, "no timestamps (a sequence needs at least one frame)")
    t = np.array([v[0] for _, v in rows], dtype=float)
    back = np.flatnonzero(np.diff(t) < 0)
    if back.size:
        raise InputFileError(path, f"line {rows[back[0] + 1][0]}: time goes backwards")
    return t


def read_kitti_poses(path: Path) -> np.ndarray:
    """A KITTI pose file (12 numbers per line: row-major 3 x 4) -> (N, 4, 4) float64, as written."""
    return _rows_to_kitti(path, _read_numeric_rows(path, comments=False))


def read_calib_tr(path: Path) -> np.ndarray:
    """``calib.txt`` -> (4, 4) float64 ``Tr = T_cam0_velo`` from its ``Tr:`` line."""
    if not path.is_file():
        raise InputFileError(
            path, "calib.txt not found (its Tr line converts camera poses to the LiDAR frame)"
        )
    for lineno, line in enumerate(_read_text(path).splitlines(), start=1):
        key, sep, rest = line.partition(":")
        if sep and key.strip() in ("Tr", "Tr_velo_to_cam"):
            try:
                values = [float(v) for v in rest.split()]
            except ValueError:
                raise InputFileError(path, f"line {lineno}: Tr has a value that is not a number") from None
            if len(values) != 12 or not all(math.isfinite(v) for v in values):
                raise InputFileError(path, f"line {lineno}: Tr needs 12 finite numbers, got {len(values)}")
            T = np.eye(4)
            T[:3, :] = np.reshape(values, (3, 4))
            _check_rotations(path, T[None], [lineno])
            return T
    raise InputFileError(path, "no 'Tr:' line (T_cam0_velo, 12 numbers)")


def read_georef(path: Path) -> Georeference:
    """A ``georef.json`` (:meth:`Georeference.to_dict` layout) -> :class:`Georeference`."""
    try:
        data = json.loads(_read_text(path))
    except json.JSONDecodeError as exc:
        raise InputFileError(path, f"not valid JSON ({exc})") from exc
    if not isinstance(data, dict):
        raise InputFileError(path, "expected a JSON object")
    return Georeference.from_dict(data, source=str(path))


def match_by_time(
    stamps: np.ndarray, T: np.ndarray, times: np.ndarray, *, source: str | Path = "odometry"
) -> np.ndarray:
    """Pick for each frame the pose of the nearest stamp.

    ``stamps`` (S,) float64 seconds and ``T`` (S, 4, 4) the stamped poses; ``times`` (N,) the frame
    times in the same clock. A frame whose nearest stamp is more than half a frame period away
    (the median spacing of ``times``) raises :class:`SequenceError`. Returns (N, 4, 4) float64."""
    times = np.asarray(times, dtype=float)
    order = np.argsort(stamps, kind="stable")
    stamps, T = np.asarray(stamps, dtype=float)[order], T[order]
    if len(times) == 0:
        return np.zeros((0, 4, 4))
    if len(stamps) == 0:
        raise SequenceError(f"{source}: no poses to match with the {len(times)} frames")
    period = float(np.median(np.diff(times))) if len(times) > 1 else DEFAULT_PERIOD_S
    tol = 0.5 * period
    if stamps[-1] < times[0] - tol or stamps[0] > times[-1] + tol:
        raise SequenceError(
            f"{source}: stamps {stamps[0]:.3f}..{stamps[-1]:.3f} s do not overlap the frame times "
            f"{times[0]:.3f}..{times[-1]:.3f} s of times.txt; write the stamps in the clock of times.txt"
        )
    if len(stamps) == 1:
        nearest = np.zeros(len(times), dtype=np.int64)
    else:
        right = np.clip(np.searchsorted(stamps, times), 1, len(stamps) - 1)
        left = right - 1
        nearest = np.where(np.abs(stamps[left] - times) <= np.abs(stamps[right] - times), left, right)
    gap = np.abs(stamps[nearest] - times)
    bad = np.flatnonzero(gap > tol + 1e-9)
    if bad.size:
        k = int(bad[0])
        raise SequenceError(
            f"{source}: no pose within {tol:.3f} s (half a frame period) of frame {k} at "
            f"t = {times[k]:.3f} s (nearest {gap[k]:.3f} s away; {bad.size} frames unmatched)"
        )
    return T[nearest].copy()


def kitti_georeference(data_dir: str | Path, sequence: str | int) -> Georeference:
    """The georeference of a real KITTI odometry sequence from the OPAL GPS files.

    ``data_dir`` is the ``kitti_odometry`` data folder (holding ``georef/opal_gps_NN.npz``; the
    ``georef`` folder itself is accepted too). The result ties the Velodyne frame of frame 0 to
    WGS84: ``Georeference(lat0, lon0, alt0 = world_lla, convention="mercator",
    T_local_W = T_w_velo[0])`` -- KITTI's ground truth is in the devkit's spherical Mercator metric
    around ``world_lla``."""
    data_dir = Path(data_dir)
    seq = f"{int(sequence):02d}" if str(sequence).isdigit() else str(sequence)
    candidates = [data_dir / "georef" / f"opal_gps_{seq}.npz", data_dir / f"opal_gps_{seq}.npz"]
    path = next((p for p in candidates if p.is_file()), None)
    if path is None:
        raise InputFileError(candidates[0], f"no georeference for KITTI sequence {seq}")
    try:
        with np.load(path, allow_pickle=False) as data:
            lla = np.asarray(data["world_lla"], dtype=float)
            T0 = np.asarray(data["T_w_velo"][0], dtype=float)
    except (KeyError, ValueError, OSError) as exc:
        raise InputFileError(path, f"not an OPAL GPS file with world_lla and T_w_velo ({exc})") from exc
    if lla.shape != (3,) or T0.shape != (4, 4):
        raise InputFileError(path, "world_lla must have 3 values and T_w_velo be (N, 4, 4)")
    return Georeference(float(lla[0]), float(lla[1]), float(lla[2]), "mercator", T0)


# ---------------------------------------------------------------------------------------------
# Helpers
# ---------------------------------------------------------------------------------------------


def _file_size(path: Path) -> int:
    try:
        return path.stat().st_size
    except OSError as exc:
        raise InputFileError(path, f"cannot read ({exc.strerror or exc})") from exc


def _read_text(path: Path) -> str:
    try:
        return path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputFileError(path, "file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputFileError(path, f"cannot read ({exc})") from exc


def _read_numeric_rows(path: Path, *, comments: bool) -> list[tuple[int, list[float]]]:
    """Numbers of each line as ``(line number, values)``. Blank lines are allowed only at the end
    (an inner one would silently shift frame numbers) unless ``comments`` (TUM), where blank
    lines and ``#`` comments may appear anywhere."""
    lines = _read_text(path).splitlines()
    while lines and not lines[-1].strip():
        lines.pop()
    rows: list[tuple[int, list[float]]] = []
    for lineno, line in enumerate(lines, start=1):
        text = line.strip()
        if comments and (not text or text.startswith("#")):
            continue
        if not text:
            raise InputFileError(path, f"line {lineno}: empty line")
        try:
            values = [float(v) for v in text.split()]
        except ValueError:
            raise InputFileError(path, f"line {lineno}: not a list of numbers: {text[:60]!r}") from None
        if not all(math.isfinite(v) for v in values):
            raise InputFileError(path, f"line {lineno}: non-finite number")
        rows.append((lineno, values))
    return rows


def _rows_to_kitti(path: Path, rows: list[tuple[int, list[float]]]) -> np.ndarray:
    for lineno, values in rows:
        if len(values) != 12:
            raise InputFileError(path, f"line {lineno}: {len(values)} numbers; a KITTI pose line has 12")
    T = np.tile(np.eye(4), (len(rows), 1, 1))
    if rows:
        T[:, :3, :] = np.array([v for _, v in rows]).reshape(-1, 3, 4)
    _check_rotations(path, T, [ln for ln, _ in rows])
    return T


def _rows_to_tum(path: Path, rows: list[tuple[int, list[float]]]) -> tuple[np.ndarray, np.ndarray]:
    for lineno, values in rows:
        if len(values) != 8:
            raise InputFileError(path, f"line {lineno}: {len(values)} numbers; a TUM pose line has 8")
    a = np.array([v for _, v in rows], dtype=float).reshape(-1, 8)
    q = a[:, 4:8]
    norm = np.linalg.norm(q, axis=1)
    bad = np.flatnonzero(norm < 1e-6)
    if bad.size:
        raise InputFileError(path, f"line {rows[bad[0]][0]}: zero quaternion")
    T = np.tile(np.eye(4), (len(a), 1, 1))
    T[:, :3, :3] = quaternion_to_matrix(q / norm[:, None])
    T[:, :3, 3] = a[:, 1:4]
    return a[:, 0], T


def quaternion_to_matrix(q: np.ndarray) -> np.ndarray:
    """(N, 4) unit quaternions ``qx, qy, qz, qw`` (TUM order) -> (N, 3, 3) rotation matrices."""
    x, y, z, w = np.asarray(q, dtype=float).T
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], axis=-1),
            np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], axis=-1),
            np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], axis=-1),
        ],
        axis=-2,
    )


def _check_rotations(path: Path, T: np.ndarray, linenos: Seq[int]) -> None:
    """Reject pose lines whose 3 x 3 part is not a rotation (a sign of a shifted or garbled file)."""
    if len(T) == 0:
        return
    R = T[:, :3, :3]
    err = np.abs(np.einsum("nji,njk->nik", R, R) - np.eye(3)).max(axis=(1, 2))
    det = np.linalg.det(R)
    bad = np.flatnonzero((err > _ORTHO_TOL) | (det < 0))
    if bad.size:
        raise InputFileError(path, f"line {linenos[bad[0]]}: the 3x3 part is not a rotation matrix")


def _check_count(path: Path, n: int, times_path: Path, n_times: int) -> None:
    if n != n_times:
        raise SequenceError(
            f"{path}: {n} poses but {times_path} has {n_times} frames (missing or extra frames)"
        )


def _camera_to_lidar(P: np.ndarray, Tr: np.ndarray) -> np.ndarray:
    """Camera-convention poses ``P_k = T_w_cam0(k)`` -> ``Tr^-1 P_k Tr`` (LiDAR frame k in LiDAR frame 0)."""
    return np.linalg.inv(Tr) @ P @ Tr
