"""What every file-backed ``ScanSequence`` reads once when it is opened and then hands out: the
odometry, the ground truth, the georeference and the stamps (the protocol's properties, written
once for the KITTI, KITTI-360, point-folder and ROS bag sequences)."""

from __future__ import annotations

import numpy as np

from ..geo import Georeference


class StoredPoses:
    """The protocol's pose and time properties over attributes the subclass sets when it opens:

    * ``_odometry`` (N, 4, 4) float64 ``T_O_Lk``, the odometry poses of the LiDAR frames;
    * ``_ground_truth`` (N, 4, 4) float64 ``T_W_Lk`` in the format's world frame W (its module
      says which), LiDAR axes; or ``None``;
    * ``_georef`` the georeference of W, or ``None``;
    * ``_times`` (N,) float64 seconds since the first frame (the format's clock)."""

    _odometry: np.ndarray
    _ground_truth: np.ndarray | None
    _georef: Georeference | None
    _times: np.ndarray

    @property
    def odometry(self) -> np.ndarray:
        """(N, 4, 4) float64 ``T_O_Lk``: odometry poses of the LiDAR frames."""
        return self._odometry

    @property
    def ground_truth(self) -> np.ndarray | None:
        """(N, 4, 4) float64 ``T_W_Lk`` (W: the format's world frame), or ``None``."""
        return self._ground_truth

    @property
    def georef(self) -> Georeference | None:
        return self._georef

    @property
    def times(self) -> np.ndarray:
        """(N,) float64 seconds since the first frame."""
        return self._times


__all__ = ["StoredPoses"]
