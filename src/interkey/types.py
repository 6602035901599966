"""The data that flows between stages: map data, LiDAR scans and the protocol of a scan
sequence, the unified intersection representation (:class:`Site`), keypoints and the result of
describing a site.

All are small frozen dataclasses over numpy arrays (and shapely geometry for polygons), plus one
protocol (:class:`ScanSequence`). Arrays are never mutated after construction. This module sits
at the bottom of the package (it imports only :mod:`interkey.geo`), so that every stage -- the
map side, the LiDAR side, the simulator and the dataset readers -- can share these types without
importing each other.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal, Protocol, runtime_checkable

import numpy as np
import shapely

from .geo import SE2, Georeference, Projection

# ---------------------------------------------------------------------------------------------
# Map side
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Way:
    """Attributes of one OSM way (or GeoJSON road feature) that contributed road segments."""

    osm_id: int
    highway: str
    name: str
    tags: dict[str, str] = field(default_factory=dict)


@dataclass(frozen=True)
class RoadGraph:
    """A road graph in frame G, split at every OSM node: each edge is one straight segment between
    two consecutive nodes of a way, so a node's degree is its number of distinct neighbours.

    * ``node_ids`` (N,) int64 -- OSM node ids; inputs without ids (GeoJSON) get stable negative
      ids derived from the rounded coordinates.
    * ``xy`` (N, 2) float64 -- node positions, metres, frame G.
    * ``edges`` (E, 2) int64 -- indices into ``node_ids``; each undirected segment appears once,
      stored with the smaller index first.
    * ``edge_way`` (E,) int64 -- index into ``ways`` of the way the segment came from.
    * ``ways`` -- the ways that contributed segments.
    """

    node_ids: np.ndarray
    xy: np.ndarray
    edges: np.ndarray
    edge_way: np.ndarray
    ways: tuple[Way, ...]

    @property
    def n_nodes(self) -> int:
        return len(self.node_ids)

    @property
    def n_edges(self) -> int:
        return len(self.edges)

    def degree(self) -> np.ndarray:
        """(N,) int64 number of incident segments of every node."""
        return np.bincount(self.edges.ravel(), minlength=self.n_nodes).astype(np.int64)


@dataclass(frozen=True)
class Building:
    """One building footprint in frame G (metres): a shapely Polygon (inner rings kept) or
    MultiPolygon. ``levels`` is ``building:levels`` where the map has it; ``height`` likewise."""

    osm_id: int
    polygon: shapely.Polygon | shapely.MultiPolygon
    levels: float | None = None
    height: float | None = None


@dataclass(frozen=True)
class Area:
    """A non-building area of the map in frame G that the simulator turns into ground classes or
    vegetation: ``kind`` is one of ``park``, ``grass``, ``forest``, ``parking``, ``water``."""

    osm_id: int
    kind: str
    polygon: shapely.Polygon | shapely.MultiPolygon


@dataclass(frozen=True)
class MapData:
    """Everything read from one OSM extract, projected to the metric frame G of ``projection``.

    ``roads`` holds every highway way of the file (the road filter of the localizer is applied
    later by :func:`interkey.osm.graph.drivable_graph`), so the simulator can build the whole
    world from the same object."""

    projection: Projection
    roads: RoadGraph
    buildings: tuple[Building, ...]
    areas: tuple[Area, ...]
    source: str
    trees: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    """(T, 2) float64 positions of mapped single trees (``natural=tree``), metres, frame G."""


# ---------------------------------------------------------------------------------------------
# LiDAR side: scans and sequences
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Scan:
    """One LiDAR sweep in its own vehicle frame L_k.

    * ``points`` -- (P, 4) float32: x, y, z in metres (frame L_k: x forward, y left, z up) and
      remission in [0, 1], exactly as a KITTI ``velodyne/*.bin`` stores them.
    * ``labels`` -- (P,) uint32 SemanticKITTI labels: the lower 16 bits are the raw semantic id
      (road 40, building 50, ...), the upper 16 bits the instance id.
    """

    points: np.ndarray
    labels: np.ndarray

    @property
    def semantic(self) -> np.ndarray:
        """(P,) uint16 raw semantic ids (lower 16 bits of the labels)."""
        return (self.labels & 0xFFFF).astype(np.uint16)


@runtime_checkable
class ScanSequence(Protocol):
    """What every LiDAR data source offers the pipeline: a sequence of scans with odometry, and
    ground truth and georeference where known.

    A real dataset on disk (:class:`interkey.datasets.kitti.KittiSequence`) and the simulator
    (:class:`interkey.datasets.sim.SimulatedSequence`) both implement it, so the pipeline never
    knows which it got. Poses are cheap and available for every frame; scans are produced lazily
    by :meth:`scan`, so a pipeline that needs only keyframes never loads (or simulates) the rest.
    A source may also offer ``has_scan(k) -> bool`` when scans exist for only some frames (a
    keyframes-only export); the pipeline then picks keyframes among those.

    * ``odometry`` -- (N, 4, 4) float64 ``T_O_Lk``: the vehicle's odometry estimate in the
      odometry frame O (drifts; no loop closure).
    * ``ground_truth`` -- (N, 4, 4) float64 ``T_W_Lk`` in the ground-truth world W, or ``None``.
    * ``georef`` -- ties W to WGS84 (:class:`~interkey.geo.Georeference`), or ``None``.
    * ``times`` -- (N,) float64 seconds since the first frame.
    """

    name: str

    def __len__(self) -> int: ...

    @property
    def odometry(self) -> np.ndarray: ...

    @property
    def ground_truth(self) -> np.ndarray | None: ...

    @property
    def georef(self) -> Georeference | None: ...

    @property
    def times(self) -> np.ndarray: ...

    def scan(self, k: int) -> Scan: ...


# ---------------------------------------------------------------------------------------------
# The hinge: a site, from either modality
# ---------------------------------------------------------------------------------------------

Modality = Literal["map", "lidar"]


@dataclass(frozen=True)
class Site:
    """An intersection candidate with its binary road and building imprints (Sec. III-A, III-B).

    * ``road``, ``building`` -- (M, M) bool imprints of the site's frame S, laid out by
      :func:`interkey.geo.metric_to_pixel` (origin at the image centre, +x right, +y up).
    * ``resolution`` -- metres per pixel.
    * ``position`` -- (2,) float64, metres, frame S: the preprocessed intersection point
      (the OSM node for the map, the detected corner for LiDAR).
    * ``T_ref_S`` -- pose of the imprint frame in the reference frame: G for a map site (a pure
      translation to the node), L_c for a LiDAR site (the identity: the imprint is centred on and
      aligned with the middle keyframe; a translation to the detection where the imprints were
      re-made around a far one, :func:`interkey.lidar.detect.recentred_site`).
    * ``node_id`` -- OSM node id of a map site; ``None`` for LiDAR.
    * ``modality`` -- ``"map"`` or ``"lidar"``; ``describe`` uses it only for the symmetric-
      orientation rule of Sec. III-C2 when no explicit policy is given.
    """

    road: np.ndarray
    building: np.ndarray
    resolution: float
    position: np.ndarray
    T_ref_S: SE2
    modality: Modality
    node_id: int | None = None

    @property
    def size(self) -> int:
        """M, the side of the imprints in pixels."""
        return int(self.road.shape[0])


@dataclass(frozen=True)
class Keypoint:
    """One descriptor of a site.

    * ``bits`` -- (Q / 8,) uint8, the packed descriptor (numpy ``packbits``, big-endian bit order);
      for InterKey Q = 288 -> 36 bytes.
    * ``pose`` -- ``T_S_K``: the refined intersection position and the characteristic orientation
      as SE(2) in the site's frame S (metres, radians).
    * ``symmetric`` -- whether the site was judged symmetric (|nu^s| <= tau^s, eq. 6).
    """

    bits: np.ndarray
    pose: SE2
    symmetric: bool = False


@dataclass(frozen=True)
class Description:
    """What describing one site produced: its keypoints, or none and the reason why.

    ``refined`` is the refined intersection point (2,) in frame S (``None`` when no keypoint);
    ``branches`` the number of branches found; ``reason`` is ``None`` on success, else a short
    stable text (e.g. ``"fewer than two branches"``) that reports count."""

    keypoints: tuple[Keypoint, ...]
    reason: str | None = None
    refined: np.ndarray | None = None
    branches: int = 0

    @property
    def ok(self) -> bool:
        return self.reason is None and len(self.keypoints) > 0
