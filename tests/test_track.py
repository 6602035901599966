"""Tracking between intersections (interkey.track): the registration of a window's imprint
points with the map, the Kalman filter of the alignment and the tracker over a drive, on
synthetic maps with known answers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from interkey.config import RegisterConfig
from interkey.geo import SE2
from interkey.pose import Fix, track
from interkey.track.filter import AlignmentState, correction_about, delta_between
from interkey.track.register import LineSamples, MapGeometry, ScanPoints, register
from interkey.track.tracker import Tracking, WindowScan, odometry_distance, track_registered

CFG = RegisterConfig()


def _geometry(roads: list[tuple[tuple[float, float], tuple[float, float]]], buildings=()) -> MapGeometry:
    def samples(segs):
        a = np.array([s[0] for s in segs], dtype=float).reshape(-1, 2)
        b = np.array([s[1] for s in segs], dtype=float).reshape(-1, 2)
        return LineSamples.from_segments(a, b, CFG.map_step_m)

    return MapGeometry(roads=samples(roads), buildings=samples(list(buildings)))


def _box(x0: float, y0: float, x1: float, y1: float) -> list[tuple[tuple[float, float], tuple[float, float]]]:
    c = [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]
    return [(c[i], c[(i + 1) % 4]) for i in range(4)]


# An L-shaped crossing (a road along x, one along y from its middle) with two blocks of houses.
L_ROADS = [((-200.0, 0.0), (200.0, 0.0)), ((0.0, 0.0), (0.0, 200.0))]
L_BUILDINGS = _box(8.0, 8.0, 30.0, 25.0) + _box(-40.0, 10.0, -12.0, 22.0) + _box(-25.0, -30.0, 5.0, -9.0)


def _seen_from(
    geometry: MapGeometry, T_G_Lc: SE2, rng: np.random.Generator, noise_m: float = 0.05
) -> ScanPoints:
    """What a window at the true pose ``T_G_Lc`` sees of the map: its samples within 40 m,
    in L_c, thinned to one per metre and with a little noise."""

    def near(lines: LineSamples) -> np.ndarray:
        xy = lines.xy[np.hypot(*(lines.xy - T_G_Lc.xy).T) <= 40.0][::2]
        return (
            T_G_Lc.inverse().apply(xy) + rng.normal(0.0, noise_m, xy.shape) if len(xy) else np.zeros((0, 2))
        )

    return ScanPoints(road=near(geometry.roads), building=near(geometry.buildings))


def _windows(geometry: MapGeometry, true: np.ndarray, centres: range, seed: int) -> tuple[WindowScan, ...]:
    """One window per centre frame of ``true`` (N, 3) poses, each seeing the map from its true pose
    (:func:`_seen_from`) and available 10 frames later; the noise drawn from ``seed``."""
    rng = np.random.default_rng(seed)
    return tuple(
        WindowScan(centre=c, available=c + 10, points=_seen_from(geometry, SE2(*true[c]), rng))
        for c in centres
    )


def test_line_samples_lie_on_their_segment_with_its_normal() -> None:
    s = LineSamples.from_segments(np.array([[0.0, 0.0]]), np.array([[3.0, 4.0]]), 0.5)
    assert len(s) == 11  # 5 m in steps of at most 0.5 m, both ends
    np.testing.assert_allclose(s.xy[0], [0, 0])
    np.testing.assert_allclose(s.xy[-1], [3, 4])
    np.testing.assert_allclose(s.normal, np.tile([-0.8, 0.6], (11, 1)))
    assert len(LineSamples.from_segments(np.array([[1.0, 1.0]]), np.array([[1.0, 1.0]]), 0.5)) == 0


@pytest.mark.parametrize("error", [SE2(1.5, -1.0, math.radians(2.0)), SE2(-2.0, 1.2, math.radians(-3.0))])
def test_registration_removes_a_known_drift_on_an_l_shaped_map(error: SE2) -> None:
    geometry = _geometry(L_ROADS, L_BUILDINGS)
    truth = SE2(-6.0, 0.4, math.radians(5.0))
    scan = _seen_from(geometry, truth, np.random.default_rng(0))
    predicted = error @ truth
    reg = register(scan, geometry, predicted, CFG)
    assert reg.ok, reg.reason
    fixed = reg.correction @ predicted
    assert math.hypot(fixed.x - truth.x, fixed.y - truth.y) < 0.15
    assert abs(math.degrees(fixed.yaw - truth.yaw)) < 0.3
    # The correction's parametrisation (about the predicted position) is the one the filter uses.
    np.testing.assert_allclose(correction_about(reg.delta, predicted.xy).matrix(), reg.correction.matrix())
    # Both directions are constrained at a crossing.
    w = np.linalg.eigvalsh(reg.information[:2, :2])
    assert w[0] > 0.2 * w[1]


def test_registration_on_a_straight_street_corrects_only_across_it() -> None:
    geometry = _geometry([((-300.0, 0.0), (300.0, 0.0))])
    truth = SE2(10.0, 0.0, 0.0)
    scan = _seen_from(geometry, truth, np.random.default_rng(1))
    predicted = SE2(11.5, 1.2, 0.0)  # 1.5 m ahead along the street, 1.2 m to its side
    reg = register(scan, geometry, predicted, CFG)
    assert reg.ok, reg.reason
    fixed = reg.correction @ predicted
    assert abs(fixed.y - truth.y) < 0.1  # across: removed
    assert abs(fixed.x - predicted.x) < 0.05  # along: nothing to see, left where it was
    w, v = np.linalg.eigh(reg.information)
    assert w[0] < 1e-6 * w[-1]  # the weakest direction of the fit ...
    assert abs(v[0, 0]) > 0.99  # ... is along the street (x)


def test_registration_refuses_too_few_points_and_a_too_large_correction() -> None:
    geometry = _geometry(L_ROADS, L_BUILDINGS)
    truth = SE2(0.0, 0.0, 0.0)
    scan = _seen_from(geometry, truth, np.random.default_rng(2))
    few = ScanPoints(road=scan.road[:10], building=np.zeros((0, 2)))
    assert register(few, geometry, truth, CFG).reason == "too few points"
    tight = RegisterConfig(max_correction_m=0.5)
    reg = register(scan, geometry, SE2(2.0, 1.5, 0.0) @ truth, tight)
    assert not reg.ok and reg.reason == "correction too large"
    assert reg.correction == SE2.identity()


def test_filter_update_moves_only_along_measured_directions() -> None:
    A = SE2(100.0, 50.0, 0.3)
    T = np.eye(4)
    state = AlignmentState.start(A, T, 0.0, np.array([2.0, 2.0, 0.05]))
    info = np.diag([0.0, 1e6, 0.0])  # measures y only, very precisely
    new, applied = state.update(np.array([3.0, -1.0, 0.02]), info)
    assert abs(applied[0]) < 1e-9 and abs(applied[2]) < 1e-9
    assert applied[1] == pytest.approx(-1.0, abs=1e-4)
    assert new.P[1, 1] < 1e-5 and new.P[0, 0] == pytest.approx(4.0)
    # delta_between is the inverse of correction_about about the first pose.
    a, b = SE2(1.0, 2.0, 0.1), SE2(3.0, -1.0, 0.4)
    np.testing.assert_allclose(
        (correction_about(delta_between(a, b), a.xy) @ a).matrix(), b.matrix(), atol=1e-12
    )


def _drive(n: int, step: float) -> tuple[np.ndarray, np.ndarray]:
    """True poses (N, 3) along the x road then up the y road of the L map, and a drifting
    odometry of them (N, 4, 4): 2 % scale and 0.02 degrees of heading per metre."""
    true = []
    for k in range(n):
        s = k * step
        true.append((-150.0 + s, 0.0, 0.0) if s < 150.0 else (0.0, s - 150.0, math.pi / 2))
    true = np.array(true)
    odo = np.zeros((n, 4, 4))
    pose = SE2(0.0, 0.0, 0.0)
    for k in range(n):
        if k:
            rel = SE2(*true[k - 1]).inverse() @ SE2(*true[k])
            rel = SE2(rel.x * 1.02, rel.y * 1.02, rel.yaw + math.radians(0.02) * step)
            pose = pose @ rel
        odo[k] = pose.matrix4()
    return true, odo


def test_tracker_keeps_the_pose_on_the_map_where_odometry_drifts() -> None:
    geometry = _geometry(L_ROADS, L_BUILDINGS)
    true, odo = _drive(280, 1.0)
    fix = Fix(query=0, centre=20, available=30, T_G_Lc=SE2(*true[20]))
    scans = _windows(geometry, true, range(20, 270, 5), seed=3)
    paper, _ = track([fix], odo)
    poses, source, stats = track_registered([fix], odo, Tracking(geometry, scans, CFG))
    err_paper = np.hypot(*(paper[:, :2] - true[:, :2]).T)
    err = np.hypot(*(poses[:, :2] - true[:, :2]).T)
    assert np.isnan(poses[:30]).all() and (source[30:] == 0).all()
    assert stats.applied > 30 and stats.lost == 0 and stats.misfit == 0
    # Frames 200.. are on the y road: across it (x) odometry alone drifts off the map, the
    # registered track stays on it; along it only the houses near the crossing constrain it, so
    # the error there grows again, but from a corrected start.
    across_paper = np.abs(paper[200:, 0] - true[200:, 0])
    across = np.abs(poses[200:, 0] - true[200:, 0])
    assert across_paper.max() > 3.0
    assert across.max() < 0.3
    assert np.nanmax(err[30:]) < 0.5 * np.nanmax(err_paper[30:])
    # Without registrations the tracker is the paper's odometry between fixes.
    alone, _, _ = track_registered([fix], odo, Tracking(geometry, (), CFG))
    np.testing.assert_allclose(alone[30:], paper[30:], atol=1e-9)


def test_tracker_restarts_on_a_fix_that_disagrees_and_fuses_one_that_agrees() -> None:
    geometry = _geometry(L_ROADS, L_BUILDINGS)
    true, odo = _drive(120, 1.0)
    first = Fix(query=0, centre=10, available=20, T_G_Lc=SE2(*true[10]))
    agreeing = Fix(query=1, centre=40, available=50, T_G_Lc=SE2(0.5, 0.0, 0.0) @ SE2(*true[40]))
    far = Fix(query=2, centre=70, available=80, T_G_Lc=SE2(30.0, 12.0, 0.0) @ SE2(*true[70]))
    _, source, stats = track_registered([first, agreeing, far], odo, Tracking(geometry, (), CFG))
    assert stats.fused == 1 and stats.restarts == 1
    assert (source[50:80] == 1).all() and (source[80:] == 2).all()


def test_odometry_distance() -> None:
    T = np.tile(np.eye(4), (3, 1, 1))
    T[1, :2, 3] = (3.0, 4.0)
    T[2, :2, 3] = (3.0, 10.0)
    np.testing.assert_allclose(odometry_distance(T), [0.0, 5.0, 11.0])


# --- Sequential verification on a repeated block pattern -------------------------------------

BLOCK = 100.0
GRID_JUNCTIONS = np.array([[x, 0.0] for x in np.arange(-200.0, 801.0, BLOCK)])


def _straight_drive(n: int) -> np.ndarray:
    """(N, 4, 4) odometry (exact: no drift) of a drive along y = 0 from x = -50, 1 m per frame."""
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, 0, 3] = -50.0 + np.arange(n)
    return T


def _detections_at_junctions(T: np.ndarray, step: int) -> list:
    """A window every ``step`` frames; it detects the nearest grid junction within 15 m."""
    from interkey.track.verify import Detection

    out = []
    for q, c in enumerate(range(0, len(T) - 10, step)):
        x = T[c, 0, 3]
        j = GRID_JUNCTIONS[np.argmin(np.abs(GRID_JUNCTIONS[:, 0] - x))]
        if abs(j[0] - x) <= 15.0:
            out.append(Detection(query=q, centre=c, available=c + 10, xy_O=j.copy()))
    return out


def _match(det, T: np.ndarray, shift_m: float) -> Fix:
    """The match of detection ``det`` to the map junction ``shift_m`` metres (along x) from the
    true one: the car placed that far off."""
    true = SE2.from_matrix(T[det.centre])
    return Fix(
        query=det.query, centre=det.centre, available=det.available, T_G_Lc=SE2(shift_m, 0.0, 0.0) @ true
    )


def test_landmarks_group_the_views_of_one_intersection() -> None:
    from interkey.track.verify import landmarks_of

    T = _straight_drive(400)
    dets = _detections_at_junctions(T, 5)
    labels = landmarks_of(dets, 10.0, 15)
    xs = np.array([d.xy_O[0] for d in dets])
    assert len(set(labels)) == len(set(xs)) == 4  # junctions 0, 100, 200, 300
    for lab in set(labels):
        assert len(set(xs[labels == lab])) == 1


def test_sequence_rejects_an_agreeing_false_fix_of_a_repeated_block_and_accepts_the_true_one() -> None:
    from interkey.config import LocalizeConfig
    from interkey.pose import consistent_fixes
    from interkey.track.tracker import odometry_distance
    from interkey.track.verify import verified_fixes

    T = _straight_drive(400)
    dets = _detections_at_junctions(T, 5)
    at = {x: [d for d in dets if d.xy_O[0] == x] for x in (0.0, 100.0, 200.0)}
    true_0 = [_match(d, T, 0.0) for d in at[0.0][:2]]
    false_100 = [_match(d, T, BLOCK) for d in at[100.0][:2]]  # one block ahead, seen twice
    true_200 = [_match(d, T, 0.0) for d in at[200.0][:1]]
    matches = true_0 + false_100 + true_200
    pairs = consistent_fixes(matches, T, min_agreeing=2, agree_m=5.0, agree_rad=math.radians(5.0), memory=10)
    assert false_100[1].query in {f.query for f in pairs}  # the pairwise check is fooled by the second
    cfg = LocalizeConfig(verification="sequence")
    got = {f.query for f in verified_fixes(matches, dets, T, GRID_JUNCTIONS, odometry_distance(T), cfg)}
    assert not got & {f.query for f in false_100}  # no other intersection agrees with it
    assert true_200[0].query in got  # the first intersection's matches confirm it
    assert not got & {f.query for f in true_0}  # nothing before them to confirm the first one
    # With the map's junctions alone (no hit needed): an alignment half a block off puts the
    # intersections seen before in the middle of blocks, the true one on junctions.
    half = [_match(d, T, BLOCK / 2) for d in at[200.0][:1]]
    lenient = LocalizeConfig(verification="sequence", min_hits=0, max_miss_share=0.34)
    assert not verified_fixes(half, dets, T, GRID_JUNCTIONS, odometry_distance(T), lenient)
    assert verified_fixes(true_200, dets, T, GRID_JUNCTIONS, odometry_distance(T), lenient) == true_200


def test_localize_frames_takes_the_configured_check_and_the_tracking() -> None:
    from interkey.config import LocalizeConfig
    from interkey.pipeline import localize_frames
    from interkey.query import QueryRecord

    T = _straight_drive(400)
    dets = _detections_at_junctions(T, 5)
    at = {x: [d for d in dets if d.xy_O[0] == x] for x in (0.0, 100.0, 200.0)}
    shifts = {0.0: 0.0, 100.0: BLOCK, 200.0: 0.0}  # the middle intersection matched a block ahead
    matched = {d.query: _match(d, T, shifts[x]) for x, ds in at.items() for d in ds[:2]}
    records = [
        QueryRecord(
            index=d.query, centre=d.centre, available=d.available, detected=d.xy_O - T[d.centre, :2, 3],
            accepted=d.query in matched, T_G_Lc=matched[d.query].T_G_Lc if d.query in matched else None,
        )
        for d in dets
    ]  # fmt: skip
    false_queries = {d.query for d in at[100.0][:2]}
    _, src_pairs = localize_frames(records, T, LocalizeConfig())
    _, src_seq = localize_frames(
        records, T, LocalizeConfig(verification="sequence"), junctions_xy=GRID_JUNCTIONS
    )
    assert set(src_pairs.tolist()) & false_queries
    assert not set(src_seq.tolist()) & false_queries
    assert set(src_seq.tolist()) - {-1} == {d.query for d in at[200.0][:2]}


def test_tracker_holds_back_one_disagreeing_fix_while_the_map_confirms_the_track() -> None:
    geometry = _geometry(L_ROADS, L_BUILDINGS)
    true, odo = _drive(140, 1.0)
    scans = _windows(geometry, true, range(10, 130, 5), seed=4)
    wrong = SE2(30.0, 12.0, 0.0)
    fixes = [
        Fix(query=0, centre=10, available=20, T_G_Lc=SE2(*true[10])),
        Fix(query=1, centre=50, available=60, T_G_Lc=wrong @ SE2(*true[50])),
        Fix(query=2, centre=55, available=65, T_G_Lc=wrong @ SE2(*true[55])),  # the same junction again
        Fix(query=3, centre=90, available=100, T_G_Lc=wrong @ SE2(*true[90])),  # another one agrees
    ]
    # The hold rule alone (lost_after 0: a track is never dropped for its misfits).
    at_once = RegisterConfig(restart_after_m=0.0, lost_after=0)
    _, src, stats = track_registered(fixes, odo, Tracking(geometry, scans, at_once))
    assert stats.restarts == 1 and (src[60:] != 0).all()  # the paper's rule: the first wrong fix wins
    _, src, stats = track_registered(
        fixes, odo, Tracking(geometry, scans, RegisterConfig(restart_after_m=20.0, lost_after=0))
    )
    assert stats.held == 2 and stats.restarts == 1
    assert (src[20:100] == 0).all() and (src[100:] == 3).all()
    # With the defaults the wrong track that the two agreeing fixes start is dropped once its
    # windows stop fitting the map.
    defaults = RegisterConfig(restart_after_m=20.0)
    _, src, stats = track_registered(fixes, odo, Tracking(geometry, scans, defaults))
    assert stats.held == 2 and stats.lost == 1 and (src[20:100] == 0).all()
    assert (src[100:] == 3).any() and (src[-10:] == -1).all()


def test_tracker_drops_a_track_whose_windows_stop_fitting_the_map() -> None:
    # A wrong first fix 60 m to the side of the x road: the windows' points (seen from the true
    # poses) find no map there, so after register.lost_after such windows the track is dropped
    # and there is no estimate until the true fix at frame 90 starts a new one.
    geometry = _geometry(L_ROADS, L_BUILDINGS)
    true, odo = _drive(140, 1.0)
    scans = _windows(geometry, true, range(10, 130, 5), seed=5)
    fixes = [
        Fix(query=0, centre=10, available=20, T_G_Lc=SE2(0.0, 60.0, 0.0) @ SE2(*true[10])),
        Fix(query=1, centre=90, available=100, T_G_Lc=SE2(*true[90])),
    ]
    _, src_kept, stats_kept = track_registered(
        fixes, odo, Tracking(geometry, scans, RegisterConfig(lost_after=0))
    )
    # Every window before the true fix misfits (16: centres 10 .. 85); the 8 after it fit.
    assert stats_kept.lost == 0 and stats_kept.misfit == 16 and stats_kept.applied == 8
    assert (src_kept[20:100] == 0).all()  # never dropped: 80 frames 60 m off
    poses, src, stats = track_registered(fixes, odo, Tracking(geometry, scans, RegisterConfig(lost_after=5)))
    assert stats.lost == 1
    # Windows centred at 10, 15, ... become available 10 frames later; the fifth misfit is the
    # window of frame 30, complete at frame 40.
    assert (src[20:40] == 0).all() and np.isnan(poses[40:100]).all() and (src[40:100] == -1).all()
    assert (src[100:] == 1).all()
    err = np.hypot(*(poses[100:, :2] - true[100:, :2]).T)
    assert err.max() < 1.0  # the true track is kept: its windows fit the map
    assert stats.applied > 0 and stats.misfit == 5


def test_map_geometry_is_absent_with_a_warning_when_the_database_map_is_gone(tmp_path, caplog) -> None:
    import logging
    from types import SimpleNamespace

    from interkey.config import Config
    from interkey.pipeline import map_geometry, tracking_for

    # A stand-in with the two members map_geometry reads: the map file is gone, so map_inputs
    # finds nothing (as Database.map_inputs does when no recorded file exists).
    db = SimpleNamespace(source=str(tmp_path / "gone.osm"), projection=None, map_inputs=lambda: None)
    with caplog.at_level(logging.WARNING):
        assert map_geometry(None, db, Config()) is None
    assert "gone.osm" in caplog.text and "not at hand" in caplog.text
    off = Config().replace(register=RegisterConfig(enabled=False))
    assert map_geometry(None, db, off) is None  # nothing asked for: no map read, no warning
    assert tracking_for([], _geometry(L_ROADS), off.register) is None
