"""The localizer through its front door: a simulated drive through the embedded town, written in
the KITTI layout, localized with `interkey localize` against a database of the same OSM file, and
judged with `interkey evaluate`."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from matplotlib.image import imread

from clihelp import run_cli, run_cli_capture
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
    # True labels: these tests check the commands' files and answers on a drive that localizes;
    # with RangeNet++-like errors (sim.label_error_scale 1) InterKey accepts 3 of 114 queries here
    # and localizes no frame (docs/simulator.md).
    sim = dataclasses.replace(cfg.sim, label_error_scale=0.0)
    seq = SimulatedSequence.random(data, 700.0, sim, name="drive")
    keyframes = select_keyframes(seq.odometry, cfg.keyframes)
    write_kitti(seq, root / "seq", keyframes=keyframes)
    db = root / "town.db"
    assert run_cli(["build-db", town, "-o", db]) == 0
    return {"root": root, "town": town, "seq": root / "seq", "db": db}


@pytest.fixture(scope="module")
def localize_stdout(drive: dict[str, Path]) -> str:
    run = drive["root"] / "run"
    code, stdout = _run_stdout(["localize", "--db", drive["db"], "--sequence", drive["seq"], "--out", run])
    assert code == 0
    return stdout


@pytest.fixture(scope="module")
def localized(localize_stdout: str, drive: dict[str, Path]) -> Path:
    return drive["root"] / "run"


def test_localize_writes_the_run_folder(localized: Path, drive: dict[str, Path]) -> None:
    names = sorted(p.name for p in localized.iterdir())
    assert names == [
        "config.yaml", "matches.geojson", "poses.txt", "poses_tum.txt", "queries.jsonl", "run.json",
        "trajectory.csv", "trajectory.geojson", "trajectory.gpx",
    ]  # fmt: skip
    frames = len((drive["seq"] / "times.txt").read_text().split())
    poses = np.loadtxt(localized / "poses.txt", ndmin=2)
    assert poses.shape == (frames, 12)
    queries = [json.loads(line) for line in (localized / "queries.jsonl").read_text().splitlines()]
    described = [q for q in queries if q["candidates"]]
    assert len(described) >= 10
    assert all(len(q["candidates"]) == 10 for q in described)
    ranks = [c["rank"] for c in described[0]["candidates"]]
    assert ranks == list(range(1, 11))
    # Geometric verification (the default): the candidates tried against the map come first, best
    # fit first; the untried follow in the descriptor's order. With the landmark memory (the
    # default) a query also lists what its intersection's earlier windows registered, so some
    # list more tried candidates than one window registers.
    registrations = Config().match.verify_registrations
    counts = []
    for q in described:
        tried = [c["fit"] for c in q["candidates"] if c["fit"] is not None]
        assert tried and tried == sorted(tried, reverse=True)
        assert all(c["fit"] is not None for c in q["candidates"][: len(tried)])
        untried = [c["distance"] for c in q["candidates"][len(tried) :]]
        assert untried == sorted(untried)
        counts.append(len(tried))
    assert min(counts) <= registrations < max(counts)
    csv = (localized / "trajectory.csv").read_text().splitlines()
    assert csv[0] == "frame,time,x,y,lat,lon,yaw_deg,query,node_id"
    assert len(csv) == frames + 1
    # Frames with an estimate have a lat/lon on the town (around 49 N, 8.4 E).
    located = [line.split(",") for line in csv[1:] if line.split(",")[4]]
    assert located, "no frame was localized"
    assert all(48.9 < float(c[4]) < 49.1 and 8.3 < float(c[5]) < 8.5 for c in located)


@pytest.fixture(scope="module")
def evaluated(localized: Path, drive: dict[str, Path]) -> dict[str, object]:
    report = drive["root"] / "report"
    code, stdout = _run_stdout(["evaluate", localized, "--sequence", drive["seq"], "-o", report])
    assert code == 0
    return {"report": report, "stdout": stdout}


def _run_stdout(args: list[object]) -> tuple[int, str]:
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        code = run_cli(args)
    return code, buf.getvalue()


def test_evaluate_retrieves_most_intersections_at_top1(evaluated: dict, drive: dict[str, Path]) -> None:
    report = evaluated["report"]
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
    # The tables of a user's run: its own sequence only, no paper rows, a label that says what ran.
    stdout = evaluated["stdout"]
    assert "published (real KITTI)" not in stdout and " 00 " not in stdout
    assert f"sequence seq, run {drive['root'] / 'run'}" in stdout


def test_evo_ape_reproduces_the_rmse(evaluated: dict) -> None:
    """`evo_ape tum evo/ground_truth.tum evo/estimate.tum`, no alignment, gives the position RMSE
    that `interkey evaluate` reports."""
    import re
    import subprocess
    import sys

    report = evaluated["report"]
    results = json.loads((report / "results.json").read_text())
    (seq_result,) = results["methods"]["interkey"]["sequences"].values()
    evo_ape = Path(sys.executable).with_name("evo_ape")
    res = subprocess.run(
        [str(evo_ape), "tum", "evo/ground_truth.tum", "evo/estimate.tum"],
        cwd=report, capture_output=True, text=True, check=True,
    )  # fmt: skip
    rmse = float(re.search(r"^\s*rmse\s+([0-9.eE+-]+)", res.stdout, re.MULTILINE).group(1))
    assert seq_result["position_rmse_m"] > 0
    assert rmse == pytest.approx(seq_result["position_rmse_m"], abs=1e-5)
    assert f"evo_ape tum {report / 'evo' / 'ground_truth.tum'}" in evaluated["stdout"]


def test_localize_evaluate_and_report_count_alike(localize_stdout: str, evaluated: dict) -> None:
    """One run: `localize`, `evaluate`, run.json and the report's results.json and tables give the
    same windows, detected windows and queries, in the same words (docs/evaluation.md)."""
    import re

    line = r"windows: (\d+), detected: (\d+), queries: (\d+)"
    localize = re.search(line, localize_stdout)
    evaluate = re.search(line, evaluated["stdout"])
    assert localize and evaluate and localize.groups() == evaluate.groups()
    windows, detected, queries = (int(v) for v in localize.groups())
    assert windows >= detected >= queries >= 10
    report = evaluated["report"]
    results = json.loads((report / "results.json").read_text())
    (seq_result,) = results["methods"]["interkey"]["sequences"].values()
    run = json.loads((report.parent / "run" / "run.json").read_text())
    for counts in (seq_result, run):
        assert (counts["windows"], counts["detected"], counts["queries"]) == (windows, detected, queries)
    row = re.search(rf"\| seq \| {windows} \| {detected} \| {queries} \|", (report / "tables.md").read_text())
    assert row, "the report's table of windows"


def test_frame_times_are_in_the_run_and_the_report(localized: Path, evaluated: dict) -> None:
    from geocheck import kinds, read_rfc7946

    def times(path: Path) -> dict[int, float]:
        frames = kinds(read_rfc7946(path), "frame")
        return {f["properties"]["frame"]: f["properties"]["time_s"] for f in frames}

    run = times(localized / "trajectory.geojson")
    assert run and all(isinstance(t, float) for t in run.values())
    assert times(evaluated["report"] / "trajectory_seq_interkey.geojson") == run


def test_run_and_report_maps_are_rfc7946_and_gpx(localized: Path, evaluated: dict) -> None:
    from geocheck import kinds, read_gpx, read_rfc7946

    csv = [line.split(",") for line in (localized / "trajectory.csv").read_text().splitlines()[1:]]
    located = [c for c in csv if c[4]]
    doc = read_rfc7946(localized / "trajectory.geojson")
    frames = kinds(doc, "frame")
    assert [f["properties"]["frame"] for f in frames] == [int(c[0]) for c in located]
    assert frames[0]["geometry"]["coordinates"] == [
        round(float(located[0][5]), 8),
        round(float(located[0][4]), 8),
    ]
    assert len(kinds(doc, "estimate")) == 1
    matches = read_rfc7946(localized / "matches.geojson")
    assert kinds(matches, "map intersection") and all(
        f["properties"]["true"] is None for f in matches["features"]
    )
    gpx = read_gpx(localized / "trajectory.gpx")
    assert sum(len(s.points) for s in gpx.tracks[0].segments) == len(located)
    # The report's files judge every frame and match.
    report = evaluated["report"]
    doc = read_rfc7946(report / "trajectory_seq_interkey.geojson")
    classes = {f["properties"]["error_class"] for f in kinds(doc, "frame")}
    assert classes and classes <= {"< 2 m", "2-5 m", "5-10 m", ">= 10 m"}
    assert len(kinds(doc, "ground truth")) == 1
    verdicts = [
        f["properties"]["true"] for f in kinds(read_rfc7946(report / "matches_seq_interkey.geojson"), "match")
    ]
    results = json.loads((report / "results.json").read_text())
    (seq_result,) = results["methods"]["interkey"]["sequences"].values()
    assert len(verdicts) == seq_result["queries"] and sum(verdicts) == round(
        seq_result["recall_top1"] * len(verdicts)
    )
    assert [t.name for t in read_gpx(report / "trajectory_seq_interkey.gpx").tracks] == [
        "estimate",
        "ground truth",
    ]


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
    # Latitude and longitude swapped: refused, with the reading that lies on the map.
    assert run_cli([*args, "--prior", "8.4,49.0"]) == 2
    err = capsys.readouterr().err
    assert "latitude and longitude look swapped" in err and "49,8.4 lies on the map" in err
    assert run_cli([*args, "--prior-radius", "500"]) == 2
    assert "needs --prior" in capsys.readouterr().err
    assert not out.exists()


def test_mistakes_that_localize_nothing_are_warned_about(
    drive: dict[str, Path], tmp_path: Path, capsys
) -> None:
    """A prior far from the map and odometry read in the wrong convention: the run completes
    (exit 0), and stderr says what is wrong at the start and at the end."""
    out = tmp_path / "run"
    code = run_cli(["localize", "--db", drive["db"], "--sequence", drive["seq"], "-o", out, "-q",
                    "--prior", "49.5,8.4", "--odometry-frame", "lidar"])  # fmt: skip
    captured = capsys.readouterr()
    assert code == 0 and captured.out.startswith("windows:")  # -q: no "run written" chatter
    err = captured.err
    assert "warning: --prior 49.5,8.4 is" in err and "farther than --prior-radius 1000 m" in err
    assert "odometry.txt: read in the lidar frame" in err and "it looks right in the camera frame" in err
    assert "warning: no frame was localized" in err and "it was read in the lidar frame" in err
    assert json.loads((out / "run.json").read_text())["localized_frames"] == 0


def test_error_messages_are_printed_verbatim(tmp_path: Path, capsys) -> None:
    odd = tmp_path / "map[/x][bold].osm"
    assert run_cli(["build-db", odd, "-o", tmp_path / "db"]) == 2
    err = capsys.readouterr().err
    assert "[/x][bold]" in err and "Traceback" not in err


@pytest.fixture(scope="module")
def osm_context_run(drive: dict[str, Path]) -> Path:
    run = drive["root"] / "run_osm_context"
    args = ["localize", "--method", "osm-context", "--map", drive["town"], "--sequence", drive["seq"]]
    assert run_cli([*args, "--out", run]) == 0
    return run


def test_osm_context_localizes_every_keyframe_on_the_map(
    osm_context_run: Path, drive: dict[str, Path]
) -> None:
    meta = json.loads((osm_context_run / "run.json").read_text())
    assert meta["method"] == "osm-context" and meta["database"] is None
    assert Path(meta["map"]) == drive["town"].resolve()
    assert (osm_context_run / "queries.jsonl").read_text() == ""  # no intersection queries
    frames = len((drive["seq"] / "times.txt").read_text().split())
    csv = [line.split(",") for line in (osm_context_run / "trajectory.csv").read_text().splitlines()[1:]]
    # Frame 0 is a keyframe: every frame has an estimate, from its latest keyframe.
    assert len(csv) == frames and all(c[2] for c in csv)
    keyframe = [int(c[7]) for c in csv]
    assert keyframe == sorted(keyframe) and keyframe[0] == 0

    report = drive["root"] / "report_osm_context"
    assert run_cli(["evaluate", osm_context_run, "--sequence", drive["seq"], "--out", report]) == 0
    results = json.loads((report / "results.json").read_text())
    (seq_result,) = results["methods"]["osm-context"]["sequences"].values()
    assert seq_result["queries"] == 0 and seq_result["recall_top1"] is None
    # The building ranges find the vehicle within 5 m far more often than chance: the town's pose
    # grid runs along some 20 km of road, of which a 5 m disk covers about 10 m (0.05 %).
    assert seq_result["recall_5m"] >= 0.1
    assert "OSM Context" in (report / "tables.md").read_text()


def test_osm_context_options_are_checked(drive: dict[str, Path], tmp_path: Path, capsys) -> None:
    out = tmp_path / "run"
    base = ["localize", "--sequence", drive["seq"], "--out", out]
    assert run_cli([*base, "--method", "osm-context"]) == 2
    assert "--map" in capsys.readouterr().err
    assert run_cli([*base, "--method", "osm-context", "--map", drive["town"], "--db", drive["db"]]) == 2
    assert run_cli([*base, "--method", "sift", "--db", drive["db"]]) == 2
    assert "unknown method" in capsys.readouterr().err
    assert run_cli([*base, "--method", "brisk", "--db", drive["db"]]) == 2  # the database holds interkey
    assert not out.exists()


def test_query_of_three_keyframes_at_a_junction(drive: dict[str, Path], tmp_path: Path, capsys) -> None:
    # Keyframes 46-48 (frames 315, 322, 329) of the drive pass a town intersection 1.2 m from the
    # middle one: the one window of these three scans retrieves it at rank 1 and places the
    # vehicle within 5 m.
    picture = tmp_path / "query.png"
    args = ["query", "--db", drive["db"], "--sequence", drive["seq"], "--frames", "315,322,329"]
    code, out, err = run_cli_capture([*args, "-o", picture], capsys)
    assert code == 0, err
    lines = _key_lines(out)
    assert "odometry" not in lines  # the export has its own odometry.txt
    assert "relaxed" not in lines  # three frames keep the building filter's three (few_frames_config)
    assert lines["window"].startswith("frames 315, 322, 329 (centre 322")
    table = [line.split() for line in out.splitlines() if line.startswith("  ")]
    assert [int(row[0]) for row in table if row[0].isdigit()] == list(range(1, 11))
    assert lines["true_rank"] == "1"
    assert float(lines["position_error_m"]) < 5.0
    assert lines["accepted"].startswith("yes")
    assert picture.stat().st_size > 10_000
    # Both panels in one frame and scale (viz.site_pair): the 12 x 6.6 in figure at 100 dpi.
    assert imread(picture).shape[:2] == (660, 1200)


def test_query_refuses_frames_without_scans(drive: dict[str, Path], capsys) -> None:
    base = ["query", "--db", drive["db"], "--sequence", drive["seq"]]
    code, _, err = run_cli_capture([*base, "--frames", "43,50,56"], capsys)
    assert code == 2 and "000043.bin" in err and "no scan" in err
    code, _, err = run_cli_capture([*base, "--frames", "3,3"], capsys)
    assert code == 2 and "distinct" in err
    code, _, err = run_cli_capture([*base, "--frames", "999999"], capsys)
    assert code == 2 and "beyond" in err


def test_query_on_the_real_frames(shared_data: Path, tmp_path: Path, capsys) -> None:
    # KITTI 00 frames 0-2 (SOURCES.md section 11) against the KITTI 00 OSM map: the folder has no
    # odometry.txt, so the ground truth is used (and said); the junction under the vehicle is
    # detected (the footprint fill) and retrieved.
    db = tmp_path / "kitti00.db"
    roads = shared_data / "osm" / "osm_context_geojson" / "kitti00_roads.geojson"
    assert run_cli(["build-db", roads, "-o", db]) == 0
    seq = shared_data / "real_kitti" / "sequences" / "00"
    picture = tmp_path / "real.png"
    args = ["query", "--db", db, "--sequence", seq, "--frames", "0,1,2", "-o", picture]
    code, out, err = run_cli_capture(args, capsys)
    assert code == 0, err
    lines = _key_lines(out)
    table = [line.split() for line in out.splitlines() if line.startswith("  ")]
    assert "using the ground truth as odometry" in lines["odometry"]
    x, y = (float(v.split()[1]) for v in lines["detected"].split(",")[:2])
    assert np.hypot(x, y) < 5.0
    # The map keypoint of the branch that OSM and the scans draw alike (describe.map_orientations:
    # every-branch, chosen on town drives) ranks the junction first, 0.6 m from the truth; with
    # parking not counted as road (lidar.road_labels) it is close enough (36 bits) and distinctive
    # enough to be accepted (with parking as road: 41 bits, refused by the ratio test).
    assert lines["true_rank"] == "1"
    assert float(lines["position_error_m"]) < 1.5
    assert lines["accepted"].startswith("yes")
    # Geometric verification (match.verify_geometry): the real window's centreline and building
    # points fit the map at the junction's implied pose (0.70 of them, from the keypoint of best
    # rough fit; one registration per intersection) far better than at any other intersection's
    # (0.45 at rank 2), so the fix passes verify_min_share (0.5) and verify_margin (0.2) with room.
    fit = float(lines["accepted"].split("fit ")[1].split()[0])
    fits = [float(row[-1]) for row in table if row[0].isdigit() and row[-1] != "-"]
    assert fits[0] == pytest.approx(fit, abs=0.005) and fit >= 0.65
    assert fit - max(fits[1:]) >= 0.2
    assert picture.is_file()


def _key_lines(out: str) -> dict[str, str]:
    """The ``key: value`` lines of a command's output (not the indented table rows)."""
    return dict(line.split(": ", 1) for line in out.splitlines() if ": " in line and not line.startswith(" "))
