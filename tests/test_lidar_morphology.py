"""The bit-packed closing and opening (interkey.lidar.morphology) against OpenCV's, pixel for pixel."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from interkey.lidar import morphology
from interkey.lidar.morphology import disk, half_widths, pack, unpack


@st.composite
def _images(draw: st.DrawFn) -> np.ndarray:
    """Binary images of 1-150 rows and 1-200 columns (across and on the 64-bit word boundaries),
    from sparse speckle to nearly full."""
    h = draw(st.integers(1, 150))
    w = draw(st.sampled_from([1, 2, 63, 64, 65, 127, 128, 129, 200]) | st.integers(1, 200))
    density = draw(st.floats(0.02, 0.95))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    return (rng.random((h, w)) < density).astype(np.uint8)


@settings(max_examples=150, deadline=None)
@given(img=_images(), radius=st.integers(0, 13))
def test_closing_and_opening_are_opencvs(img: np.ndarray, radius: int) -> None:
    for op, ours in ((cv2.MORPH_CLOSE, morphology.close), (cv2.MORPH_OPEN, morphology.open_)):
        want = cv2.morphologyEx(img, op, disk(radius)) if radius else img
        assert np.array_equal(ours(img, radius), want)


@pytest.mark.parametrize("radius", [1, 6, 9, 40, 70])
def test_dilation_and_erosion_are_opencvs_at_the_edges(radius: int) -> None:
    """Pixels outside the image are background for the dilation and foreground for the erosion,
    as OpenCV's default border; radii past one 64-bit word shift across words."""
    rng = np.random.default_rng(radius)
    img = np.zeros((90, 150), np.uint8)
    img[rng.random(img.shape) < 0.01] = 1
    img[:, :3] = 1  # a band along the left edge
    img[40:50, 140:] = 1  # a block touching the right edge
    w = img.shape[1]
    assert np.array_equal(unpack(morphology.dilate(pack(img), radius, w), w), cv2.dilate(img, disk(radius)))
    full = 1 - img
    assert np.array_equal(unpack(morphology.erode(pack(full), radius, w), w), cv2.erode(full, disk(radius)))


def test_one_pixel_dilates_to_the_disk() -> None:
    img = np.zeros((31, 31), np.uint8)
    img[15, 15] = 1
    out = unpack(morphology.dilate(pack(img), 9, 31), 31)
    assert np.array_equal(out[6:25, 6:25], disk(9))
    assert out.sum() == disk(9).sum()


def test_pack_round_trips_and_clears_the_padding() -> None:
    rng = np.random.default_rng(0)
    img = (rng.random((5, 70)) < 0.5).astype(np.uint8)
    bits = pack(img)
    assert bits.shape == (5, 2) and bits.dtype == np.uint64
    assert np.array_equal(unpack(bits, 70), img)
    assert not (bits[:, 1] >> np.uint64(6)).any()  # pixels 70..127 of each row are 0
    assert int(bits[0, 0]) & 1 == img[0, 0]  # pixel 0 is bit 0 of word 0


def test_half_widths_describe_the_disk() -> None:
    for r in range(1, 20):
        k = disk(r)
        w = half_widths(r)
        assert len(w) == 2 * r + 1
        for dy in range(2 * r + 1):
            assert np.array_equal(np.flatnonzero(k[dy]) - r, np.arange(-w[dy], w[dy] + 1))
