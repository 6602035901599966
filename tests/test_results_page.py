"""docs/results.md is generated from the benchmarks' output folders (``benchmarks.results_page``)."""

from __future__ import annotations

import json
from pathlib import Path

from benchmarks.results_page import headline_table, render, split_published

TABLE = """| Method | Source | Top 1 |
|:---|:---|---:|
| InterKey | simulated LiDAR | 92.45 |
| InterKey | published (real KITTI) | 67.81 |
| BRISK | simulated LiDAR | 91.30 |"""


def test_published_rows_get_a_table_of_their_own() -> None:
    lines = split_published(TABLE).splitlines()
    first = lines[: lines.index("")]
    assert first[2:] == ["| InterKey | simulated LiDAR | 92.45 |", "| BRISK | simulated LiDAR | 91.30 |"]
    second = lines[lines.index("") + 3 :]
    assert second[0] == first[0] and second[2:] == ["| InterKey | published (real KITTI) | 67.81 |"]


def test_the_page_keeps_real_and_simulated_apart(tmp_path: Path) -> None:
    sim, real = tmp_path / "sim", tmp_path / "real"
    sim.mkdir()
    real.mkdir()
    meta = {"date": "2026-12-24", "commit": "abc1234", "seeds": [0, 1, 2], "wall_s": 1800.0, "workers": 2}
    (sim / "results.json").write_text(json.dumps({"meta": meta}))
    (sim / "tables.md").write_text("**Recall@TopN (%)**\n\n" + TABLE + "\n")
    (real / "real_windows.json").write_text(
        json.dumps({"commit": "abc1234", "version": "0.1.0", "seeds": [0], "wall_s": 200.0})
    )
    (real / "real_windows.md").write_text("# Real KITTI windows\n\n```\n00 f0-9 defaults 1 A\n```\n")
    page = render(sim, real)
    real_at, sim_at = page.index("## Real KITTI scans"), page.index("## Simulated benchmark")
    assert real_at < sim_at and "00 f0-9 defaults 1 A" in page[real_at:sim_at]
    assert "--seeds 0,1,2 --workers 2" in page and "30 min" in page
    assert "### Recall@TopN (%)" in page[sim_at:]
    assert page.count("| InterKey | published (real KITTI) | 67.81 |") == 1


def test_the_readme_table_has_the_spread_over_the_seeds(tmp_path: Path) -> None:
    avg = {"recall_top1": 0.9245, "recall_top1_std": 0.0069, "recall_top10": 0.968, "recall_top10_std": 0.01}
    avg |= {
        "recall_2m": 0.9,
        "recall_2m_std": None,
        "recall_5m": 0.938,
        "recall_5m_std": 0.007,
        "queries": 2582.0,
    }
    loc = {"recall_top1": None, "recall_2m": 0.268, "recall_5m": 0.335, "recall_5m_std": 0.02, "queries": 0}
    methods = {"interkey": {"average": avg}, "osm-context": {"average": loc}}
    (tmp_path / "results.json").write_text(json.dumps({"methods": methods}))
    rows = headline_table(tmp_path).splitlines()
    assert rows[2] == "| InterKey | 92.5 ± 0.7 | 96.8 ± 1.0 | 90.0 | 93.8 ± 0.7 | 2582 |"
    assert rows[3] == "| OSM Context | – | – | 26.8 | 33.5 ± 2.0 | – |"
