"""Geometry with known answers: SE(2) algebra, the imprint pixel mapping, georeferences."""

from __future__ import annotations

import math

import numpy as np
import pytest

from interkey.geo import SE2, Georeference, Projection, metric_to_pixel, pixel_to_metric, pixels


def test_se2_compose_inverse_apply() -> None:
    a = SE2(1.0, 2.0, math.pi / 2)
    b = SE2(3.0, 0.0, 0.0)
    ab = a @ b
    assert (ab.x, ab.y, ab.yaw) == pytest.approx((1.0, 5.0, math.pi / 2))
    np.testing.assert_allclose(ab.matrix(), a.matrix() @ b.matrix(), atol=1e-12)
    ident = a @ a.inverse()
    assert (ident.x, ident.y, ident.yaw) == pytest.approx((0.0, 0.0, 0.0), abs=1e-12)
    np.testing.assert_allclose(a.apply(np.array([[1.0, 0.0]])), [[1.0, 3.0]], atol=1e-12)


def test_pixel_mapping_round_trip_and_layout() -> None:
    m, r = 750, 0.16
    # The frame's origin is the image centre; +x to the right, +y up.
    np.testing.assert_allclose(metric_to_pixel(np.array([[0.0, 0.0]]), m, r), [[375.0, 375.0]])
    np.testing.assert_allclose(metric_to_pixel(np.array([[1.6, 0.0]]), m, r), [[375.0, 385.0]])
    np.testing.assert_allclose(metric_to_pixel(np.array([[0.0, 1.6]]), m, r), [[365.0, 375.0]])
    xy = np.random.default_rng(0).uniform(-60, 60, (50, 2))
    np.testing.assert_allclose(pixel_to_metric(metric_to_pixel(xy, m, r), m, r), xy, atol=1e-9)


def test_projection_round_trip() -> None:
    p = Projection(49.0, 8.4)
    xy = p.forward(np.array([49.0, 49.001]), np.array([8.4, 8.401]))
    np.testing.assert_allclose(xy[0], [0.0, 0.0], atol=1e-6)
    # 0.001 deg of latitude is ~111.2 m north, 0.001 deg of longitude ~73.0 m east at 49 N.
    assert xy[1, 1] == pytest.approx(111.2, abs=0.2)
    assert xy[1, 0] == pytest.approx(73.0, abs=0.2)
    lat, lon = p.inverse(xy)
    np.testing.assert_allclose(lat, [49.0, 49.001], atol=1e-9)
    np.testing.assert_allclose(lon, [8.4, 8.401], atol=1e-9)


def test_height_in_a_tilted_world_moves_the_point_horizontally() -> None:
    # W pitched by 10 degrees about the local y axis: a point 10 m above W's origin lies
    # 10 sin(10 deg) = 1.74 m east of it in the level frame.
    c, s = math.cos(math.radians(10)), math.sin(math.radians(10))
    T = np.array([[c, 0, s, 0], [0, 1, 0, 0], [-s, 0, c, 0], [0, 0, 0, 1.0]])
    geo = Georeference(49.0, 8.4, 0.0, "tmerc", T)
    p = Projection(49.0, 8.4)
    lat, lon = geo.world_to_latlon(np.array([[0.0, 0.0, 10.0]]))
    np.testing.assert_allclose(p.forward(lat, lon), [[10 * s, 0.0]], atol=1e-6)
    pose = np.eye(4)
    pose[2, 3] = 10.0
    x, y, yaw = geo.poses_in(p, pose[None])[0]
    assert (x, y) == pytest.approx((10 * s, 0.0), abs=1e-6)
    assert yaw == pytest.approx(0.0, abs=1e-9)


def test_mercator_convention_origin_and_scale() -> None:
    geo = Georeference(49.0, 8.4, 0.0, "mercator", np.eye(4))
    lat, lon = geo.local_to_latlon(np.array([[0.0, 0.0], [0.0, 1000.0]]))
    assert (lat[0], lon[0]) == pytest.approx((49.0, 8.4), abs=1e-9)
    # 1 km north in KITTI's scaled Mercator is ~1 km on the ground (scale = cos(lat0)).
    assert (lat[1] - 49.0) * 111_200.0 == pytest.approx(1000.0, rel=0.01)


def test_enu_convention_is_metric_east_north() -> None:
    geo = Georeference(48.98, 8.39, 0.0, "enu", np.eye(4))
    lat, lon = geo.local_to_latlon(np.array([[0.0, 0.0], [1000.0, 0.0], [0.0, 1000.0]]))
    g = Projection(48.98, 8.39).forward(lat, lon)
    # Topocentric east/north and a transverse Mercator on the same origin agree to millimetres at 1 km.
    np.testing.assert_allclose(g, [[0.0, 0.0], [1000.0, 0.0], [0.0, 1000.0]], atol=0.01)


@pytest.mark.parametrize("shape", [(750, 750), (7, 3), (1, 9), (13, 1), (9, 8), (0, 5)])
@pytest.mark.parametrize("density", [0.0, 0.003, 0.3, 1.0])
def test_pixels_are_numpys_nonzero_in_raster_order(shape: tuple[int, int], density: float) -> None:
    rng = np.random.default_rng(shape[0] * 31 + shape[1])
    mask = rng.random(shape) < density
    for img in (mask, mask.astype(np.uint8) * 255, np.asfortranarray(mask)):
        rows, cols = pixels(img)
        want_rows, want_cols = np.nonzero(mask)
        assert rows.dtype == cols.dtype == np.int64
        np.testing.assert_array_equal(rows, want_rows)
        np.testing.assert_array_equal(cols, want_cols)


def test_pixels_refuses_what_is_not_a_binary_image() -> None:
    with pytest.raises(ValueError, match="bool or uint8"):
        pixels(np.ones((3, 3), np.float32))
    with pytest.raises(ValueError, match="bool or uint8"):
        pixels(np.ones(9, bool))
