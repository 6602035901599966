"""The tracked alignment of the odometry frame with the map, and its uncertainty.

Once localized, the vehicle pose is ``T_G_Lk = A · T_O_Lk`` with ``A = T_G_O`` (eq. 8 folds the
fix into A). Odometry drifts, so A is corrected, by registrations (:mod:`.register`) and by the
fixes of matched intersections, in a Kalman filter over a small correction of A: ``delta = (dx,
dy, dyaw)``, a turn by ``dyaw`` about the reference point ``c`` (the vehicle position at the
latest window centre, frame G) followed by a shift ``(dx, dy)``. Moving the reference point
along the odometry carries the covariance with its lever arm and adds the drift of the distance
travelled.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..geo import SE2


def correction_about(delta: np.ndarray, centre: np.ndarray) -> SE2:
    """The SE(2) of G that turns by ``delta[2]`` about ``centre`` (2,) and then shifts by
    ``delta[:2]`` (metres, radians): ``p -> R (p - c) + c + t``."""
    c, s = math.cos(float(delta[2])), math.sin(float(delta[2]))
    rc = np.array([c * centre[0] - s * centre[1], s * centre[0] + c * centre[1]])
    t = np.asarray(centre, dtype=float) - rc + np.asarray(delta[:2], dtype=float)
    return SE2(float(t[0]), float(t[1]), float(delta[2]))


def delta_between(T_from: SE2, T_to: SE2) -> np.ndarray:
    """(3,) the correction about ``T_from``'s position that carries pose ``T_from`` to ``T_to``
    (both frame G): ``correction_about(delta, T_from.xy) @ T_from == T_to``."""
    dyaw = math.atan2(math.sin(T_to.yaw - T_from.yaw), math.cos(T_to.yaw - T_from.yaw))
    return np.array([T_to.x - T_from.x, T_to.y - T_from.y, dyaw])


@dataclass(frozen=True)
class Drift:
    """How fast the alignment's uncertainty grows: ``position`` standard deviation per metre
    travelled, per axis (a fraction), and ``heading`` variance per metre, rad^2/m."""

    position: float
    heading: float


@dataclass(frozen=True)
class AlignmentState:
    """``A`` (``T_G_O``), its covariance ``P`` (3, 3) (metres, radians, about ``centre``) and the
    reference point ``centre`` (2,) metres in G with its odometry distance ``travelled`` (metres)."""

    A: SE2
    P: np.ndarray
    centre: np.ndarray
    travelled: float

    @staticmethod
    def start(A: SE2, T_O_Lc: np.ndarray, travelled: float, sigma: np.ndarray) -> AlignmentState:
        """A new alignment at a window centre (``T_O_Lc`` (4, 4)), with standard deviations
        ``sigma`` (3,) (metres, metres, radians)."""
        c = (A @ SE2.from_matrix(T_O_Lc)).xy
        return AlignmentState(A, np.diag(np.asarray(sigma, dtype=float) ** 2), c, float(travelled))

    def moved(self, T_O_Lc: np.ndarray, travelled: float, drift: Drift) -> AlignmentState:
        """The state with its reference point moved to a new window centre (``T_O_Lc`` (4, 4) at
        odometry distance ``travelled``): lever arm of the heading error plus the drift."""
        c = (self.A @ SE2.from_matrix(T_O_Lc)).xy
        d = c - self.centre
        F = np.array([[1.0, 0.0, -d[1]], [0.0, 1.0, d[0]], [0.0, 0.0, 1.0]])
        ds = abs(float(travelled) - self.travelled)
        Q = np.diag([(drift.position * ds) ** 2, (drift.position * ds) ** 2, drift.heading * ds])
        return AlignmentState(self.A, F @ self.P @ F.T + Q, c, float(travelled))

    def pose(self, T_O_L: np.ndarray) -> SE2:
        """The vehicle pose in G of a frame with odometry pose ``T_O_L`` (4, 4)."""
        return self.A @ SE2.from_matrix(T_O_L)

    def update(self, z: np.ndarray, information: np.ndarray) -> tuple[AlignmentState, np.ndarray]:
        """Fuse a measured correction ``z`` (3,) about ``centre`` whose information matrix is
        ``information`` (3, 3) (the inverse of its covariance; singular along directions it does
        not measure). Returns the new state and the correction applied (3,)."""
        P_inv = np.linalg.inv(self.P)
        P_new = np.linalg.inv(P_inv + information)
        applied = P_new @ (information @ np.asarray(z, dtype=float))
        A = correction_about(applied, self.centre) @ self.A
        P_new = 0.5 * (P_new + P_new.T)
        return AlignmentState(A, P_new, self.centre + applied[:2], self.travelled), applied

    def mahalanobis2(self, z: np.ndarray, covariance: np.ndarray) -> float:
        """Squared Mahalanobis distance of a measured correction ``z`` (3,) with ``covariance``
        (3, 3) against this state's uncertainty."""
        S = self.P + covariance
        return float(z @ np.linalg.solve(S, z))
