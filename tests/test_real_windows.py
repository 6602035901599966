"""`interkey benchmark --real`: windows of labelled KITTI-layout scans, their records and pictures.

The known-answer case is a KITTI folder written from a simulated drive through the embedded town
(true labels), whose window at an intersection must be matched there and accepted, and the real
KITTI windows of ../shared/data where they are at hand."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from clihelp import run_cli_capture
from interkey.config import Config
from interkey.datasets.kitti import KittiSequence
from interkey.datasets.sim import SimulatedSequence
from interkey.errors import InterkeyError
from interkey.evaluation import accuracy
from interkey.evaluation import real_windows as rw
from interkey.geo import SE2, metric_to_pixel
from interkey.matching.match import Candidate
from interkey.osm.read import read_map
from interkey.sim.export import write_kitti
from interkey.sim.town import write_town
from interkey.track.register import MapGeometry
from interkey.types import Site
from interkey.viz.site_pair import resample

# ---------------------------------------------------------------------------------------------
# Windows: parsing, defaults, refusals
# ---------------------------------------------------------------------------------------------


def test_windows_parse_as_sequence_and_inclusive_frame_range() -> None:
    got = rw.parse_windows("00:0-2, 00:0-9,05:3-3")
    assert got == [
        rw.WindowSpec("00", (0, 1, 2)),
        rw.WindowSpec("00", tuple(range(10))),
        rw.WindowSpec("05", (3,)),
    ]
    assert got[1].label == "00 f0-9"


@pytest.mark.parametrize("text", ["00", "00:2", "00:3-1", ",", "00:a-b", "00:0-2;05:0-1"])
def test_bad_windows_are_refused_naming_the_part(text: str) -> None:
    with pytest.raises(InterkeyError, match="--windows"):
        rw.parse_windows(text)


def test_consecutive_runs() -> None:
    assert rw.consecutive_runs([5, 0, 1, 2, 9, 10]) == [(0, 1, 2), (5,), (9, 10)]
    assert rw.consecutive_runs([]) == []


def _fake_folder(root: Path, name: str, *, scans: list[int], labels: list[int], frames: int) -> Path:
    """A KITTI-layout folder with empty scan and label files (only their names are read here)."""
    folder = root / name
    (folder / "velodyne").mkdir(parents=True)
    (folder / "labels").mkdir()
    for k in scans:
        (folder / "velodyne" / f"{k:06d}.bin").write_bytes(b"")
    for k in labels:
        (folder / "labels" / f"{k:06d}.label").write_bytes(b"")
    (folder / "times.txt").write_text("".join(f"{0.1 * k:.1f}\n" for k in range(frames)))
    return folder


def test_default_windows_are_the_runs_of_labelled_frames(tmp_path: Path) -> None:
    # Frame 15 has a scan but no labels (as real 00's): no window; 20-21 a second run.
    _fake_folder(tmp_path, "00", scans=[0, 1, 2, 15, 20, 21], labels=[0, 1, 2, 20, 21], frames=30)
    _fake_folder(tmp_path, "05", scans=[3, 4], labels=[3, 4], frames=10)
    (tmp_path / "notes").mkdir()  # no velodyne/: not a sequence
    assert rw.default_windows(tmp_path) == [
        rw.WindowSpec("00", (0, 1, 2)),
        rw.WindowSpec("00", (20, 21)),
        rw.WindowSpec("05", (3, 4)),
    ]


def test_check_windows_names_the_missing_file(tmp_path: Path) -> None:
    folder = _fake_folder(tmp_path, "00", scans=[0, 1, 2, 4], labels=[0, 1, 2, 3], frames=5)
    rw.check_windows(tmp_path, [rw.WindowSpec("00", (0, 1, 2))])
    with pytest.raises(InterkeyError, match=r"000003\.bin: no scan for frame 3 of window 00 f2-3"):
        rw.check_windows(tmp_path, [rw.WindowSpec("00", (2, 3))])
    with pytest.raises(InterkeyError, match=r"000004\.label: no labels for frame 4"):
        rw.check_windows(tmp_path, [rw.WindowSpec("00", (4,))])
    with pytest.raises(
        InterkeyError, match=r"times\.txt: window 00 f3-7 ends at frame 7, but the sequence has 5"
    ):
        rw.check_windows(tmp_path, [rw.WindowSpec("00", (3, 4, 5, 6, 7))])
    with pytest.raises(InterkeyError, match="no such KITTI-layout sequence folder"):
        rw.check_windows(tmp_path, [rw.WindowSpec("02", (0,))])
    _fake_folder(tmp_path, "77", scans=[0], labels=[0], frames=1)
    with pytest.raises(InterkeyError, match="has no benchmark map"):
        rw.check_windows(tmp_path, [rw.WindowSpec("77", (0,))])
    rw.check_windows(tmp_path, [rw.WindowSpec("77", (0,))], benchmark_maps=False)
    assert folder.is_dir()


@pytest.mark.parametrize(
    ("windows", "message"),
    [
        ("00:0-3", "000003.bin: no scan for frame 3"),
        ("00:0-9", "ends at frame 9, but the sequence has 5 frames"),
        ("00:2-1", "ends before it starts"),
    ],
)
def test_the_command_refuses_a_bad_window_in_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], windows: str, message: str
) -> None:
    _fake_folder(tmp_path, "00", scans=[0, 1, 2], labels=[0, 1, 2], frames=5)
    out = tmp_path / "out"
    code, _, err = run_cli_capture(["benchmark", "--real", tmp_path, "--windows", windows, "-o", out], capsys)
    assert code == 2
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and message in lines[0]
    assert not out.exists()


def test_windows_and_map_need_real(capsys: pytest.CaptureFixture[str]) -> None:
    code, _, err = run_cli_capture(["benchmark", "--windows", "00:0-2"], capsys)
    assert code == 2 and "need --real DIR" in err


# ---------------------------------------------------------------------------------------------
# The figures of a record
# ---------------------------------------------------------------------------------------------


def _cands(*distances: int) -> list[Candidate]:
    return [
        Candidate(rank=k, index=k, node_id=100 + k, distance=d, xy=np.zeros(2), pose=SE2(0.0, 0.0, 0.0))
        for k, d in enumerate(distances, start=1)
    ]


def test_shares_are_distances_over_the_bits_and_the_margin_their_difference() -> None:
    assert rw.shares(_cands(20, 30, 44), 1, 200) == pytest.approx((0.10, 0.15, 0.05))
    # The true intersection third: the nearest other is the first candidate, a negative margin.
    assert rw.shares(_cands(20, 30, 44), 3, 200) == pytest.approx((0.22, 0.10, -0.12))
    assert rw.shares(_cands(20, 30), None, 200) == (None, None, None)
    assert rw.shares(_cands(20), 1, 200) == (pytest.approx(0.1), None, None)


def test_pose_errors_wrap_the_heading() -> None:
    err, yaw = rw.pose_errors(SE2(3.0, 4.0, np.radians(179.0)), np.array([0.0, 0.0, np.radians(-179.0)]))
    assert err == pytest.approx(5.0) and yaw == pytest.approx(2.0)
    assert rw.pose_errors(None, np.zeros(3)) == (None, None)


def _record(**kw: object) -> rw.WindowRecord:
    base: dict[str, object] = {
        "source": "real", "seed": None, "sequence": "00", "frames": (0, 1, 2), "method": "interkey",
        "mode": "defaults", "detected": True, "near_m": 1.0, "true_rank": 1, "accepted": True,
        "position_error_m": 0.5, "yaw_error_deg": 1.0, "true_share": 0.1, "rival_share": 0.2,
        "margin_share": 0.1,
    }  # fmt: skip
    base.update(kw)
    return rw.WindowRecord(**base)  # type: ignore[arg-type]


def test_records_keep_exactly_the_documented_keys() -> None:
    d = _record().to_dict()
    assert tuple(d) == rw.RECORD_KEYS
    assert d["frames"] == [0, 1, 2]
    json.dumps(d)


def test_sim_over_real_ratios_and_counts() -> None:
    records = [
        _record(true_share=0.10, margin_share=0.10),
        _record(source="sim", seed=0, true_share=0.20, margin_share=0.02),
        _record(source="sim", seed=1, true_share=0.30, margin_share=0.06),
        # A far window (no true answer) counts in neither ratio; its acceptance is counted.
        _record(sequence="06", near_m=20.0, true_rank=None, accepted=True, true_share=None),
        _record(sequence="05", true_rank=2, accepted=True, position_error_m=3.0),
    ]
    ratios = rw.sim_real_ratios(records)["interkey"]
    assert ratios["windows"] == 1
    assert ratios["true_share_ratio"] == pytest.approx(2.5)
    assert ratios["margin_ratio"] == pytest.approx(0.4)
    assert ratios["margin_diff"] == pytest.approx(-0.06)
    c = rw.counts(records, "defaults")["interkey"]
    assert c == {"near": 2, "top1": 1, "accepted_2m": 1, "far": 1, "far_accepted": 1}


def _site(road: np.ndarray, T: SE2, modality: str = "lidar") -> Site:
    return Site(
        road=road, building=np.zeros_like(road), resolution=0.5, position=np.zeros(2), T_ref_S=T,
        modality=modality,  # type: ignore[arg-type]
    )  # fmt: skip


def test_the_map_site_is_resampled_into_the_lidar_frame() -> None:
    m, res = 81, 0.5
    # A map pixel at (10, 4) m from the node at (100, 50), axes of G: at (110, 54) in G. The LiDAR
    # site frame sits at (106, 54), turned 90 degrees: the point lies 4 m to its right, (0, -4).
    road = np.zeros((m, m), bool)
    r, c = metric_to_pixel(np.array([[10.0, 4.0]]), m, res)[0].astype(int)
    road[r, c] = True
    map_site = _site(road, SE2(100.0, 50.0, 0.0), "map")
    lidar = _site(np.zeros((m, m), bool), SE2(0.0, 0.0, 0.0))
    T_G_Sl = SE2(106.0, 54.0, np.pi / 2)
    warped, _ = resample(map_site, map_site.T_ref_S, lidar, T_G_Sl)
    want = metric_to_pixel(T_G_Sl.inverse().apply(np.array([[110.0, 54.0]])), m, res)[0].astype(int)
    assert np.argwhere(warped).tolist() == [want.tolist()]
    assert T_G_Sl.inverse().apply(np.array([[110.0, 54.0]]))[0] == pytest.approx([0.0, -4.0])


# ---------------------------------------------------------------------------------------------
# A known answer: a simulated drive through the town, written as a KITTI folder
# ---------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def town_drive(tmp_path_factory: pytest.TempPathFactory) -> dict[str, object]:
    """A 200 m drive through the embedded town (true labels) written as KITTI folder ``00``
    with the 10 frames around its frame nearest an intersection, and the town's databases."""
    root = tmp_path_factory.mktemp("realwin")
    town = write_town(root / "town.osm", seed=1)
    cfg = Config()
    data = read_map(town)
    sim = dataclasses.replace(cfg.sim, label_error_scale=0.0)
    seq = SimulatedSequence.random(data, 200.0, sim, name="drive")
    bundle = accuracy.prepare_map(data, cfg, ("interkey", "scan-context", "brisk"))
    gt = accuracy.ground_truth_in(seq, bundle.projection)
    xy = bundle.intersections_xy
    dist = np.min(np.hypot(*(gt[:, None, :2] - xy[None]).transpose(2, 0, 1)), axis=1)
    k = int(np.argmin(dist))
    frames = tuple(range(max(0, k - 5), max(0, k - 5) + 10))
    write_kitti(seq, root / "seqs" / "00", keyframes=frames)
    return {"root": root, "town": town, "bundle": bundle, "data": data, "frames": frames, "cfg": cfg}


def test_a_window_at_a_town_intersection_is_matched_there(town_drive: dict[str, object]) -> None:
    root, frames, cfg = town_drive["root"], town_drive["frames"], town_drive["cfg"]
    assert isinstance(root, Path) and isinstance(cfg, Config)
    seq = KittiSequence(root / "seqs" / "00", odometry="ground-truth")
    spec = rw.WindowSpec("00", frames)  # type: ignore[arg-type]
    geometry = MapGeometry.build(town_drive["data"], cfg.register)  # type: ignore[arg-type]
    records = rw.window_records(
        seq, spec, town_drive["bundle"], geometry, cfg, mode="defaults", source="real", seed=None,  # type: ignore[arg-type]
        methods=("interkey", "scan-context", "brisk"),
    )  # fmt: skip
    assert [r.method for r in records] == ["interkey", "scan-context", "brisk"]
    ik = records[0]
    assert ik.detected and ik.near_m is not None and ik.near_m <= 5.0
    assert ik.true_rank == 1 and ik.accepted
    assert ik.position_error_m is not None and ik.position_error_m < 5.0
    assert ik.yaw_error_deg is not None and ik.yaw_error_deg < 5.0
    assert ik.true_share is not None and ik.rival_share is not None
    assert ik.margin_share == pytest.approx(ik.rival_share - ik.true_share, abs=1e-4)
    assert ik.margin_share > 0


def test_the_command_on_a_users_own_map_writes_records_and_pictures(
    town_drive: dict[str, object], capsys: pytest.CaptureFixture[str]
) -> None:
    root, frames = town_drive["root"], town_drive["frames"]
    assert isinstance(root, Path)
    out = root / "report"
    code, _, _ = run_cli_capture(
        ["-q", "benchmark", "--real", root / "seqs", "--map", town_drive["town"], "--methods",
         "interkey,brisk", "-o", out],
        capsys,
    )  # fmt: skip
    assert code == 0
    summary = json.loads((out / "real_windows.json").read_text())
    recs = summary["records"]
    # One record per method x mode, all from the real (here: exported) scans, no simulator.
    assert {(r["method"], r["mode"], r["source"]) for r in recs} == {
        (m, mode, "real") for m in ("interkey", "brisk") for mode in rw.MODES
    }
    assert all(tuple(r) == rw.RECORD_KEYS for r in recs)
    ik = next(r for r in recs if r["method"] == "interkey" and r["mode"] == "defaults")
    assert ik["frames"] == list(frames) and ik["true_rank"] == 1 and ik["accepted"]  # type: ignore[arg-type]
    name = f"00_f{frames[0]}-{frames[-1]}.png"  # type: ignore[index]
    png = (out / "windows" / name).read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 20_000
    assert "00 f" in (out / "real_windows.md").read_text()


# ---------------------------------------------------------------------------------------------
# The real KITTI windows
# ---------------------------------------------------------------------------------------------


def test_real_kitti_windows_are_found_and_judged(shared_data: Path) -> None:
    root = shared_data / "real_kitti" / "sequences"
    if not root.is_dir():
        pytest.skip(f"real KITTI scans not found at {root}")
    windows = rw.default_windows(root)
    assert rw.WindowSpec("00", tuple(range(10))) in windows  # frame 15 (no labels) is no window
    spec = rw.WindowSpec("00", (0, 1, 2))
    result = rw.run_windows(root, shared_data, [spec], Config(), methods=("interkey",), modes=("defaults",))
    (rec,) = result.records
    # Real 00's first junction: detected within 5 m of the map intersection and matched there.
    assert rec.source == "real" and rec.detected and rec.near
    assert rec.true_rank == 1 and rec.accepted
    assert rec.position_error_m is not None and rec.position_error_m < 2.0
