"""The Sequence protocol: what every LiDAR data source offers the pipeline.

A real dataset on disk (:mod:`interkey.datasets.kitti`) and the simulator
(:mod:`interkey.datasets.sim`) both implement it, so the pipeline never knows which it got.
Poses are cheap and available for every frame; scans are produced lazily by :meth:`scan`, so a
pipeline that needs only keyframes never loads (or simulates) the rest.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from ..geo import Georeference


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
class Sequence(Protocol):
    """A LiDAR sequence with odometry, and ground truth and georeference where known.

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
