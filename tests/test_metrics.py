"""Evaluation metrics against hand-computed answers (Sec. IV-B, IV-C)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from interkey.evaluation import metrics, published
from interkey.evaluation.metrics import (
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
    path_length_m,
    precision_recall,
    queries_near_map,
    query_truth,
    recall_at_k_m,
    recall_at_top_n,
    recall_key,
    weighted_average,
)

NAN = np.nan

# ---------------------------------------------------------------------------------------------
# Matching
# ---------------------------------------------------------------------------------------------


def test_query_truth_is_strict_and_nan_safe():
    query = np.array([[0.0, 0.0], [100.0, 100.0], [NAN, NAN]])
    cand = np.array(
        [
            [[3.0, 4.0], [3.0, 3.99], [NAN, NAN]],  # exactly 5.0 m: not true; 4.99 m: true; missing
            [[100.0, 100.0], [200.0, 100.0], [104.9, 100.0]],
            [[0.0, 0.0], [1.0, 1.0], [NAN, NAN]],  # query without a position: never true
        ]
    )
    truth = query_truth(query, cand, radius_m=5.0)
    assert truth.dtype == bool
    assert truth.tolist() == [[False, True, False], [True, False, True], [False, False, False]]


def test_query_truth_rejects_bad_shapes():
    with pytest.raises(ValueError):
        query_truth(np.zeros((2, 2)), np.zeros((3, 1, 2)))
    with pytest.raises(ValueError):
        query_truth(np.zeros((2, 3)), np.zeros((2, 1, 2)))


def test_recall_at_top_n_three_queries():
    truth = np.zeros((3, 10), dtype=bool)
    truth[0, 0] = True  # A: true at rank 1
    truth[1, 2] = True  # B: true at rank 3
    truth[1, 7] = True  # ... and again at rank 8, which must not count twice
    # C: never true
    r = recall_at_top_n(truth, n_max=10)
    assert r.shape == (10,)
    np.testing.assert_allclose(r, [1 / 3, 1 / 3, 2 / 3, 2 / 3, 2 / 3, 2 / 3, 2 / 3, 2 / 3, 2 / 3, 2 / 3])


def test_recall_at_top_n_fewer_candidates_than_n_and_no_queries():
    truth = np.array([[False, True], [False, False]])
    np.testing.assert_allclose(recall_at_top_n(truth, n_max=4), [0.0, 0.5, 0.5, 0.5])
    assert np.all(recall_at_top_n(np.zeros((2, 0), dtype=bool), n_max=3) == 0.0)
    empty = recall_at_top_n(np.zeros((0, 10), dtype=bool))
    assert empty.shape == (10,) and np.all(np.isnan(empty))


# Hand-made Top-1 set: distances and truth of 6 queries (the last one has no candidate).
D = np.array([10.0, 20.0, 20.0, 30.0, 40.0, NAN])
Y = np.array([True, False, True, True, False, False])


def test_precision_recall_points():
    c = precision_recall(D, Y)
    # (threshold, precision, recall) with positives = 3 true Top-1 candidates:
    # t=10: accepts {10}             -> tp 1 of 1 -> (1, 1/3)
    # t=20: accepts {10, 20, 20}     -> tp 2 of 3 -> (2/3, 2/3)
    # t=30: accepts 4 queries        -> tp 3 of 4 -> (3/4, 1)
    # t=40: accepts 5 queries        -> tp 3 of 5 -> (3/5, 1)
    np.testing.assert_allclose(c.thresholds, [10, 20, 30, 40])
    np.testing.assert_allclose(c.precision, [1, 2 / 3, 3 / 4, 3 / 5])
    np.testing.assert_allclose(c.recall, [1 / 3, 2 / 3, 1, 1])
    assert c.positives == 3
    # AP = 1/3 * 1 + 1/3 * 2/3 + 1/3 * 3/4 + 0 * 3/5 = 29/36
    assert average_precision(c) == pytest.approx(29 / 36)


def test_precision_recall_over_all_queries():
    c = precision_recall(D, Y, positives=6)
    np.testing.assert_allclose(c.recall, [1 / 6, 2 / 6, 3 / 6, 3 / 6])
    np.testing.assert_allclose(c.precision, [1, 2 / 3, 3 / 4, 3 / 5])
    assert average_precision(c) == pytest.approx(29 / 72)


def test_precision_recall_edge_cases():
    with pytest.raises(ValueError):
        precision_recall(D, Y, positives=2)  # fewer positives than true Top-1
    with pytest.raises(ValueError):
        precision_recall(np.array([NAN]), np.array([True]))  # true without a distance
    with pytest.raises(ValueError):
        precision_recall(np.zeros(2), np.zeros(3, dtype=bool))
    empty = precision_recall(np.array([NAN, NAN]), np.array([False, False]))
    assert len(empty.thresholds) == 0 and math.isnan(average_precision(empty))
    none_true = precision_recall(np.array([1.0, 2.0]), np.array([False, False]))
    np.testing.assert_allclose(none_true.precision, [0.0, 0.0])
    assert np.all(np.isnan(none_true.recall)) and math.isnan(average_precision(none_true))


def test_queries_near_map():
    q = np.array([[0.0, 0.0], [10.0, 0.0], [NAN, NAN], [20.0, 4.9]])
    m = np.array([[5.0, 0.0], [20.0, 0.0]])
    # 5.0 m from the first map node: not near (strict); 4.9 m from the second: near.
    assert queries_near_map(q, m, 5.0).tolist() == [False, False, False, True]
    assert queries_near_map(q, np.zeros((0, 2)), 5.0).tolist() == [False] * 4


def test_matching_result_and_dict_round_trip():
    query = np.array([[0.0, 0.0], [100.0, 0.0], [300.0, 0.0]])
    cand = np.full((3, 10, 2), NAN)
    dist = np.full((3, 10), NAN)
    cand[0, :2] = [[1.0, 0.0], [50.0, 0.0]]  # true at rank 1
    cand[1, :3] = [[150.0, 0.0], [160.0, 0.0], [101.0, 1.0]]  # true at rank 3
    cand[2, :1] = [[0.0, 0.0]]  # never true, and 300 m from any map node
    dist[0, :2], dist[1, :3], dist[2, :1] = [12, 30], [25, 26, 40], [18]
    map_xy = np.array([[0.0, 0.0], [100.0, 0.0], [150.0, 0.0]])
    r = matching_result(query, cand, dist, descriptor_bytes=36, map_xy_G=map_xy)
    assert r.queries == 3 and r.queries_near == 2
    assert r.recall_top(1) == pytest.approx(1 / 3)
    assert r.recall_top(5) == pytest.approx(2 / 3)
    assert r.recall_topn_near[0] == pytest.approx(1 / 2) and r.recall_topn_near[2] == pytest.approx(1.0)
    # Top-1 distances 12 (true), 18 (false), 25 (false): positives 1.
    np.testing.assert_allclose(r.pr.thresholds, [12, 18, 25])
    np.testing.assert_allclose(r.pr.precision, [1, 1 / 2, 1 / 3])
    assert r.average_precision == pytest.approx(1.0)
    d = json.loads(json.dumps(r.to_dict(), allow_nan=False))
    assert d["recall_top1"] == pytest.approx(1 / 3) and d["recall_top10"] == pytest.approx(2 / 3)
    assert d["recall_near_top1"] == pytest.approx(0.5)
    assert (d["queries"], d["queries_near"], d["descriptor_bytes"]) == (3, 2, 36)
    back = MatchingResult.from_dict(d)
    np.testing.assert_allclose(back.recall_topn, r.recall_topn)
    np.testing.assert_allclose(back.pr.recall, r.pr.recall)
    assert back.queries_near == 2


def test_matching_result_without_map_leaves_near_unknown():
    r = matching_result(np.zeros((1, 2)), np.zeros((1, 1, 2)), np.zeros((1, 1)), descriptor_bytes=60)
    d = r.to_dict()
    assert d["queries_near"] == -1 and d["recall_near_top1"] is None
    assert d["recall_top1"] == 1.0 and d["recall_top10"] == 1.0


# ---------------------------------------------------------------------------------------------
# Localization
# ---------------------------------------------------------------------------------------------

# Ten frames: two without an estimate, one exactly at 5.0 m (a 3-4-5 triangle, exact in floats).
OFFSETS = np.array(
    [
        [NAN, NAN],
        [NAN, NAN],
        [1.0, 0.0],
        [0.0, -1.99],
        [2.0, 0.0],
        [-4.0, 0.0],
        [3.0, 4.0],  # 5.0 m
        [7.0, 0.0],
        [0.0, 9.99],
        [12.0, 0.0],
    ]
)


def test_localization_errors_and_recall_at_k_m():
    gt = np.column_stack((np.arange(10.0) * 10.0, np.full(10, 5.0)))
    est = gt + OFFSETS
    err = localization_errors(est, gt)
    np.testing.assert_allclose(err, [NAN, NAN, 1.0, 1.99, 2.0, 4.0, 5.0, 7.0, 9.99, 12.0])
    rec = recall_at_k_m(err, (2.0, 5.0, 10.0))
    # < 2 m: 1.0, 1.99; < 5 m adds 2.0, 4.0 (5.0 is not "less than 5"); < 10 m adds 5.0, 7.0, 9.99.
    assert rec == {2.0: 0.2, 5.0: 0.4, 10.0: 0.7}


def test_recall_at_k_m_empty_and_bad_shapes():
    assert all(math.isnan(v) for v in recall_at_k_m(np.zeros(0)).values())
    with pytest.raises(ValueError):
        localization_errors(np.zeros((3, 2)), np.zeros((4, 2)))


def test_localization_result_round_trip():
    gt = np.zeros((10, 2))
    r = localization_result(OFFSETS, gt, radii=(2.0, 5.0, 10.0, 2.5))
    assert (r.frames, r.estimated) == (10, 8)
    assert r.median_error_m == pytest.approx((4.0 + 5.0) / 2)
    d = r.to_dict()
    assert d["recall_2m"] == 0.2 and d["recall_5m"] == 0.4 and d["recall_10m"] == 0.7
    assert d["recall_2.5m"] == 0.3 and d["frames"] == 10  # 1.0, 1.99, 2.0
    assert LocalizationResult.from_dict(d).recall == r.recall
    none = localization_result(np.full((3, 2), NAN), np.zeros((3, 2))).to_dict()
    assert none["recall_5m"] == 0.0 and none["median_error_m"] is None and none["estimated"] == 0
    assert recall_key(5.0) == "recall_5m" and recall_key(2.5) == "recall_2.5m"


def test_path_length():
    assert path_length_m(np.array([[0.0, 0.0], [3.0, 4.0], [NAN, NAN], [3.0, 10.0]])) == pytest.approx(11.0)
    assert path_length_m(np.zeros((1, 2))) == 0.0


# ---------------------------------------------------------------------------------------------
# Averages
# ---------------------------------------------------------------------------------------------


def test_weighted_average():
    # (0.5 * 3 + 0.2 * 1) / 4 = 0.425; the NaN sequence is skipped whatever its weight.
    v = weighted_average({"a": 0.5, "b": 0.2, "c": NAN}, {"a": 3, "b": 1, "c": 10})
    assert v == pytest.approx(0.425)
    assert math.isnan(weighted_average({"a": NAN}, {"a": 3}))
    assert math.isnan(weighted_average({"a": 0.5}, {"a": 0}))
    with pytest.raises(ValueError):
        weighted_average({"a": 0.5}, {})
    with pytest.raises(ValueError):
        weighted_average({"a": 0.5}, {"a": -1})


def test_mean_over():
    assert mean_over([0.2, NAN, None, 0.4]) == pytest.approx(0.3)
    assert mean_over({"00": 0.1, "02": 0.3}) == pytest.approx(0.2)
    assert math.isnan(mean_over([]))
    assert math.isnan(mean_over([NAN, None]))


def test_published_table_iv_average_is_weighted_by_table_i_frames():
    frames = {s: p.frames for s, p in published.TABLE_I.items()}
    for row in published.TABLE_IV.values():
        assert weighted_average(dict(row.recall_5m), frames) == pytest.approx(row.average, abs=0.005)


def test_average_matching_and_localization():
    keys = ("recall_top1", "recall_top5", "recall_top10", "queries", "queries_near", "average_precision")
    by_seq = {
        "00": dict(zip(keys, (0.5, 0.8, 1.0, 10, 8, 0.9), strict=True), descriptor_bytes=36),
        "02": dict(zip(keys, (0.3, 0.4, 0.6, 30, 20, None), strict=True), descriptor_bytes=36),
        "05": dict(zip(keys, (None, None, None, 0, 0, None), strict=True), descriptor_bytes=36),
    }
    a = average_matching(by_seq)
    assert a["recall_top1"] == pytest.approx(0.4)  # plain mean of 0.5 and 0.3; "05" skipped
    assert a["recall_top5"] == pytest.approx(0.6) and a["recall_top10"] == pytest.approx(0.8)
    assert a["average_precision"] == pytest.approx(0.9)
    assert (a["queries"], a["queries_near"], a["descriptor_bytes"], a["sequences"]) == (40, 28, 36, 3)
    # The ceiling of Top-N over all queries: the plain mean of 8/10 and 20/30 ("05" has no query).
    assert a["near_share"] == pytest.approx((0.8 + 20 / 30) / 2)

    loc = {
        "00": LocalizationResult({2.0: 0.1, 5.0: 0.5}, frames=100, estimated=90, median_error_m=3.0),
        "02": {"recall_2m": 0.3, "recall_5m": 0.2, "frames": 300},
    }
    b = average_localization(loc)
    assert b["recall_5m"] == pytest.approx((0.5 * 100 + 0.2 * 300) / 400)
    assert b["recall_2m"] == pytest.approx((0.1 * 100 + 0.3 * 300) / 400)
    assert b["frames"] == 400


def test_near_share_is_the_ceiling_of_recall_over_all_queries():
    # Query 0 sits on a map intersection and is matched; query 1 lies 7 m from every one.
    query = np.array([[0.0, 0.0], [107.0, 0.0]])
    cands = np.array([[[0.0, 0.0], [100.0, 0.0]], [[100.0, 0.0], [0.0, 0.0]]])
    map_xy = np.array([[0.0, 0.0], [100.0, 0.0]])
    r = matching_result(query, cands, np.zeros((2, 2)), descriptor_bytes=36, map_xy_G=map_xy)
    d = r.to_dict()
    assert (d["queries"], d["queries_near"], d["near_share"]) == (2, 1, 0.5)
    assert d["recall_top10"] <= d["near_share"]
    assert math.isnan(metrics.near_share(-1, 5)) and math.isnan(metrics.near_share(0, 0))
    assert metrics.near_share(3, 4) == 0.75


def test_pr_curve_dict_round_trip():
    c = PRCurve(np.array([1.0, 2.0]), np.array([1.0, 0.5]), np.array([NAN, NAN]), positives=0)
    d = json.loads(json.dumps(c.to_dict(), allow_nan=False))
    assert d["recall"] == [None, None]
    back = PRCurve.from_dict(d)
    assert np.all(np.isnan(back.recall)) and back.positives == 0
    assert metrics.TOPN_REPORTED == (1, 5, 10)


def test_map_error_floor_is_the_share_of_frames_the_map_holds_within_k():
    gt = np.zeros((4, 2))
    map_xy = np.array([[0.5, 0.0], [0.0, 1.9], [2.0, 0.0], [3.0, 4.0]])  # 0.5, 1.9, 2 (not < 2), 5 m off
    assert metrics.map_error_floor(map_xy, gt, (2.0, 5.0, 10.0)) == {2.0: 0.5, 5.0: 0.75, 10.0: 1.0}
    assert metrics.floor_key(2.0) == "map_floor_2m"
