"""The paper's published numbers, PUBLISHED ON REAL KITTI (Tables I, III and IV of
``paper/interkey.tex``), copied digit for digit from its LaTeX tables.

They are reference values to print beside our own results, never inputs to any computation:
our runs (simulated LiDAR on OSM, or other data) are not the paper's experiment. Percentages are
kept in PERCENT, exactly as printed; everything computed by :mod:`interkey.evaluation.metrics`
is a fraction.

Method keys are the ones the library uses for its own methods and baselines (``interkey``,
``scan-context``, ``brisk``) plus the two localization baselines the paper quotes from their
papers (``osm-context``, ``bdf``); :data:`DISPLAY_NAMES` spells them as the paper does.
"""

from __future__ import annotations

from dataclasses import dataclass
from types import MappingProxyType

PUBLISHED_LABEL = "published (real KITTI)"
"""How tables label every published row or column."""

DISPLAY_NAMES = MappingProxyType(
    {
        "interkey": "InterKey",
        "scan-context": "Scan Context",
        "brisk": "BRISK",
        "brisk-cv": "BRISK (OpenCV)",
        "osm-context": "OSM Context",
        "bdf": "BDF",
    }
)
"""Method key -> name as printed in the paper."""

SEQUENCES = ("00", "02", "05", "06", "07", "08", "09", "10")
"""The KITTI odometry sequences of the paper's experiments (Table I), in its column order."""


def display_name(method: str) -> str:
    """The paper's name of a method key; unknown keys are returned unchanged."""
    return DISPLAY_NAMES.get(method, method)


@dataclass(frozen=True)
class PublishedSequence:
    """One column of Table I: travelled distance (km), number of LiDAR point clouds (frames) and
    number of OSM intersection nodes of one KITTI sequence."""

    distance_km: float
    frames: int
    intersections: int


TABLE_I = MappingProxyType(
    {
        "00": PublishedSequence(3.72, 4541, 39),
        "02": PublishedSequence(5.06, 4661, 45),
        "05": PublishedSequence(2.21, 2761, 37),
        "06": PublishedSequence(1.24, 1101, 37),
        "07": PublishedSequence(0.69, 1101, 39),
        "08": PublishedSequence(3.22, 4071, 28),
        "09": PublishedSequence(1.70, 1591, 42),
        "10": PublishedSequence(0.92, 1201, 42),
    }
)
"""Table I, "Experimental dataset information", published on real KITTI."""


@dataclass(frozen=True)
class PublishedMatching:
    """One row of Table III: Recall@Top1/5/10 (PERCENT) of intersection matching averaged over the
    KITTI sequences, and the feature vector size (bytes)."""

    recall_top1: float
    recall_top5: float
    recall_top10: float
    descriptor_bytes: int


TABLE_III = MappingProxyType(
    {
        "brisk": PublishedMatching(16.73, 31.38, 42.00, 64),
        "scan-context": PublishedMatching(42.85, 69.16, 74.72, 60),
        "interkey": PublishedMatching(67.81, 86.09, 90.70, 36),
    }
)
"""Table III, "Recall@TopN (%) of intersection matching averaged over KITTI dataset and the
feature vector size (bytes) of methods", published on real KITTI, in the paper's row order."""


@dataclass(frozen=True)
class PublishedLocalization:
    """One row of Table IV: Recall@5 m (PERCENT) of global localization per KITTI sequence and the
    frame-weighted average, as printed."""

    recall_5m: MappingProxyType[str, float]
    average: float


def _row(values: tuple[float, ...], average: float) -> PublishedLocalization:
    return PublishedLocalization(MappingProxyType(dict(zip(SEQUENCES, values, strict=True))), average)


TABLE_IV = MappingProxyType(
    {
        "osm-context": _row((48.34, 1.85, 37.52, 62.13, 37.33, 29.89, 22.25, 11.66), 29.12),
        "bdf": _row((35.94, 1.16, 21.26, 48.95, 40.05, 16.68, 9.93, 9.08), 19.97),
        "interkey": _row((81.15, 25.83, 89.03, 65.03, 54.77, 45.69, 29.23, 30.39), 54.00),
    }
)
"""Table IV, "Recall@5m (%) of global localization on KITTI sequences and the weighted
average", published on real KITTI, in the paper's row order. The average is weighted by the
frames of Table I (it reproduces to 0.01)."""
