"""The segmenter: features with known answers, the exported trees against scikit-learn, model
file refusals, label maps, `interkey segment` and `--labels auto`."""

from __future__ import annotations

import functools
import json
import logging
import shutil
from pathlib import Path

import numpy as np
import pytest

from interkey.errors import InputFileError, InterkeyError
from interkey.segment import features as ft
from interkey.segment.classes import CLASS_IDS, class_index
from interkey.segment.label_maps import PRESETS, load_label_map, preset_path
from interkey.segment.model import (
    FORMAT_VERSION,
    NetModel,
    TreeModel,
    float32_at_most,
    load_model,
    manifest_path,
    save_model,
    shipped_model_path,
)
from test_cli_map import run

REAL = Path(__file__).resolve().parents[2] / "shared" / "data" / "real_kitti" / "sequences"
COL = {name: k for k, name in enumerate(ft.FEATURE_NAMES)}


def plane(n: int = 20000, z: float = -1.7, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    xy = rng.uniform(-30, 30, size=(n, 2))
    return np.column_stack([xy, np.full(n, z), rng.uniform(0, 1, n)]).astype(np.float32)


def wall(n: int = 5000, x: float = 10.0, seed: int = 1) -> np.ndarray:
    rng = np.random.default_rng(seed)
    y = rng.uniform(-10, 10, n)
    z = rng.uniform(-1.7, 4.0, n)
    return np.column_stack([np.full(n, x), y, z, rng.uniform(0, 1, n)]).astype(np.float32)


# -- features -------------------------------------------------------------------------------


def test_plane_is_ground_and_flat():
    f = ft.scan_features(plane())
    assert f.shape == (20000, len(ft.FEATURE_NAMES))
    assert np.all(np.abs(f[:, COL["h"]]) < 1e-4)
    assert np.all(np.abs(f[:, COL["ground_rel"]]) < 1e-4)
    shaped = f[:, COL["verticality_15"]] >= 0  # voxels of 3+ points
    assert shaped.mean() > 0.9
    assert np.all(f[shaped, COL["verticality_15"]] < 0.01)


def test_wall_is_vertical_and_tall_above_ground():
    pts = np.concatenate([plane(), wall()])
    f = ft.scan_features(pts)
    w = slice(20000, None)
    shaped = f[w, COL["verticality_15"]] >= 0
    assert np.median(f[w, COL["verticality_15"]][shaped]) > 0.99
    assert np.median(f[w, COL["col_max_h"]]) > 5.0
    # The wall does not lift the ground model: its base is at height ~0.
    low = f[w][f[w, COL["z"]] < -1.6]
    assert np.all(np.abs(low[:, COL["h"]]) < 0.15)


def test_bad_input_is_segmented_with_a_warning(caplog):
    with caplog.at_level(logging.WARNING, logger="interkey.segment.features"):
        f3 = ft.scan_features(plane(3000)[:, :3])
    assert f3.shape == (3000, len(ft.FEATURE_NAMES)) and np.all(f3[:, COL["remission"]] == 0)
    assert "no remission" in caplog.text
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="interkey.segment.features"):
        few = ft.scan_features(plane(12))
    assert few.shape[0] == 12 and "12 points" in caplog.text
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="interkey.segment.features"):
        ft.scan_features(plane(5000))
    assert "flat" in caplog.text
    bad = plane(2000)
    bad[::7] = np.nan
    assert np.isfinite(ft.scan_features(bad)).all()
    assert ft.scan_features(np.zeros((0, 4), np.float32)).shape == (0, len(ft.FEATURE_NAMES))


def test_rows_and_representatives_are_the_full_features():
    pts = np.concatenate([plane(), wall()])
    full = ft.scan_features(pts)
    rows = np.array([0, 17, 20000, 24999, 17])
    assert np.array_equal(ft.scan_features(pts, rows), full[rows])
    X, first, inverse = ft.representative_features(pts)
    assert np.array_equal(X, full[first])
    f2, i2 = ft.representatives(pts)
    assert np.array_equal(first, f2) and np.array_equal(inverse, i2)
    # Every point lies in its representative's 0.25 m voxel, and each voxel has one representative.
    cell = np.floor((pts[:, :3].astype(np.float64) + ft.EXTENT_M) / ft.REPRESENTATIVE_M)
    assert np.array_equal(cell, cell[first][inverse])
    assert len(np.unique(cell[first], axis=0)) == len(first)


def beam_scan(screen_x: float | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """An HDL-64-like sweep (one beam per range-image row, one shot per azimuth bin, at the bin
    centres) of a wall at x = 10 m (|azimuth| < 30 degrees) over a flat ground 1.73 m below; with
    ``screen_x``, a see-through screen at that x in front of the wall, hit by every other
    azimuth bin. Returns (N, 4) points, (N,) kinds (0 ground, 1 wall, 2 screen) and (N,) rows."""
    rows = np.arange(3, 68)
    el = np.radians(ft.BEAM_TOP_DEG - (rows + 0.5) * ft.BEAM_ROW_DEG)
    cols = np.arange(ft.BEAM_COLUMNS)
    az = (cols + 0.5) / ft.BEAM_COLUMNS * 2 * np.pi - np.pi
    E, A = np.meshgrid(el, az, indexing="ij")
    R, J = np.meshgrid(rows, cols, indexing="ij")
    d = np.stack([np.cos(E) * np.cos(A), np.cos(E) * np.sin(A), np.sin(E)], -1)
    t_ground = np.where(d[..., 2] < 0, -1.73 / np.minimum(d[..., 2], -1e-9), np.inf)
    on_wall = np.abs(A) < np.radians(30)
    t_wall = np.where(on_wall, 10.0 / d[..., 0], np.inf)
    t, kind = np.minimum(t_ground, t_wall), np.where(t_wall < t_ground, 1, 0)
    if screen_x is not None:
        t_screen = np.where(on_wall & (J % 2 == 0), screen_x / d[..., 0], np.inf)
        kind = np.where(t_screen < t, 2, kind)
        t = np.minimum(t, t_screen)
    keep = np.isfinite(t) & (t < 80)
    pts = d[keep] * t[keep][:, None]
    pts = np.column_stack([pts, np.full(len(pts), 0.3)]).astype(np.float32)
    return pts, kind[keep], R[keep]


def test_beam_features_tell_an_opaque_wall_from_a_screen():
    pts, kind, rows = beam_scan()
    f = ft.scan_features(pts)
    assert np.array_equal(f[:, COL["beam_valid"] :], ft.beam_features(pts))
    inner = (kind == 1) & (rows > 5) & (rows < 28) & (np.abs(np.arctan2(pts[:, 1], pts[:, 0])) < 0.4)
    wall_f = f[inner]
    assert len(wall_f) > 1000
    # An opaque plane: every neighbour pixel has a return, none far behind or in front.
    assert np.all(wall_f[:, COL["beam_valid"]] == 1.0)
    assert np.all(wall_f[:, COL["beam_behind"]] == 0) and np.all(wall_f[:, COL["beam_front"]] == 0)
    assert np.all(wall_f[:, COL["beam_roughness"]] < 0.01)
    assert np.all(wall_f[:, COL["beam_curvature_1"]] < 1e-3)
    # The beams above and below meet the wall at the same horizontal range.
    assert np.all(np.abs(wall_f[:, COL["beam_rho_up"]]) < 1e-3)
    assert np.all(np.abs(wall_f[:, COL["beam_rho_down"]]) < 1e-3)
    # On the ground the beam above lands farther out.
    ground = (kind == 0) & (np.hypot(pts[:, 0], pts[:, 1]) < 8) & (rows > 40) & (rows < 60)
    assert np.all(f[ground, COL["beam_rho_up"]] > 0.05) and np.all(f[ground, COL["beam_rho_down"]] > 0.05)
    # A screen hit by every other column: of its 24 neighbours, the 10 in the odd columns (+-1)
    # see the wall 5 m behind it.
    pts, kind, rows = beam_scan(screen_x=5.0)
    f = ft.scan_features(pts)
    scr = (kind == 2) & (rows > 5) & (rows < 45) & (np.abs(np.arctan2(pts[:, 1], pts[:, 0])) < 0.4)
    assert scr.sum() > 500
    np.testing.assert_allclose(f[scr, COL["beam_behind"]], 10 / 24, atol=1e-6)
    # Where both its row neighbours see the wall (above row 30; lower, the ground in front of
    # it), the range jumps by twice the screen's: a second difference of 2, clipped to 1.
    assert np.all(f[scr & (rows < 30), COL["beam_curvature_1"]] == 1.0)


def test_remission_spread_of_a_voxel():
    rng = np.random.default_rng(2)
    # One 0.5 m voxel of the grid (edges at -EXTENT_M + 0.5 k: 0.1 .. 0.6 m) with remission 0 and 1
    # alternating, another with a constant remission; a ground plane around them.
    a = rng.uniform(0.15, 0.55, size=(400, 3))
    b = rng.uniform(0.15, 0.55, size=(400, 3)) + np.array([2.0, 0.0, 0.0])
    alternating = np.column_stack([a, np.arange(400) % 2])
    inside = np.concatenate([alternating, np.column_stack([b, np.full(400, 0.4)])])
    pts = np.concatenate([plane(), inside.astype(np.float32)])
    f = ft.scan_features(pts)[20000:]
    np.testing.assert_allclose(f[:400, COL["remission_sd_05"]], 0.5, atol=1e-6)
    np.testing.assert_allclose(f[400:, COL["remission_sd_05"]], 0.0, atol=1e-6)


def test_context_vote_follows_the_neighbourhood():
    from interkey.segment.model import context_index

    # Three fine voxels in one 1.5 m context voxel, one alone in another (the grid's edges lie at
    # -EXTENT_M + 1.5 k: ..., -0.4, 1.1, ...).
    xyz = np.array([[0.0, 0.0, 0.0], [0.3, 0.2, 0.1], [0.5, 0.5, 0.5], [5.0, 5.0, 0.0]])
    scores = np.array([[0.0, 3.0], [0.0, 3.0], [0.5, 0.0], [0.5, 0.0]])
    weight = np.array([10, 10, 1, 1])
    assert context_index(scores, xyz, weight, mix=0.0).tolist() == [1, 1, 0, 0]
    assert context_index(scores, xyz, weight).tolist() == [1, 1, 1, 0]
    # With the outvoted voxel heavier than the others, its own class holds.
    assert context_index(scores, xyz, np.array([1, 1, 1000, 1])).tolist() == [1, 1, 0, 0]


def test_closed_form_shape_equals_eigh():
    rng = np.random.default_rng(5)
    for k in range(300):
        a = rng.normal(size=(3, 3)) * rng.uniform(0.01, 3, size=3)
        if k % 3 == 0:
            a[:, 2] *= 1e-3  # flat, as ground and walls are
        c = a @ a.T
        got = ft._shape(c[0, 0], c[0, 1], c[0, 2], c[1, 1], c[1, 2], c[2, 2])
        w, v = np.linalg.eigh(c)
        l3, l2, l1 = max(w[0], 0), max(w[1], 0), w[2]
        want = ((l1 - l2) / l1, (l2 - l3) / l1, l3 / l1, 1 - abs(v[2, 0]), abs(v[2, 2]))
        np.testing.assert_allclose(got, want, atol=1e-6)


def test_class_index_folds_and_ignores():
    raw = np.array([40, 60, 252, 0, 1, 81, 50 | (7 << 16)], dtype=np.uint32)
    assert class_index(raw).tolist() == [0, 0, 10, -1, -1, 11, 5]
    assert CLASS_IDS[[0, 5, 10, 11]].tolist() == [40, 50, 10, 99]


# -- the tree evaluator -----------------------------------------------------------------------


def tiny_model(n_classes: int = 4) -> tuple[TreeModel, object, np.ndarray]:
    sklearn = pytest.importorskip("sklearn.ensemble", reason="scikit-learn (the segment/test extra)")
    from interkey.segment.model import export_sklearn

    rng = np.random.default_rng(3)
    X = rng.normal(size=(3000, len(ft.FEATURE_NAMES))).astype(np.float32)
    y = (X[:, 0] > 0).astype(int) + 2 * (X[:, 3] + 0.5 * X[:, 5] > 0.3)
    y = y % n_classes
    clf = sklearn.HistGradientBoostingClassifier(max_iter=15, max_leaf_nodes=15, random_state=0).fit(X, y)
    return export_sklearn(clf, CLASS_IDS, {"test": True}), clf, X


@pytest.mark.parametrize("n_classes", [4, 2])
def test_trees_equal_sklearn_predict(n_classes):
    model, clf, X = tiny_model(n_classes)
    Xt = np.random.default_rng(9).normal(size=(4000, X.shape[1])).astype(np.float32)
    Xt = np.concatenate([Xt, X[:500]])  # values exactly at the thresholds' neighbourhood
    assert np.array_equal(model.predict_index(Xt), clf.predict(Xt))  # type: ignore[attr-defined]
    raw = clf._raw_predict(Xt.astype(np.float64))  # type: ignore[attr-defined]
    if n_classes > 2:
        np.testing.assert_allclose(model.scores(Xt), raw, atol=1e-4)


def test_float32_threshold_keeps_the_decision():
    t = np.array([0.1, 1 / 3, -2.5, 1e-8, 7.0])
    f = float32_at_most(t)
    for ti, fi in zip(t, f, strict=True):
        x = np.float32(ti)
        for v in (np.nextafter(x, np.float32(-1e9)), x, np.nextafter(x, np.float32(1e9))):
            assert (float(v) <= ti) == (v <= fi)


def test_model_file_round_trip_and_refusals(tmp_path):
    model, _, X = tiny_model()
    npz = tmp_path / "m.npz"
    save_model(model, npz)
    back = load_model(npz)
    assert np.array_equal(back.predict(X), model.predict(X))
    meta = json.loads(manifest_path(npz).read_text())
    assert meta["format_version"] == FORMAT_VERSION and len(meta["sha256"]) == 64

    with pytest.raises(InputFileError, match="not found") as e:
        load_model(tmp_path / "missing.npz")
    assert "missing.npz" in str(e.value)
    cut = tmp_path / "cut.npz"
    cut.write_bytes(npz.read_bytes()[:1000])
    shutil.copy(manifest_path(npz), manifest_path(cut))
    with pytest.raises(InputFileError, match="checksum") as e:
        load_model(cut)
    assert "cut.npz" in str(e.value)
    other = tmp_path / "other.npz"
    shutil.copy(npz, other)
    for version in (FORMAT_VERSION + 1, 1):  # 1: the trees-only layout before the kinds
        manifest_path(other).write_text(json.dumps(meta | {"format_version": version}))
        with pytest.raises(InputFileError, match="format version"):
            load_model(other)
    manifest_path(other).write_text(json.dumps(meta | {"features": ["z"]}))
    with pytest.raises(InputFileError, match="other features"):
        load_model(other)


def test_feature_tables_map_to_quantiles():
    from interkey.segment.model import feature_tables, map_features

    rng = np.random.default_rng(8)
    X = np.column_stack([
        rng.exponential(3.0, 20000),  # heavy tail
        np.where(rng.random(20000) < 0.3, -1.0, rng.random(20000)),  # a point mass (-1: no shape)
        np.full(20000, 2.0),  # constant
    ] + [rng.normal(size=20000)] * (len(ft.FEATURE_NAMES) - 3)).astype(np.float32)  # fmt: skip
    tables = feature_tables(X)
    Z = map_features(X, *tables)
    order = np.argsort(X[:, 0])
    assert np.all(np.diff(Z[order, 0]) >= 0)  # increasing
    # About uniform on [-1.7, 1.7]: the quantile, not the value, reaches the network.
    np.testing.assert_allclose(np.quantile(Z[:, 0], [0.1, 0.5, 0.9]), [-1.36, 0.0, 1.36], atol=0.05)
    assert np.ptp(Z[X[:, 1] == -1.0, 1]) == 0 and np.all(Z[:, 2] == 0)
    out = map_features(np.full((1, X.shape[1]), 1e9, np.float32), *tables)
    assert out[0, 0] == pytest.approx(1.7)  # beyond the table: its last value


@functools.cache
def tiny_net() -> tuple[NetModel, TreeModel, np.ndarray]:
    from interkey.segment.train import distil

    teacher, _, X = tiny_model()
    # The teacher scores points drawn like its training set: more of them than it was trained on.
    XS = np.random.default_rng(4).normal(size=(10000, X.shape[1])).astype(np.float32)
    return distil(teacher, XS, {"hidden": (32,), "max_iter": 40}), teacher, X


def test_distilled_net_follows_its_teacher_and_round_trips(tmp_path):
    net, teacher, X = tiny_net()
    assert net.kind == "mlp" and [w.shape for w in net.weights] == [(len(ft.FEATURE_NAMES), 32), (32, 4)]
    Xt = np.random.default_rng(11).normal(size=(3000, X.shape[1])).astype(np.float32)
    assert np.mean(net.predict_index(Xt) == teacher.predict_index(Xt)) > 0.9
    npz = tmp_path / "net.npz"
    save_model(net, npz)
    back = load_model(npz)
    assert isinstance(back, NetModel) and np.array_equal(back.predict(Xt), net.predict(Xt))
    meta = json.loads(manifest_path(npz).read_text())
    assert meta["kind"] == "mlp" and meta["layers"] == [32, 4]
    # The standardisation folded into the first layer is the network that was trained.
    assert back.scores(Xt).dtype == np.float32
    # Another kind, and arrays that do not chain, are refused naming the file.
    manifest_path(npz).write_text(json.dumps(meta | {"kind": "forest"}))
    with pytest.raises(InputFileError, match="kind 'forest'") as e:
        load_model(npz)
    assert "net.json" in str(e.value)
    arrays = net.arrays() | {"w1": np.zeros((31, 4), np.float32)}
    np.savez(npz, **arrays)
    from interkey.segment.model import sha256

    manifest_path(npz).write_text(json.dumps(meta | {"sha256": sha256(npz)}))
    with pytest.raises(InputFileError, match="inconsistent"):
        load_model(npz)


def test_shipped_model_loads_and_labels_a_scan():
    path = shipped_model_path()
    if not path.is_file():
        pytest.skip(f"{path}: not trained yet (make segmenter)")
    model = load_model(path)
    assert path.stat().st_size < 1e6 and model.kind in ("mlp", "trees")
    assert (path.parent / "LICENSE-segmenter.txt").is_file()
    labels = model.label_scan(np.concatenate([plane(), wall()]))
    assert set(np.unique(labels)) <= set(CLASS_IDS.tolist())


# -- label maps -------------------------------------------------------------------------------


@pytest.mark.parametrize("name", PRESETS)
def test_presets_load_and_cite_a_source(name):
    m = load_label_map(name)
    assert m.source.startswith("http")
    assert "http" in preset_path(name).read_text()
    if m.table is None:
        labels = np.array([40, 50 | (3 << 16)], dtype=np.uint32)
        assert np.array_equal(m.apply(labels), labels)
        return
    ids = np.flatnonzero(m.table >= 0)
    out = m.apply(ids.astype(np.uint32))
    raw = set(int(v) for v in out)
    assert raw <= {0, 1, 10, 11, 13, 15, 16, 18, 20, 30, 31, 32, 40, 44, 48, 49, 50, 51, 52, 60, 70, 71, 72,
                   80, 81, 99}  # fmt: skip
    assert 40 in raw and 50 in raw


def test_learning_preset_is_the_inverse_of_class_folding():
    m = load_label_map("semantickitti-learning")
    assert m.apply(np.array([9, 13, 11, 1, 0], dtype=np.uint32)).tolist() == [40, 50, 48, 10, 0]
    assert load_label_map("nuscenes-lidarseg").apply(np.array([24, 28, 26], np.uint32)).tolist() == [
        40,
        50,
        48,
    ]
    assert load_label_map("waymo").apply(np.array([18, 14, 22], np.uint32)).tolist() == [40, 50, 48]


def test_label_map_file_and_refusals(tmp_path):
    p = tmp_path / "mine.yaml"
    p.write_text("name: mine\nmap:\n  0: 0\n  1: 40\n  2: 50\n")
    m = load_label_map(p)
    assert m.apply(np.array([1, 2, 0], np.uint32)).tolist() == [40, 50, 0]
    with pytest.raises(InterkeyError, match="label id 7"):
        m.apply(np.array([7], np.uint32))
    with pytest.raises(InputFileError, match="not found"):
        load_label_map(tmp_path / "nope.yaml")
    p.write_text("map:\n  a: 40\n")
    with pytest.raises(InputFileError, match="integers"):
        load_label_map(p)
    p.write_text("- 1\n")
    with pytest.raises(InputFileError, match="not a label map"):
        load_label_map(p)


# -- sequences and the CLI ----------------------------------------------------------------------


def kitti_folder(root: Path, frames: int = 2, labels: bool = False) -> Path:
    """A tiny KITTI-layout folder of ground + wall scans (no labels unless asked)."""
    from interkey.formats import kitti as kf

    seq = root / "seq"
    (seq / "velodyne").mkdir(parents=True)
    for k in range(frames):
        pts = np.concatenate([plane(6000, seed=k), wall(2000, seed=k + 10)])
        pts.tofile(seq / "velodyne" / f"{k:06d}.bin")
        if labels:
            (seq / "labels").mkdir(exist_ok=True)
            np.zeros(len(pts), np.uint32).tofile(seq / "labels" / f"{k:06d}.label")
    (seq / "times.txt").write_text("".join(f"{0.1 * k:.6e}\n" for k in range(frames)))
    (seq / "calib.txt").write_text(kf.format_calib())
    eye = np.tile(np.eye(4), (frames, 1, 1))
    (seq / "poses.txt").write_text(kf.format_poses(eye))
    return seq


@pytest.fixture
def tiny_shipped(tmp_path, monkeypatch):
    """A tiny network standing in for the shipped one (the env var of --labels auto)."""
    model, _, _ = tiny_net()
    npz = tmp_path / "model" / "m.npz"
    save_model(model, npz)
    monkeypatch.setenv("INTERKEY_SEGMENTER_MODEL", str(npz))
    return npz


def test_labels_auto_on_a_sequence_without_labels(tmp_path, tiny_shipped):
    from interkey.datasets.readers import SequenceOptions, open_sequence

    seq_dir = kitti_folder(tmp_path)
    seq = open_sequence(seq_dir, options=SequenceOptions(labels=Path("auto"), odometry="ground-truth"))
    scan = seq.scan(1)
    assert scan.labels.dtype == np.uint32 and len(scan.labels) == 8000
    assert set(np.unique(scan.labels)) <= set(CLASS_IDS.tolist())
    assert len(seq) == 2 and seq.ground_truth is not None and seq.odometry.shape == (2, 4, 4)


def test_labels_auto_on_ply_scans_without_a_label_field(tmp_path, tiny_shipped):
    plyfile = pytest.importorskip("plyfile", reason="plyfile (the sensors/test extra)")
    from interkey.datasets.readers import SequenceOptions, open_sequence

    folder = tmp_path / "ply"
    folder.mkdir()
    for k in range(2):
        pts = np.concatenate([plane(3000, seed=k), wall(1000, seed=k)])
        v = np.zeros(len(pts), dtype=[("x", "f4"), ("y", "f4"), ("z", "f4"), ("intensity", "f4")])
        for i, name in enumerate(("x", "y", "z", "intensity")):
            v[name] = pts[:, i]
        plyfile.PlyData([plyfile.PlyElement.describe(v, "vertex")]).write(str(folder / f"{k:06d}.ply"))
    with pytest.raises(InterkeyError, match="label"):
        open_sequence(folder, options=SequenceOptions(odometry="from-scans")).scan(0)
    seq = open_sequence(folder, options=SequenceOptions(labels=Path("auto"), odometry="from-scans"))
    assert len(seq.scan(1).labels) == 4000
    assert set(np.unique(seq.scan(0).labels)) <= set(CLASS_IDS.tolist())


def test_label_map_on_a_sequence(tmp_path):
    from interkey.datasets.readers import SequenceOptions, open_sequence

    seq_dir = kitti_folder(tmp_path, labels=True)
    np.full(8000, 13, np.uint32).tofile(seq_dir / "labels" / "000000.label")
    opts = SequenceOptions(odometry="ground-truth", label_map="semantickitti-learning")
    assert np.all(open_sequence(seq_dir, options=opts).scan(0).labels == 50)


def test_cli_segment_writes_label_files(tmp_path, tiny_shipped, capsys):
    seq_dir = kitti_folder(tmp_path, frames=3)
    out = tmp_path / "labels_out"
    args = ["segment", "--sequence", str(seq_dir), "-o", str(out), "--model", str(tiny_shipped)]
    code, _, err = run(args, capsys)
    assert code == 0, err
    names = sorted(p.name for p in out.glob("*.label"))
    assert names == ["000000.label", "000001.label", "000002.label"]
    lab = np.fromfile(out / "000002.label", dtype=np.uint32)
    assert len(lab) == 8000 and set(np.unique(lab)) <= set(CLASS_IDS.tolist())
    # The labels read back as predicted labels of the sequence.
    from interkey.datasets.kitti import KittiSequence

    assert len(KittiSequence(seq_dir, labels_dir=out, odometry="ground-truth").scan(0).labels) == 8000
    # A broken model is one error line, and nothing is written.
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"nope")
    args = ["segment", "--sequence", str(seq_dir), "-o", str(tmp_path / "o2"), "--model", str(bad)]
    code, _, err = run(args, capsys)
    assert code == 2 and "bad.json" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "o2").exists()


@pytest.mark.skipif(not REAL.is_dir(), reason="needs ../shared/data/real_kitti (the labelled real scans)")
def test_shipped_model_on_a_real_scan():
    from interkey.formats import kitti as kf

    path = shipped_model_path()
    if not path.is_file():
        pytest.skip(f"{path}: not trained yet (make segmenter)")
    pts = kf.read_points(REAL / "00" / "velodyne" / "000000.bin")
    truth = class_index(kf.read_labels(REAL / "00" / "labels" / "000000.label"))
    pred = class_index(load_model(path).label_scan(pts))
    road = truth == 0
    # Trained on this scan: road must be found (a sanity check, not an evaluation).
    assert ((pred == 0) & road).sum() / ((pred == 0) | road).sum() > 0.8
