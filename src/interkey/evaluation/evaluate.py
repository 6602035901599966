"""Judge one localization run of one sequence against its ground truth (Sec. IV-B, IV-C).

The run's queries and per-frame poses are compared with the ground truth moved into the
database's frame G through the sequence's georeference. Which queries count:

* ``queries`` -- every keyframe window whose site was detected AND described (it has a keypoint and
  was matched); windows without a detection are not queries. Recall@TopN is reported over these.
  ``windows`` (every keyframe window processed) and ``detected`` (those with a detected junction)
  stand beside it, as :class:`interkey.query.WindowCounts` defines all three.
* ``queries_near`` -- the subset whose refined position (moved to G with the ground truth) lies
  within ``evaluation.true_match_m`` of some map intersection's refined keypoint position (the
  positions a retrieval returns, so exactly the queries that can be true at all). Recall@TopN
  over them is reported as ``recall_near_top*``.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from ..config import EvaluationConfig
from ..geo import SE2
from ..query import WindowCounts
from . import metrics

if TYPE_CHECKING:  # for the annotation only: this module stays a pure computation
    from ..query import QueryRecord

log = logging.getLogger(__name__)

TOP_N = 10


@dataclass(frozen=True)
class SequenceEvaluation:
    """Metrics of one method on one sequence (fractions in [0, 1]).

        Arrays kept for plots: ``gt_xy`` (N, 2) and ``est_xy`` (N, 2, NaN: no estimate) metres in G,
        ``errors`` (N,) metres (NaN: none), ``query_xy`` (Q, 2) refined query positions in G (ground
        truth), ``top1_xy`` (Q, 2) the Top-1 map intersections, ``top1_true`` (Q,), ``top1_distance``
        (Q,) Hamming distances, ``top1_accepted`` (Q,) bool: the Top-1 candidate passed the matcher's
        decision (the run used it). ``extra`` holds a method's own figures, written into ``results.json``
        beside the common keys (OSM Context: its per-keyframe recall); ``matches_intersections`` is false
    for a method without intersection queries (its matching figures are NaN, it has no Fig. 5).
    ``windows`` and ``detected`` count the run's keyframe windows and those with a detection
    (:class:`~interkey.query.WindowCounts`); ``times`` (N,) float64 seconds of every frame, for the
    report's files (``None``: unknown)."""

    sequence: str
    method: str
    frames: int
    distance_km: float
    descriptor_bytes: int
    recall_topn: np.ndarray
    recall_topn_near: np.ndarray
    queries_near: int
    pr: metrics.PRCurve
    average_precision: float
    recall_km: dict[float, float]
    gt_xy: np.ndarray = field(repr=False)
    est_xy: np.ndarray = field(repr=False)
    errors: np.ndarray = field(repr=False)
    query_xy: np.ndarray = field(repr=False)
    top1_xy: np.ndarray = field(repr=False)
    top1_true: np.ndarray = field(repr=False)
    top1_distance: np.ndarray = field(repr=False)
    top1_accepted: np.ndarray = field(repr=False)
    extra: Mapping[str, float | int] = field(default_factory=dict)
    matches_intersections: bool = True
    windows: int = 0
    detected: int = 0
    times: np.ndarray | None = field(default=None, repr=False)

    @property
    def queries(self) -> int:
        return len(self.query_xy)

    @property
    def counts(self) -> WindowCounts:
        """Windows, detected windows and queries of the run (the same as ``WindowCounts.of`` of
        its records)."""
        return WindowCounts(windows=self.windows, detected=self.detected, queries=self.queries)

    def to_dict(self) -> dict[str, float | int | str]:
        """The JSON keys of ``results.json`` (fractions, not percent)."""
        r = self.recall_topn
        rn = self.recall_topn_near
        return {
            "recall_top1": _num(r[0]),
            "recall_top5": _num(r[4]),
            "recall_top10": _num(r[9]),
            "recall_near_top1": _num(rn[0]),
            "recall_near_top5": _num(rn[4]),
            "recall_near_top10": _num(rn[9]),
            **{metrics.recall_key(k): _num(v) for k, v in self.recall_km.items()},
            "average_precision": _num(self.average_precision),
            "position_rmse_m": _num(metrics.position_rmse(self.errors)),
            "localized_frames": int(np.isfinite(self.errors).sum()),
            "windows": self.windows,
            "detected": self.detected,
            "queries": self.queries,
            "queries_near": self.queries_near,
            "near_share": _num(metrics.near_share(self.queries_near, self.queries)),
            "frames": self.frames,
            "distance_km": round(self.distance_km, 3),
            "descriptor_bytes": self.descriptor_bytes,
            **{k: _num(v) if isinstance(v, float) else v for k, v in self.extra.items()},
        }


def _num(v: float) -> float:
    return float(v) if np.isfinite(v) else float("nan")


def evaluate_run(
    records: list,
    poses: np.ndarray,
    gt_G: np.ndarray,
    map_xy: np.ndarray,
    cfg: EvaluationConfig,
    *,
    sequence: str,
    method: str,
    descriptor_bytes: int,
    extra: Mapping[str, float | int] | None = None,
    matches_intersections: bool = True,
    times: np.ndarray | None = None,
) -> SequenceEvaluation:
    """Metrics of one run.

    Parameters
    ----------
    records
        The run's :class:`interkey.query.QueryRecord` list.
    poses
        (N, 3) estimated x, y, yaw per frame in G (NaN: no estimate).
    gt_G
        (N, 3) ground-truth x, y, yaw per frame in G.
    map_xy
        (K, 2) positions in G of the database's keypoints (refined map intersections), for
        ``queries_near``; see :func:`interkey.evaluation.accuracy.matchable_xy`.
    extra, matches_intersections
        A method's own figures for :attr:`SequenceEvaluation.extra`; false for a method without
        intersection queries (``records`` empty: OSM Context), which gets NaN matching figures
        and its localization figures alone.
    times
        (N,) seconds of every frame, kept for the report's files (:attr:`SequenceEvaluation.times`).
    """
    radius = cfg.true_match_m
    counts = WindowCounts.of(records)
    matched = [r for r in records if r.matched]
    q = len(matched)
    query_xy = np.full((q, 2), np.nan)
    cand_xy = np.full((q, TOP_N, 2), np.nan)
    top1_dist = np.full(q, np.nan)
    for i, r in enumerate(matched):
        c = gt_G[r.centre]
        query_xy[i] = SE2(c[0], c[1], c[2]).apply(r.T_Lc_I.xy)[0]
        for j, cand in enumerate(r.candidates[:TOP_N]):
            cand_xy[i, j] = cand.xy
        top1_dist[i] = r.candidates[0].distance
    truth = metrics.query_truth(query_xy, cand_xy, radius_m=radius)
    near = metrics.queries_near_map(query_xy, np.asarray(map_xy).reshape(-1, 2), radius_m=radius)
    if matches_intersections and q and not near.any():
        log.warning("%s", off_map_message(sequence, q, radius, gt_G, map_xy))
    top1_true = truth[:, 0] if q else np.zeros(0, dtype=bool)
    pr = metrics.precision_recall(top1_dist, top1_true)
    errors = metrics.localization_errors(poses[:, :2], gt_G[:, :2])
    steps = np.linalg.norm(np.diff(gt_G[:, :2], axis=0), axis=1)
    return SequenceEvaluation(
        sequence=sequence,
        method=method,
        frames=len(gt_G),
        distance_km=float(steps.sum() / 1000.0),
        descriptor_bytes=descriptor_bytes,
        recall_topn=metrics.recall_at_top_n(truth, TOP_N),
        recall_topn_near=metrics.recall_at_top_n(truth[near], TOP_N),
        queries_near=int(near.sum()),
        pr=pr,
        average_precision=metrics.average_precision(pr),
        recall_km=metrics.recall_at_k_m(errors, cfg.recall_radii_m),
        gt_xy=gt_G[:, :2],
        est_xy=poses[:, :2],
        errors=errors,
        query_xy=query_xy,
        top1_xy=cand_xy[:, 0] if q else np.zeros((0, 2)),
        top1_true=top1_true,
        top1_distance=top1_dist,
        top1_accepted=np.array([bool(r.accepted) for r in matched], dtype=bool),
        extra=dict(extra or {}),
        matches_intersections=matches_intersections,
        windows=counts.windows,
        detected=counts.detected,
        times=None if times is None else np.asarray(times, dtype=float),
    )


OFF_MAP_M = 100.0
"""A drive that never comes this close to a map intersection, metres, is not on the map."""


def off_map_message(
    sequence: str, queries: int, radius_m: float, gt_G: np.ndarray, map_xy: np.ndarray
) -> str:
    """The warning of a run none of whose ``queries`` lies within ``radius_m`` of a map
    intersection (so none can be a true match). ``gt_G`` (N, 3) and ``map_xy`` (K, 2), metres in
    frame G, tell how near the drive comes to the map at best: beyond :data:`OFF_MAP_M` the drive
    is not on the database's map (a database of another map, a wrong georeference), and its
    matches, however confident, are false."""
    from scipy.spatial import cKDTree

    gt = np.asarray(gt_G, dtype=float)[:, :2]
    gt = gt[np.isfinite(gt).all(axis=1)]
    pts = np.asarray(map_xy, dtype=float).reshape(-1, 2)
    text = f"{sequence}: none of the {queries} queries lies within {radius_m:g} m of a map intersection"
    if not (len(gt) and len(pts)):
        return text
    nearest = float(cKDTree(pts).query(gt, k=1)[0].min())
    if nearest <= OFF_MAP_M:
        return f"{text}, though the drive passes {nearest:.0f} m from one: no match can be true"
    return (
        f"{text}, and the drive comes no nearer than {nearest:.0f} m to one: it is not on the "
        "database's map (a database of another map, or a wrong georeference?); no match can be true"
    )


@dataclass(frozen=True)
class QueryJudgement:
    """One query against the ground truth (``interkey query``).

    * ``true_rank`` -- rank (1 = best) of the first true candidate (eq. 9), ``None`` when no
      candidate is true or there are none.
    * ``position_error_m`` -- distance (metres, G) from the vehicle position at L_c that the best
      candidate implies (eq. 8) to the true one; ``None`` without a candidate.
    * ``query_xy`` -- (2,) float64 metres, G: the refined query point moved to G with the ground
      truth (NaN when the query has no keypoint).
    """

    true_rank: int | None
    position_error_m: float | None
    query_xy: np.ndarray


def judge_query(record: QueryRecord, gt_G: np.ndarray, cfg: EvaluationConfig) -> QueryJudgement:
    """Judge one :class:`interkey.query.QueryRecord` with ``gt_G`` (N, 3) ground-truth x, y,
    yaw per frame in G, as :func:`evaluate_run` judges every query of a run."""
    c = gt_G[record.centre]
    T_G_Lc = SE2(c[0], c[1], c[2])
    if record.T_Lc_I is None or not record.candidates:
        xy = T_G_Lc.apply(record.T_Lc_I.xy)[0] if record.T_Lc_I is not None else np.full(2, np.nan)
        return QueryJudgement(true_rank=None, position_error_m=None, query_xy=xy)
    query_xy = T_G_Lc.apply(record.T_Lc_I.xy)
    cand_xy = np.array([[cand.xy for cand in record.candidates]], dtype=float)
    truth = metrics.query_truth(query_xy, cand_xy, radius_m=cfg.true_match_m)[0]
    rank = int(np.argmax(truth)) + 1 if truth.any() else None
    error = None
    if record.T_G_Lc is not None:
        error = float(np.hypot(record.T_G_Lc.x - c[0], record.T_G_Lc.y - c[1]))
    return QueryJudgement(true_rank=rank, position_error_m=error, query_xy=query_xy[0])
