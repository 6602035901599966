"""The short form of the KITTI-on-OSM benchmark (one sequence) on the shared data, and its
refusal of a data folder that is not there."""

from __future__ import annotations

import json
from pathlib import Path

from clihelp import run_cli
from interkey.config import Config

KEYS = (
    "recall_top1",
    "recall_top5",
    "recall_top10",
    "recall_2m",
    "recall_5m",
    "recall_10m",
    "queries",
    "frames",
)


def test_benchmark_one_sequence(shared_data: Path, tmp_path: Path) -> None:
    out = tmp_path / "bench"
    assert run_cli(["benchmark", "--data", shared_data, "--sequences", "07", "--out", out]) == 0
    results = json.loads((out / "results.json").read_text())
    assert set(results["methods"]) == {"interkey", "scan-context", "brisk", "brisk-cv", "osm-context"}
    osm = results["methods"].pop("osm-context")["sequences"]["07"]
    # OSM Context localizes the same keyframes by their scans: no intersection queries, every frame
    # carried from its latest keyframe (frame 0 is one).
    assert osm["queries"] == 0 and osm["recall_top1"] is None and osm["frames"] == 1101
    assert osm["keyframes"] > 100 and 0.0 <= osm["recall_2m"] <= osm["recall_5m"] <= osm["recall_10m"] <= 1.0
    assert osm["keyframe_recall_5m"] <= osm["keyframe_stage1_5m"]  # stage 2 picks among stage 1's poses
    for method in results["methods"].values():
        seq = method["sequences"]["07"]
        for key in KEYS:
            assert key in seq and key in method["average"], key
        assert seq["frames"] == 1101  # KITTI 07 has 1101 frames
        assert seq["queries"] > 20
        assert 0.0 <= seq["recall_top1"] <= seq["recall_top5"] <= seq["recall_top10"] <= 1.0
        assert seq["chance_top10"] == 10 / 39 and method["average"]["chance_top1"] == 1 / 39
        assert "recall_top1_std" in seq and seq["recall_top1_std"] is None  # one seed: no spread
    match = Config().match
    thresholds = {m: v["threshold"] for m, v in results["methods"].items()}
    assert thresholds == {
        "interkey": 50, "scan-context": match.scan_context_threshold, "brisk": match.brisk_threshold,
        "brisk-cv": match.brisk_cv_threshold,
    }  # fmt: skip
    assert results["methods"]["interkey"]["descriptor_bits"] == 288
    assert results["methods"]["scan-context"]["descriptor_bits"] == 480
    assert results["methods"]["brisk"]["descriptor_bits"] == 512
    assert results["methods"]["brisk-cv"]["descriptor_bits"] == 512
    assert results["meta"]["seeds"] == [0]
    assert results["data"]["07"]["intersections"] == 39  # the KITTI 00/07 map: 39 with either preset
    assert abs(results["data"]["07"]["distance_km"] - 0.69) < 0.03  # Table I: 0.69 km
    # The map-error floor: per sequence and frame-weighted, growing with K.
    floor = results["data"]["07"]
    assert 0.0 < floor["map_floor_2m"] <= floor["map_floor_5m"] <= floor["map_floor_10m"] <= 1.0
    assert results["map_floor"]["map_floor_2m"] == floor["map_floor_2m"]
    tables = (out / "tables.md").read_text()
    assert "published (real KITTI)" in tables
    assert "| OSM Context | simulated" in tables and "| OSM Context | published" in tables
    assert "InterKey (τ 50/288)" in tables and "chance (N / map intersections)" in tables
    assert "| map-error floor | simulated" in tables
    assert (out / "curves_07.png").is_file()


def test_benchmark_without_data_exits_2(tmp_path: Path) -> None:
    out = tmp_path / "bench"
    assert run_cli(["benchmark", "--data", tmp_path / "nowhere", "--sequences", "07", "--out", out]) == 2
    assert not out.exists()
    assert run_cli(["benchmark", "--data", tmp_path, "--sequences", "03", "--out", out]) == 2
