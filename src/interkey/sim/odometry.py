"""Simulated odometry: what a LiDAR-inertial odometry without loop closure (LIO-SAM in the paper,
Sec. IV-A) would report for a ground-truth trajectory.

The relative motion between consecutive frames is corrupted and re-integrated, so the error grows
with distance like real odometry drift:

* a per-sequence scale error of the translation, ``N(0, (0.8 drift)^2)``;
* white translation noise per step, std ``drift / 2`` x the step length per axis;
* a heading random walk: per step ``N(0, sigma_h^2 |step|)`` with ``sigma_h`` =
  ``cfg.odometry_heading_walk_deg`` per sqrt(metre), turned about the vehicle's z axis;
* a gyro scale error: each step's yaw change is off by ``N(0, (drift / 5)^2)`` of itself.

With the defaults (1 %, 0.05 deg/sqrt(m)) the translation error over 400 m segments (the KITTI
odometry metric, :func:`translation_drift`) is 0.5-0.8 % of the distance travelled on a city
drive. Roll, pitch and height are passed through unchanged.
"""

from __future__ import annotations

import math

import numpy as np

from ..config import SimConfig


def simulate_odometry(T_W_L: np.ndarray, cfg: SimConfig, *, seed: int) -> np.ndarray:
    """Odometry estimate ``T_O_Lk`` for ground-truth poses ``T_W_Lk``.

    Parameters
    ----------
    T_W_L
        (N, 4, 4) float64 ground-truth LiDAR poses (metres).
    cfg
        ``odometry_drift`` and ``odometry_heading_walk_deg`` set the error (module docstring).
    seed
        Seed of the errors; the same seed gives the same estimate.

    Returns
    -------
    (N, 4, 4) float64 ``T_O_Lk``; O coincides with W at frame 0 (``T_O_L0 = T_W_L0``).
    """
    T = np.asarray(T_W_L, dtype=float)
    if T.ndim != 3 or T.shape[1:] != (4, 4):
        raise ValueError(f"expected (N, 4, 4) poses, got {T.shape}")
    n = len(T)
    out = T.copy()
    if n < 2:
        return out
    rng = np.random.default_rng([int(seed), 0x0D0])
    rel = np.linalg.solve(T[:-1], T[1:])  # inv(T_k-1) @ T_k
    step = np.linalg.norm(rel[:, :3, 3], axis=1)
    dyaw = np.arctan2(rel[:, 1, 0], rel[:, 0, 0])
    drift = cfg.odometry_drift
    scale = 1.0 + rng.normal(0.0, 0.8 * drift)
    gyro = rng.normal(0.0, drift / 5.0)
    sigma_h = math.radians(cfg.odometry_heading_walk_deg)
    walk = rng.standard_normal(n - 1) * sigma_h * np.sqrt(step)
    noise = rng.standard_normal((n - 1, 2)) * (drift / 2.0) * step[:, None]
    err_yaw = walk + gyro * dyaw
    c, s = np.cos(err_yaw), np.sin(err_yaw)
    Rz = np.tile(np.eye(4), (n - 1, 1, 1))
    Rz[:, 0, 0], Rz[:, 0, 1], Rz[:, 1, 0], Rz[:, 1, 1] = c, -s, s, c
    noisy = rel.copy()
    noisy[:, :3, 3] *= scale
    noisy[:, :2, 3] += noise
    noisy = noisy @ Rz
    for k in range(1, n):
        out[k] = out[k - 1] @ noisy[k - 1]
    return out


def translation_drift(T_gt: np.ndarray, T_est: np.ndarray, *, segment_m: float = 400.0) -> float:
    """Mean translation error over all sub-trajectories of ``segment_m`` metres of travel,
    relative to their length (the KITTI odometry benchmark's t_err, one segment length): for every
    start frame, the end-point error of the estimate's motion relative to the ground truth's over
    the next ``segment_m`` of travel, divided by that length. NaN when the trajectory is shorter."""
    T_gt = np.asarray(T_gt, dtype=float)
    T_est = np.asarray(T_est, dtype=float)
    dist = np.concatenate(([0.0], np.cumsum(np.linalg.norm(np.diff(T_gt[:, :3, 3], axis=0), axis=1))))
    errors = []
    for i in range(len(T_gt)):
        if i and dist[i] - dist[i - 1] < 1e-9:
            continue
        j = int(np.searchsorted(dist, dist[i] + segment_m))
        if j >= len(T_gt):
            break
        err = segment_error(T_gt, T_est, i, j)
        errors.append(np.linalg.norm(err[:3, 3]) / (dist[j] - dist[i]))
    return float(np.mean(errors)) if errors else float("nan")


def segment_error(T_gt: np.ndarray, T_est: np.ndarray, i: int, j: int) -> np.ndarray:
    """(4, 4) error of the estimate's motion from frame i to j against the ground truth's,
    ``inv(inv(E_i) E_j) inv(G_i) G_j`` for poses ``T_gt`` = G and ``T_est`` = E (N, 4, 4): the
    identity when the estimate moved exactly as the truth (KITTI's odometry metric)."""
    d_gt = np.linalg.solve(T_gt[i], T_gt[j])
    d_est = np.linalg.solve(T_est[i], T_est[j])
    return np.linalg.solve(d_est, d_gt)
