"""Figures over several seeds (evaluation.spread), the job runner (evaluation.parallel) and the
benchmark's seed options."""

from __future__ import annotations

import dataclasses
import math

import pytest

from clihelp import run_cli_capture
from interkey.cli.eval_cmds import parse_seeds, worker_count
from interkey.config import Config, MatchConfig, SimConfig
from interkey.errors import InterkeyError
from interkey.evaluation import report
from interkey.evaluation.accuracy import chance_levels, method_label
from interkey.evaluation.parallel import map_jobs
from interkey.evaluation.spread import aggregate, mean_std


def test_mean_and_sample_std_skip_missing_values():
    assert mean_std([1.0, 3.0]) == pytest.approx((2.0, math.sqrt(2.0)))
    assert mean_std([0.5, None, float("nan")]) == (0.5, None)  # one value: no spread
    m, s = mean_std([None])
    assert math.isnan(m) and s is None


def test_aggregate_keeps_the_shape_and_adds_std_beside_every_figure():
    seeds = [
        {"a": 1.0, "n": 4, "b": {"c": 0.2, "k": 7}, "l": [1.0, 2.0], "s": "x", "pr": [1, 2, 3]},
        {"a": 3.0, "n": 6, "b": {"c": 0.4, "k": 7}, "l": [3.0, 4.0], "s": "y", "pr": [1]},
    ]
    out = aggregate(seeds)
    assert out["a"] == 2.0 and out["a_std"] == pytest.approx(math.sqrt(2.0))
    assert out["n"] == 5.0 and out["n_std"] == pytest.approx(math.sqrt(2.0))
    assert out["b"]["c"] == pytest.approx(0.3) and out["b"]["c_std"] == pytest.approx(0.1414, abs=1e-4)
    assert out["b"]["k"] == 7 and isinstance(out["b"]["k"], int) and out["b"]["k_std"] == 0.0
    assert out["l"] == [2.0, 3.0] and out["l_std"] == pytest.approx([math.sqrt(2.0)] * 2)
    assert out["s"] == "x" and "s_std" not in out
    assert out["pr"] == [1, 2, 3] and "pr_std" not in out  # curves of differing length: the first
    one = aggregate(seeds[:1])
    assert one["a"] == 1.0 and one["a_std"] is None


def test_map_jobs_runs_in_order_here_and_on_workers():
    assert map_jobs(pow, [2, 3, 4], workers=1, shared={"exp": 3}) == [8, 27, 64]
    # On workers, with configuration dataclasses as jobs, shared values and results (Dask looks
    # into dataclasses and dicts it is handed; the shared values must arrive as they were).
    done = []
    jobs = [Config(), Config().replace(sim=SimConfig(seed=5))]
    shared = {"match": MatchConfig(threshold=7), "lidar": Config().lidar}
    out = map_jobs(
        dataclasses.replace, jobs, workers=2, shared=shared, progress=lambda d, t: done.append((d, t))
    )
    assert [c.match.threshold for c in out] == [7, 7] and [c.sim.seed for c in out] == [0, 5]
    assert all(isinstance(c, Config) for c in out) and done[-1] == (2, 2)
    # Two shared dicts with the same keys stay apart (Dask keys scattered dicts by their keys).
    by_seq = {"07": {"interkey": {"recall_5m": 0.25, "frames": 10}}}
    shared2 = {"names": {"interkey": "X"}, "averages": {"interkey": {"recall_5m": 0.5}}, "radii": (5.0,)}
    here = map_jobs(report.table_localization, [by_seq, by_seq], workers=1, shared=shared2)
    there = map_jobs(report.table_localization, [by_seq, by_seq], workers=2, shared=shared2)
    assert there == here and "| X | this run | 5 m | 25.00 |" in here[0] and "| 50.00 |" in here[0]


def test_seed_and_worker_options():
    assert parse_seeds(None, 7) == [7]
    assert parse_seeds("0,1,2", 7) == [0, 1, 2]
    for bad in ("0,0", "a", "-1", ","):
        with pytest.raises(InterkeyError, match="--seeds"):
            parse_seeds(bad, 0)
    assert worker_count(4, 3) == 3 and worker_count(1, 24) == 1 and worker_count(0, 1) == 1


def test_benchmark_refuses_bad_seeds_before_any_work(tmp_path, capsys):
    code, _, err = run_cli_capture(["benchmark", "--seeds", "1,x", "--out", tmp_path / "b"], capsys)
    assert code == 2 and "--seeds" in err and not (tmp_path / "b").exists()


def test_chance_levels_and_threshold_labels():
    assert chance_levels(13) == pytest.approx(
        {"chance_top1": 1 / 13, "chance_top5": 5 / 13, "chance_top10": 10 / 13}
    )
    assert chance_levels(4)["chance_top5"] == 1.0  # never above 1
    assert (
        method_label("scan-context", {"threshold": 97, "descriptor_bits": 480}) == "Scan Context (τ 97/480)"
    )
    assert method_label("osm-context", {}) == "OSM Context"  # no threshold: the plain name


def test_tables_print_spread_chance_and_thresholds():
    avg = {
        "recall_top1": 0.5, "recall_top1_std": 0.01, "recall_top5": 0.6, "recall_top5_std": None,
        "recall_top10": 0.7, "descriptor_bytes": 36, "queries": 10, "recall_5m": 0.4, "recall_5m_std": 0.02,
    }  # fmt: skip
    t = report.table_matching(
        {"interkey": avg}, published_rows=False, names={"interkey": "InterKey (τ 50/288)"},
        chance={"chance_top1": 0.1, "chance_top5": 0.5, "chance_top10": 1.0},
    )  # fmt: skip
    row = next(line for line in t.splitlines() if line.startswith("| InterKey (τ 50/288)"))
    assert "| 50.00 ± 1.00 | 60.00 | 70.00 |" in row
    assert "| chance (N / map intersections) | this run | 10.00 | 50.00 | 100.00 |" in t
    by_seq = {"09": {"interkey": {**avg, "frames": 100}}, "10": {"interkey": {**avg, "frames": 300}}}
    loc = report.table_localization(by_seq, published_rows=False, radii=(5.0,), averages={"interkey": avg})
    assert "| 40.00 ± 2.00 | 40.00 ± 2.00 | 40.00 ± 2.00 |" in loc
    chance = {"09": chance_levels(13), "10": chance_levels(13)}
    per = report.table_matching_by_sequence(by_seq, chance_by_seq=chance)
    assert "| chance (N / map intersections) | map | Top 10 | 76.92 | 76.92 | 76.92 |" in per
    assert "near share" not in per  # results without near counts get no ceiling row


def test_per_sequence_table_ends_with_each_methods_near_share():
    # 09: 8 of 10 queries near a map intersection, 10: 30 of 40; seeds spread the second.
    by_seq = {
        "09": {"interkey": {"recall_top1": 0.7, "near_share": 0.8}, "brisk": {"recall_top1": 0.6}},
        "10": {"interkey": {"recall_top1": 0.7, "near_share": 0.75, "near_share_std": 0.05}},
    }
    per = report.table_matching_by_sequence(by_seq)
    lines = per.splitlines()
    row = _line(lines, "| InterKey | this run | near share (ceiling) |")
    assert row.endswith("| 80.00 | 75.00 ± 5.00 | 77.50 |")  # plain mean over sequences
    assert lines.index(row) > lines.index(_line(lines, "| InterKey | this run | Top 10 |"))
    assert not any(x.startswith("| BRISK | this run | near share") for x in lines)  # no counts, no row
    given = report.table_matching_by_sequence(
        by_seq, averages={"interkey": {"recall_top1": 0.7, "near_share": 0.77, "near_share_std": 0.01}}
    )
    assert _line(given.splitlines(), "| InterKey | this run | near share").endswith("| 77.00 ± 1.00 |")


def _line(lines: list[str], start: str) -> str:
    (hit,) = [x for x in lines if x.startswith(start)]
    return hit
