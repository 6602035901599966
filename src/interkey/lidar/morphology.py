"""Binary closing and opening by a disk on bit-packed rows: OpenCV's result, in a fifth of its time.

The road surface (:func:`interkey.lidar.imprint.road_surface`) is closed with a 13-pixel disk and
opened with a 19-pixel one on an imprint of ~700 x 700 pixels, every keyframe window; with
``cv2.morphologyEx`` that took 6 ms, a tenth of the localizer's per-keyframe time. The images
are binary, so here each row is packed into 64-bit words: a row dilated by a run of width
2w + 1 is the OR of its shifts by -w..w (every width the disk needs, from the one before), and
the disk's dilation of row y the OR, over the disk's rows dy, of row y + dy dilated by that row's
half width. Erosion is the complement of the complement's dilation.

The result is OpenCV's to the pixel (``tests/test_lidar_morphology.py`` compares them;
``benchmarks/bench_lidar.py`` times both): the structuring element is the one of
:func:`disk` (``cv2.MORPH_ELLIPSE``), and pixels outside the image are ignored, as with OpenCV's
default border (background for a dilation, foreground for an erosion).
"""

from __future__ import annotations

from functools import lru_cache

import cv2
import numba
import numpy as np


def disk(radius_px: int) -> np.ndarray:
    """A (2r+1, 2r+1) uint8 disk structuring element (OpenCV's ellipse)."""
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius_px + 1, 2 * radius_px + 1))


@lru_cache(maxsize=16)
def half_widths(radius_px: int) -> np.ndarray:
    """(2r+1,) int64: for each row dy = -r..r of :func:`disk`, the half width w of its run of set
    pixels (columns -w..w). Read-only (shared)."""
    k = disk(radius_px).astype(bool)
    w = np.zeros(len(k), np.int64)
    for i, row in enumerate(k):
        cols = np.flatnonzero(row) - radius_px
        # The ellipse's rows are runs centred on the middle column; the packing relies on it.
        if len(cols) == 0 or cols[0] != -cols[-1] or len(cols) != cols[-1] - cols[0] + 1:
            raise ValueError(f"row {i} of the disk of radius {radius_px} is not a centred run")
        w[i] = cols[-1]
    w.flags.writeable = False
    return w


def pack(img: np.ndarray) -> np.ndarray:
    """(H, W) 0/1 image -> (H, ceil(W / 64)) uint64: pixel x of a row is bit x % 64 of word x // 64;
    the bits past W are 0."""
    h, width = img.shape
    words = -(-width // 64)
    padded = np.zeros((h, words * 64), np.uint8)
    padded[:, :width] = img != 0
    return np.packbits(padded, axis=1, bitorder="little").view("<u8").reshape(h, words)


def unpack(bits: np.ndarray, width: int) -> np.ndarray:
    """The inverse of :func:`pack`: (H, words) uint64 -> (H, ``width``) uint8 0/1."""
    h = bits.shape[0]
    return np.unpackbits(bits.view(np.uint8).reshape(h, -1), axis=1, count=width, bitorder="little")


@numba.njit(cache=True)
def _shifted_or(out: np.ndarray, row: np.ndarray, s: int) -> None:  # pragma: no cover - compiled
    """``out |= row`` moved by ``s`` pixels towards higher x and by ``s`` towards lower x (both),
    for one packed row (words,) uint64; ``s`` >= 1."""
    n = row.shape[0]
    q, t = s // 64, s % 64
    for k in range(n):
        # Towards higher x: pixel x of the result is pixel x - s of the row.
        src = k - q
        v = np.uint64(0)
        if 0 <= src < n:
            v = row[src] << np.uint64(t)
            if t and src - 1 >= 0:
                v |= row[src - 1] >> np.uint64(64 - t)
        # Towards lower x: pixel x of the result is pixel x + s.
        src = k + q
        u = np.uint64(0)
        if 0 <= src < n:
            u = row[src] >> np.uint64(t)
            if t and src + 1 < n:
                u |= row[src + 1] << np.uint64(64 - t)
        out[k] |= v | u


@numba.njit(cache=True)
def _dilate(bits: np.ndarray, widths: np.ndarray, width: int) -> np.ndarray:  # pragma: no cover
    """The dilation of packed ``bits`` (H, words) by the disk of half widths ``widths`` (2r+1,),
    pixels outside the image background; the bits past ``width`` are cleared."""
    h, n = bits.shape
    r = (widths.shape[0] - 1) // 2
    wmax = 0
    for w in widths:
        wmax = max(wmax, w)
    # runs[w, y]: row y dilated by a run of half width w, each from the one before.
    runs = np.empty((wmax + 1, h, n), np.uint64)
    runs[0] = bits
    for w in range(1, wmax + 1):
        for y in range(h):
            runs[w, y] = runs[w - 1, y]
            _shifted_or(runs[w, y], bits[y], w)
    out = np.zeros((h, n), np.uint64)
    for y in range(h):
        for dy in range(-r, r + 1):
            yy = y + dy
            if 0 <= yy < h:
                src = runs[widths[dy + r], yy]
                for k in range(n):
                    out[y, k] |= src[k]
    _clear_padding(out, width)
    return out


@numba.njit(cache=True)
def _clear_padding(bits: np.ndarray, width: int) -> None:  # pragma: no cover - compiled
    """Clear the bits of pixels x >= ``width`` of every packed row."""
    n = bits.shape[1]
    full, t = width // 64, width % 64
    for y in range(bits.shape[0]):
        if t:
            bits[y, full] &= (np.uint64(1) << np.uint64(t)) - np.uint64(1)
            for k in range(full + 1, n):
                bits[y, k] = 0
        else:
            for k in range(full, n):
                bits[y, k] = 0


def _complement(bits: np.ndarray, width: int) -> np.ndarray:
    out = ~bits
    _clear_padding(out, width)
    return out


def dilate(bits: np.ndarray, radius_px: int, width: int) -> np.ndarray:
    """Packed (:func:`pack`) image of ``width`` pixels per row, dilated by :func:`disk`."""
    return _dilate(bits, half_widths(radius_px), width) if radius_px > 0 else bits


def erode(bits: np.ndarray, radius_px: int, width: int) -> np.ndarray:
    """Packed image eroded by :func:`disk`, pixels outside the image foreground (the disk is
    symmetric, so the erosion is the complement of the complement's dilation)."""
    if radius_px <= 0:
        return bits
    return _complement(_dilate(_complement(bits, width), half_widths(radius_px), width), width)


def close(img: np.ndarray, radius_px: int) -> np.ndarray:
    """``cv2.morphologyEx(img, cv2.MORPH_CLOSE, disk(radius_px))`` of an (H, W) 0/1 uint8 image:
    (H, W) uint8 0/1."""
    w = img.shape[1]
    return unpack(erode(dilate(pack(img), radius_px, w), radius_px, w), w)


def open_(img: np.ndarray, radius_px: int) -> np.ndarray:
    """``cv2.morphologyEx(img, cv2.MORPH_OPEN, disk(radius_px))`` of an (H, W) 0/1 uint8 image:
    (H, W) uint8 0/1."""
    w = img.shape[1]
    return unpack(dilate(erode(pack(img), radius_px, w), radius_px, w), w)
