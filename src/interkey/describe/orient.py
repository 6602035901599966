"""Orientation determination (Sec. III-C2, eq. 6).

The orientation of a branch is the unit vector from the refined point to the branch centroid; the
summary vector nu^s is their sum. When |nu^s| > tau^s the intersection is asymmetric and its
characteristic orientation is the branch orientation nearest in angle to nu^s (eq. 6); opposite
branches cancel in the sum, which is why nu^s picks a branch instead of being used directly.
A symmetric intersection (|nu^s| <= tau^s) follows a policy:

* ``"all"`` (map side): every branch orientation is a characteristic orientation; the database
  gets one keypoint per branch and matching picks the best.
* ``"smallest-angle"`` (LiDAR side): the branch orientation with the smallest angle in the image
  coordinate system, :func:`interkey.geo.angle_in_image` (counter-clockwise from +x, in [0, 2 pi)).

``"every-branch"`` goes beyond the paper: every branch orientation, symmetric or not, the one the
paper would choose ("smallest-angle" rule) first. A query described this way is matched in every
orientation, so a branch the sensor missed or added (which moves nu^s and can flip eq. 6's choice)
no longer costs the match.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from ..errors import InterkeyError
from ..geo import angle_in_image

SymmetricPolicy = Literal["all", "smallest-angle", "every-branch"]
POLICIES: tuple[SymmetricPolicy, ...] = ("all", "smallest-angle", "every-branch")


@dataclass(frozen=True, eq=False)
class Orientation:
    """The outcome of eq. 6 for one site.

    * ``branch_vectors`` -- (B, 2) float64 unit branch orientations nu_b, frame S.
    * ``summary`` -- (2,) float64 summary vector nu^s, frame S.
    * ``symmetric`` -- |nu^s| <= tau^s.
    * ``chosen`` -- indices into ``branch_vectors`` of the characteristic orientations.
    """

    branch_vectors: np.ndarray
    summary: np.ndarray
    symmetric: bool
    chosen: tuple[int, ...]

    @property
    def angles(self) -> tuple[float, ...]:
        """Characteristic orientations as angles (radians, counter-clockwise from +x of S)."""
        v = self.branch_vectors[list(self.chosen)]
        return tuple(float(a) for a in np.arctan2(v[:, 1], v[:, 0]))


def branch_orientations(refined: np.ndarray, centroids: np.ndarray) -> np.ndarray:
    """(B, 2) unit vectors from ``refined`` (2,) to each of ``centroids`` (B, 2), metres, frame S.
    A centroid on the refined point (impossible for a branch outside the disk) gives (0, 0)."""
    v = np.asarray(centroids, dtype=float).reshape(-1, 2) - np.asarray(refined, dtype=float).reshape(1, 2)
    n = np.linalg.norm(v, axis=1, keepdims=True)
    return np.divide(v, n, out=np.zeros_like(v), where=n > 0)


def determine_orientation(
    refined: np.ndarray, centroids: np.ndarray, threshold: float, policy: SymmetricPolicy
) -> Orientation:
    """Eq. 6 and the symmetric rule for one site (module docstring). ``threshold`` is tau^s."""
    if policy not in POLICIES:
        raise InterkeyError(f"unknown symmetric policy {policy!r} (known: {', '.join(POLICIES)})")
    v = branch_orientations(refined, centroids)
    if len(v) == 0:
        raise ValueError("orientation needs at least one branch")
    s = v.sum(axis=0)
    symmetric = float(np.linalg.norm(s)) <= threshold
    if not symmetric:
        diff = np.abs(
            np.mod(np.arctan2(v[:, 1], v[:, 0]) - math.atan2(s[1], s[0]) + math.pi, 2 * math.pi) - math.pi
        )
        first = int(np.argmin(diff))
    elif policy == "all":
        return Orientation(v, s, True, tuple(range(len(v))))
    else:
        first = int(np.argmin(angle_in_image(v)))
    if policy == "every-branch":
        return Orientation(v, s, symmetric, (first, *(i for i in range(len(v)) if i != first)))
    return Orientation(v, s, symmetric, (first,))
