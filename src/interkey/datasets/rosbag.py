"""ROS bags: a ``sensor_msgs/PointCloud2`` topic with a label field plus an odometry topic.

Read with ``rosbags`` (the ``sensors`` extra): ROS 2 bag folders (``metadata.yaml`` with ``.db3``
or ``.mcap`` storage), bare ``.mcap`` files and ROS 1 ``.bag`` files alike.

* Frames: the messages of the cloud topic, in bag order; frame times are their header stamps.
  Constructing the sequence reads the bag once (headers and poses); a scan is read from the bag
  when :meth:`RosbagSequence.scan` asks for it.
* Points: fields x, y, z and the label field (any integer type, or a float holding integers) in
  the cloud's frame (``header.frame_id``) = the LiDAR frame L_k; intensity where present.
* Odometry: ``nav_msgs/Odometry``, ``geometry_msgs/PoseStamped`` or
  ``geometry_msgs/PoseWithCovarianceStamped``, matched to each cloud by the nearest header stamp
  within half a frame period. Where the odometry's ``child_frame_id`` is not the cloud's frame,
  the static transform between the two is taken from ``/tf_static``; without one the bag is
  refused, since the poses would not be those of the LiDAR.
* Ground truth: optionally another pose topic of the same types; a georeference from a
  ``georef.json`` (:class:`~interkey.geo.Georeference`).
* Topics: with one cloud topic and one pose topic in the bag they are found; otherwise name them.
"""

from __future__ import annotations

import logging
import struct
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputFileError, InterkeyError, SequenceError, clip
from ..formats.kitti import read_georef
from ..formats.tum import quaternion_to_matrix
from ..geo import Georeference
from ..types import Scan
from .frames import odometry_frame_problem
from .odometry import match_by_time
from .pointfiles import scan_from_fields
from .stored import StoredPoses

log = logging.getLogger(__name__)

CLOUD_TYPE = "sensor_msgs/msg/PointCloud2"
POSE_TYPES = (
    "nav_msgs/msg/Odometry",
    "geometry_msgs/msg/PoseStamped",
    "geometry_msgs/msg/PoseWithCovarianceStamped",
)
TF_STATIC = "/tf_static"

# sensor_msgs/PointField datatypes.
_POINT_FIELD_TYPES = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}


@dataclass(frozen=True)
class _Poses:
    """Stamped poses of one topic: (M,) seconds, (M, 4, 4) ``T_parent_child``, the child frame."""

    stamps: np.ndarray
    T: np.ndarray
    child_frame: str


class RosbagSequence(StoredPoses):
    """A ROS 1 / ROS 2 bag or MCAP file; implements :class:`~interkey.types.ScanSequence`.

    Parameters
    ----------
    path
        A ROS 2 bag folder, an ``.mcap`` file or a ROS 1 ``.bag`` file.
    cloud_topic, odometry_topic
        Topics of the labelled clouds and of the odometry; default: the only one of its type.
    label_field
        Name of the per-point label field of the clouds.
    ground_truth_topic
        Optional pose topic of the ground truth ``T_W_Lk``.
    georef
        A ``georef.json`` path or :class:`~interkey.geo.Georeference` tying W to WGS84.
    name
        Sequence name; default the bag's name.
    """

    def __init__(
        self,
        path: str | Path,
        *,
        cloud_topic: str | None = None,
        odometry_topic: str | None = None,
        label_field: str = "label",
        ground_truth_topic: str | None = None,
        georef: str | Path | Georeference | None = None,
        name: str | None = None,
    ) -> None:
        self.path = Path(path)
        if not self.path.exists():
            raise InputFileError(self.path, "bag not found")
        self.name = name if name is not None else self.path.resolve().name.removesuffix(".mcap")
        self.label_field = label_field
        for mcap in [self.path] if self.path.is_file() else sorted(self.path.glob("*.mcap")):
            if mcap.suffix.lower() == ".mcap":
                check_mcap_sizes(mcap)
        with _open(self.path) as reader, _bag_errors(self.path):
            connections = list(reader.connections)
            cloud = _pick(connections, (CLOUD_TYPE,), cloud_topic, self.path, "cloud", exclude=())
            odom = _pick(
                connections, POSE_TYPES, odometry_topic, self.path, "odometry", exclude=(ground_truth_topic,)
            )
            gt = (
                _pick(connections, POSE_TYPES, ground_truth_topic, self.path, "ground-truth", exclude=())
                if ground_truth_topic is not None
                else None
            )
            self.cloud_topic, self.odometry_topic = cloud.topic, odom.topic
            self._log_ns, stamps, frames = _cloud_index(reader, cloud)
            if not len(stamps):
                raise SequenceError(f"{self.path}: topic {cloud.topic} has no messages")
            self.lidar_frame = frames[0]
            odometry = _read_poses(reader, odom)
            ground_truth = _read_poses(reader, gt) if gt is not None else None
            static = _static_transforms(reader, connections)
        self._t0 = float(stamps[0])
        self._times = stamps - self._t0
        self._odometry = self._in_lidar_frame(odometry, static, odom.topic)
        problem = odometry_frame_problem(self._odometry)
        if problem is not None:
            log.warning(
                "%s: odometry topic %s does not look like a car's: %s", self.path, odom.topic, problem
            )
        self._ground_truth = (
            None if ground_truth is None else self._in_lidar_frame(ground_truth, static, gt.topic)  # type: ignore[union-attr]
        )
        self._georef = (
            georef if isinstance(georef, Georeference) or georef is None else read_georef(Path(georef))
        )

    # -- Sequence protocol ----------------------------------------------------------------------

    def __len__(self) -> int:
        return len(self._times)

    def scan(self, k: int) -> Scan:
        """Frame k's cloud, read from the bag."""
        k = int(k)
        if not 0 <= k < len(self):
            raise IndexError(f"frame {k} out of range for {self.name} of {len(self)} frames")
        t = int(self._log_ns[k])
        # Clouds logged at the same instant are told apart by their order in the bag.
        nth = int(np.sum(self._log_ns[:k] == t))
        with _open(self.path) as reader, _bag_errors(self.path):
            conns = [c for c in reader.connections if c.topic == self.cloud_topic]
            for i, (conn, _, raw) in enumerate(reader.messages(connections=conns, start=t, stop=t + 1)):
                if i == nth:
                    msg = reader.deserialize(raw, conn.msgtype)
                    break
            else:
                raise SequenceError(f"{self.path}: cloud {k} of {self.cloud_topic} is gone from the bag")
        source = f"{self.path} {self.cloud_topic} message {k}"
        return scan_from_fields(
            pointcloud2_fields(msg, source=source), label_field=self.label_field, source=source
        )

    def __repr__(self) -> str:
        return f"RosbagSequence({str(self.path)!r}, cloud_topic={self.cloud_topic!r}, frames={len(self)})"

    # -- internals ------------------------------------------------------------------------------

    def _in_lidar_frame(
        self, poses: _Poses, static: dict[tuple[str, str], np.ndarray], topic: str
    ) -> np.ndarray:
        """(N, 4, 4) poses of the cloud frame at the frame times, from the stamped poses of ``topic``."""
        T = match_by_time(poses.stamps - self._t0, poses.T, self._times, source=f"{self.path} {topic}")
        child = poses.child_frame
        if not child or not self.lidar_frame or child == self.lidar_frame:
            return T
        if (child, self.lidar_frame) in static:
            return T @ static[(child, self.lidar_frame)]
        if (self.lidar_frame, child) in static:
            return T @ np.linalg.inv(static[(self.lidar_frame, child)])
        raise SequenceError(
            f"{self.path}: {topic} gives poses of frame {child!r} but the clouds are in "
            f"{self.lidar_frame!r}, and {TF_STATIC} has no transform between them"
        )


# ---------------------------------------------------------------------------------------------
# Messages
# ---------------------------------------------------------------------------------------------


def pointcloud2_fields(msg: Any, *, source: str | Path = "PointCloud2") -> dict[str, np.ndarray]:
    """The fields of a ``sensor_msgs/PointCloud2`` message, name -> (P,) array (count > 1: (P, C))."""
    order = ">" if msg.is_bigendian else "<"
    names, formats, offsets = [], [], []
    for f in msg.fields:
        if f.datatype not in _POINT_FIELD_TYPES:
            raise InputFileError(source, f"field {f.name!r} has unknown datatype {f.datatype}")
        names.append(f.name)
        base = order + _POINT_FIELD_TYPES[f.datatype]
        formats.append(base if f.count <= 1 else (base, (f.count,)))
        offsets.append(f.offset)
    dtype = np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": msg.point_step})
    data = np.asarray(msg.data, dtype=np.uint8)
    width, height, row = int(msg.width), int(msg.height), int(msg.row_step)
    if width * msg.point_step > row or data.size < height * row:
        raise InputFileError(
            source,
            f"{data.size} bytes of data do not hold {height} x {width} points of {msg.point_step} bytes",
        )
    rows = data[: height * row].reshape(height, row)[:, : width * msg.point_step]
    points = np.ascontiguousarray(rows).view(dtype).ravel()
    return {n: points[n] for n in names}


def _pose_matrix(position: Any, orientation: Any) -> np.ndarray:
    T = np.eye(4)
    q = np.array([orientation.x, orientation.y, orientation.z, orientation.w], dtype=float)
    norm = float(np.linalg.norm(q))
    if norm < 1e-9:
        raise ValueError("zero quaternion")
    T[:3, :3] = quaternion_to_matrix((q / norm)[None])[0]
    T[:3, 3] = (position.x, position.y, position.z)
    return T


def _stamp(header: Any) -> float:
    return float(header.stamp.sec) + 1e-9 * float(header.stamp.nanosec)


def _read_poses(reader: Any, conn: Any) -> _Poses:
    stamps, mats, child = [], [], ""
    for c, _, raw in reader.messages(connections=[conn]):
        msg = reader.deserialize(raw, c.msgtype)
        pose = msg.pose.pose if hasattr(msg.pose, "pose") else msg.pose
        try:
            mats.append(_pose_matrix(pose.position, pose.orientation))
        except ValueError as exc:
            raise InputFileError(f"{reader.paths[0]} {conn.topic}", f"message {len(stamps)}: {exc}") from None
        stamps.append(_stamp(msg.header))
        child = getattr(msg, "child_frame_id", "") or child
    if not stamps:
        raise SequenceError(f"{reader.paths[0]}: pose topic {conn.topic} has no messages")
    return _Poses(np.asarray(stamps), np.asarray(mats), child)


def _cloud_index(reader: Any, conn: Any) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """Log times (ns, for reading a cloud again), header stamps (s) and frames of every cloud."""
    log_ns, stamps, frames = [], [], []
    for c, t, raw in reader.messages(connections=[conn]):
        header = reader.deserialize(raw, c.msgtype).header
        log_ns.append(t)
        stamps.append(_stamp(header))
        frames.append(header.frame_id)
    return np.asarray(log_ns, dtype=np.int64), np.asarray(stamps, dtype=float), frames


def _static_transforms(reader: Any, connections: list[Any]) -> dict[tuple[str, str], np.ndarray]:
    """``(parent, child) -> T_parent_child`` (4, 4) of every transform on ``/tf_static``."""
    out: dict[tuple[str, str], np.ndarray] = {}
    conns = [c for c in connections if c.topic == TF_STATIC]
    for c, _, raw in reader.messages(connections=conns) if conns else ():
        for tf in reader.deserialize(raw, c.msgtype).transforms:
            tr = tf.transform
            out[(tf.header.frame_id, tf.child_frame_id)] = _pose_matrix(tr.translation, tr.rotation)
    return out


def _pick(
    connections: list[Any],
    types: tuple[str, ...],
    topic: str | None,
    path: Path,
    what: str,
    *,
    exclude: tuple[str | None, ...],
) -> Any:
    """The connection of ``topic`` (checked to be of one of ``types``), or the only one of them."""
    if topic is not None:
        found = [c for c in connections if c.topic == topic]
        if not found:
            raise InputFileError(
                path, f"no topic {topic} (topics: {', '.join(sorted({c.topic for c in connections}))})"
            )
        if found[0].msgtype not in types:
            raise InputFileError(path, f"topic {topic} is {found[0].msgtype}, not {' or '.join(types)}")
        return found[0]
    found = [c for c in connections if c.msgtype in types and c.topic not in exclude]
    topics = sorted({c.topic for c in found})
    if len(topics) != 1:
        listed = ", ".join(topics) if topics else "none"
        raise InputFileError(path, f"name the {what} topic: {' or '.join(types)} topics in the bag: {listed}")
    return found[0]


def _open(path: Path) -> Any:
    try:
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore
    except ImportError as exc:
        raise InterkeyError(
            f"reading ROS bags needs the package rosbags: pip install 'interkey[sensors]' ({exc})"
        ) from exc
    # Bags that carry no message definitions (ROS 2 sqlite3 bags before Iron) fall back to Humble's.
    reader = AnyReader([path], default_typestore=get_typestore(Stores.ROS2_HUMBLE))
    with _bag_errors(path):  # rosbags raises its own ReaderError / AnyReaderError on bad bags
        reader.open()
    return _Closing(reader)


MCAP_MAGIC = b"\x89MCAP0\r\n"
MCAP_MAX_EXPANSION = 1000
"""A compressed MCAP chunk may hold at most this many bytes per compressed byte."""
_MCAP_CHUNK = 0x06


def check_mcap_sizes(path: Path) -> None:
    """Refuse an MCAP file whose record lengths run past its end, or whose chunks claim more
    uncompressed bytes than their data can hold, before rosbags reads them: it allocates what a
    length field says (a mutated one of 8 bytes claims exabytes). One pass over the record
    headers (opcode uint8, length uint64), seeking over the bodies."""
    try:
        size = path.stat().st_size
        with open(path, "rb") as fh:
            if fh.read(8) != MCAP_MAGIC:
                return  # not MCAP: rosbags says what it is not
            pos = 8
            while pos + 9 <= size - 8:
                fh.seek(pos)
                opcode, length = struct.unpack("<BQ", fh.read(9))
                if length > size - 8 - (pos + 9):  # the file ends with the magic again
                    raise InputFileError(
                        path, f"MCAP record at byte {pos} claims {length} bytes past the end"
                    )
                if opcode == _MCAP_CHUNK and length >= 32:
                    head = fh.read(32)
                    uncompressed = struct.unpack_from("<Q", head, 16)[0]
                    (name_len,) = struct.unpack_from("<I", head, 28)
                    if name_len <= length - 40:
                        fh.seek(name_len, 1)
                        (records,) = struct.unpack("<Q", fh.read(8))
                        if records > length or uncompressed > MCAP_MAX_EXPANSION * max(records, 1024):
                            raise InputFileError(
                                path, f"MCAP chunk at byte {pos} claims {uncompressed} bytes from {records}"
                            )
                pos += 9 + length
    except OSError as exc:
        raise InputFileError(path, f"cannot read ({exc.strerror or exc})") from exc


@contextmanager
def _bag_errors(path: Path) -> Iterator[None]:
    """Whatever rosbags or its message decoder raise while a bag is read (a chunk whose checksum
    fails, a record cut short, a message that does not decode: ``ReaderError``, ``struct.error``,
    ``ValueError``, ``IndexError``, found by the fuzzer) as one :class:`InputFileError` line;
    our own errors pass unchanged."""
    try:
        yield
    except InterkeyError:
        raise
    except MemoryError:
        # rosbags reads what a length field claims; Python refuses a read beyond memory at
        # once, before anything is filled (MCAP's record and chunk lengths are checked first).
        raise InputFileError(
            path, "not a readable ROS bag (a length field claims more than memory holds)"
        ) from None
    except Exception as exc:
        why = f"{type(exc).__name__}: {clip(str(exc))}"
        raise InputFileError(path, f"not a readable ROS bag ({why})") from exc


class _Closing:
    """``with`` support for an already opened reader (so that opening errors are ours to word)."""

    def __init__(self, reader: Any) -> None:
        self.reader = reader

    def __enter__(self) -> Any:
        return self.reader

    def __exit__(self, *exc: object) -> None:
        self.reader.close()
