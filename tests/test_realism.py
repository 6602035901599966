"""The realism comparison (interkey.evaluation.realism) and `interkey realism`: known answers on
synthetic points, file checks, and the command on the real KITTI frames where present."""

from __future__ import annotations

import json
import math
import shutil

import numpy as np
import pytest

from clihelp import run_cli_capture
from interkey.config import SimConfig
from interkey.datasets.sim import SimulatedSequence
from interkey.errors import InputFileError
from interkey.evaluation import realism
from interkey.osm.read import read_map
from interkey.sim.world.discrepancy import DISCREPANCY_KEYS, exact_map_config


def test_group_shares_sum_to_one_and_merge_ids():
    sem = np.array([40, 60, 44, 48, 50, 70, 71, 72, 10, 252, 0, 81], dtype=np.uint16)
    s = realism.group_shares(sem)
    assert s["road"] == pytest.approx(2 / 12)  # road and lane marking
    assert s["vegetation"] == pytest.approx(2 / 12)  # crowns and trunks
    assert s["car"] == pytest.approx(2 / 12)  # parked and moving cars
    assert s["other"] == pytest.approx(2 / 12)  # unlabelled and a traffic sign
    assert sum(s.values()) == pytest.approx(1.0)


def test_scan_stats_ranges_and_ground_hole():
    # Ground rings from 4 m out and a wall at 30 m; by label and, without labels, by height.
    r = np.repeat(np.arange(4.0, 24.0), 50)
    a = np.tile(np.linspace(-np.pi, np.pi, 50, endpoint=False), 20)
    ground = np.column_stack((r * np.cos(a), r * np.sin(a), np.full(len(r), -1.73)))
    wall = np.column_stack((np.full(100, 30.0), np.zeros(100), np.linspace(0, 5, 100)))
    pts = np.vstack((ground, wall))
    sem = np.concatenate((np.full(len(ground), 40), np.full(len(wall), 50))).astype(np.uint16)
    s = realism.scan_stats(pts, sem, sensor_height_m=1.73)
    assert s.points == 1100
    assert s.range_max_m == pytest.approx(30.0)
    assert s.ground_hole_m == pytest.approx(4.0)
    assert s.shares["building"] == pytest.approx(100 / 1100)
    unlabelled = realism.scan_stats(pts, None, sensor_height_m=1.73)
    assert unlabelled.shares is None
    assert unlabelled.ground_hole_m == pytest.approx(4.0)


def test_share_within_counts_points_near_the_other_set():
    a = np.array([[0.0, 0.0], [5.0, 0.0], [10.0, 0.0]])
    b = np.array([[0.5, 0.0], [10.0, 0.9]])
    assert realism.share_within(a, b) == pytest.approx(2 / 3)
    assert realism.share_within(a, np.zeros((0, 2))) == 0.0
    assert math.isnan(realism.share_within(np.zeros((0, 2)), b))


def test_best_shift_recovers_a_known_translation():
    rng = np.random.default_rng(0)
    # Two walls and a road patch: a shift is observable in both axes.
    wall = np.column_stack((rng.uniform(-20, 20, 3000), np.full(3000, 8.0)))
    side = np.column_stack((np.full(2000, 15.0), rng.uniform(-10, 10, 2000)))
    road = rng.uniform((-10, -3), (10, 3), size=(3000, 2))
    true = np.array([0.75, -0.5])
    fixed = [wall, np.vstack((road, side))]
    shift, score = realism.best_shift([f - true for f in fixed], fixed)
    np.testing.assert_allclose(shift, true, atol=1e-9)
    assert score > 0.99
    none, nan = realism.best_shift([np.zeros((0, 2))], [wall])
    assert math.isnan(nan) and not none.any()


def test_building_profile_bins_and_range_limit():
    # Points at 0.4 deg (bin 0), -0.4 deg (bin 0 too), 10.6 deg (bin 11) and one beyond 50 m.
    ang = np.radians([0.4, -0.4, 10.6, 20.0, 30.0])
    r = np.array([12.0, 9.0, 20.0, 55.0, 30.0])
    pts = np.column_stack((r * np.cos(ang), r * np.sin(ang), np.zeros(5)))
    sem = np.array([50, 50, 50, 50, 70], dtype=np.uint16)
    p = realism.building_profile(pts, sem)
    assert p.shape == (360,)
    assert p[0] == pytest.approx(9.0)
    assert p[11] == pytest.approx(20.0)
    assert p[20] == 0.0  # beyond 50 m
    assert p[30] == 0.0  # vegetation
    assert np.count_nonzero(p) == 2


def test_profile_agreement_known_answer():
    real = np.zeros((2, 360))
    sim = np.zeros((2, 360))
    real[0, :90] = 10.0
    sim[0, :45] = 11.0
    sim[0, 300:] = 5.0
    a = realism.profile_agreement(real, sim)
    assert a["frames"] == 2
    assert a["bins_with_building_real"] == pytest.approx(90 / 720)
    assert a["bins_with_building_sim"] == pytest.approx(105 / 720)
    assert a["bin_agreement"] == pytest.approx(1 - (45 + 60) / 720)
    assert a["range_diff_median_m"] == pytest.approx(1.0)


def test_transient_share_counts_sightings_of_one_sweep():
    """Five sweeps: a wall seen in every one of bins 0-9, a label that flickers on in bin 100 in
    sweep 2 only, and one that holds bin 200 for sweeps 1-2. Over sweeps 1-3 the wall gives 30
    sightings, bin 200 two (neither alone: each has the other beside it in time), bin 100 one that
    lasts one sweep."""
    p = np.zeros((5, 360))
    p[:, :10] = 8.0
    p[2, 100] = 20.0
    p[1:3, 200] = 15.0
    assert realism.transient_share(p) == pytest.approx(1 / 33)
    assert math.isnan(realism.transient_share(p[:2]))
    assert math.isnan(realism.transient_share(np.zeros((4, 360))))
    # Bins are not pooled: a sighting in the next bin one sweep earlier does not extend bin
    # 100's, and lasts one sweep itself.
    p[1, 101] = 20.0
    assert realism.transient_share(p) == pytest.approx(2 / 34)


def test_read_profiles_refuses_bad_files(tmp_path):
    good = tmp_path / "good.csv"
    good.write_text("\n".join(",".join(["0"] * 359 + ["12.5"]) for _ in range(3)) + "\n")
    assert realism.read_profiles(good, frames=3).shape == (3, 360)
    with pytest.raises(InputFileError, match="3 rows, but the sequence has 4 frames"):
        realism.read_profiles(good, frames=4)
    short = tmp_path / "short.csv"
    short.write_text(",".join(["1"] * 10) + "\n")
    with pytest.raises(InputFileError, match="line 1: 10 values, expected 360"):
        realism.read_profiles(short)
    bad = tmp_path / "bad.csv"
    bad.write_text(",".join(["x"] * 360) + "\n")
    with pytest.raises(InputFileError, match="not a number"):
        realism.read_profiles(bad)
    neg = tmp_path / "neg.csv"
    neg.write_text(",".join(["-1"] * 360) + "\n")
    with pytest.raises(InputFileError, match="non-negative"):
        realism.read_profiles(neg)


def test_scan_files_and_labels(tmp_path):
    with pytest.raises(InputFileError, match="no velodyne"):
        realism.scan_files(tmp_path)
    (tmp_path / "velodyne").mkdir()
    with pytest.raises(InputFileError, match="no scans"):
        realism.scan_files(tmp_path)
    np.zeros((5, 4), np.float32).tofile(tmp_path / "velodyne" / "000007.bin")
    np.zeros((5, 4), np.float32).tofile(tmp_path / "velodyne" / "3.bin")
    files = realism.scan_files(tmp_path)
    assert list(files) == [3, 7]
    pts, sem = realism.read_real_scan(files[7])
    assert pts.shape == (5, 4) and sem is None
    (tmp_path / "labels").mkdir()
    np.zeros(4, np.uint32).tofile(tmp_path / "labels" / "000007.label")
    with pytest.raises(InputFileError, match="4 labels for the 5 points"):
        realism.read_real_scan(files[7])
    np.zeros((5, 4), np.float32).tofile(tmp_path / "velodyne" / "scan.bin")
    with pytest.raises(InputFileError, match="not a frame index"):
        realism.scan_files(tmp_path)


def test_exact_map_config_turns_every_discrepancy_off():
    cfg = exact_map_config(SimConfig())
    for key in DISCREPANCY_KEYS:
        assert getattr(cfg, key) == 0
    assert cfg.label_error_scale == SimConfig().label_error_scale


def test_command_needs_something_to_compare(tmp_path, capsys):
    args = ["realism", tmp_path / "map.geojson", "--sequence", "00", "--out", tmp_path / "o"]
    code, _, err = run_cli_capture(args, capsys)
    assert code == 2
    assert "nothing to compare" in err


# ---------------------------------------------------------------------------------------------
# Real data
# ---------------------------------------------------------------------------------------------


def test_profile_of_the_simulator_agrees_with_itself(shared_data):
    """The simulator's own profiles, written as a "real" file, agree bin for bin."""
    data = read_map(shared_data / "osm" / "osm_context_geojson" / "kitti00_roads.geojson")
    seq = SimulatedSequence.kitti(data, shared_data, "07", SimConfig())
    own = np.zeros((len(seq), 360))
    for k in range(0, len(seq), 250):
        scan = seq.scan(k)
        own[k] = realism.building_profile(scan.points, scan.semantic)
    p = realism.compare_profiles(seq, own, step=250)
    assert p["frames"] == 5
    assert p["bin_agreement"] == 1.0
    assert p["range_diff_median_m"] == 0.0
    assert 0.2 < p["bins_with_building_sim"] < 1.0


def test_command_on_real_frames(shared_data, tmp_path, capsys):
    """One labelled and one unlabelled real frame through the command: the JSON layout, and
    the real scan's facts of SOURCES.md section 11."""
    src = shared_data / "real_kitti" / "sequences" / "00"
    scans = tmp_path / "scans"
    (scans / "velodyne").mkdir(parents=True)
    (scans / "labels").mkdir()
    for name in ("000000", "000003"):
        shutil.copy(src / "velodyne" / f"{name}.bin", scans / "velodyne")
    shutil.copy(src / "labels" / "000000.label", scans / "labels")
    out = tmp_path / "out"
    roads = shared_data / "osm" / "osm_context_geojson" / "kitti00_roads.geojson"
    code, stdout, err = run_cli_capture(
        ["realism", roads, "--sequence", "00", "--scans", scans, "--data", shared_data, "--out", out], capsys
    )
    assert code == 0, err
    assert "Real scans vs the simulator" in stdout
    res = json.loads((out / "realism.json").read_text())
    assert [f["frame"] for f in res["frames"]] == [0, 3]
    keys = {"points", "range_max_m", "range_median_m", "shares", "road_within_1m", "building_within_1m"}
    for f in res["frames"]:
        for side in ("real", "sim", "sim_exact_map"):
            assert keys <= set(f[side])
    real0 = res["frames"][0]["real"]
    assert real0["points"] == 124_668
    assert 79.0 < real0["range_max_m"] < 80.5
    assert 0.25 < real0["shares"]["road"] < 0.30
    assert 3.0 < real0["ground_hole_m"] < 4.5
    assert 0.0 <= res["frames"][0]["sim"]["road_within_1m"] <= 1.0
    assert res["frames"][1]["real"]["shares"] is None
    assert res["frames"][1]["sim"]["road_within_1m"] is None
    assert (out / "config.yaml").is_file() and (out / "tables.md").is_file()


def test_keyframe_shares_and_iou_without_errors_are_the_truth():
    """With the segmentation errors off, predicted shares equal the true ones and every present
    class has IoU 1."""
    import dataclasses

    from interkey.config import Config
    from test_sim_world import small_map

    cfg = dataclasses.replace(SimConfig(seed=4), label_error_scale=0.0, azimuth_resolution_deg=1.0)
    seq = SimulatedSequence.random(small_map(), 60.0, cfg)
    out = realism.keyframe_shares(seq, Config().keyframes)
    assert out["keyframes"] >= 5
    assert out["true"] == out["predicted"]
    assert 0.1 < out["true"]["road"] < 0.8 and sum(out["true"].values()) <= 1.0
    present = [lab for lab, v in out["iou"].items() if not math.isnan(v)]
    assert 40 in present and all(out["iou"][lab] == 1.0 for lab in present)


def test_command_profiles_and_classes(shared_data, tmp_path, capsys):
    """--profiles and --classes on 07 (sparse keyframes to keep it short): the JSON keys and tables."""
    import yaml

    cfg = tmp_path / "cfg.yaml"
    cfg.write_text(yaml.safe_dump({"keyframes": {"distance_m": 60.0, "heading_deg": 90.0}}))
    release = shared_data / "osm" / "osm_context_release"
    roads = shared_data / "osm" / "osm_context_geojson" / "kitti00_roads.geojson"
    out = tmp_path / "out"
    args = ["realism", roads, "--sequence", "07", "--profiles", release / "kitti07_lidar_descriptor.csv"]
    args += ["--step", "250", "--classes", "--data", shared_data, "--config", cfg, "--out", out]
    code, stdout, err = run_cli_capture(args, capsys)
    assert code == 0, err
    assert "Building-range profiles" in stdout and "RangeNet++ IoU" in stdout
    res = json.loads((out / "realism.json").read_text())
    p = res["profiles"]
    assert p["frames"] == 5 and p["step"] == 250
    assert set(p) >= {
        "bins_with_building_real",
        "bins_with_building_sim",
        "bin_agreement",
        "range_diff_median_m",
    }
    assert p["bins_with_building_real"] == pytest.approx(
        float(np.mean(realism.read_profiles(release / "kitti07_lidar_descriptor.csv")[::250] > 0))
    )
    classes = res["classes"]
    assert set(classes["true"]) == set(realism.SEMANTICKITTI_CLASSES)
    assert classes["semantickitti"]["road"] == pytest.approx(0.199, abs=0.001)


def test_profile_table_names_the_step_and_shows_the_one_sweep_share_only_for_consecutive_frames():
    p = {
        "frames": 4,
        "bins_with_building_real": 0.5,
        "bins_with_building_sim": 0.25,
        "bin_agreement": 0.75,
        "range_diff_median_m": 1.0,
        "step": 1,
        "transient_real": 0.0073,
        "transient_sim": float("nan"),
    }
    text = realism.table_profiles(p, fmt="markdown")
    assert "every frame" in text
    assert "| sightings lasting one sweep, real (%) | 0.73 |" in text
    assert "| sightings lasting one sweep, simulated (%) | - |" in text
    p.update(step=10, transient_real=None, transient_sim=None)
    text = realism.table_profiles(p, fmt="markdown")
    assert "every 10th frame" in text and "one sweep" not in text
    assert "every 2nd frame" in realism.table_profiles({**p, "step": 2}, fmt="markdown")
    assert "every 21st frame" in realism.table_profiles({**p, "step": 21}, fmt="markdown")
    assert "every 12th frame" in realism.table_profiles({**p, "step": 12}, fmt="markdown")
