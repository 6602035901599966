"""benchmarks/directions.py: how one seed's figures pool over the sequences, and which variants
change the detections."""

from __future__ import annotations

import math

import pytest
from benchmarks.directions import VARIANTS, seed_figures
from benchmarks.town_variants import DETECTION_SECTIONS

from interkey.config import Config, with_overrides


def _seq(top1: float, top10: float, r2: float, r5: float, frames: int, estimated: int, within: int) -> dict:
    return {
        "recall_top1": top1, "recall_top5": top1, "recall_top10": top10,
        "recall_near_top1": top1, "recall_near_top5": top1, "recall_near_top10": top10,
        "average_precision": None, "queries": 10, "queries_near": 5,
        "recall_2m": r2, "recall_5m": r5, "recall_10m": r5, "frames": frames,
        "frames_estimated": estimated, "frames_within_10m": within,
    }  # fmt: skip


def test_seed_figures_mean_recall_at_topn_weight_recall_at_k_m_by_frames_and_pool_fixes() -> None:
    got = seed_figures(
        {"a": _seq(0.2, 0.4, 0.5, 0.6, 100, 80, 60), "b": _seq(0.6, 0.8, 0.1, 0.2, 300, 200, 200)}
    )
    assert got["recall_top1"] == pytest.approx(40.0)  # plain mean over sequences, as Table III
    assert got["recall_top10"] == pytest.approx(60.0)
    assert got["recall_2m"] == pytest.approx(100.0 * (0.5 * 100 + 0.1 * 300) / 400)  # frame-weighted
    assert got["recall_5m"] == pytest.approx(100.0 * (0.6 * 100 + 0.2 * 300) / 400)
    assert got["fix_precision_10m"] == pytest.approx(100.0 * 260 / 280)  # pooled over the frames
    assert got["estimated"] == pytest.approx(70.0)
    none = seed_figures({"a": _seq(0.2, 0.4, 0.0, 0.0, 100, 0, 0)})
    assert math.isnan(none["fix_precision_10m"]) and none["estimated"] == 0.0


def test_only_the_lidar_variants_change_the_detections_and_each_changes_what_it_names() -> None:
    base = Config()
    detecting = {name for name, v in VARIANTS.items() if set(v) & set(DETECTION_SECTIONS)}
    # The other rows share the defaults' detected sites, so they differ only by what they name.
    assert detecting == {
        "parking counts as road (before the parking change)",
        "road surface opened with a 1 m disk (before the driveway change)",
        "no ground veto (before the veto change)",
        "far detections on the vehicle's imprints (before the far-detection change)",
    }
    for name, variant in VARIANTS.items():
        cfg = with_overrides(base, variant)
        for section, keys in variant.items():
            for key, value in keys.items():
                assert getattr(getattr(cfg, section), key) == value
                assert getattr(getattr(base, section), key) != value, (
                    f"{name}: {section}.{key} is the default"
                )


def test_only_selects_the_defaults_and_the_variants_named() -> None:
    from benchmarks.directions import DEFAULTS, selected

    assert selected(None) == VARIANTS and selected([]) == VARIANTS
    few = selected(["eq. 3", "registration off"])
    assert list(few) == [
        DEFAULTS,
        "registration off (dir. 5)",
        "branches in any direction (eq. 3's, the paper)",
        "eq. 3 along nearly parallel lines (the paper)",
        "eq. 3's map lines through the whole branches' centroids (the paper)",
    ]
    assert few[DEFAULTS] == {}
    with pytest.raises(ValueError, match="'no such row'"):
        selected(["eq. 3", "no such row"])


def test_the_sensitivity_study_switches_off_exactly_the_paper_mode() -> None:
    """benchmarks/sensitivity.py's ADDITIONS, one at a time and all at once, are config.PAPER_MODE:
    an addition added to one but not the other would leave the "paper" rows wrong."""
    from benchmarks.sensitivity import ADDITIONS

    from interkey.config import PAPER_MODE

    union: dict[str, dict] = {}
    for _, overrides in ADDITIONS:
        for section, kv in overrides.items():
            assert not set(kv) & set(union.get(section, {})), f"{section}: a key in two additions"
            union.setdefault(section, {}).update(kv)
    assert union == PAPER_MODE
    paper = VARIANTS["paper (preset, refinement, verification, registration, agreeing fixes off)"]
    assert all(PAPER_MODE[s][k] == v for s, kv in paper.items() for k, v in kv.items())
