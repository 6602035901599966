"""benchmarks/real_frames.py: the margins it reports, on candidate lists with known distances."""

from __future__ import annotations

import math

import numpy as np
import pytest
from benchmarks.real_frames import descriptor_config, margin_of

from interkey.config import Config
from interkey.geo import SE2
from interkey.match import Candidate


def _cands(*distances: int) -> list[Candidate]:
    return [
        Candidate(rank=k, index=k, node_id=100 + k, distance=d, xy=np.zeros(2), pose=SE2(0.0, 0.0, 0.0))
        for k, d in enumerate(distances, start=1)
    ]


def test_margin_is_the_nearest_other_distance_minus_the_true_one_over_the_bits() -> None:
    first = margin_of(_cands(20, 30, 44), 1, 200)
    assert (first.rank, first.true_bits, first.other_bits) == (1, 20, 30)
    assert first.true_share == pytest.approx(0.10) and first.margin == pytest.approx(0.05)
    # The true junction third: the nearest other is the first candidate, so the margin is negative.
    third = margin_of(_cands(20, 30, 44), 3, 200)
    assert (third.true_bits, third.other_bits) == (44, 20)
    assert third.margin == pytest.approx(-0.12)


def test_a_missing_true_junction_has_no_margin() -> None:
    none = margin_of(_cands(20, 30), None, 200)
    assert none.rank is None and none.other_bits == 20
    assert math.isnan(none.true_share) and math.isnan(none.margin)
    alone = margin_of(_cands(20), 1, 200)
    assert alone.other_bits is None and math.isnan(alone.margin)


def test_the_descriptor_ranking_lists_the_whole_map_without_the_verification() -> None:
    cfg = descriptor_config(Config())
    assert cfg.match.verify_geometry is False and cfg.match.top_n == 1000
    assert Config().match.verify_geometry is True
