"""The localizer through its front door: a simulated drive through the embedded town, written in
the KITTI layout, localized with `interkey localize` against a database of the same OSM file, and
judged with `interkey evaluate`."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from clihelp import run_cli
from interkey.config import Config
from interkey.datasets.sim import SimulatedSequence
from interkey.lidar.keyframes import select_keyframes
from interkey.osm.read import read_map
from interkey.sim.export import write_kitti
from interkey.sim.town import write_town


@pytest.fixture(scope="module")
def drive(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("drive")
    town = write_town(root / "town.osm", seed=1)
    cfg = Config()
    data = read_map(town)
    seq = SimulatedSequence.random(data, 700.0, cfg.sim, name="drive")
    keyframes = select_keyframes(seq.odometry, cfg.keyframes)
    write_kitti(seq, root / "seq", keyframes=keyframes)
    db = root / "town.db"
    assert run_cli(["build-db", town, "-o", db]) == 0
    return {"root": root, "town": town, "seq": root / "seq", "db": db}


@pytest.fixture(scope="module")
def localized(drive: dict[str, Path]) -> Path:
    run = drive["root"] / "run"
    assert run_cli(["localize", "--db", drive["db"], "--sequence", drive["seq"], "--out", run]) == 0
    return run


def test_localize_writes_the_run_folder(localized: Path, drive: dict[str, Path]) -> None:
    names = sorted(p.name for p in localized.iterdir())
    assert names == ["config.yaml", "poses.txt", "queries.jsonl", "run.json", "trajectory.csv"]
    frames = len((drive["seq"] / "times.txt").read_text().split())
    poses = np.loadtxt(localized / "poses.txt", ndmin=2)
    assert poses.shape == (frames, 12)
    queries = [json.loads(line) for line in (localized / "queries.jsonl").read_text().splitlines()]
    described = [q for q in queries if q["candidates"]]
    assert len(described) >= 10
    assert all(len(q["candidates"]) == 10 for q in described)
    ranks = [c["rank"] for c in described[0]["candidates"]]
    assert ranks == list(range(1, 11))
    distances = [c["distance"] for c in described[0]["candidates"]]
    assert distances == sorted(distances)
    csv = (localized / "trajectory.csv").read_text().splitlines()
    assert csv[0] == "frame,time,x,y,lat,lon,yaw_deg,query,node_id"
    assert len(csv) == frames + 1
    # Frames with an estimate have a lat/lon on the town (around 49 N, 8.4 E).
    located = [line.split(",") for line in csv[1:] if line.split(",")[4]]
    assert located, "no frame was localized"
    assert all(48.9 < float(c[4]) < 49.1 and 8.3 < float(c[5]) < 8.5 for c in located)


def test_evaluate_retrieves_most_intersections_at_top1(localized: Path, drive: dict[str, Path]) -> None:
    report = drive["root"] / "report"
    assert run_cli(["evaluate", localized, "--sequence", drive["seq"], "--out", report]) == 0
    results = json.loads((report / "results.json").read_text())
    (seq_result,) = results["methods"]["interkey"]["sequences"].values()
    # The sanity floor of the issue: at least half of the queries that lie within 5 m of a map
    # intersection retrieve it at Top-1.
    assert seq_result["queries_near"] >= 10
    assert seq_result["recall_near_top1"] >= 0.5
    assert seq_result["recall_top10"] >= seq_result["recall_top1"]
    assert seq_result["frames"] == len((drive["seq"] / "times.txt").read_text().split())
    assert (report / "tables.md").is_file()
    assert any(p.suffix == ".png" for p in report.iterdir())


def test_bad_input_leaves_nothing_behind(drive: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "run"
    assert (
        run_cli(["localize", "--db", tmp_path / "missing.db", "--sequence", drive["seq"], "--out", out]) == 2
    )
    assert not out.exists()
    # A truncated scan in the middle of the sequence: the run fails with exit 2, writes nothing.
    broken = tmp_path / "seq"
    broken.mkdir()
    for p in drive["seq"].iterdir():
        if p.is_dir():
            (broken / p.name).mkdir()
            for f in sorted(p.iterdir()):
                (broken / p.name / f.name).write_bytes(f.read_bytes())
        else:
            (broken / p.name).write_bytes(p.read_bytes())
    scans = sorted((broken / "velodyne").iterdir())
    victim = scans[len(scans) // 2]
    victim.write_bytes(victim.read_bytes()[:-7])
    assert run_cli(["localize", "--db", drive["db"], "--sequence", broken, "--out", out]) == 2
    assert not out.exists()
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []


def test_prior_option_is_checked(drive: dict[str, Path], tmp_path: Path, capsys) -> None:
    out = tmp_path / "run"
    args = ["localize", "--db", drive["db"], "--sequence", drive["seq"], "--out", out]
    assert run_cli([*args, "--prior", "north"]) == 2
    assert "--prior" in capsys.readouterr().err
    # A prior without a radius in the configuration is refused, not silently ignored.
    assert run_cli([*args, "--prior", "49.0,8.4"]) == 2
    assert "prior_radius_m" in capsys.readouterr().err
    assert not out.exists()


def test_error_messages_are_printed_verbatim(tmp_path: Path, capsys) -> None:
    odd = tmp_path / "map[/x][bold].osm"
    assert run_cli(["build-db", odd, "-o", tmp_path / "db"]) == 2
    err = capsys.readouterr().err
    assert "[/x][bold]" in err and "Traceback" not in err
