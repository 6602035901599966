"""Evaluation metrics of Sec. IV-B (intersection matching) and Sec. IV-C (global localization).

Every function is pure and works on plain numpy arrays; positions are in metres in the map frame
G (x east, y north). Shares are returned as FRACTIONS in [0, 1]; only the report tables print
percent. "No data" (no queries, no frames) gives NaN, never an exception, so that one empty
sequence does not break a whole benchmark; the averaging helpers skip NaN values.

Definitions (see also ``docs/evaluation.md``):

* A retrieved candidate is *true* when the query's refined intersection position, moved to G with
  the ground-truth pose, lies strictly less than ``radius_m`` (5 m) from the candidate's map
  intersection (eq. 9: the paper's "smaller than 5 m").
* Recall@TopN = (queries with at least one true candidate among their first N) / (all queries).
* The precision-recall curve is that of the Top-1 candidate as a binary decision: a query is
  *accepted* when its Top-1 descriptor distance is <= the threshold (the localizer's rule with
  tau^h, Sec. III-D2). precision = true accepted / accepted; recall = true accepted / positives,
  where positives defaults to the number of queries whose Top-1 candidate is true (the queries
  that could be accepted correctly at all), so recall reaches 1 at the largest threshold.
* Recall@K m = (frames whose position error is strictly less than K metres) / (ALL frames);
  frames without an estimate count as failures.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..config import RECALL_RADII_M

TOPN_REPORTED = (1, 5, 10)
"""The N of Recall@TopN that the paper's Table III reports and ``to_dict`` names."""


# ---------------------------------------------------------------------------------------------
# Intersection matching (Sec. IV-B)
# ---------------------------------------------------------------------------------------------


def query_truth(query_xy_G: np.ndarray, candidate_xy_G: np.ndarray, radius_m: float = 5.0) -> np.ndarray:
    """Which retrieved candidates are true matches (eq. 9).

    Parameters
    ----------
    query_xy_G
        (Q, 2) float, metres, frame G: the refined query intersection of every query, moved to G
        with the GROUND-TRUTH pose of its middle keyframe (``T̄_G_Lc · p_Lc_Î``). A NaN row (a
        query without a refined position) has no true candidate.
    candidate_xy_G
        (Q, N, 2) float, metres, frame G: position of the map intersection of each query's
        candidates in rank order (rank 1 first). NaN rows mark missing candidates (a database
        with fewer than N keypoints, or a prior radius that left fewer).
    radius_m
        A candidate is true when its distance is strictly less than this (metres).

    Returns
    -------
    (Q, N) bool -- ``truth[q, n]`` is True when candidate n of query q is a true match. NaN
    positions compare False.
    """
    q = np.asarray(query_xy_G, dtype=float)
    c = np.asarray(candidate_xy_G, dtype=float)
    if q.ndim != 2 or q.shape[1] != 2:
        raise ValueError(f"query_xy_G must be (Q, 2), got {q.shape}")
    if c.ndim != 3 or c.shape[2] != 2 or c.shape[0] != q.shape[0]:
        raise ValueError(f"candidate_xy_G must be (Q, N, 2) with Q = {q.shape[0]}, got {c.shape}")
    if not radius_m >= 0:
        raise ValueError(f"radius_m must be >= 0, got {radius_m}")
    d = np.linalg.norm(c - q[:, None, :], axis=2)
    with np.errstate(invalid="ignore"):
        return d < radius_m  # NaN < r is False: missing candidates are never true


def queries_near_map(query_xy_G: np.ndarray, map_xy_G: np.ndarray, radius_m: float = 5.0) -> np.ndarray:
    """Which queries could be matched at all ("near" queries): those strictly within
    ``radius_m`` of SOME map intersection -- the same strict bound as :func:`query_truth`, so a
    query is near exactly when some database entry could be its true match. A detection far from
    every mapped intersection (a junction OSM lacks, a false corner) can never be a true match;
    Recall@TopN over the near queries separates descriptor quality from detection quality
    (DESIGN.md, "Queries").

    Parameters
    ----------
    query_xy_G
        (Q, 2) float, metres, frame G, as for :func:`query_truth`.
    map_xy_G
        (L, 2) float, metres, frame G: every map intersection of the database (one row per
        intersection, not per descriptor).

    Returns
    -------
    (Q,) bool.
    """
    q = np.asarray(query_xy_G, dtype=float)
    m = np.asarray(map_xy_G, dtype=float).reshape(-1, 2)
    if q.ndim != 2 or q.shape[1] != 2:
        raise ValueError(f"query_xy_G must be (Q, 2), got {q.shape}")
    if len(m) == 0 or len(q) == 0:
        return np.zeros(len(q), dtype=bool)
    d2 = ((q[:, None, :] - m[None, :, :]) ** 2).sum(axis=2)
    with np.errstate(invalid="ignore"):
        return (d2 < radius_m**2).any(axis=1)


def recall_at_top_n(truth: np.ndarray, n_max: int = 10) -> np.ndarray:
    """Recall@TopN for N = 1..n_max (Sec. IV-B1).

    Parameters
    ----------
    truth
        (Q, N) bool, from :func:`query_truth`; columns in rank order. When N < n_max the missing
        ranks hold no true candidate, so the curve stays flat beyond N.
    n_max
        Largest N reported.

    Returns
    -------
    (n_max,) float64 fractions in [0, 1]; element ``i`` is Recall@Top(i + 1) = share of the Q
    queries with at least one true candidate among their first i + 1. All NaN when Q = 0.
    """
    t = np.asarray(truth, dtype=bool)
    if t.ndim != 2:
        raise ValueError(f"truth must be (Q, N), got {t.shape}")
    if n_max < 1:
        raise ValueError(f"n_max must be >= 1, got {n_max}")
    if t.shape[0] == 0:
        return np.full(n_max, np.nan)
    hit = np.zeros((t.shape[0], n_max), dtype=bool)
    k = min(n_max, t.shape[1])
    if k:
        hit[:, :k] = np.logical_or.accumulate(t[:, :k], axis=1)
        hit[:, k:] = hit[:, k - 1 : k]
    return hit.mean(axis=0)


@dataclass(frozen=True)
class PRCurve:
    """Precision-recall curve of the Top-1 candidate over the decision threshold.

    * ``thresholds`` (P,) float64 -- the distinct finite Top-1 descriptor distances, ascending
      (same unit as the descriptor distance: Hamming bits for InterKey).
    * ``precision`` (P,) float64 -- true accepted / accepted at each threshold, in [0, 1].
    * ``recall`` (P,) float64 -- true accepted / positives at each threshold, in [0, 1],
      non-decreasing; NaN when there are no positives.
    * ``positives`` -- the recall denominator used.
    """

    thresholds: np.ndarray
    precision: np.ndarray
    recall: np.ndarray
    positives: int

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly lists (NaN as ``None``)."""
        return {
            "thresholds": _list(self.thresholds),
            "precision": _list(self.precision),
            "recall": _list(self.recall),
            "positives": int(self.positives),
        }

    @staticmethod
    def from_dict(d: Mapping[str, Any]) -> PRCurve:
        """Inverse of :meth:`to_dict`."""
        return PRCurve(
            thresholds=_array(d["thresholds"]),
            precision=_array(d["precision"]),
            recall=_array(d["recall"]),
            positives=int(d["positives"]),
        )


def precision_recall(
    top1_distance: np.ndarray, top1_true: np.ndarray, *, positives: int | None = None
) -> PRCurve:
    """The precision-recall curve of the Top-1 candidate (Sec. IV-B1, Fig. 5d).

    A query is accepted at threshold t when its Top-1 distance d <= t (the same "at or below"
    rule as the localizer's tau^h). One curve point per distinct finite distance t, ascending:

    * precision(t) = #(accepted and true) / #accepted
    * recall(t)    = #(accepted and true) / positives

    Parameters
    ----------
    top1_distance
        (Q,) float, the descriptor distance of every query's Top-1 candidate; NaN or inf for a
        query without a candidate (never accepted).
    top1_true
        (Q,) bool, whether that candidate is a true match (``truth[:, 0]``).
    positives
        Recall denominator. Default: ``top1_true.sum()``, the queries whose Top-1 candidate is
        true -- the classic binary PR curve of the accept decision, reaching recall 1 at the
        largest threshold (as in Scan Context-style place-recognition evaluation, where the
        precision-recall trade-off is that of accepting the best match). Pass ``Q`` to measure
        recall over all queries instead (its maximum is then Recall@Top1). Must be at least
        ``top1_true.sum()``.

    Returns
    -------
    :class:`PRCurve`; empty arrays when no query has a finite distance.
    """
    d = np.asarray(top1_distance, dtype=float).ravel()
    y = np.asarray(top1_true, dtype=bool).ravel()
    if d.shape != y.shape:
        raise ValueError(f"top1_distance {d.shape} and top1_true {y.shape} differ in length")
    finite = np.isfinite(d)
    if np.any(y & ~finite):
        raise ValueError("a query without a Top-1 distance cannot have a true Top-1 candidate")
    n_true = int(y.sum())
    pos = n_true if positives is None else int(positives)
    if pos < n_true:
        raise ValueError(f"positives = {pos} is below the number of true Top-1 candidates ({n_true})")
    d, y = d[finite], y[finite]
    order = np.argsort(d, kind="stable")
    d, y = d[order], y[order]
    tp = np.cumsum(y)
    accepted = np.arange(1, len(d) + 1)
    # The last index of each run of equal distances: all of the run is accepted at once.
    last = np.flatnonzero(np.r_[d[1:] != d[:-1], True]) if len(d) else np.zeros(0, dtype=int)
    precision = tp[last] / accepted[last]
    recall = tp[last] / pos if pos > 0 else np.full(len(last), np.nan)
    return PRCurve(thresholds=d[last], precision=precision.astype(float), recall=recall, positives=pos)


def average_precision(curve: PRCurve) -> float:
    """Area under the PR curve, step-wise without interpolation:
    ``AP = sum_k (R_k - R_{k-1}) * P_k`` over the curve points in threshold order, R_0 = 0
    (each recall increment is weighted by the precision at which it was reached; the same
    definition as scikit-learn's ``average_precision_score``).

    Returns a fraction in [0, 1]; NaN for an empty curve or one without positives.
    """
    r = np.asarray(curve.recall, dtype=float)
    p = np.asarray(curve.precision, dtype=float)
    if len(r) == 0 or not np.all(np.isfinite(r)):
        return math.nan
    return float(np.sum(np.diff(np.r_[0.0, r]) * p))


@dataclass(frozen=True)
class MatchingResult:
    """Intersection-matching result of one method on one sequence (Table III, Fig. 5).

    * ``recall_topn`` (n_max,) float64 -- Recall@Top1..n_max over ALL queries, fractions.
    * ``recall_topn_near`` (n_max,) float64 -- the same over the near queries only (within the
      true-match radius of some map intersection, :func:`queries_near_map`); NaN when unknown
      or when there is none.
    * ``pr`` -- Top-1 precision-recall curve; ``average_precision`` its
      :func:`average_precision`.
    * ``queries`` -- number of queries Q; ``queries_near`` -- how many of them are near (-1 when
      the map intersections were not given).
    * ``descriptor_bytes`` -- size of one descriptor (feature size of Table III), bytes.
    """

    recall_topn: np.ndarray
    pr: PRCurve
    average_precision: float
    queries: int
    descriptor_bytes: int
    recall_topn_near: np.ndarray = field(default_factory=lambda: np.full(10, np.nan))
    queries_near: int = -1

    def recall_top(self, n: int) -> float:
        """Recall@TopN over all queries (NaN when N exceeds the computed range)."""
        return float(self.recall_topn[n - 1]) if 1 <= n <= len(self.recall_topn) else math.nan

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly dict; shares are fractions in [0, 1], NaN written as ``None``.

        Keys: ``recall_top1``, ``recall_top5``, ``recall_top10``, ``recall_topn`` (list),
        ``recall_near_top1/5/10``, ``recall_topn_near`` (list), ``average_precision``,
        ``queries``, ``queries_near``, ``near_share`` (:func:`near_share`), ``descriptor_bytes``,
        ``pr`` (see :meth:`PRCurve.to_dict`)."""
        out: dict[str, Any] = {}
        for n in TOPN_REPORTED:
            out[f"recall_top{n}"] = _num(self.recall_top(n))
        for n in TOPN_REPORTED:
            v = self.recall_topn_near[n - 1] if n <= len(self.recall_topn_near) else math.nan
            out[f"recall_near_top{n}"] = _num(v)
        out["recall_topn"] = _list(self.recall_topn)
        out["recall_topn_near"] = _list(self.recall_topn_near)
        out["average_precision"] = _num(self.average_precision)
        out["queries"] = int(self.queries)
        out["queries_near"] = int(self.queries_near)
        out["near_share"] = _num(near_share(self.queries_near, self.queries))
        out["descriptor_bytes"] = int(self.descriptor_bytes)
        out["pr"] = self.pr.to_dict()
        return out

    @staticmethod
    def from_dict(d: Mapping[str, Any]) -> MatchingResult:
        """Inverse of :meth:`to_dict`."""
        return MatchingResult(
            recall_topn=_array(d["recall_topn"]),
            pr=PRCurve.from_dict(d["pr"]),
            average_precision=_float(d["average_precision"]),
            queries=int(d["queries"]),
            descriptor_bytes=int(d["descriptor_bytes"]),
            recall_topn_near=_array(d.get("recall_topn_near", [None] * len(d["recall_topn"]))),
            queries_near=int(d.get("queries_near", -1)),
        )


def matching_result(
    query_xy_G: np.ndarray,
    candidate_xy_G: np.ndarray,
    candidate_distance: np.ndarray,
    *,
    descriptor_bytes: int,
    map_xy_G: np.ndarray | None = None,
    radius_m: float = 5.0,
    n_max: int = 10,
) -> MatchingResult:
    """All matching metrics of one method on one sequence, from the raw retrieval output.

    Parameters
    ----------
    query_xy_G
        (Q, 2) float, metres, frame G: refined query positions moved to G with the ground truth.
    candidate_xy_G
        (Q, N, 2) float, metres, frame G: map intersection of each ranked candidate (NaN: none).
    candidate_distance
        (Q, N) float: descriptor distance of each candidate (NaN: none); only column 0 is used,
        for the PR curve.
    descriptor_bytes
        Size of one descriptor in bytes (36 for InterKey).
    map_xy_G
        (L, 2) float, metres, frame G: all map intersections, for the near-query recall;
        ``None`` leaves those fields NaN / -1.
    radius_m
        True-match radius (strict), metres.
    n_max
        Largest N of Recall@TopN.
    """
    truth = query_truth(query_xy_G, candidate_xy_G, radius_m)
    dist = np.asarray(candidate_distance, dtype=float)
    if dist.shape != truth.shape:
        raise ValueError(f"candidate_distance must be {truth.shape}, got {dist.shape}")
    q = truth.shape[0]
    if truth.shape[1] == 0:
        top1_d, top1_t = np.full(q, np.nan), np.zeros(q, dtype=bool)
    else:
        top1_d, top1_t = dist[:, 0], truth[:, 0]
    curve = precision_recall(top1_d, top1_t)
    if map_xy_G is None:
        near_recall, n_near = np.full(n_max, np.nan), -1
    else:
        near = queries_near_map(query_xy_G, map_xy_G, radius_m)
        near_recall, n_near = recall_at_top_n(truth[near], n_max), int(near.sum())
    return MatchingResult(
        recall_topn=recall_at_top_n(truth, n_max),
        pr=curve,
        average_precision=average_precision(curve),
        queries=q,
        descriptor_bytes=int(descriptor_bytes),
        recall_topn_near=near_recall,
        queries_near=n_near,
    )


# ---------------------------------------------------------------------------------------------
# Global localization (Sec. IV-C)
# ---------------------------------------------------------------------------------------------


def localization_errors(est_xy: np.ndarray, gt_xy: np.ndarray) -> np.ndarray:
    """Position error of every frame (eq. 10): ``||p_G_Lk - p̄_G_Lk||``.

    Parameters
    ----------
    est_xy
        (F, 2) float, metres, frame G: estimated vehicle positions; a NaN row marks a frame
        without an estimate (before the first accepted match).
    gt_xy
        (F, 2) float, metres, frame G: ground-truth vehicle positions.

    Returns
    -------
    (F,) float64 metres; NaN where there is no estimate.
    """
    e = np.asarray(est_xy, dtype=float)
    g = np.asarray(gt_xy, dtype=float)
    if e.ndim != 2 or e.shape[1] != 2 or e.shape != g.shape:
        raise ValueError(f"est_xy and gt_xy must both be (F, 2), got {e.shape} and {g.shape}")
    return np.linalg.norm(e - g, axis=1)


def position_rmse(errors: np.ndarray) -> float:
    """Root mean square of the position errors (F,) metres over the frames with an estimate (NaN
    errors skipped): what ``evo_ape`` reports as ``rmse`` for the translation part of the same
    poses in one frame. NaN when no frame has an estimate."""
    e = np.asarray(errors, dtype=float).ravel()
    e = e[np.isfinite(e)]
    return float(np.sqrt(np.mean(e * e))) if e.size else float("nan")


def recall_at_k_m(errors: np.ndarray, radii: Sequence[float] = RECALL_RADII_M) -> dict[float, float]:
    """Recall@K m (Sec. IV-C1): share of ALL frames whose error is strictly less than K metres.

    Parameters
    ----------
    errors
        (F,) float metres from :func:`localization_errors`; NaN (no estimate) counts as a
        failure at every K.
    radii
        The K values, metres.

    Returns
    -------
    ``{K: fraction in [0, 1]}`` for every K (as float keys); NaN values when F = 0.
    """
    e = np.asarray(errors, dtype=float).ravel()
    out: dict[float, float] = {}
    for k in radii:
        if len(e) == 0:
            out[float(k)] = math.nan
        else:
            with np.errstate(invalid="ignore"):
                out[float(k)] = float(np.count_nonzero(e < k) / len(e))
    return out


def recall_key(k: float) -> str:
    """JSON / table key of Recall@K m: 5.0 -> ``"recall_5m"``, 2.5 -> ``"recall_2.5m"``."""
    return f"recall_{float(k):g}m"


def floor_key(k: float) -> str:
    """JSON / table key of the map-error floor at K m: 2.0 -> ``"map_floor_2m"``."""
    return f"map_floor_{float(k):g}m"


def map_error_floor(
    map_xy: np.ndarray, gt_xy: np.ndarray, radii: Sequence[float] = RECALL_RADII_M
) -> dict[float, float]:
    """The map-error floor of Recall@K m: the share of ALL frames whose true position lies
    strictly within K m of where the map puts it.

    ``map_xy`` (F, 2) metres, frame G: where a localizer that knew every true correspondence
    between the world and the map would place each frame (in the simulator,
    :meth:`interkey.sim.world.discrepancy.RoadCorrespondence.map_position` of the true
    positions); ``gt_xy`` (F, 2): the true positions. No localizer on this map can do better,
    because it can only be as right as the map. Returns ``{K: fraction}``."""
    return recall_at_k_m(localization_errors(map_xy, gt_xy), radii)


@dataclass(frozen=True)
class LocalizationResult:
    """Global-localization result of one method on one sequence (Table IV, Fig. 4).

    * ``recall`` -- ``{K metres: fraction of all frames with error < K}``.
    * ``frames`` -- F, all frames of the sequence (the weight of Table IV's average).
    * ``estimated`` -- frames that have an estimate.
    * ``median_error_m`` -- median error over the frames with an estimate (NaN if none).
    """

    recall: dict[float, float]
    frames: int
    estimated: int
    median_error_m: float

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly dict: ``recall_2m``, ``recall_5m``, ``recall_10m`` (fractions; one key per
        K, see :func:`recall_key`), ``frames``, ``estimated``, ``median_error_m``."""
        out: dict[str, Any] = {recall_key(k): _num(v) for k, v in sorted(self.recall.items())}
        out["frames"] = int(self.frames)
        out["estimated"] = int(self.estimated)
        out["median_error_m"] = _num(self.median_error_m)
        return out

    @staticmethod
    def from_dict(d: Mapping[str, Any]) -> LocalizationResult:
        """Inverse of :meth:`to_dict`."""
        recall = {float(k[7:-1]): _float(v) for k, v in d.items() if _is_recall_km(k)}
        return LocalizationResult(
            recall=recall,
            frames=int(d["frames"]),
            estimated=int(d.get("estimated", -1)),
            median_error_m=_float(d.get("median_error_m")),
        )


def localization_result(
    est_xy: np.ndarray, gt_xy: np.ndarray, radii: Sequence[float] = RECALL_RADII_M
) -> LocalizationResult:
    """All localization metrics of one sequence from (F, 2) estimated (NaN rows: none) and
    ground-truth positions in metres, frame G."""
    err = localization_errors(est_xy, gt_xy)
    ok = np.isfinite(err)
    return LocalizationResult(
        recall=recall_at_k_m(err, radii),
        frames=len(err),
        estimated=int(ok.sum()),
        median_error_m=float(np.median(err[ok])) if ok.any() else math.nan,
    )


def path_length_m(xy: np.ndarray) -> float:
    """Travelled distance of a trajectory (Table I): sum of the steps between consecutive (F, 2)
    positions, metres. NaN rows are skipped (the steps around them are bridged)."""
    p = np.asarray(xy, dtype=float).reshape(-1, 2)
    p = p[np.all(np.isfinite(p), axis=1)]
    return float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum()) if len(p) > 1 else 0.0


# ---------------------------------------------------------------------------------------------
# Averages over sequences
# ---------------------------------------------------------------------------------------------


def weighted_average(values_by_seq: Mapping[str, float], weights_by_seq: Mapping[str, int]) -> float:
    """Weighted average over sequences, as Table IV's "Average" column (weights: frames).

    ``sum_s w_s v_s / sum_s w_s`` over the sequences of ``values_by_seq`` whose value is not
    NaN (a sequence with no frames has no value; skipping it equals giving it weight 0). Every
    such sequence must have a weight >= 0 in ``weights_by_seq``. NaN when no weight remains.
    """
    num = 0.0
    den = 0.0
    for seq, v in values_by_seq.items():
        if v is None or not math.isfinite(v):
            continue
        if seq not in weights_by_seq:
            raise ValueError(f"no weight given for sequence {seq!r}")
        w = float(weights_by_seq[seq])
        if not w >= 0:
            raise ValueError(f"weight of sequence {seq!r} must be >= 0, got {w}")
        num += w * float(v)
        den += w
    return num / den if den > 0 else math.nan


def mean_over(values: Iterable[float | None] | Mapping[str, float | None]) -> float:
    """Plain mean over sequences, as Table III's average: NaN / ``None`` values (sequences without
    queries) are skipped; NaN when none remains. A mapping's values are averaged."""
    vals = values.values() if isinstance(values, Mapping) else values
    finite = [float(v) for v in vals if v is not None and math.isfinite(v)]
    return sum(finite) / len(finite) if finite else math.nan


def near_share(queries_near: int | None, queries: int | None) -> float:
    """The share (fraction) of the queries that are near a map intersection
    (:func:`queries_near_map`): the ceiling of Recall@TopN over all queries, since a query with no
    map intersection within the true-match radius has no true candidate at any N. NaN when there
    is no query or the near count is unknown (negative or ``None``)."""
    if queries is None or queries_near is None or queries <= 0 or queries_near < 0:
        return math.nan
    return float(queries_near) / float(queries)


def result_dict(result: Any) -> dict[str, Any]:
    """The JSON-friendly dict of a result: its ``to_dict()`` when it has one (every result class
    of the library does), else the mapping itself as a plain dict."""
    to_dict = getattr(result, "to_dict", None)
    return dict(to_dict()) if callable(to_dict) else dict(result)


def average_matching(results_by_seq: Mapping[str, Any]) -> dict[str, Any]:
    """Table III's row of one method: the plain mean over sequences (:func:`mean_over`, skipping
    sequences without queries) of ``recall_top1/5/10``, ``recall_near_top1/5/10`` and
    ``average_precision``, and of each sequence's ``near_share`` (:func:`near_share` of its
    counts: the ceiling of the averaged Recall@TopN over all queries); ``queries`` and
    ``queries_near`` summed (``queries_near`` -1 when any sequence lacks it), and so are
    ``windows`` and ``detected`` where every sequence has them; ``descriptor_bytes`` the largest
    given; ``sequences`` their number.

    ``results_by_seq`` maps sequence -> :class:`MatchingResult` or its dict (any dict with those
    keys, fractions). Returns fractions."""
    rows = [result_dict(r) for r in results_by_seq.values()]
    keys = [f"recall_top{n}" for n in TOPN_REPORTED] + [f"recall_near_top{n}" for n in TOPN_REPORTED]
    out: dict[str, Any] = {k: mean_over(r.get(k) for r in rows) for k in [*keys, "average_precision"]}
    out["near_share"] = mean_over(near_share(r.get("queries_near", -1), r.get("queries", 0)) for r in rows)
    near = [int(r.get("queries_near", -1)) for r in rows]
    out["queries"] = sum(int(r.get("queries", 0)) for r in rows)
    out["queries_near"] = sum(near) if rows and min(near) >= 0 else -1
    for key in ("windows", "detected"):
        if rows and all(key in r for r in rows):
            out[key] = sum(int(r[key]) for r in rows)
    sizes = [int(r["descriptor_bytes"]) for r in rows if "descriptor_bytes" in r]
    out["descriptor_bytes"] = max(sizes, default=0)
    out["sequences"] = len(rows)
    return out


def average_localization(results_by_seq: Mapping[str, Any]) -> dict[str, Any]:
    """Table IV's "Average" of one method: every ``recall_<K>m`` key averaged over sequences with
    :func:`weighted_average`, weighted by each sequence's ``frames``; ``frames`` summed.

    ``results_by_seq`` maps sequence -> :class:`LocalizationResult` or its dict. Returns fractions."""
    rows = {s: result_dict(r) for s, r in results_by_seq.items()}
    weights = {s: int(r.get("frames", 0)) for s, r in rows.items()}
    keys = sorted({k for r in rows.values() for k in r if _is_recall_km(k)}, key=lambda k: float(k[7:-1]))
    out: dict[str, Any] = {
        k: weighted_average({s: _float(r.get(k)) for s, r in rows.items()}, weights) for k in keys
    }
    out["frames"] = sum(weights.values())
    return out


def _is_recall_km(key: str) -> bool:
    if not (key.startswith("recall_") and key.endswith("m")):
        return False
    try:
        float(key[7:-1])
    except ValueError:
        return False
    return True


# ---------------------------------------------------------------------------------------------
# JSON helpers
# ---------------------------------------------------------------------------------------------


def _num(v: Any) -> float | None:
    v = float(v)
    return v if math.isfinite(v) else None


def _float(v: Any) -> float:
    return math.nan if v is None else float(v)


def _list(a: np.ndarray) -> list[float | None]:
    return [_num(v) for v in np.asarray(a, dtype=float).ravel()]


def _array(values: Iterable[Any]) -> np.ndarray:
    return np.array([_float(v) for v in values], dtype=float)
