"""Eq. 8 and odometry tracking with hand-made poses whose answers are known."""

from __future__ import annotations

import math

import numpy as np
import pytest

from interkey.geo import SE2
from interkey.pose import Fix, georeference, track


def _poses(planar: list[tuple[float, float, float]]) -> np.ndarray:
    return np.stack([SE2(*p).matrix4() for p in planar])


def test_georeference_recovers_vehicle_pose() -> None:
    # Vehicle at (100, 50) heading north in G; it sees the intersection 20 m ahead, 3 m left,
    # with the intersection's orientation 30 degrees left of the vehicle's heading.
    T_G_Lc = SE2(100.0, 50.0, math.pi / 2)
    T_Lc_I = SE2(20.0, 3.0, math.radians(30))
    T_G_Y = T_G_Lc @ T_Lc_I  # where the map says that intersection is
    assert T_G_Y.x == pytest.approx(97.0)
    assert T_G_Y.y == pytest.approx(70.0)
    got = georeference(T_G_Y, T_Lc_I)
    assert (got.x, got.y, got.yaw) == pytest.approx((100.0, 50.0, math.pi / 2))


def test_track_carries_fix_by_odometry_from_available_frame() -> None:
    # Odometry: straight along its own x axis, 1 m per frame; the true G pose is rotated by 90 deg
    # and shifted, so a correct fix must reproduce that rigid offset for all later frames.
    odom = _poses([(float(k), 0.0, 0.0) for k in range(10)])
    offset = SE2(500.0, -20.0, math.pi / 2)
    truth = np.array([[500.0, -20.0 + k, math.pi / 2] for k in range(10)])
    fix = Fix(query=0, centre=3, available=6, T_G_Lc=offset @ SE2(3.0, 0.0, 0.0))

    poses, source = track([fix], odom, causal=True)
    assert np.isnan(poses[:6]).all()
    assert (source[:6] == -1).all()
    np.testing.assert_allclose(poses[6:], truth[6:], atol=1e-9)
    assert (source[6:] == 0).all()

    poses, _ = track([fix], odom, causal=False)
    assert np.isnan(poses[:3]).all()
    np.testing.assert_allclose(poses[3:], truth[3:], atol=1e-9)


def test_later_fix_replaces_earlier_one() -> None:
    odom = _poses([(float(k), 0.0, 0.0) for k in range(8)])
    a = Fix(query=0, centre=0, available=1, T_G_Lc=SE2(0.0, 0.0, 0.0))
    b = Fix(query=1, centre=2, available=4, T_G_Lc=SE2(10.0, 10.0, 0.0))
    poses, source = track([b, a], odom)
    assert source.tolist() == [-1, 1, 1, 1, 0, 0, 0, 0]
    np.testing.assert_allclose(poses[1, :2], [1.0, 0.0])
    # From frame 4 on: fix b at frame 2 (10, 10), two more metres along x.
    np.testing.assert_allclose(poses[4, :2], [12.0, 10.0])
