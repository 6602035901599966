"""benchmarks/waterfall.py: the stage counts of a run, read from the benchmark's own evaluation of
hand-made query records with a known answer, and the variants of the forward selection."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from benchmarks.waterfall import (
    CHAIN,
    DEFAULTS,
    PAPER,
    first_loss,
    merged,
    pooled,
    render,
    render_over_seeds,
    selected,
    stage_shares,
    variants,
    violations,
    waterfall_row,
)

from interkey import config as cfgmod
from interkey.config import Config, EvaluationConfig
from interkey.evaluation.evaluate import evaluate_run
from interkey.geo import SE2
from interkey.matching.match import Candidate
from interkey.query import QueryRecord

MAP_XY = np.array([[0.0, 0.0], [100.0, 0.0], [200.0, 0.0]])
"""Three map keypoints on the x axis of G, 100 m apart."""


def _cand(rank: int, node: int, distance: int) -> Candidate:
    xy = MAP_XY[node]
    return Candidate(
        rank=rank, index=node, node_id=node, distance=distance, xy=xy.copy(), pose=SE2(xy[0], xy[1], 0.0)
    )


def _query(
    index: int, point: tuple[float, float], cands: list[tuple[int, int]], accepted: bool
) -> QueryRecord:
    """A query at window centre frame 0 whose keypoint lies at ``point`` in L_c (= G there: the
    ground truth of frame 0 is the identity), with candidates ``(node, distance)`` best first."""
    return QueryRecord(
        index=index,
        centre=0,
        available=0,
        detected=np.array(point),
        T_Lc_I=SE2(point[0], point[1], 0.0),
        candidates=tuple(_cand(r + 1, n, d) for r, (n, d) in enumerate(cands)),
        accepted=accepted,
    )


def _records() -> list[QueryRecord]:
    return [
        QueryRecord(index=0, centre=0, available=0),  # nothing detected
        QueryRecord(index=1, centre=0, available=0, detected=np.array([3.0, 0.0]), reason="few branches"),
        _query(2, (1.0, 0.0), [(0, 30), (1, 70)], accepted=True),  # near node 0, Top-1 true, accepted
        _query(3, (2.0, 0.0), [(1, 40), (2, 45), (0, 47)], accepted=True),  # near, true at rank 3, accepted
        _query(4, (50.0, 0.0), [(1, 20)], accepted=False),  # 50 m from every keypoint: not near
        _query(5, (0.0, 1.0), [(2, 60), (1, 61)], accepted=False),  # near, no true candidate
        _query(6, (101.0, 2.0), [(1, 60), (0, 70)], accepted=False),  # near node 1, Top-1 true, refused
    ]


def _evaluation():
    gt = np.zeros((10, 3))
    gt[:, 0] = np.arange(10.0)  # frame k at (k, 0), heading east; frame 0 is the identity
    poses = np.full((10, 3), np.nan)
    poses[6:, :2] = gt[6:, :2] + [[1.0, 0.0], [0.0, 4.0], [3.0, 3.0], [7.0, 0.0]]  # 1, 4, 4.24, 7 m off
    return evaluate_run(
        _records(),
        poses,
        gt,
        MAP_XY,
        EvaluationConfig(),
        sequence="t",
        method="interkey",
        descriptor_bytes=36,
    )


def test_the_stage_counts_of_hand_made_records_are_the_known_ones() -> None:
    row = waterfall_row(_evaluation())
    counts = {k: row[k] for k in (*CHAIN, "accepted")}
    assert counts == {
        "windows": 7,
        "detected": 6,
        "queries": 5,
        "near": 4,
        "near_top10": 3,
        "near_top1": 2,
        "accepted": 2,
        "accepted_true": 1,
    }
    assert row["near_share"] == pytest.approx(4 / 5)
    assert row["recall_near_top1"] == pytest.approx(2 / 4) and row["recall_near_top10"] == pytest.approx(
        3 / 4
    )
    assert row["recall_top1"] == pytest.approx(2 / 5) and row["recall_top10"] == pytest.approx(3 / 5)
    assert row["true_top1_bits_median"] == 45.0 and row["true_top1_bits_min"] == 30.0  # queries 2 and 6
    assert row["frames"] == 10 and row["localized"] == 4
    assert row["recall_5m"] == pytest.approx(3 / 10)  # 1, 4 and 4.24 m; 7 m is not within 5 m
    assert row["recall_2m"] == pytest.approx(1 / 10)
    assert violations(row) == []


def test_the_stages_that_can_only_shrink_are_checked() -> None:
    row = waterfall_row(_evaluation())
    assert all(row[a] >= row[b] for a, b in itertools.pairwise(CHAIN))
    assert violations({**row, "near_top1": 4}) == ["near_top10 3 < near_top1 4"]
    assert violations({**row, "accepted": 6}) == ["accepted 6 > queries 5"]
    assert violations({**row, "accepted_true": 3, "accepted": 2}) == [
        "near_top1 2 < accepted_true 3",
        "accepted_true 3 > accepted 2",
    ]


def test_a_run_without_queries_has_empty_stages() -> None:
    gt = np.zeros((4, 3))
    ev = evaluate_run(
        [QueryRecord(index=0, centre=0, available=0)], np.full((4, 3), np.nan), gt, MAP_XY,
        EvaluationConfig(), sequence="t", method="interkey", descriptor_bytes=36,
    )  # fmt: skip
    row = waterfall_row(ev)
    assert (row["windows"], row["detected"], row["queries"], row["near"], row["near_top1"]) == (1, 0, 0, 0, 0)
    assert math.isnan(row["near_share"]) and row["recall_5m"] == 0.0 and row["localized"] == 0
    assert math.isnan(row["true_top1_bits_median"])
    assert violations(row) == []


def test_the_shares_and_the_stage_kept_least() -> None:
    row = waterfall_row(_evaluation())
    shares = stage_shares(row)
    assert shares["detected/windows"] == pytest.approx(6 / 7)
    assert shares["near/queries"] == pytest.approx(4 / 5)
    assert shares["near_top1/near"] == pytest.approx(1 / 2)
    assert shares["accepted_true/near_top1"] == pytest.approx(1 / 2)
    worse = {**row, "near": 1, "near_top10": 1, "near_top1": 1, "accepted_true": 1}
    # near/queries falls from 4/5 to 1/5 (x 0.25), the deepest cut; the later shares rise.
    stage, ratio = first_loss(worse, row)
    assert stage == "near/queries" and ratio == pytest.approx(0.25)
    text = render({PAPER: worse, DEFAULTS: row})
    assert text.splitlines()[0].startswith("| variant | windows | detected | queries |")
    want = "| defaults | 7 | 6 | 5 | 4 (80.00) | 3 (75.00) | 2 (50.00) | 2 | 1 | 45 (30) | 40.00 | 30.00 |"
    assert want in text


def test_one_variant_per_paper_mode_key_each_the_paper_mode_but_that_key() -> None:
    base = Config()
    paper = cfgmod.paper_mode(base)
    got = variants(base)
    names = [name for name, _, _ in got]
    keys = [(s, k) for s, kv in cfgmod.PAPER_MODE.items() for k in kv]
    assert names[0] == PAPER and names[-1] == DEFAULTS and len(got) == len(keys) + 2
    assert got[0][1] == paper and got[-1][1] == base
    for (section, key), (name, cfg, change) in zip(keys, got[1:-1], strict=True):
        assert f"({section}.{key})" in name and change == {
            section: {key: getattr(getattr(base, section), key)}
        }
        for s, kv in cfgmod.PAPER_MODE.items():
            for k in kv:
                want = getattr(getattr(base if (s, k) == (section, key) else paper, s), k)
                assert getattr(getattr(cfg, s), k) == want, f"{name}: {s}.{k}"
    assert [n for n, _, _ in selected(got, ["ground veto"])] == [PAPER, names[6], DEFAULTS]
    assert "ground veto" in names[6]
    with pytest.raises(ValueError, match="'no such addition'"):
        selected(got, ["no such addition"])


def _row(
    queries: int, near: int, near_top1: int, accepted: int, true: int, top1: float, r5: float, frames: int
):
    return {
        "queries": queries, "near": near, "near_top1": near_top1, "accepted": accepted,
        "accepted_true": true, "near_share": near / queries, "recall_near_top1": near_top1 / near,
        "recall_top1": top1, "recall_5m": r5, "frames": frames,
    }  # fmt: skip


def test_sequences_pooled_sum_their_counts_and_weigh_recall_by_frames() -> None:
    a = _row(10, 5, 2, 3, 1, 0.2, 0.5, 100)
    b = _row(30, 15, 12, 9, 9, 0.4, 1.0, 300)
    p = pooled([a, b])
    assert (p["queries"], p["near"], p["near_top1"], p["accepted"], p["accepted_true"]) == (
        40,
        20,
        14,
        12,
        10,
    )
    assert p["near_share"] == pytest.approx(0.5) and p["recall_near_top1"] == pytest.approx(14 / 20)
    assert p["recall_top1"] == pytest.approx((2 + 12) / 40)  # hits 2 and 12
    assert p["recall_5m"] == pytest.approx((50 + 300) / 400)


def test_the_seed_table_gives_mean_and_std_per_sequence_and_the_pooled_eight() -> None:
    rows = {
        "07/0": {PAPER: _row(10, 4, 1, 0, 0, 0.1, 0.0, 100)},
        "07/1": {PAPER: _row(10, 6, 3, 2, 2, 0.3, 0.2, 100)},
        "00/0": {PAPER: _row(30, 3, 0, 0, 0, 0.0, 0.0, 300)},
        "00/1": {PAPER: _row(30, 9, 3, 0, 0, 0.1, 0.0, 300)},
    }
    table = render_over_seeds(rows)
    lines = {line.split("|")[1].strip(): line for line in table.splitlines() if line.startswith("|")}
    # 07: near share 40 and 60 % -> 50.0 ± 10.0; Recall@5 m 0 and 20 % -> 10.0 ± 10.0
    assert "50.0 ± 10.0" in lines["07"] and "10.0 ± 10.0" in lines["07"] and "1.0 (1.0)" in lines["07"]
    # all, seed 0: 7 of 40 near (17.5 %); seed 1: 15 of 40 (37.5 %) -> 27.5 ± 10.0
    assert "27.5 ± 10.0" in lines["all"]
    # all, Recall@5 m: seed 0 0 %, seed 1 20 / 400 = 5 % -> 2.5 ± 2.5
    assert "2.5 ± 2.5" in lines["all"]


def test_runs_of_other_seeds_merge_into_one_table() -> None:
    one = {
        "variants": {PAPER: {}},
        "rows": {"07/0": {PAPER: {"a": 1}}},
        "meta": {"command": "x", "commit": "c1", "wall": "1 s"},
    }
    two = {
        "variants": {PAPER: {}},
        "rows": {"07/1": {PAPER: {"a": 2}}},
        "meta": {"command": "y", "commit": "c2", "wall": "2 s"},
    }
    out = merged([one, two])
    assert out["rows"] == {"07/0": {PAPER: {"a": 1}}, "07/1": {PAPER: {"a": 2}}}
    assert out["meta"]["commit"] == "c1; c2"
