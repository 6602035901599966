"""BRISK as OpenCV computes it: the paper's protocol (Sec. IV-B: "We scaled the sampling pattern
of BRISK so that its radius reaches 40 m ... We kept the rotation estimation method as the
original").

:mod:`interkey.baselines.brisk` is our own BRISK, turned to InterKey's orientations by default
(the fair-additions row). This module is the published baseline: ``cv2.BRISK_create`` with its
own orientation, one keypoint per site at the refined point of the same refined combined imprint
the other methods see, the 64-byte descriptor, compared by Hamming distance.

**The pattern's scale.** OpenCV's pattern at ``patternScale`` s has its outer ring (20 points) at
``0.85 * 10.8 * s`` px times the scale factor of the keypoint's scale index,
``30 ** (i / 64)`` with ``i = round(64 / log2(30) * log2(size / 7.2))`` (``basicSize`` 12 times
0.6), clipped to 0..63. A keypoint of ``size`` 7.2 has index 0 and factor 1, so
``s = R / (0.85 * 10.8)`` with R the radius in pixels: 40 m at 0.16 m/px is 250 px, s = 27.23
(:func:`pattern_scale`). The outer ring's points are smoothed over boxes of half-width
``sigma = 1.3 * R * sin(pi / 20)`` (50.8 px), so the pattern reads pixels up to
``R + sqrt(2) * sigma`` from the keypoint (:func:`interkey.baselines.brisk.pattern_extent_m`,
the same pattern geometry).

**The border.** OpenCV drops a keypoint closer than ``ceil(R + sigma) + 1`` px (302 px) to the
image border instead of describing it (a 750 px imprint keeps only keypoints within 73 px of its
centre). OpenCV is therefore given a canvas of zeros centred on the keypoint, that border plus
one pixel on every side of it, holding whatever part of the imprint it covers: every keypoint is
kept, wherever it lies (a refined point may even lie outside the imprint), and the pattern reads
zeros beyond the imprint, as our BRISK and the other methods do. The pattern's boxes lie inside
the canvas, so their integral-image sums, and the descriptor, are those of the imprint padded
by any larger margin.

**Orientation and frames.** OpenCV always estimates the orientation itself (a keypoint's given
angle is overwritten): the mean gradient over the long pairs, pointing from the brighter to the
darker side, rounded to 1024 steps, in degrees clockwise on the image (x right, y down). The
keypoint's yaw in frame S (counter-clockwise, y up) is its negative. OpenCV's pixel (col, row)
centre is at integer coordinates, ``geo.metric_to_pixel``'s at +0.5.

**Intensities.** The imprint is 0/1; OpenCV rounds its smoothed box means to integers, so the
image is given as 0/255 to keep the grey levels of partly set boxes.
"""

from __future__ import annotations

import math
from functools import lru_cache

import cv2
import numpy as np

from ..config import BaselinesConfig
from ..describe.mitigate import Mitigation
from ..errors import InterkeyError
from ..geo import SE2, metric_to_pixel, wrap_angle
from ..types import Description, Keypoint

NBYTES = 64
UNIT_RADIUS_PX = 0.85 * 10.8
"""The outer ring's radius of OpenCV's BRISK pattern at ``patternScale`` 1 and scale factor 1, px."""
KEYPOINT_SIZE = 0.6 * 12.0
"""The keypoint ``size`` whose scale index is 0 (OpenCV's ``0.6 * basicSize``): scale factor 1."""
_OUTER_POINTS = 20


def pattern_scale(radius_m: float, resolution: float) -> float:
    """OpenCV's ``patternScale`` whose outer ring lies ``radius_m`` from a keypoint of size
    :data:`KEYPOINT_SIZE` on an image of ``resolution`` metres per pixel."""
    return radius_m / resolution / UNIT_RADIUS_PX


def border_px(radius_m: float, resolution: float) -> int:
    """The border (px) within which OpenCV drops a keypoint: ``ceil(R + sigma) + 1`` with R the
    outer ring's radius in pixels and sigma its smoothing half-width (OpenCV's ``sizeList``)."""
    r = radius_m / resolution
    sigma = 1.3 * r * math.sin(math.pi / _OUTER_POINTS)
    return math.ceil(r + sigma) + 1


@lru_cache(maxsize=4)
def extractor(scale: float) -> cv2.Feature2D:
    """``cv2.BRISK_create`` with ``patternScale`` ``scale`` (no octaves: nothing is detected,
    keypoints are given). Its look-up tables are built once per process."""
    if not hasattr(cv2, "BRISK_create"):
        raise InterkeyError(
            f"OpenCV {cv2.__version__} has no BRISK (OpenCV 5 moved it to the contrib modules); "
            "the brisk-cv method needs opencv-python-headless < 5 (pip install -e '.[test]')"
        )
    return cv2.BRISK_create(30, 0, float(scale))


def keypoint_canvas(image: np.ndarray, y: float, x: float, pad: int) -> tuple[np.ndarray, tuple[int, int]]:
    """A (W, W) uint8 canvas, W = 2 pad + 2, of ``image`` (M, N) bool as 0/255 around the point
    (``x``, ``y``) in OpenCV's pixel coordinates (column, row; centres at integers), zeros where it
    lies beyond the image, and the image's (row, column) at the canvas's (0, 0): the point lies in
    the canvas at (x - column, y - row), ``pad`` to ``pad + 1`` pixels from every side."""
    w = 2 * pad + 2
    r0, c0 = math.floor(y) - pad, math.floor(x) - pad
    canvas = np.zeros((w, w), dtype=np.uint8)
    rows = slice(max(r0, 0), min(r0 + w, image.shape[0]))
    cols = slice(max(c0, 0), min(c0 + w, image.shape[1]))
    if rows.start < rows.stop and cols.start < cols.stop:
        part = np.asarray(image[rows, cols], dtype=np.uint8) * np.uint8(255)
        canvas[rows.start - r0 : rows.stop - r0, cols.start - c0 : cols.stop - c0] = part
    return canvas, (r0, c0)


def encode(
    image: np.ndarray, centre: np.ndarray, resolution: float, radius_m: float
) -> tuple[np.ndarray, float]:
    """OpenCV's BRISK of ``image`` (M, M) bool at ``centre`` (2,) metres in frame S, the pattern's
    outer ring at ``radius_m``, its own orientation.

    Returns the (64,) uint8 descriptor and the orientation (radians, counter-clockwise in S)."""
    row, col = metric_to_pixel(centre, image.shape[0], resolution)[0]
    img, (r0, c0) = keypoint_canvas(
        image, float(row - 0.5), float(col - 0.5), border_px(radius_m, resolution) + 1
    )
    kp = cv2.KeyPoint(float(col - 0.5 - c0), float(row - 0.5 - r0), KEYPOINT_SIZE)
    kps, desc = extractor(pattern_scale(radius_m, resolution)).compute(img, [kp])
    if desc is None or len(kps) != 1:  # the canvas keeps every keypoint; never drop one silently
        raise InterkeyError(f"OpenCV's BRISK dropped the keypoint at {tuple(np.round(centre, 2))} m")
    yaw = float(wrap_angle(np.array([-math.radians(kps[0].angle)]))[0])
    return np.ascontiguousarray(desc[0], dtype=np.uint8), yaw


def describe_mitigated(mit: Mitigation, cfg: BaselinesConfig) -> Description:
    """One keypoint at the refined point with OpenCV's orientation, or the mitigation's reason."""
    if not mit.ok or mit.refined is None:
        return Description((), reason=mit.reason, refined=None, branches=len(mit.branches))
    bits, yaw = encode(mit.combined, mit.refined, mit.resolution, cfg.brisk_radius_m)
    kp = Keypoint(bits=bits, pose=SE2(float(mit.refined[0]), float(mit.refined[1]), yaw))
    return Description((kp,), reason=None, refined=mit.refined.copy(), branches=len(mit.branches))
