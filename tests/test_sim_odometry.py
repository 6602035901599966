"""Simulated odometry drifts about cfg.odometry_drift of the distance, reproducibly."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from interkey.config import SimConfig
from interkey.datasets.sim import planar_to_matrix
from interkey.sim.odometry import simulate_odometry, translation_drift


def city_drive(n: int = 3000) -> np.ndarray:
    """(n, 4, 4) poses of a 1 m-per-frame drive with a 90 deg turn every 150 m (frame W)."""
    yaw = np.zeros(n)
    for k in range(150, n, 150):
        yaw[k : k + 15] += np.linspace(0, math.pi / 2, 15)
        yaw[k + 15 :] += math.pi / 2
    xy = np.cumsum(np.column_stack((np.cos(yaw), np.sin(yaw))), axis=0)
    return planar_to_matrix(np.column_stack((xy, yaw)))


def test_first_frame_is_exact_and_seeds_reproduce():
    T = city_drive(500)
    a = simulate_odometry(T, SimConfig(), seed=1)
    b = simulate_odometry(T, SimConfig(), seed=1)
    c = simulate_odometry(T, SimConfig(), seed=2)
    np.testing.assert_array_equal(a[0], T[0])
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)
    # Still rigid transforms.
    R = a[:, :3, :3]
    np.testing.assert_allclose(
        np.einsum("nji,njk->nik", R, R), np.broadcast_to(np.eye(3), R.shape), atol=1e-9
    )


def test_drift_is_about_one_percent_of_distance():
    T = city_drive()
    drifts = [
        translation_drift(T, simulate_odometry(T, SimConfig(), seed=s), segment_m=400.0) for s in range(8)
    ]
    assert 0.003 < np.mean(drifts) < 0.03
    more = dataclasses.replace(SimConfig(), odometry_drift=0.05, odometry_heading_walk_deg=0.25)
    assert translation_drift(T, simulate_odometry(T, more, seed=0)) > 2 * np.mean(drifts)


def test_zero_drift_is_the_ground_truth():
    T = city_drive(300)
    cfg = dataclasses.replace(SimConfig(), odometry_drift=0.0, odometry_heading_walk_deg=0.0)
    np.testing.assert_allclose(simulate_odometry(T, cfg, seed=3), T, atol=1e-9)
    assert translation_drift(T, T, segment_m=100.0) == pytest.approx(0.0, abs=1e-12)
