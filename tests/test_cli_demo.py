"""`interkey demo` end to end on a short drive: every output it promises is there and consistent."""

from __future__ import annotations

import json
import re
import shlex
from pathlib import Path

import numpy as np
import pytest

from clihelp import run_cli_capture
from interkey.database.ikdb import load_database
from interkey.evaluation.published import TABLE_IV


def test_demo_short_drive(tmp_path: Path, capsys, monkeypatch: pytest.MonkeyPatch) -> None:
    # Relative paths, as `make demo` prints them (out/demo): the command lines fit the terminal.
    monkeypatch.chdir(tmp_path)
    out = Path("demo")
    # A 400 m drive is one or two junctions: whether it gets a fix depends on the seed. Since the
    # segmentation errors are fixed in the world in 10 m regions (issue 35), seed 1's drive gets
    # none (73.6 % of its frames within 5 m before); seeds 0-5 give 31, 0, 0 (no junction), 18,
    # 71 and 35 %. Seed 4 is a drive that localizes, as the headline check below needs.
    code, stdout, _ = run_cli_capture(["demo", "--out", out, "--length", 400, "--seed", 4], capsys)
    assert code == 0
    lines = stdout.splitlines()
    assert max(len(line) for line in lines) <= 100, max(lines, key=len)
    results = json.loads((out / "report" / "results.json").read_text())
    assert set(results["methods"]) == {"interkey", "scan-context", "brisk", "brisk-cv"}
    assert results["config"]["sim"]["seed"] == 4
    ((name, ours),) = results["methods"]["interkey"]["sequences"].items()

    # The headline: the report's Recall@5 m and drive length, and the paper's Table IV average.
    headline = re.fullmatch(
        r"InterKey: ([0-9.]+) % of frames within 5 m on a simulated ([0-9.]+) km drive; "
        r"the paper: ([0-9.]+) % on real KITTI",
        lines[0],
    )
    assert headline, lines[0]
    assert float(headline[1]) == round(100.0 * ours["recall_5m"], 1) and ours["recall_5m"] > 0.3
    assert float(headline[2]) == round(results["data"][name]["distance_km"], 1) == 0.4
    assert float(headline[3]) == TABLE_IV["interkey"].average
    assert "Recall@TopN" in stdout and "published (real KITTI)" in stdout
    assert "Windows  Detected  Queries" in stdout
    assert f"report with plots: {out / 'report'}" in stdout

    db = load_database(out / "town.db")
    assert db.method == "interkey" and len(db) > 0
    run = json.loads((out / "run" / "run.json").read_text())
    assert run["method"] == "interkey" and run["frames"] == results["data"][name]["frames"]
    assert (run["windows"], run["detected"], run["queries"]) == (
        ours["windows"], ours["detected"], ours["queries"],
    )  # fmt: skip
    assert sorted(p.suffix for p in (out / "report").iterdir()).count(".png") >= 7

    # The sequence as `interkey sim` writes it, the evo files as `interkey evaluate` writes them,
    # and the two commands the demo ends with, which re-check the report from those files.
    assert (out / "sequence" / "interkey_export.json").is_file()
    assert len(list((out / "sequence" / "velodyne").glob("*.bin"))) > ours["windows"]
    assert (out / "report" / "evo" / "ground_truth.tum").is_file()
    assert (out / "report" / "evo" / "estimate.tum").is_file()
    evaluate, evo_ape = (shlex.split(line) for line in lines[-2:])
    recheck = out / "recheck"
    assert evaluate == ["interkey", "evaluate", str(out / "run"), "--sequence", str(out / "sequence"),
                        "-o", str(recheck)]  # fmt: skip
    assert evo_ape == ["evo_ape", "tum", str(recheck / "evo" / "ground_truth.tum"),
                       str(recheck / "evo" / "estimate.tum")]  # fmt: skip
    code, again, _ = run_cli_capture(evaluate[1:], capsys)
    assert code == 0
    rechecked = json.loads((recheck / "results.json").read_text())
    (theirs,) = rechecked["methods"]["interkey"]["sequences"].values()
    assert theirs["recall_5m"] == ours["recall_5m"]
    assert theirs["recall_top1"] == ours["recall_top1"]
    assert f"windows: {ours['windows']}, detected: {ours['detected']}, queries: {ours['queries']}" in again
    # The same poses, to the rounding of the sequence's and the run's text files (micrometres).
    for tum in ("ground_truth.tum", "estimate.tum"):
        mine, again_tum = np.loadtxt(out / "report" / "evo" / tum), np.loadtxt(recheck / "evo" / tum)
        assert mine.shape == again_tum.shape and len(mine) > 0
        assert np.allclose(mine, again_tum, rtol=0.0, atol=1e-5)
