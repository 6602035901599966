"""`interkey demo` end to end on a short drive: every output it promises is there and consistent."""

from __future__ import annotations

import json
from pathlib import Path

from clihelp import run_cli_capture
from interkey.database.ikdb import load_database


def test_demo_short_drive(tmp_path: Path, capsys) -> None:
    out = tmp_path / "demo"
    code, stdout, _ = run_cli_capture(["demo", "--out", out, "--length", 400, "--seed", 2], capsys)
    assert code == 0
    assert "Recall@TopN" in stdout and "published (real KITTI)" in stdout
    assert f"report with plots: {out / 'report'}" in stdout.replace("\n", "")
    results = json.loads((out / "report" / "results.json").read_text())
    assert set(results["methods"]) == {"interkey", "scan-context", "brisk"}
    assert results["config"]["sim"]["seed"] == 2
    db = load_database(out / "town.db")
    assert db.method == "interkey" and len(db) > 0
    run = json.loads((out / "run" / "run.json").read_text())
    assert run["method"] == "interkey" and run["frames"] == results["data"][run["sequence"]]["frames"]
    assert sorted(p.suffix for p in (out / "report").iterdir()).count(".png") >= 7
