"""The classes the segmenter predicts, as SemanticKITTI raw label ids, and how the ground truth's
ids fold into them.

The method needs road and building (and the other ground classes, to tell them from road); the
rest is what a street holds. Every raw id of SemanticKITTI's ``semantic-kitti.yaml`` that is
not one of these folds into the nearest (moving car -> car, lane marking -> road) or into
``other`` (99, other-object); unlabelled and outliers (0, 1) are not trained or scored.
"""

from __future__ import annotations

import numpy as np

CLASSES: tuple[tuple[str, int], ...] = (
    ("road", 40),
    ("parking", 44),
    ("sidewalk", 48),
    ("other-ground", 49),
    ("terrain", 72),
    ("building", 50),
    ("vegetation", 70),
    ("trunk", 71),
    ("pole", 80),
    ("fence", 51),
    ("car", 10),
    ("other", 99),
)
"""(name, SemanticKITTI raw id) of every class, in the model's class order."""

CLASS_NAMES: tuple[str, ...] = tuple(name for name, _ in CLASSES)
CLASS_IDS = np.array([raw for _, raw in CLASSES], dtype=np.uint32)
"""(C,) uint32 raw id of each class index."""

IGNORED = (0, 1)
"""Raw ids neither trained on nor scored: unlabelled, outlier."""

_FOLD = {60: 40, 252: 10, 256: 99, 257: 99, 258: 99, 259: 99}
"""Raw ids that fold into another class than ``other``: lane marking is road, a moving car a car."""


def class_index(raw: np.ndarray) -> np.ndarray:
    """(N,) int16 class index (:data:`CLASSES` order) of (N,) raw ids (the lower 16 bits of
    SemanticKITTI labels are taken); -1 for the ignored ids (:data:`IGNORED`)."""
    sem = (np.asarray(raw).astype(np.int64) & 0xFFFF).astype(np.int64)
    lut = np.full(65536, len(CLASSES) - 1, dtype=np.int16)  # anything else: other
    for k, (_, rid) in enumerate(CLASSES):
        lut[rid] = k
    for rid, target in _FOLD.items():
        lut[rid] = CLASS_NAMES.index(next(n for n, r in CLASSES if r == target))
    for rid in IGNORED:
        lut[rid] = -1
    return lut[sem]
