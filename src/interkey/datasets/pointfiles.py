"""Folders of PCD or PLY scans that carry a per-point label field.

A folder (what exporters of ROS, PCL and Open3D pipelines write)::

    DIR/
      NNNNNN.pcd | NNNNNN.ply   one scan per frame, in name order (numbers compared as numbers);
                                fields x, y, z (metres, frame L_k), a label field (SemanticKITTI
                                raw ids, any integer type), optionally intensity
      times.txt                 optional: seconds, one line per scan; default: the names where they
                                are timestamps (seconds, or nanoseconds above 1e15), else 10 Hz
      odometry.txt              odometry, KITTI (12 columns, LiDAR frame by default) or TUM (8)
      poses.txt                 optional ground truth T_W_Lk, KITTI or TUM, LiDAR frame
      calib.txt                 optional: its ``Tr:`` line, for camera-convention odometry
      georef.json               optional: ties W to WGS84 (:class:`~interkey.geo.Georeference`)

PCD files are read with ``pypcd4`` (ascii, binary and binary_compressed), PLY files with
``plyfile`` (ascii and binary, the ``vertex`` element); both are in the ``sensors`` extra
(``pip install 'interkey[sensors]'``). Points with a non-finite coordinate (the holes of an
organised cloud) are dropped. Labels must be non-negative integers (an integer-valued float field
is accepted); intensities of an integer type are scaled to [0, 1], float intensities kept.
"""

from __future__ import annotations

import logging
import re
import struct
from collections.abc import Mapping
from pathlib import Path
from typing import Literal

import numpy as np

from ..errors import InputFileError, InterkeyError, SequenceError, clip
from ..formats.kitti import read_calib_tr, read_georef, read_times
from ..types import Scan
from .odometry import DEFAULT_PERIOD_S, load_odometry, load_poses
from .stored import StoredPoses

log = logging.getLogger(__name__)

PointFormat = Literal["pcd", "ply"]
INTENSITY_FIELDS = ("intensity", "remission", "reflectance", "reflectivity")
"""Field names read as the remission channel, first found wins."""

NANOSECOND_STAMP = 1e15
"""Names (as numbers) above this are nanoseconds since the epoch, below it seconds."""


class PointFolderSequence(StoredPoses):
    """A folder of PCD or PLY scans; implements :class:`~interkey.types.ScanSequence`.

    Parameters
    ----------
    path
        The folder (see the module docstring for its layout).
    format
        ``"pcd"`` or ``"ply"``; default: the one suffix the folder holds.
    label_field
        Name of the per-point label field.
    odometry, odometry_frame
        As for :class:`~interkey.datasets.kitti.KittiSequence` (default ``DIR/odometry.txt``,
        12-column files in the ``"lidar"`` frame).
    name
        Sequence name; default the folder name.
    """

    def __init__(
        self,
        path: str | Path,
        *,
        format: PointFormat | None = None,
        label_field: str = "label",
        odometry: str | Path | None = None,
        odometry_frame: Literal["camera", "lidar"] = "lidar",
        name: str | None = None,
    ) -> None:
        self.path = Path(path)
        if not self.path.is_dir():
            raise InputFileError(self.path, "scan folder not found")
        self.format = format or detect_point_format(self.path)
        if self.format not in ("pcd", "ply"):
            raise ValueError(f"format must be 'pcd' or 'ply', got {self.format!r}")
        self.files = sorted(self.path.glob(f"*.{self.format}"), key=natural_key)
        if not self.files:
            raise InputFileError(self.path, f"no .{self.format} scans in the folder")
        self.label_field = label_field
        self.odometry_frame = odometry_frame
        self.name = name if name is not None else self.path.resolve().name
        raw_times = self._read_times()
        self._times = raw_times - raw_times[0]
        self.stamps = raw_times  # the clock of TUM odometry: times.txt or the names' stamps
        gt_path = self.path / "poses.txt"
        self._ground_truth = load_poses(gt_path, times=raw_times) if gt_path.is_file() else None
        self.ground_truth_path = gt_path if gt_path.is_file() else None
        georef_path = self.path / "georef.json"
        self._georef = read_georef(georef_path) if georef_path.is_file() else None
        self._odometry, self.odometry_path = load_odometry(
            odometry,
            default=self.path / "odometry.txt",
            ground_truth=self._ground_truth,
            times=raw_times,
            frame=odometry_frame,
            tr=lambda: read_calib_tr(self.path / "calib.txt"),
            owner=self.path,
        )

    def __len__(self) -> int:
        return len(self.files)

    def scan(self, k: int) -> Scan:
        """Frame k's points and labels, read from its file."""
        k = int(k)
        if not 0 <= k < len(self):
            raise IndexError(f"frame {k} out of range for {self.name} of {len(self)} frames")
        path = self.files[k]
        fields = read_pcd(path) if self.format == "pcd" else read_ply(path)
        return scan_from_fields(fields, label_field=self.label_field, source=path)

    def __repr__(self) -> str:
        return f"PointFolderSequence({str(self.path)!r}, format={self.format!r}, frames={len(self)})"

    def _read_times(self) -> np.ndarray:
        times_path = self.path / "times.txt"
        if times_path.is_file():
            t = read_times(times_path)
            if len(t) != len(self.files):
                raise SequenceError(f"{times_path}: {len(t)} timestamps but {len(self.files)} scans")
            return t
        stamps = times_from_names(self.files)
        if stamps is not None:
            return stamps
        log.info("%s: no times.txt and no timestamps in the names; assuming 10 Hz", self.path)
        return np.arange(len(self.files)) * DEFAULT_PERIOD_S


# ---------------------------------------------------------------------------------------------
# Files
# ---------------------------------------------------------------------------------------------


def detect_point_format(folder: Path) -> PointFormat:
    """``"pcd"`` or ``"ply"``: the one point-cloud suffix among the folder's files."""
    found = [f for f in ("pcd", "ply") if next(folder.glob(f"*.{f}"), None) is not None]
    if len(found) != 1:
        what = "both .pcd and .ply" if found else "no .pcd or .ply"
        raise InputFileError(folder, f"holds {what} files; name the format")
    return found[0]  # type: ignore[return-value]


def natural_key(path: Path) -> list[object]:
    """Sort key of a file name with its runs of digits compared as numbers (``2.pcd`` < ``10.pcd``)."""
    return [(0, int(t)) if t.isdigit() else (1, t) for t in re.split(r"(\d+)", path.name)]


def times_from_names(files: list[Path]) -> np.ndarray | None:
    """(N,) seconds when every file name (less its suffix) is a timestamp: seconds since the
    epoch, or nanoseconds above :data:`NANOSECOND_STAMP`; strictly increasing. Else ``None``."""
    try:
        values = [float(f.stem) for f in files]
    except ValueError:
        return None
    t = np.asarray(values)
    if not np.all(t > 1e8):  # frame numbers, not stamps
        return None
    t = np.where(t > NANOSECOND_STAMP, t / 1e9, t)
    return t if np.all(np.diff(t) > 0) else None


def _sensors_extra(package: str, exc: ImportError) -> InterkeyError:
    return InterkeyError(
        f"reading this format needs the package {package}: pip install 'interkey[sensors]' ({exc})"
    )


def read_pcd(path: Path) -> dict[str, np.ndarray]:
    """A PCD file -> its fields, name -> (P,) array (multi-count fields: (P, C))."""
    try:
        from pypcd4 import PointCloud
    except ImportError as exc:
        raise _sensors_extra("pypcd4", exc) from exc
    _check_pcd_sizes(path)
    try:
        with np.errstate(over="ignore", invalid="ignore"):  # as for PLY: values checked later
            data = PointCloud.from_path(path).pc_data
    except Exception as exc:  # pypcd4 raises bare ValueError, KeyError, struct errors on bad files
        raise InputFileError(
            path, f"not a readable PCD file ({type(exc).__name__}: {clip(str(exc))})"
        ) from exc
    return {n: np.asarray(data[n]) for n in data.dtype.names or ()}


PCD_MAX_EXPANSION = 1000
"""A binary_compressed PCD may hold at most this many bytes per compressed byte."""


def _check_pcd_sizes(path: Path) -> None:
    """Refuse a PCD whose header claims more points than its data can hold, before pypcd4
    allocates them: it trusts ``POINTS`` (``np.zeros(POINTS)``, filled field by field) and a
    compressed block's ``uncompressed_size`` (a buffer of up to 4 GB), so a mutated header of a
    few bytes would exhaust memory. Headers it cannot parse are left to pypcd4 to refuse."""
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise InputFileError(path, f"cannot read ({exc.strerror or exc})") from exc
    fields: dict[str, list[str]] = {}
    pos = 0
    for _ in range(64):  # a PCD header has about ten lines
        end = raw.find(b"\n", pos)
        if end < 0:
            return
        words = raw[pos:end].decode("ascii", "replace").split()
        pos = end + 1
        if words and not words[0].startswith("#"):
            fields[words[0].upper()] = words[1:]
            if words[0].upper() == "DATA":
                break
    else:
        return
    try:
        points = int(fields["POINTS"][0])
        row = sum(int(a) * int(b) for a, b in zip(fields["SIZE"], fields["COUNT"], strict=True))
        encoding = fields["DATA"][0].lower()
    except (KeyError, IndexError, ValueError):
        return
    body = len(raw) - pos
    if encoding == "binary_compressed" and body >= 8:
        compressed, uncompressed = struct.unpack("<II", raw[pos : pos + 8])
        if compressed > body - 8 or uncompressed > PCD_MAX_EXPANSION * max(compressed, 1):
            raise InputFileError(
                path, f"compressed block of {compressed} bytes claims {uncompressed} bytes uncompressed"
            )
        if uncompressed != points * row:
            raise InputFileError(path, f"POINTS {points} x {row} bytes but {uncompressed} bytes of data")
    elif points < 0 or points * max(row, 1) > body or (encoding == "ascii" and points > body):
        raise InputFileError(path, f"POINTS {points} but the file holds {body} bytes of data")


def read_ply(path: Path) -> dict[str, np.ndarray]:
    """A PLY file -> the properties of its ``vertex`` element, name -> (P,) array."""
    try:
        from plyfile import PlyData
    except ImportError as exc:
        raise _sensors_extra("plyfile", exc) from exc
    try:
        # plyfile parses ascii numbers with numpy scalar casts: "1e39" in a float field or "nan"
        # in an integer one warns (overflow / invalid value). The values are checked afterwards
        # (non-finite points dropped, labels checked), so the casts are let be silent.
        with np.errstate(over="ignore", invalid="ignore"):
            ply = PlyData.read(str(path))
        vertex = ply["vertex"]
    except KeyError:
        raise InputFileError(path, "no 'vertex' element") from None
    except Exception as exc:  # plyfile raises its own PlyParseError and struct errors
        raise InputFileError(
            path, f"not a readable PLY file ({type(exc).__name__}: {clip(str(exc))})"
        ) from exc
    return {p.name: np.asarray(vertex[p.name]) for p in vertex.properties}


def scan_from_fields(
    fields: Mapping[str, np.ndarray], *, label_field: str | None, source: str | Path
) -> Scan:
    """A :class:`Scan` from per-point fields (name -> (P,) array): x, y, z, the label field and,
    where present, an intensity (:data:`INTENSITY_FIELDS`). Used by every point-cloud reader.
    ``label_field=None``: the cloud has no labels (all 0; ``--labels auto`` makes them)."""
    if label_field is None:
        label_field = "label"
        fields = {**fields, label_field: np.zeros(len(np.asarray(fields.get("x", ())).ravel()), np.uint32)}
    missing = [f for f in ("x", "y", "z", label_field) if f not in fields]
    if missing:
        raise InputFileError(
            source,
            f"no field {missing[0]!r} (fields: {', '.join(fields) or 'none'})"
            + ("; name the label field with --label-field NAME" if missing[0] == label_field else ""),
        )
    xyz = np.column_stack([np.asarray(fields[a], dtype=np.float64).ravel() for a in "xyz"])
    # Beyond float32 (a Scan's dtype) a coordinate is as unusable as a NaN.
    keep = np.all(np.abs(xyz) < np.finfo(np.float32).max, axis=1)
    labels = _labels(np.asarray(fields[label_field]).ravel(), label_field, source)
    intensity = next((np.asarray(fields[f]).ravel() for f in INTENSITY_FIELDS if f in fields), None)
    points = np.zeros((int(keep.sum()), 4), dtype=np.float32)
    points[:, :3] = xyz[keep]
    if intensity is not None:
        scale = np.iinfo(intensity.dtype).max if np.issubdtype(intensity.dtype, np.integer) else 1.0
        points[:, 3] = intensity[keep] / scale
    return Scan(points=points, labels=labels[keep])


def _labels(values: np.ndarray, name: str, source: str | Path) -> np.ndarray:
    """(P,) uint32 labels from an integer field, or a float field holding integers."""
    if np.issubdtype(values.dtype, np.floating):
        bad = ~np.isfinite(values) | (values != np.round(values))
        if bad.any():
            v = values[bad][0]
            raise InputFileError(source, f"field {name!r}: label {v} is not an integer")
    elif not np.issubdtype(values.dtype, np.integer):
        raise InputFileError(source, f"field {name!r}: labels must be integers, got {values.dtype}")
    if values.size and values.min() < 0:
        raise InputFileError(source, f"field {name!r}: negative label {values.min()}")
    if values.size and values.max() > np.iinfo(np.uint32).max:
        raise InputFileError(source, f"field {name!r}: label {values.max()} does not fit in 32 bits")
    return values.astype(np.uint32)


__all__ = [
    "PointFolderSequence",
    "detect_point_format",
    "natural_key",
    "read_pcd",
    "read_ply",
    "scan_from_fields",
    "times_from_names",
]
