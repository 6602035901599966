"""Report tables and the results JSON."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from interkey.errors import InputFileError
from interkey.evaluation import published, report
from interkey.evaluation.metrics import LocalizationResult, matching_result

MATCHING = {
    "interkey": {
        "recall_top1": 0.5, "recall_top5": 0.75, "recall_top10": 0.9,
        "recall_near_top1": 0.6, "recall_near_top5": 0.8, "recall_near_top10": 1.0,
        "descriptor_bytes": 36, "queries": 40, "queries_near": 30,
    },
    "scan-context": {"recall_top1": 0.2534, "recall_top5": None, "recall_top10": 0.6,
                     "descriptor_bytes": 60, "queries": 40},
}  # fmt: skip


def _row(table: str, *cells: str) -> str:
    """The one Markdown row that starts with these cells."""
    start = "| " + " | ".join(cells) + " |"
    rows = [line for line in table.splitlines() if line.startswith(start)]
    assert len(rows) == 1, (start, table)
    return rows[0]


def test_table_matching_markdown():
    t = report.table_matching(MATCHING, near=True, label="simulated")
    assert _row(t, "InterKey", "simulated") == "| InterKey | simulated | 50.00 | 75.00 | 90.00 | 36 | 40 |"
    assert _row(t, "InterKey", "simulated, near queries").endswith("| 60.00 | 80.00 | 100.00 | - | 30 |")
    # 0.2534 -> 25.34 %, a missing value -> "-"
    assert (
        _row(t, "Scan Context", "simulated") == "| Scan Context | simulated | 25.34 | - | 60.00 | 60 | 40 |"
    )
    assert "near queries" not in _row(t, "Scan Context", "simulated")
    assert len([x for x in t.splitlines() if x.startswith("| Scan Context")]) == 2  # no near row
    # The paper's rows, labelled, in the paper's order (BRISK first although we lack it).
    assert (
        _row(t, "BRISK", "published (real KITTI)")
        == "| BRISK | published (real KITTI) | 16.73 | 31.38 | 42.00 | 64 | - |"
    )
    assert "| 67.81 | 86.09 | 90.70 | 36 |" in _row(t, "InterKey", "published (real KITTI)")
    lines = t.splitlines()
    assert lines.index(_row(t, "BRISK", "published (real KITTI)")) < lines.index(
        _row(t, "InterKey", "simulated")
    )


def test_table_matching_text_and_without_published():
    t = report.table_matching(MATCHING, fmt="text", published_rows=False, title=None)
    lines = t.splitlines()
    assert lines[0].split() == [
        "Method",
        "Source",
        "Top",
        "1",
        "Top",
        "5",
        "Top",
        "10",
        "Feature",
        "size",
        "[B]",
        "Queries",
    ]
    assert set(lines[1]) == {"-", " "}
    assert "67.81" not in t and "published" not in t
    ik = next(x for x in lines if x.startswith("InterKey"))
    assert ik.split() == ["InterKey", "this", "run", "50.00", "75.00", "90.00", "36", "40"]
    # Right-aligned numbers end in the same column as their header.
    assert lines[0].index("Queries") + len("Queries") == len(ik)


def test_table_matching_takes_result_objects():
    r = matching_result(np.zeros((2, 2)), np.array([[[1.0, 0.0]], [[9.0, 0.0]]]), np.zeros((2, 1)),
                        descriptor_bytes=36)  # fmt: skip
    t = report.table_matching({"interkey": r}, published_rows=False)
    assert "| InterKey | this run | 50.00 | 50.00 | 50.00 | 36 | 2 |" in t


def test_table_localization():
    loc = {
        "00": {"interkey": {"recall_2m": 0.1, "recall_5m": 0.5, "recall_10m": 0.9, "frames": 100}},
        "02": {"interkey": LocalizationResult({2.0: 0.05, 5.0: 0.2, 10.0: 0.4}, 300, 250, 4.0)},
    }
    t = report.table_localization(loc)
    header = t.splitlines()[2]
    assert header == "| Method | Source | K | 00 | 02 | 05 | 06 | 07 | 08 | 09 | 10 | Average |"
    # Frame-weighted average at 5 m: (0.5 * 100 + 0.2 * 300) / 400 = 27.50 %.
    assert (
        _row(t, "InterKey", "this run", "5 m")
        == "| InterKey | this run | 5 m | 50.00 | 20.00 | - | - | - | - | - | - | 27.50 |"
    )
    assert _row(t, "InterKey", "this run", "2 m").endswith("| 6.25 |")  # (10 + 15) / 400
    assert _row(t, "InterKey", "this run", "10 m").endswith("| 52.50 |")
    assert _row(t, "OSM Context", "published (real KITTI)", "5 m").endswith(
        "| 48.34 | 1.85 | 37.52 | 62.13 | 37.33 | 29.89 | 22.25 | 11.66 | 29.12 |"
    )
    assert _row(t, "BDF", "published (real KITTI)", "5 m").endswith("| 19.97 |")
    assert _row(t, "InterKey", "published (real KITTI)", "5 m").endswith("| 30.39 | 54.00 |")
    floor = {"00": {"map_floor_2m": 0.8, "frames": 100}, "02": {"map_floor_2m": 0.4, "frames": 300}}
    with_floor = report.table_localization(loc, radii=(2.0,), floor=floor)
    assert _row(with_floor, "map-error floor", "this run", "2 m").endswith(
        "| 80.00 | 40.00 | - | - | - | - | - | - | 50.00 |"  # (80 + 120) / 400
    )
    given = report.table_localization(loc, radii=(2.0,), floor=floor, floor_average={"map_floor_2m": 0.6})
    assert _row(given, "map-error floor", "this run", "2 m").endswith("| 60.00 |")
    plain = report.table_localization(loc, published_rows=False, radii=(5.0,), fmt="text", title=None)
    lines = plain.splitlines()
    assert lines[0].split() == ["Method", "Source", "K", "00", "02", "Average"]
    assert lines[2].split() == ["InterKey", "this", "run", "5", "m", "50.00", "20.00", "27.50"]
    assert len(lines) == 3


def test_table_data():
    t = report.table_data({"00": {"distance_km": 3.7012, "frames": 4541, "intersections": 40}})
    assert _row(t, "Traveled distance [km]", "this run").startswith(
        "| Traveled distance [km] | this run | 3.70 | - |"
    )
    assert _row(t, "#OSM intersection nodes", "published (real KITTI)") == (
        "| #OSM intersection nodes | published (real KITTI) | 39 | 45 | 37 | 37 | 39 | 28 | 42 | 42 |"
    )
    assert _row(t, "#LiDAR point clouds", "this run").startswith("| #LiDAR point clouds | this run | 4541 |")
    own = report.table_data({"town": {"frames": 12}}, published_rows=False, fmt="text", title=None)
    assert own.splitlines()[0].split() == ["Sequence", "Source", "town"]
    assert "#LiDAR point clouds      this run    12" in own.splitlines()


def test_render_table_checks_its_input():
    with pytest.raises(ValueError):
        report.render_table(["a", "b"], [["1"]])
    with pytest.raises(ValueError):
        report.render_table(["a"], [["1"]], fmt="html")  # type: ignore[arg-type]
    assert report.pct(None) == "-" and report.pct(math.nan) == "-" and report.pct(0.12345) == "12.35"


def test_published_constants_are_the_papers():
    assert published.TABLE_III["interkey"].recall_top1 == 67.81
    assert published.TABLE_III["brisk"].descriptor_bytes == 64
    assert published.TABLE_IV["bdf"].recall_5m["02"] == 1.16
    assert sum(p.frames for p in published.TABLE_I.values()) == 21028
    assert tuple(published.TABLE_I) == published.SEQUENCES
    assert published.display_name("scan-context") == "Scan Context" and published.display_name("x") == "x"


def test_write_results_json(tmp_path):
    r = LocalizationResult({5.0: math.nan}, frames=0, estimated=0, median_error_m=math.nan)
    path = tmp_path / "out" / "results.json"
    results = {"00": {"interkey": r}, "arr": np.array([1.5, np.nan]), "n": np.int64(3), 2.5: (True, None)}
    assert report.write_results_json(path, results) == path
    data = json.loads(path.read_text())
    assert data == {
        "00": {"interkey": {"recall_5m": None, "frames": 0, "estimated": 0, "median_error_m": None}},
        "arr": [1.5, None],
        "n": 3,
        "2.5": [True, None],
    }
    assert report.read_results_json(path) == data
    assert sorted(p.name for p in path.parent.iterdir()) == ["results.json"]  # no temporary left


def test_write_results_json_failures_leave_the_old_file(tmp_path):
    path = tmp_path / "results.json"
    path.write_text('{"old": 1}')
    with pytest.raises(TypeError):
        report.write_results_json(path, {"bad": object()})
    assert path.read_text() == '{"old": 1}'
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(InputFileError, match="cannot write"):
        report.write_results_json(blocker / "results.json", {})
    with pytest.raises(InputFileError, match="not valid JSON"):
        report.read_results_json(blocker)
    with pytest.raises(InputFileError, match="cannot read"):
        report.read_results_json(tmp_path / "missing.json")
