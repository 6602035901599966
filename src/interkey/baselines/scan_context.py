"""Binary Scan Context baseline (Sec. IV-B; Kim et al., binary cells after Cho et al.).

Input is the same as InterKey's: the refined intersection point and the refined combined imprint of
:func:`interkey.describe.mitigate_site`. The polar grid has ``scan_context_rings`` equally spaced
rings up to ``scan_context_radius_m`` and ``scan_context_sectors`` sectors (40 m, 8, 60 in the
paper). Sector 0 starts at the site frame's +x axis and sectors run counter-clockwise: there is no
orientation normalisation. A cell is 1 when the centre of any set pixel lies in it. Bits are
ring-major (ring 0 innermost, then its sectors), packed big-endian: 480 bits = 60 bytes.

The distance of two descriptors is the smallest Hamming distance over all column (sector) shifts:
``D(q, d) = min_s H(q, roll_s(d))`` with ``roll_s(d)[:, j] = d[:, (j + s) mod N_s]``. The best
shift ``s`` says that the query sees at sector j what the database keypoint has at sector j + s, so
the query's frame is the database keypoint's frame turned by ``s * 2 pi / N_s``: that is the
relative yaw.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numba
import numpy as np

from ..config import BaselinesConfig
from ..describe import shifted_building_offsets
from ..describe.hamming import HammingIndex
from ..describe.mitigate import NO_SHIFT, Mitigation, shift_buildings
from ..describe.pattern import n_bytes, polar_bits_turned, set_pixel_offsets
from ..geo import SE2
from ..types import Description, Keypoint


def cells_per_ring(cfg: BaselinesConfig) -> np.ndarray:
    """(rings,) int64: every ring has the same number of sectors."""
    return np.full(cfg.scan_context_rings, cfg.scan_context_sectors, dtype=np.int64)


def descriptor_bytes(cfg: BaselinesConfig) -> int:
    """Packed size: ceil(rings * sectors / 8) bytes (60 by default)."""
    return n_bytes(cells_per_ring(cfg))


def encode(offsets: np.ndarray, cfg: BaselinesConfig, yaw: float = 0.0) -> np.ndarray:
    """Packed Scan Context of set-pixel ``offsets`` (N, 2), metres from the pattern centre in
    frame S, sector 0 starting at ``yaw`` radians (0: the site frame's +x axis). Returns (60,)
    uint8 by default."""
    return encode_turned(offsets, cfg, (yaw,))[0]


def encode_turned(offsets: np.ndarray, cfg: BaselinesConfig, yaws: tuple[float, ...]) -> np.ndarray:
    """:func:`encode` at each of K ``yaws``: (K, 60) uint8 by default, the points' polar
    coordinates computed once."""
    bits = polar_bits_turned(offsets, cfg.scan_context_radius_m, cells_per_ring(cfg), yaws)
    return np.packbits(bits, axis=1, bitorder="big")


def describe_mitigated(
    mit: Mitigation,
    cfg: BaselinesConfig,
    *,
    turns: tuple[float, ...] = (0.0,),
    shifts: tuple[tuple[float, float], ...] = NO_SHIFT,
) -> Description:
    """One keypoint at the refined point with yaw 0 (the site frame's axes), or the mitigation's
    reason; with ``turns`` (radians) one keypoint per turn, its grid turned by it (the
    orientation refinement below one sector's width, :func:`interkey.matching.match.yaw_turns`);
    with ``shifts`` ((dx, dy) metres, frame S) all of them again with the building imprint
    shifted by each, shift-major, every keypoint at its unshifted pose (the offset search).

    Bit for bit :func:`interkey.methods.over_shifts` of the single-shift description, with the
    work that no shift changes done once, as InterKey's
    :func:`~interkey.describe.describe_shifted` does: a cell is set where any pixel of the
    combined imprint lies in it, so each shift's bits are the road's OR that shift's buildings'."""
    if not mit.ok or mit.refined is None:
        return Description((), reason=mit.reason, refined=None, branches=len(mit.branches))
    x, y = float(mit.refined[0]), float(mit.refined[1])
    radius = cfg.scan_context_radius_m
    if len(shifts) == 1:
        shifted = shift_buildings(mit, shifts[0])
        rows = encode_turned(
            set_pixel_offsets(shifted.combined, mit.refined, mit.resolution, radius), cfg, turns
        )
    else:
        assert mit.road is not None
        road = encode_turned(set_pixel_offsets(mit.road, mit.refined, mit.resolution, radius), cfg, turns)
        rows = np.concatenate(
            [road | encode_turned(off, cfg, turns) for off in shifted_building_offsets(mit, shifts, radius)]
        )
    kps = tuple(
        Keypoint(bits=bits, pose=SE2(x, y, t)) for bits, t in zip(rows, turns * len(shifts), strict=True)
    )
    return Description(kps, reason=None, refined=mit.refined.copy(), branches=len(mit.branches))


def shifted(query: np.ndarray, cfg: BaselinesConfig) -> np.ndarray:
    """(N_s, nbytes) uint8 for one (nbytes,) query, (K, N_s, nbytes) for (K, nbytes) queries:
    row s is ``np.roll(q, s, axis=sectors)``, so that H(row s, d) = H(q, roll_s(d)) (module
    docstring)."""
    rings, sectors = cfg.scan_context_rings, cfg.scan_context_sectors
    q = np.ascontiguousarray(np.asarray(query, dtype=np.uint8))
    many = q.reshape(-1, q.shape[-1])
    if sectors <= _WORD_SECTORS:
        out = np.zeros((len(many), sectors, many.shape[1]), dtype=np.uint8)
        _rotated_rings(many, rings, sectors, out)
    else:
        bits = np.unpackbits(many, axis=1, bitorder="big")[:, : rings * sectors]
        rolled = np.take(bits, _roll_index(rings, sectors), axis=1)  # (K, N_s, rings * sectors)
        out = np.packbits(rolled, axis=-1, bitorder="big")
    return out if q.ndim == 2 else out[0]


_WORD_SECTORS = 63
"""Up to this many sectors a ring is one 64-bit word, turned by a rotation
(:func:`_rotated_rings`); more sectors go through numpy's gather of the unpacked bits."""


@numba.njit(cache=True)
def _rotated_rings(q: np.ndarray, rings: int, sectors: int, out: np.ndarray) -> None:  # pragma: no cover
    """Fill ``out`` (K, sectors, nbytes) uint8, zeroed, with every sector shift of each row of
    ``q`` (K, nbytes): ring r's bits read as one integer (sector 0 its highest bit), rolled by s
    sectors as ``np.roll`` does (a right rotation of that integer), written back big-endian with
    the unused tail bits 0, as ``np.packbits`` leaves them."""
    n = np.uint64(sectors)
    full = (np.uint64(1) << n) - np.uint64(1)
    half = sectors // 2
    word = np.zeros(rings, dtype=np.uint64)
    for k in range(q.shape[0]):
        for r in range(rings):
            x = np.uint64(0)
            for j in range(sectors):
                p = r * sectors + j
                x = (x << np.uint64(1)) | np.uint64((q[k, p >> 3] >> (7 - (p & 7))) & 1)
            word[r] = x
        for s in range(sectors):
            acc = np.uint64(0)  # bits not yet written, at most 7 + 32 of them
            held = 0
            byte = 0
            for r in range(rings):
                x = word[r]
                if s:
                    x = ((x >> np.uint64(s)) | (x << (n - np.uint64(s)))) & full
                # Two pieces, so that the held bits never exceed the 64 of the word.
                for width, piece in (
                    (sectors - half, x >> np.uint64(half)),
                    (half, x & ((np.uint64(1) << np.uint64(half)) - np.uint64(1))),
                ):
                    acc = (acc << np.uint64(width)) | piece
                    held += width
                    while held >= 8:
                        held -= 8
                        out[k, s, byte] = np.uint8((acc >> np.uint64(held)) & np.uint64(0xFF))
                        byte += 1
            if held:
                out[k, s, byte] = np.uint8((acc << np.uint64(8 - held)) & np.uint64(0xFF))


@lru_cache(maxsize=8)
def _roll_index(rings: int, sectors: int) -> np.ndarray:
    """(sectors, rings * sectors) int: row s gathers the bits of ``np.roll(grid, s, axis=1)``
    from the flat (ring-major) grid, so that all shifts are one fancy index."""
    flat = np.arange(rings * sectors).reshape(rings, sectors)
    index = np.stack([np.roll(flat, s, axis=1).ravel() for s in range(sectors)])
    index.setflags(write=False)
    return index


def shift_to_yaw(shift: int, cfg: BaselinesConfig) -> float:
    """Relative yaw (radians, wrapped to [-pi, pi)) of a best column shift."""
    yaw = shift * 2.0 * math.pi / cfg.scan_context_sectors
    return (yaw + math.pi) % (2.0 * math.pi) - math.pi


class ShiftedHammingIndex:
    """Scan Context distances over ``db`` (N, nbytes) uint8: the minimum Hamming distance over
    all sector shifts (module docstring)."""

    def __init__(self, db: np.ndarray, cfg: BaselinesConfig) -> None:
        self._cfg = cfg
        self._plain = HammingIndex(db)

    def all_shifts(self, query: np.ndarray) -> np.ndarray:
        """(N_s, N) int64: distance at every shift s."""
        return np.stack([self._plain.distances(v) for v in shifted(query, self._cfg)])

    def distances(self, query: np.ndarray) -> np.ndarray:
        """(nbytes,) uint8 query -> (N,) int64 distances (the best shift's) to the database rows."""
        variants = shifted(query, self._cfg)
        best = self._plain.distances_u16(variants[0])
        for v in variants[1:]:
            np.minimum(best, self._plain.distances_u16(v), out=best)
        return best.astype(np.int64)
