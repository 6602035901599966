"""The area-equalised sampling pattern (Sec. III-C3, eq. 7) and its bit layout."""

from __future__ import annotations

import math

import numpy as np
import pytest

from interkey.config import DescribeConfig
from interkey.describe import pattern


def test_paper_layout_has_288_cells_in_36_bytes():
    cells = pattern.interkey_cells_per_ring(8, 8)
    assert cells.tolist() == [8 * i for i in range(1, 9)]
    assert pattern.n_bits(cells) == 288
    assert pattern.n_bytes(cells) == 36


def test_cell_areas_follow_eq7_on_a_fine_raster():
    """Count the points of a 2 cm raster that fall in each cell: every cell of ring i covers
    kappa (2 - 1/i), kappa = pi R^2 / (N^b N_r^2), to 1 %."""
    radius, rings, base = 40.0, 8, 8
    cells = pattern.interkey_cells_per_ring(rings, base)
    step = 0.02
    g = np.arange(-radius + step / 2, radius, step)
    xx, yy = np.meshgrid(g, g)
    idx = pattern.polar_cells(np.column_stack((xx.ravel(), yy.ravel())), radius, cells, 0.3, centred=True)
    counts = np.bincount(idx[idx >= 0], minlength=288) * step * step
    kappa = math.pi * radius**2 / (base * rings**2)
    first = 0
    for i, n in enumerate(cells, start=1):
        expected = kappa * (2 - 1 / i)
        assert pattern.cell_areas(radius, cells)[i - 1] == pytest.approx(expected, rel=1e-12)
        ring_counts = counts[first : first + n]
        assert np.all(np.abs(ring_counts / expected - 1) < 0.01), (
            i,
            ring_counts.min(),
            ring_counts.max(),
            expected,
        )
        first += n
    assert first == 288


def test_cell_order_is_ring_major_counter_clockwise_from_the_orientation():
    cells = pattern.interkey_cells_per_ring(8, 8)
    yaw = math.radians(30.0)
    # Ring 1 (0-5 m): 8 cells of 45 deg. With "edge" alignment cell k spans [k*45, (k+1)*45)
    # counter-clockwise from the orientation; "centred" shifts that by half a cell.
    for k in range(8):
        a = yaw + math.radians(45 * k + 10)
        p = 2.0 * np.array([[math.cos(a), math.sin(a)]])
        assert pattern.polar_cells(p, 40.0, cells, yaw)[0] == k
        a = yaw + math.radians(45 * k - 20)
        p = 2.0 * np.array([[math.cos(a), math.sin(a)]])
        assert pattern.polar_cells(p, 40.0, cells, yaw, centred=True)[0] == k
    # Ring 3 (10-15 m) starts after 8 + 16 cells; its cells are 15 deg wide.
    a = yaw + math.radians(15 * 5 + 1)
    assert pattern.polar_cells(12.0 * np.array([[math.cos(a), math.sin(a)]]), 40.0, cells, yaw)[0] == 24 + 5
    # Points at or beyond R^o belong to no cell.
    assert pattern.polar_cells(np.array([[40.0, 0.0], [0.0, 55.0]]), 40.0, cells, 0.0).tolist() == [-1, -1]


def test_packing_is_big_endian_ring_major():
    bits = pattern.pack_cells(np.array([0, 9, 287, -1]), 288)
    assert bits.shape == (36,) and bits.dtype == np.uint8
    assert bits[0] == 0b1000_0000  # cell 0 is the most significant bit of byte 0
    assert bits[1] == 0b0100_0000  # cell 9
    assert bits[35] == 0b0000_0001
    assert int(np.bitwise_count(bits).sum()) == 3


def test_encode_marks_a_cell_when_any_pixel_lies_in_it():
    cfg = DescribeConfig()
    offsets = np.array([[1.0, 0.1], [1.2, 0.2], [-30.0, 0.0]])  # two in cell 0 of ring 1, one in ring 7
    bits = np.unpackbits(pattern.encode(offsets, 0.0, cfg))
    assert bits.sum() == 2
    assert bits[0] == 1
    ring7_first = 8 * (1 + 2 + 3 + 4 + 5 + 6)
    # 180 deg in ring 7 (56 cells, centred): cell 28.
    assert bits[ring7_first + 28] == 1


def test_set_pixel_offsets_are_pixel_centres_within_the_radius():
    img = np.zeros((100, 100), bool)
    img[50, 50] = True  # centre of pixel (50, 50) is at x = 0.5 px, y = -0.5 px
    img[0, 0] = True  # far corner
    off = pattern.set_pixel_offsets(img, np.array([0.0, 0.0]), 0.1, 2.0)
    assert off.shape == (1, 2)
    assert off[0] == pytest.approx([0.05, -0.05])


def test_encoding_many_turns_at_once_equals_one_by_one():
    cfg = DescribeConfig()
    rng = np.random.default_rng(5)
    offsets = rng.uniform(-45.0, 45.0, (3000, 2))  # some beyond R^o = 40 m
    yaws = (0.0, 0.3, -0.3, 2.0, math.pi)
    many = pattern.encode_turned(offsets, yaws, cfg)
    assert many.shape == (5, 36)
    for row, yaw in zip(many, yaws, strict=True):
        np.testing.assert_array_equal(
            row,
            pattern.pack_cells(
                pattern.polar_cells(offsets, 40.0, pattern.interkey_cells_per_ring(8, 8), yaw, centred=True),
                288,
            ),
        )
