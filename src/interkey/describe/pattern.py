"""Shape encoding with the area-equalised circular pattern (Sec. III-C3, eq. 7 and the descriptor
string d = psi(I^c, rho_hat, nu_hat) that follows it).

The pattern of radius R^o has N^r equally spaced rings; ring i (i = 1..N^r from inside) is split
into N^b i cells of equal angular width. Ring i covers pi R_o^2 (2i - 1) / N_r^2, so each of its
cells covers

    a_i = pi R_o^2 (2i - 1) / (N^b N_r^2 i) = kappa (2 - 1/i),  kappa = pi R_o^2 / (N^b N_r^2)   (eq. 7)

which saturates at 2 kappa instead of growing with i as Scan Context's cells do. With N^r = N^b
= 8 there are Q = N^b N^r (N^r + 1) / 2 = 288 cells.

Bits are laid out ring-major from inside out; within a ring, cells run counter-clockwise from the
characteristic orientation. A cell is 1 when the centre of any set pixel of the combined imprint
lies in it: radius in [(i-1) R_o/N_r, i R_o/N_r) and, with w_i = 2 pi / (N^b i) and phi measured
counter-clockwise from the characteristic orientation, phi in [(k - 1/2) w_i, (k + 1/2) w_i) for
``cell_alignment: centred`` (the default) or phi in [k w_i, (k+1) w_i) for ``edge``. The paper does
not say which; with ``edge`` the characteristic branch -- and, at right-angled junctions, every
branch -- lies exactly on a cell boundary, so its 1-px imprint falls on either side at random and
a rotated copy of a + or T junction differs in 14-52 bits instead of 1-5 (see docs/descriptor.md).
The bit string is packed with ``numpy.packbits`` (big-endian bit order): 36 bytes.

:func:`polar_cells` is shared with the Scan Context baseline, whose layout is N rings of equal
sector count.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from ..config import DescribeConfig
from ..geo import metric_to_pixel, pixel_centres_to_metric, pixels


def interkey_cells_per_ring(rings: int, base_cells: int) -> np.ndarray:
    """(N^r,) int64 cells of each ring, inside out: N^b i for i = 1..N^r."""
    return base_cells * np.arange(1, rings + 1, dtype=np.int64)


def n_bits(cells_per_ring: np.ndarray) -> int:
    """Q, the number of cells of a layout."""
    return int(np.sum(cells_per_ring))


def n_bytes(cells_per_ring: np.ndarray) -> int:
    """Bytes of the packed descriptor, ceil(Q / 8) (36 for InterKey's defaults)."""
    return (n_bits(cells_per_ring) + 7) // 8


def cell_areas(radius_m: float, cells_per_ring: np.ndarray) -> np.ndarray:
    """(R,) float64 analytic area of one cell of each ring, m^2 (eq. 7 for InterKey's layout)."""
    rings = len(cells_per_ring)
    i = np.arange(1, rings + 1)
    ring_area = math.pi * radius_m**2 * (2 * i - 1) / rings**2
    return ring_area / np.asarray(cells_per_ring, dtype=float)


def ring_radii(radius_m: float, rings: int) -> np.ndarray:
    """(rings + 1,) float64 ring boundaries, metres: ``rings`` equally spaced rings from the
    centre to ``radius_m`` (ring i, counted from 0, covers [r_i, r_{i+1}))."""
    return np.arange(rings + 1) * (radius_m / rings)


def cell_start_angles(n: int, orientation_rad: float, *, centred: bool) -> np.ndarray:
    """(n,) float64 radians, counter-clockwise in frame S: where each of the ``n`` cells of a ring
    starts; cell k covers [start_k, start_k + 2 pi / n). With ``centred`` the first cell is
    centred on ``orientation_rad``, else it starts there (as :func:`polar_cells` counts them)."""
    return orientation_rad + (np.arange(n) - (0.5 if centred else 0.0)) * (2.0 * math.pi / n)


def polar_cells(
    offsets: np.ndarray,
    radius_m: float,
    cells_per_ring: np.ndarray,
    orientation_rad: float,
    *,
    centred: bool = False,
) -> np.ndarray:
    """Cell index of each point of a ring-major polar layout.

    ``offsets`` (N, 2) metres from the pattern centre (frame S); rings are equally spaced up to
    ``radius_m``; angles are measured counter-clockwise from ``orientation_rad``, where the first
    cell of each ring starts (``centred=False``) or has its middle (``centred=True``). Returns
    (N,) int64 cell indices in [0, Q), or -1 for points at or beyond the radius."""
    return polar_cells_turned(offsets, radius_m, cells_per_ring, (orientation_rad,), centred=centred)[0]


def polar_cells_turned(
    offsets: np.ndarray,
    radius_m: float,
    cells_per_ring: np.ndarray,
    orientations_rad: tuple[float, ...] | np.ndarray,
    *,
    centred: bool = False,
) -> np.ndarray:
    """:func:`polar_cells` at each of K orientations: (K, N) int64. Radii and angles of the
    points are computed once (a query described in many orientations and turns)."""
    inside, angle, n, first, orient, half = _polar_terms(
        offsets, radius_m, cells_per_ring, orientations_rad, centred
    )
    out = np.full((len(orient), len(inside)), -1, dtype=np.int64)
    cell = np.empty((len(orient), len(angle)), dtype=np.int64)
    _turned_cells(angle, n, first, orient, half, cell, np.zeros((0, 0), dtype=np.bool_))
    out[:, inside] = cell
    return out


def polar_bits_turned(
    offsets: np.ndarray,
    radius_m: float,
    cells_per_ring: np.ndarray,
    orientations_rad: tuple[float, ...] | np.ndarray,
    *,
    centred: bool = False,
) -> np.ndarray:
    """(K, Q) bool: row k has the cells of :func:`polar_cells_turned`'s row k set (the points
    beyond the radius dropped), Q = the layout's cells. The same cells, set in the compiled pass
    that finds them: no (K, N) array of cell indices is made and scattered."""
    _, angle, n, first, orient, half = _polar_terms(
        offsets, radius_m, cells_per_ring, orientations_rad, centred
    )
    bits = np.zeros((len(orient), n_bits(np.asarray(cells_per_ring))), dtype=np.bool_)
    _turned_cells(angle, n, first, orient, half, np.zeros((0, 0), dtype=np.int64), bits)
    return bits


def _polar_terms(
    offsets: np.ndarray,
    radius_m: float,
    cells_per_ring: np.ndarray,
    orientations_rad: tuple[float, ...] | np.ndarray,
    centred: bool,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, float]:
    """What the cell kernels read: (N,) bool the points inside the radius; for those, their
    angles (radians), their ring's cell count and first cell index; (K,) float64 orientations;
    the half-cell offset (0.5 centred, else 0)."""
    offsets = np.asarray(offsets, dtype=float).reshape(-1, 2)
    orient = np.asarray(orientations_rad, dtype=float).reshape(-1)
    cells = np.asarray(cells_per_ring, dtype=np.int64)
    rings = len(cells)
    first = np.concatenate(([0], np.cumsum(cells)[:-1]))
    rho = np.hypot(offsets[:, 0], offsets[:, 1])
    ring = np.floor(rho * (rings / radius_m)).astype(np.int64)
    inside = ring < rings
    ring_in = ring[inside]
    angle = np.arctan2(offsets[inside, 1], offsets[inside, 0])
    return inside, angle, cells[ring_in], first[ring_in], orient, 0.5 if centred else 0.0


@numba.njit(cache=True, inline="always")
def _cell_turns(d: float, scale: float, half: float) -> float:  # pragma: no cover - compiled
    """The turn count ``np.mod(d, 2 pi) * scale + half`` of an angle difference ``d``, each step
    the one numpy does on whole arrays, in the same order: ``np.mod`` of a float (fmod, then
    + 2 pi where the sign differs, +0 for 0), then the product and the sum."""
    two_pi = 2.0 * math.pi
    # fmod(d, 2 pi) without the library call where it is exact arithmetic: d itself below one
    # period, d -+ 2 pi below two (exact by Sterbenz's lemma).
    if -two_pi < d < two_pi:
        phi = d
    elif two_pi <= d < 2.0 * two_pi:
        phi = d - two_pi
    elif -2.0 * two_pi < d <= -two_pi:
        phi = d + two_pi
    else:
        phi = np.fmod(d, two_pi)
    if phi < 0.0:
        phi += two_pi
    elif phi == 0.0:
        phi = 0.0  # +0 (numpy's copysign(0, 2 pi))
    return phi * scale + half


@numba.njit(cache=True)
def _turned_cells(
    angle: np.ndarray,
    n: np.ndarray,
    first: np.ndarray,
    orient: np.ndarray,
    half: float,
    out: np.ndarray,
    bits: np.ndarray,
) -> None:  # pragma: no cover - compiled
    """The cell of point j (``angle`` radians, in a ring of ``n[j]`` cells that starts at index
    ``first[j]``) at orientation ``orient[k]``: the turn count of :func:`_cell_turns`, its floor
    modulo ``n``; one compiled pass instead of five (K, N) temporaries. Written as ``out[k, j]``
    (K, N) int64, or, where ``bits`` (K, Q) bool is not empty, set as ``bits[k, cell]``."""
    two_pi = 2.0 * math.pi
    scale = np.empty(angle.shape[0])
    for j in range(angle.shape[0]):
        scale[j] = n[j] / two_pi
    to_bits = bits.shape[0] > 0
    for k in range(orient.shape[0]):
        for j in range(angle.shape[0]):
            turns = _cell_turns(angle[j] - orient[k], scale[j], half)
            cell = first[j] + int(np.floor(turns)) % n[j]
            if to_bits:
                bits[k, cell] = True
            else:
                out[k, j] = cell


def pack_cells(cells: np.ndarray, q: int) -> np.ndarray:
    """(ceil(q/8),) uint8: bit c set for every cell index c >= 0 in ``cells``, packed big-endian."""
    bits = np.zeros(q, dtype=bool)
    cells = np.asarray(cells)
    bits[cells[cells >= 0]] = True
    return np.packbits(bits, bitorder="big")


def _set_pixels(image: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``np.nonzero`` of a 2-D image: (rows, cols) int64 in raster order (for the bool and uint8
    imprints :func:`~interkey.geo.pixels`, much faster)."""
    if image.dtype in (np.bool_, np.uint8):
        return pixels(image)
    rows, cols = np.nonzero(image)
    return rows.astype(np.int64), cols.astype(np.int64)


def set_pixels_near(
    image: np.ndarray, centre: np.ndarray, resolution: float, radius_m: float
) -> tuple[np.ndarray, np.ndarray]:
    """(rows, cols) int64 of the set pixels of ``image`` (M, M) bool in the bounding square of
    the circle of ``radius_m`` around ``centre`` (2,) metres, frame S, in raster order: a
    superset of the pixels whose centres lie within the circle. Only that square is scanned."""
    m = image.shape[0]
    cx, cy = float(centre[0]), float(centre[1])
    # The circle's bounding square: its top-left and bottom-right corners in (row, col).
    (top, left), (bottom, right) = metric_to_pixel(
        np.array([[cx - radius_m, cy + radius_m], [cx + radius_m, cy - radius_m]]), m, resolution
    )
    c0 = max(math.floor(left), 0)
    c1 = min(math.ceil(right) + 1, m)
    r0 = max(math.floor(top), 0)
    r1 = min(math.ceil(bottom) + 1, m)
    if r0 >= r1 or c0 >= c1:
        empty = np.zeros(0, dtype=np.int64)
        return empty, empty
    rows, cols = _set_pixels(image[r0:r1, c0:c1])
    return rows + r0, cols + c0


def pixel_offsets(
    rows: np.ndarray, cols: np.ndarray, m: int, centre: np.ndarray, resolution: float, radius_m: float
) -> np.ndarray:
    """(N, 2) float64 metric offsets (frame S) from ``centre`` (2,) of the centres of the pixels
    (rows, cols) of an (M, M) image, those within ``radius_m`` only, in the given order."""
    xy = pixel_centres_to_metric(rows, cols, m, resolution) - np.array([float(centre[0]), float(centre[1])])
    return xy[np.einsum("ij,ij->i", xy, xy) < radius_m * radius_m]


def set_pixel_offsets(
    image: np.ndarray, centre: np.ndarray, resolution: float, radius_m: float
) -> np.ndarray:
    """(N, 2) float64 metric offsets (frame S) from ``centre`` (2,) of the centres of the set
    pixels of ``image`` (M, M) bool that lie within ``radius_m`` (the only ones a pattern of that
    radius samples). Only the bounding square of the circle is scanned."""
    rows, cols = set_pixels_near(image, centre, resolution, radius_m)
    if len(rows) == 0:
        return np.zeros((0, 2))
    return pixel_offsets(rows, cols, image.shape[0], centre, resolution, radius_m)


def encode(offsets: np.ndarray, orientation_rad: float, cfg: DescribeConfig) -> np.ndarray:
    """The descriptor string d = psi(I^c, rho_hat, nu_hat) of Sec. III-C3: the packed InterKey
    descriptor, (36,) uint8 by default.

    ``offsets`` (N, 2) metres, frame S: the set pixels of the combined imprint relative to the
    refined point (:func:`set_pixel_offsets`); ``orientation_rad`` is the characteristic orientation."""
    return encode_turned(offsets, (orientation_rad,), cfg)[0]


def encode_turned(
    offsets: np.ndarray, orientations_rad: tuple[float, ...], cfg: DescribeConfig
) -> np.ndarray:
    """:func:`encode` at each of K orientations (e.g. every branch's, each turned by the
    orientation refinement): (K, 36) uint8, the points' polar coordinates computed once."""
    cells = interkey_cells_per_ring(cfg.rings, cfg.base_cells)
    bits = polar_bits_turned(
        offsets, cfg.outer_radius_m, cells, orientations_rad, centred=cfg.cell_alignment == "centred"
    )
    return np.packbits(bits, axis=1, bitorder="big")
