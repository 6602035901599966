"""benchmarks/real_windows.py: the command it stands for, and a run on real 00 frames 0-2."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from benchmarks.real_windows import DEFAULT_WINDOWS, command, main, parse_args


def test_the_default_is_the_three_sweeps_of_00() -> None:
    argv = command(parse_args([]))
    assert argv[:2] == ["benchmark", "--real"]
    assert argv[argv.index("--windows") + 1] == DEFAULT_WINDOWS == "00:0-2"
    assert argv[argv.index("--seeds") + 1] == "0,1,2,3,4,5"


def test_all_windows_and_a_config_pass_through() -> None:
    argv = command(parse_args(["--windows", "all", "--config", "c.yaml", "--seeds", "0"]))
    assert "--windows" not in argv
    assert argv[argv.index("--config") + 1] == "c.yaml"
    assert argv[argv.index("--seeds") + 1] == "0"


def test_a_bad_window_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["--real", str(tmp_path), "--windows", "00:5-2", "--out", str(tmp_path / "out")])
    assert code == 2
    assert not (tmp_path / "out").exists()


def test_real_00_frames_0_to_2(shared_data: Path, tmp_path: Path) -> None:
    real = shared_data / "real_kitti" / "sequences"
    if not (real / "00" / "labels").is_dir():
        pytest.skip(f"no real labelled KITTI 00 scans under {real}")
    out = tmp_path / "rw"
    args = ["--real", str(real), "--data", str(shared_data), "--seeds", "0", "--out", str(out)]
    assert main([*args]) == 0
    records = json.loads((out / "real_windows.json").read_text())["records"]
    ik = [r for r in records if r["method"] == "interkey" and r["mode"] == "defaults"]
    assert {r["source"] for r in ik} == {"real", "sim"}
    real_ik = next(r for r in ik if r["source"] == "real")
    # The junction under the vehicle at frame 0 is the map's (1-2 m): found, first, accepted.
    assert real_ik["frames"] == [0, 1, 2]
    assert real_ik["near_m"] < 5.0
    assert real_ik["true_rank"] == 1 and real_ik["accepted"]
    assert real_ik["position_error_m"] < 2.0
