"""Evaluation the way the paper does it (Sec. IV-B, IV-C): metrics, tables, figures.

* :mod:`.metrics` -- pure functions over numpy arrays: true matches (eq. 9), Recall@TopN, the
  Top-1 precision-recall curve and its average precision, position errors (eq. 10) and
  Recall@K m, the averages over sequences of Tables III and IV. Shares are fractions in [0, 1].
* :mod:`.published` -- the paper's numbers on real KITTI (Tables I, III, IV), for comparison only.
* :mod:`.report` -- Markdown / plain-text tables in the shape of Tables I, III, IV (percent), and
  the results JSON.
* :mod:`.plots` -- Fig. 4 and Fig. 5 style PNGs (imported on demand: it loads matplotlib).

See ``docs/evaluation.md`` for the exact definitions.
"""

from __future__ import annotations

from .metrics import (
    LocalizationResult,
    MatchingResult,
    PRCurve,
    average_localization,
    average_matching,
    average_precision,
    localization_errors,
    localization_result,
    matching_result,
    mean_over,
    precision_recall,
    queries_near_map,
    query_truth,
    recall_at_k_m,
    recall_at_top_n,
    weighted_average,
)

__all__ = [
    "LocalizationResult",
    "MatchingResult",
    "PRCurve",
    "average_localization",
    "average_matching",
    "average_precision",
    "localization_errors",
    "localization_result",
    "matching_result",
    "mean_over",
    "precision_recall",
    "queries_near_map",
    "query_truth",
    "recall_at_k_m",
    "recall_at_top_n",
    "weighted_average",
]
