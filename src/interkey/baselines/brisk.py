"""BRISK descriptor baseline (Sec. IV-B; Leutenegger et al., ICCV 2011).

The OpenCV build this project depends on (``opencv-python-headless`` 5) no longer ships BRISK
(it moved to the contrib modules), so the descriptor is computed here, after the BRISK paper and
with the geometry of its reference pattern:

* 60 sampling points: the centre and rings of 10, 14, 15 and 20 points at radii
  0.85 * (2.9, 4.9, 7.4, 10.8) pattern units, each ring starting at angle 0;
* each point is smoothed over a box of half-width sigma (sigma = 1.3 r sin(pi / n) for a ring of n
  points at radius r, 0.65 for the centre), read from an integral image as OpenCV does;
* orientation: the mean local gradient over the 870 *long* pairs (distance > 8.2 units),
  g = mean (p_j - p_i) (I_j - I_i) / |p_j - p_i|^2, alpha = atan2(g) (``brisk_orientation:
  gradient``); by default (``branches``) the pattern is turned to InterKey's orientations instead,
  so that BRISK is queried in every branch orientation as InterKey is (:mod:`interkey.methods`);
* descriptor: the pattern turned by alpha, one bit per *short* pair (distance < 5.85 units, 512
  pairs, i < j): 1 when I(p_j) > I(p_i) -> 512 bits = 64 bytes.

The pattern is scaled so that its outer ring reaches ``brisk_radius_m`` (40 m = 250 px at
0.16 m/px; OpenCV would need keypoint size and patternScale chosen for the same radius). The
input is the same as InterKey's: the refined point and the refined combined imprint (0/1). The
image is read as zero beyond its border instead of dropping keypoints near it, as the other
methods also see nothing there. Rotation is continuous (OpenCV rounds it to 1024 steps). The
keypoint's yaw is alpha in frame S (counter-clockwise), so matches need no relative yaw.
"""

from __future__ import annotations

import math
from functools import lru_cache

import cv2
import numpy as np

from ..config import BaselinesConfig
from ..describe.mitigate import Mitigation
from ..geo import SE2, metric_to_pixel
from ..types import Description, Keypoint

NBYTES = 64
_RADII = 0.85 * np.array([0.0, 2.9, 4.9, 7.4, 10.8])
_COUNTS = (1, 10, 14, 15, 20)
_SHORT_MAX = 5.85
_LONG_MIN = 8.2


@lru_cache(maxsize=1)
def _pattern() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Unit-scale pattern: points (60, 2), sigmas (60,), short pairs (512, 2), long pairs (870, 2)."""
    pts, sig = [], []
    for r, n in zip(_RADII, _COUNTS, strict=True):
        for k in range(n):
            a = 2.0 * math.pi * k / n
            pts.append((r * math.cos(a), r * math.sin(a)))
            sig.append(0.65 if r == 0.0 else 1.3 * r * math.sin(math.pi / n))
    p = np.array(pts)
    i, j = np.triu_indices(len(p), 1)
    d = np.linalg.norm(p[j] - p[i], axis=1)
    short = np.column_stack((i, j))[d < _SHORT_MAX]
    long_ = np.column_stack((i, j))[d > _LONG_MIN]
    assert len(short) == 8 * NBYTES, len(short)
    return p, np.array(sig), short, long_


def pattern_extent_m(radius_m: float) -> float:
    """How far from the keypoint the smoothing boxes of a pattern of outer radius ``radius_m``
    reach (outer ring plus its sigma), metres: the ray-casting reach BRISK needs."""
    pts, sig, _, _ = _pattern()
    reach = np.linalg.norm(pts, axis=1) + sig * math.sqrt(2.0)
    return float(radius_m * reach.max() / _RADII[-1])


def _smoothed(integral: np.ndarray, rc: np.ndarray, sigma: np.ndarray, m: int) -> np.ndarray:
    """Box means over [row +- sigma] x [col +- sigma] (integer-rounded bounds, image zero outside).
    ``integral`` (m+1, m+1); ``rc`` (P, 2) continuous (row, col); ``sigma`` (P,) px."""
    lo = np.round(rc - sigma[:, None]).astype(np.int64)
    hi = np.round(rc + sigma[:, None]).astype(np.int64) + 1
    area = np.prod(hi - lo, axis=1).astype(float)
    lo = np.clip(lo, 0, m)
    hi = np.clip(hi, 0, m)
    s = integral[hi[:, 0], hi[:, 1]] - integral[lo[:, 0], hi[:, 1]] - integral[hi[:, 0], lo[:, 1]]
    s = s + integral[lo[:, 0], lo[:, 1]]
    return s / area


def _own_orientation(val: np.ndarray) -> float:
    """BRISK's orientation (radians, counter-clockwise in S) from the smoothed intensities
    ``val`` (60,) of the unturned pattern: the mean gradient over the long pairs."""
    pts, _, _, long_ = _pattern()
    dp = pts[long_[:, 1]] - pts[long_[:, 0]]
    w = (val[long_[:, 1]] - val[long_[:, 0]]) / np.einsum("ij,ij->i", dp, dp)
    g = (dp * w[:, None]).mean(axis=0)
    return math.atan2(g[1], g[0])


def turned_pixels(centre_rc: np.ndarray, scale: float, angles: tuple[float, ...]) -> np.ndarray:
    """The pattern's 60 points turned by each of ``angles`` (radians, counter-clockwise) about
    ``centre_rc`` (2,) continuous (row, col) pixels, ``scale`` pixels per pattern unit: (A, 60, 2)
    (row, col).

    One stacked product for all the angles: numpy's matmul runs the same BLAS product per
    (60, 2) x (2, 2) slice as ``pts @ R`` does alone, so the bits are those of one call per angle
    (an elementwise formula would not reproduce the product's fused multiply-adds)."""
    pts = _pattern()[0]
    cos_sin = np.array([(math.cos(a), math.sin(a)) for a in angles]).reshape(-1, 2)
    turns = np.empty((len(cos_sin), 2, 2))
    turns[:, 0, 0] = turns[:, 1, 1] = cos_sin[:, 0]
    turns[:, 0, 1] = cos_sin[:, 1]
    turns[:, 1, 0] = -cos_sin[:, 1]
    xy = np.matmul(pts, turns)  # (A, 60, 2): x right, y up
    return np.stack((centre_rc[0] - xy[..., 1] * scale, centre_rc[1] + xy[..., 0] * scale), axis=-1)


def encode_turned(
    image: np.ndarray,
    centre: np.ndarray,
    resolution: float,
    radius_m: float,
    alphas: tuple[float | None, ...],
) -> tuple[np.ndarray, tuple[float, ...]]:
    """BRISK of ``image`` (M, M) bool at ``centre`` (2,) metres in frame S, once per angle of
    ``alphas``: the pattern turned by it (radians, counter-clockwise in S) or, for ``None``, by
    BRISK's own mean-gradient orientation.

    Returns the (len(alphas), 64) uint8 descriptors and their orientations (radians). The image's
    integral and every turned pattern's box means are computed once for all angles: row k is
    bit for bit :func:`encode` with ``alpha=alphas[k]``."""
    m = image.shape[0]
    pts, sig, short, _ = _pattern()
    scale = radius_m / resolution / float(_RADII[-1])  # pattern unit -> px
    integral = cv2.integral(np.ascontiguousarray(image, dtype=np.uint8))
    c = metric_to_pixel(centre, m, resolution)[0]
    sigma = sig * scale

    def rows_cols(points: np.ndarray) -> np.ndarray:
        # (x right, y up) pattern offsets -> (row, col)
        return np.column_stack((c[0] - points[:, 1] * scale, c[1] + points[:, 0] * scale))

    if any(a is None for a in alphas):
        own = _own_orientation(_smoothed(integral, rows_cols(pts), sigma, m))
    angles = tuple(own if a is None else float(a) for a in alphas)
    if not angles:
        return np.zeros((0, NBYTES), np.uint8), ()
    rc = turned_pixels(c, scale, angles).reshape(-1, 2)
    n = len(pts)
    val = _smoothed(integral, rc, np.tile(sigma, len(angles)), m).reshape(-1, n)
    bits = val[:, short[:, 1]] > val[:, short[:, 0]]
    return np.packbits(bits, axis=1, bitorder="big"), angles


def encode(
    image: np.ndarray,
    centre: np.ndarray,
    resolution: float,
    radius_m: float,
    *,
    alpha: float | None = None,
) -> tuple[np.ndarray, float]:
    """BRISK of ``image`` (M, M) bool at ``centre`` (2,) metres in frame S, the pattern turned by
    ``alpha`` (radians, counter-clockwise in S) or, when it is ``None``, by BRISK's own
    mean-gradient orientation.

    Returns the (64,) uint8 descriptor and its orientation alpha (radians, counter-clockwise in S)."""
    bits, angles = encode_turned(image, centre, resolution, radius_m, (alpha,))
    return bits[0], angles[0]


def describe_mitigated(
    mit: Mitigation,
    cfg: BaselinesConfig,
    *,
    orientations: tuple[float, ...] | None = None,
    symmetric: bool = False,
) -> Description:
    """Keypoints at the refined point: one per angle of ``orientations`` (radians in S, e.g.
    InterKey's, :func:`interkey.describe.orient.determine_orientation`) or, when it is ``None``,
    one with BRISK's own orientation; or the mitigation's reason."""
    if not mit.ok or mit.refined is None:
        return Description((), reason=mit.reason, refined=None, branches=len(mit.branches))
    x, y = float(mit.refined[0]), float(mit.refined[1])
    wanted = tuple(orientations) if orientations is not None else (None,)
    rows, angles = encode_turned(mit.combined, mit.refined, mit.resolution, cfg.brisk_radius_m, wanted)
    keypoints = [
        Keypoint(bits=bits, pose=SE2(x, y, a), symmetric=symmetric)
        for bits, a in zip(rows, angles, strict=True)
    ]
    return Description(tuple(keypoints), reason=None, refined=mit.refined.copy(), branches=len(mit.branches))
