"""Exact top-N retrieval, tie order, priors, the decision rule and candidate poses."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from interkey.config import Config
from interkey.database.ikdb import Database
from interkey.describe.hamming import HammingIndex
from interkey.errors import DatabaseError, InterkeyError
from interkey.matching.match import Candidate, Matcher, accept, building_shifts, yaw_turns
from synthetic import default_buildings, keypoint_database, synthetic_site


def _db(
    bits: np.ndarray, method: str = "interkey", xy: np.ndarray | None = None, yaw=None, config=None
) -> Database:
    n = len(bits)
    xy = np.column_stack((np.arange(n, dtype=float) * 10.0, np.zeros(n))) if xy is None else xy
    return keypoint_database(
        bits,
        xy=xy,
        yaw=np.zeros(n) if yaw is None else yaw,
        node_ids=np.arange(100, 100 + n),
        method=method,
        config=config,
    )


def test_hamming_index_matches_bytewise_popcount():
    rng = np.random.default_rng(0)
    for nbytes in (36, 60, 64, 5):
        db = rng.integers(0, 256, (257, nbytes), dtype=np.uint8)
        q = rng.integers(0, 256, nbytes, dtype=np.uint8)
        ref = np.bitwise_count(db ^ q).sum(axis=1)
        assert np.array_equal(HammingIndex(db).distances(q), ref)
    with pytest.raises(InterkeyError, match="query has 60 bytes, the database descriptors have 36 bytes"):
        HammingIndex(np.zeros((3, 36), np.uint8)).distances(np.zeros(60, np.uint8))


def test_top_n_is_exact_and_ties_go_to_the_lower_index():
    rng = np.random.default_rng(1)
    bits = rng.integers(0, 256, (2000, 36), dtype=np.uint8)
    bits[[1500, 7, 900]] = bits[42]  # four identical rows
    m = Matcher(_db(bits))
    q = bits[42].copy()
    q[0] ^= 0b1000_0000  # one bit away from all four
    got = m.query(q, top_n=10)
    ref = np.bitwise_count(bits ^ q).sum(axis=1)
    order = np.lexsort((np.arange(len(ref)), ref))[:10]
    assert [c.index for c in got] == order.tolist()
    assert [c.index for c in got[:4]] == [7, 42, 900, 1500]
    assert [c.distance for c in got[:4]] == [1, 1, 1, 1]
    assert [c.rank for c in got] == list(range(1, 11))
    assert got[0].node_id == 107 and got[0].xy.tolist() == [70.0, 0.0]
    # Fewer rows than top_n: all of them, in order.
    small = Matcher(_db(bits[:3]))
    res = small.query(bits[2], top_n=10)
    d3 = np.bitwise_count(bits[:3] ^ bits[2]).sum(axis=1)
    assert [c.index for c in res] == np.lexsort((np.arange(3), d3)).tolist() and res[0].index == 2
    with pytest.raises(InterkeyError):
        m.query(q, top_n=0)


def test_batch_equals_single_queries():
    rng = np.random.default_rng(2)
    bits = rng.integers(0, 256, (300, 36), dtype=np.uint8)
    m = Matcher(_db(bits))
    qs = rng.integers(0, 256, (6, 36), dtype=np.uint8)
    batch = m.query_batch(qs, top_n=5)
    for q, res in zip(qs, batch, strict=True):
        assert [(c.index, c.distance) for c in res] == [(c.index, c.distance) for c in m.query(q, top_n=5)]


def test_prior_restricts_candidates_to_a_radius():
    rng = np.random.default_rng(3)
    bits = rng.integers(0, 256, (50, 36), dtype=np.uint8)  # keypoints at x = 0, 10, ..., 490
    m = Matcher(_db(bits))
    got = m.query(bits[0], top_n=10, prior_xy=np.array([200.0, 0.0]), prior_radius_m=25.0)
    assert sorted(c.index for c in got) == [18, 19, 20, 21, 22]
    assert m.query(bits[0], top_n=10, prior_xy=np.array([0.0, 5000.0]), prior_radius_m=10.0) == []
    with pytest.raises(InterkeyError, match="together"):
        m.query(bits[0], prior_xy=np.zeros(2))
    batch = m.query_batch(
        bits[:2], top_n=3, prior_xy=np.array([[0.0, 0.0], [490.0, 0.0]]), prior_radius_m=15.0
    )
    assert [c.index for c in batch[0]] == [0, 1] and sorted(c.index for c in batch[1]) == [48, 49]


def test_accept_is_distance_at_most_threshold():
    c = Candidate(rank=1, index=0, node_id=5, distance=50, xy=np.zeros(2), pose=None)  # type: ignore[arg-type]
    assert accept(c, 50) and not accept(c, 49)


def test_candidate_pose_applies_the_relative_yaw():
    grid = np.zeros((8, 60), np.uint8)
    grid[2, 5] = grid[5, 40] = grid[7, 11] = 1
    db_bits = np.packbits(grid.ravel()).reshape(1, -1)
    q = np.packbits(np.roll(grid, 3, axis=1).ravel())  # the query sees everything 3 sectors later
    m = Matcher(_db(db_bits, "scan-context", yaw=[0.0]), Config())
    (c,) = m.query(q, top_n=1)
    assert c.distance == 0
    assert c.pose.yaw == pytest.approx(math.radians(-18.0))
    # InterKey's candidates carry the keypoint yaw unchanged.
    ik = Matcher(_db(np.zeros((1, 36), np.uint8), yaw=[1.25]))
    assert ik.query(np.zeros(36, np.uint8))[0].pose.yaw == pytest.approx(1.25)


def test_matcher_describes_queries_with_the_database_settings_only():
    db = _db(np.zeros((2, 36), np.uint8))  # built with the defaults
    assert Matcher(db, Config()).method.cfg.describe == Config().describe
    # A run config that would describe queries otherwise is refused, naming every differing key.
    other = Config().replace(
        describe=dataclasses.replace(Config().describe, outer_radius_m=30.0, cell_alignment="edge")
    )
    with pytest.raises(DatabaseError) as err:
        Matcher(db, other)
    assert "describe.outer_radius_m is 30.0 here but 40.0 in the database" in str(err.value)
    assert "describe.cell_alignment is 'edge' here but 'centred' in the database" in str(err.value)
    assert "rings" not in str(err.value)
    # Settings InterKey does not read do not matter to an InterKey database; they do to Scan Context.
    sc_other = Config().replace(baselines=dataclasses.replace(Config().baselines, scan_context_sectors=30))
    Matcher(db, sc_other)
    with pytest.raises(DatabaseError, match=r"baselines\.scan_context_sectors is 30 here but 60"):
        Matcher(_db(np.zeros((2, 60), np.uint8), "scan-context"), sc_other)
    with pytest.raises(InterkeyError, match="36 bytes"):
        Matcher(db).query(np.zeros(60, np.uint8))


def test_an_empty_database_returns_no_candidates(tmp_path):
    from interkey.database.ikdb import load_database

    db = _db(np.zeros((0, 36), np.uint8))
    assert Matcher(db).query(np.zeros(36, np.uint8)) == []
    back = load_database(db.save(tmp_path / "empty.npz"))
    assert len(back) == 0 and back.nbytes == 36
    assert Matcher(back).query_batch(np.zeros((2, 36), np.uint8)) == [[], []]


# ---------------------------------------------------------------------------------------------
# The one-pass matcher against the former per-orientation matcher, kept here as the reference
# ---------------------------------------------------------------------------------------------


def reference_query(db, method, queries, top_n, prior=None, radius=None):
    """The matcher as it was before the search layout: one full distance pass per query
    keypoint, the prior by a scan of all positions, a stable top-N per keypoint, then each row
    once at its smallest distance (first keypoint on ties). Returns (row, distance, keypoint,
    yaw) tuples."""
    index = method.index(np.asarray(db.bits))
    best: dict[int, tuple[int, int]] = {}
    for k, bits in enumerate(queries):
        d = index.distances(bits)
        rows = np.arange(len(d))
        if prior is not None:
            dx, dy = db.xy[:, 0] - prior[0], db.xy[:, 1] - prior[1]
            rows = np.flatnonzero(dx * dx + dy * dy <= float(radius) ** 2)
        for i in rows[np.argsort(d[rows], kind="stable")][:top_n].tolist():
            if i not in best or d[i] < best[i][0]:
                best[i] = (int(d[i]), k)
    ranked = sorted(best.items(), key=lambda t: (t[1][0], t[0]))[:top_n]
    out = []
    for i, (d, k) in ranked:
        yaw = float(db.yaw[i]) + method.relative_yaw(queries[k], db.bits[i])
        out.append((i, d, k, (yaw + math.pi) % (2 * math.pi) - math.pi))
    return out


@pytest.mark.parametrize("method", ["interkey", "scan-context", "brisk"])
def test_one_pass_matcher_equals_the_reference_on_random_databases(method: str) -> None:
    from interkey.methods import get_method

    rng = np.random.default_rng({"interkey": 3, "scan-context": 4, "brisk": 5}[method])
    m = get_method(method, Config())
    for trial in range(4):
        n = int(rng.integers(50, 1500))
        bits = rng.integers(0, 256, (n, m.nbytes), dtype=np.uint8)
        if trial % 2:
            bits &= np.uint8(0x11)  # few distinct distances: many ties
            bits[rng.integers(0, n, n // 4)] = bits[0]
        xy = rng.uniform(-800, 800, (n, 2))
        db = _db(bits, method, xy=xy, yaw=rng.uniform(-np.pi, np.pi, n))
        matcher = Matcher(db)
        for _ in range(3):
            k = int(rng.integers(1, 4))
            q = bits[rng.integers(0, n, k)] ^ rng.integers(0, 256, (k, m.nbytes), dtype=np.uint8) & np.uint8(
                0x41
            )
            top_n = int(rng.integers(1, 25))
            prior = rng.uniform(-900, 900, 2) if rng.random() < 0.5 else None
            radius = float(rng.uniform(50, 900)) if prior is not None else None
            cands, which = matcher.query_keypoints(q, top_n=top_n, prior_xy=prior, prior_radius_m=radius)
            want = reference_query(db, m, q, top_n, prior, radius)
            assert [(c.index, c.distance) for c in cands] == [(i, d) for i, d, _, _ in want]
            assert which.tolist() == [k for _, _, k, _ in want]
            assert [c.pose.yaw for c in cands] == pytest.approx([y for *_, y in want], abs=1e-12)


def test_scan_context_ring_key_search() -> None:
    """The two-stage search ranks only the ring-key preselection; with every keypoint
    preselected it is the exhaustive search."""
    rng = np.random.default_rng(8)
    bits = rng.integers(0, 256, (400, 60), dtype=np.uint8)
    db = _db(bits, "scan-context", yaw=np.zeros(400))
    q = bits[17].copy()
    q[:8] ^= 0x10
    exhaustive = Matcher(db).query(q, top_n=10)

    def two_stage(candidates: int) -> Matcher:
        cfg = Config()
        match = dataclasses.replace(cfg.match, scan_context_search="ring-key", ring_key_candidates=candidates)
        return Matcher(db, cfg.replace(match=match))

    everything = two_stage(400).query(q, top_n=10)
    assert [(c.index, c.distance) for c in everything] == [(c.index, c.distance) for c in exhaustive]
    few = two_stage(5).query(q, top_n=10)
    ring = np.unpackbits(bits, axis=1)[:, :480].reshape(400, 8, 60).sum(axis=2).astype(int)
    qring = np.unpackbits(q)[:480].reshape(8, 60).sum(axis=1)
    chosen = np.argsort(((ring - qring) ** 2).sum(axis=1), kind="stable")[:5]
    assert sorted(c.index for c in few) == sorted(chosen.tolist())
    assert few[0].index == 17


def test_batches_on_threads_equal_one_by_one() -> None:
    rng = np.random.default_rng(2)
    bits = rng.integers(0, 256, (3000, 36), dtype=np.uint8)
    m = Matcher(_db(bits, xy=rng.uniform(-1000, 1000, (3000, 2))))
    q = rng.integers(0, 256, (9, 36), dtype=np.uint8)
    priors = rng.uniform(-500, 500, (9, 2))
    one = [m.query(row, top_n=5, prior_xy=p, prior_radius_m=400.0) for row, p in zip(q, priors, strict=True)]
    many = m.query_batch(q, top_n=5, prior_xy=priors, prior_radius_m=400.0, threads=3)
    assert [[c.index for c in r] for r in many] == [[c.index for c in r] for r in one]


def _turned_config(deg: float, steps: int = 2) -> Config:
    cfg = Config()
    return cfg.replace(match=dataclasses.replace(cfg.match, yaw_search_deg=deg, yaw_search_steps=steps))


def test_yaw_turns_put_zero_first_and_are_off_at_zero_degrees():
    assert yaw_turns(
        Config().replace(match=dataclasses.replace(Config().match, yaw_search_deg=0.0)).match
    ) == (0.0,)
    got = np.degrees(yaw_turns(_turned_config(3.0, 2).match))
    np.testing.assert_allclose(got, [0.0, 1.5, -1.5, 3.0, -3.0])


ROAD_TO_R_O = {"describe": {"road_reach_m": None, "map_line_reach_m": None}}


def _road_to_outer_radius() -> Config:
    """The defaults with the road imprint drawn to R^o (``describe.road_reach_m: null``, the paper):
    a turn of a few degrees moves the outer rings' cells under the long branches, which is what the
    refinement tests below measure; the default 20 m cut leaves few road bits out there. Map and
    LiDAR sites draw eq. 3's lines alike (``map_line_reach_m: null``), so that the turn is the
    only difference between them."""
    c = Config()
    return c.replace(describe=dataclasses.replace(c.describe, road_reach_m=None, map_line_reach_m=None))


def test_orientation_refinement_recovers_a_characteristic_orientation_a_few_degrees_off():
    """The map keypoint's orientation is 3.5 degrees off the query's (what eq. 6 gives when a
    branch is seen in part): described in its own orientation the query is many bits away; turned
    by the refinement's nearest turn (+2.8 degrees) it is about as near as the exact one, and the
    turn is the yaw the fix gets."""
    from interkey.describe.mitigate import mitigate_site
    from interkey.describe.pattern import encode, set_pixel_offsets
    from interkey.methods import get_method

    cfg = _road_to_outer_radius()
    site = synthetic_site(np.radians([5, 115, 230]), modality="lidar")
    method = get_method("interkey", cfg)
    (kp,) = method.describe(site, symmetric_policy="smallest-angle").keypoints
    mit = mitigate_site(site, cfg.describe)
    offsets = set_pixel_offsets(mit.combined, mit.refined, mit.resolution, cfg.describe.outer_radius_m)
    off = math.radians(3.5)
    map_bits = np.stack([encode(offsets, kp.pose.yaw + off, cfg.describe), np.zeros(36, np.uint8)])
    db = _db(map_bits, yaw=[0.0, 0.0], config=ROAD_TO_R_O)
    plain = Matcher(db, cfg).site_matcher(_turned_config(0.0).match)(site)
    refined = Matcher(db, cfg).site_matcher(_turned_config(2.8).match)(site)
    exact = int(np.bitwise_count(encode(offsets, kp.pose.yaw + off, cfg.describe) ^ map_bits[0]).sum())
    assert exact == 0
    d_plain, d_refined = plain.candidates[0].distance, refined.candidates[0].distance
    assert plain.candidates[0].index == refined.candidates[0].index == 0
    assert d_plain >= 12  # measured 20 of 288 bits: the outer rings' cells moved under the imprint
    assert d_refined <= d_plain / 3  # measured 5: within 0.7 degrees of the exact turn
    assert refined.keypoint.pose.yaw == pytest.approx(kp.pose.yaw + math.radians(2.8))
    assert plain.keypoint.pose.yaw == pytest.approx(kp.pose.yaw)


def test_scan_context_refinement_finds_a_turn_below_one_sector():
    """Scan Context's shifts find turns of whole 6 degree sectors; a site turned by half a sector
    (3 degrees) is found by the same refinement as InterKey's (measured: 24 bits of 480 without,
    9 with it; the unturned site is 0: the rest is the turned lines' pixels)."""
    from interkey.methods import get_method

    cfg = _road_to_outer_radius()
    method = get_method("scan-context", cfg)
    site = synthetic_site(np.radians([5, 115, 230]), modality="map")
    turned = synthetic_site(np.radians([5, 115, 230]), modality="lidar", rotation_rad=math.radians(3.0))
    db = _db(np.stack([method.describe(site).keypoints[0].bits]), "scan-context", config=ROAD_TO_R_O)
    plain = Matcher(db, cfg).site_matcher(_turned_config(0.0).match)(turned)
    refined = Matcher(db, cfg).site_matcher(_turned_config(3.0).match)(turned)
    assert plain.candidates[0].distance >= 16
    assert refined.candidates[0].distance <= plain.candidates[0].distance / 2
    # +3 and -3 degrees (then one sector more) tie; the first turn wins.
    assert refined.keypoint.pose.yaw == pytest.approx(math.radians(3.0))


def test_distinct_top_n_ranks_each_intersection_at_its_best_keypoint() -> None:
    """Three keypoints per intersection (its branch orientations): the distinct top-N is the
    N intersections of smallest best distance, each at its best keypoint, in that order."""
    rng = np.random.default_rng(7)
    bits = rng.integers(0, 256, (60, 36), dtype=np.uint8)
    node = np.arange(60) // 3 + 100
    q = bits[5].copy()
    q[0] ^= 1
    bits[3], bits[4] = q, bits[5]  # intersection 101 holds the three nearest keypoints
    bits[4, 1] ^= 3
    base = _db(bits)
    db = dataclasses.replace(base, node_id=node.astype(np.int64))
    m = Matcher(db)
    assert m.keypoints_per_intersection == 3
    plain = m.query(q, top_n=4)
    assert [c.node_id for c in plain[:3]] == [101, 101, 101]
    cands, which = m.query_keypoints(q[None, :], top_n=4, distinct=True)
    d = np.bitwise_count(bits ^ q).sum(axis=1)
    best_row = {n: min(np.flatnonzero(node == n), key=lambda i: (d[i], i)) for n in np.unique(node)}
    want = sorted(best_row.values(), key=lambda i: (d[i], i))[:4]
    assert [c.index for c in cands] == want
    assert cands[0].index == 3 and cands[0].distance == 0
    assert len({c.node_id for c in cands}) == 4 and [c.rank for c in cands] == [1, 2, 3, 4]
    assert len(which) == 4
    # Fewer intersections than N: every one once.
    assert len(m.query_keypoints(q[None, :], top_n=50, distinct=True)[0]) == 20


def test_a_pool_is_filled_to_n_distinct_intersections() -> None:
    """A verification pool keeps every keypoint (here the three of intersection 101 lead it);
    ``fill`` appends the best keypoint of each further intersection, in rank order, until the
    pool lists that many distinct intersections."""
    rng = np.random.default_rng(7)
    bits = rng.integers(0, 256, (60, 36), dtype=np.uint8)
    node = np.arange(60) // 3 + 100
    q = bits[5].copy()
    q[0] ^= 1
    bits[3], bits[4] = q, bits[5]
    bits[4, 1] ^= 3
    m = Matcher(dataclasses.replace(_db(bits), node_id=node.astype(np.int64)))
    plain, _ = m.query_keypoints(q[None, :], top_n=4)
    filled, which = m.query_keypoints(q[None, :], top_n=4, fill=6)
    assert [c.index for c in filled[:4]] == [c.index for c in plain]
    distinct, _ = m.query_keypoints(q[None, :], top_n=6, distinct=True)
    head = {c.node_id for c in plain}
    assert [c.node_id for c in filled[4:]] == [c.node_id for c in distinct if c.node_id not in head][
        : 6 - len(head)
    ]
    assert len({c.node_id for c in filled}) == 6 and len(which) == len(filled)
    assert [c.rank for c in filled] == list(range(1, len(filled) + 1))
    # A pool of more distinct intersections than asked is not filled.
    assert len(m.query_keypoints(q[None, :], top_n=20, fill=3)[0]) == 20


def _shift_config(shift_m: float) -> Config:
    cfg = Config()
    return cfg.replace(match=dataclasses.replace(cfg.match, building_shift_m=shift_m))


def test_building_shifts_put_no_shift_first_and_are_off_at_zero_metres():
    assert building_shifts(_shift_config(0.0).match) == ((0.0, 0.0),)
    got = np.array(building_shifts(_shift_config(3.0).match))
    assert got.shape == (9, 2) and got[0].tolist() == [0.0, 0.0]
    np.testing.assert_allclose(np.hypot(*got[1:].T), 3.0)
    angles = np.degrees(np.arctan2(got[1:, 1], got[1:, 0])) % 360
    np.testing.assert_allclose(angles, np.arange(0, 360, 45), atol=1e-9)


@pytest.mark.parametrize("name", ["interkey", "scan-context", "brisk"])
def test_offset_search_finds_the_buildings_shifted_against_the_road(name):
    """The query's buildings lie 3 m east of where the map draws them against the road (OSM
    traced roads and buildings apart). Described as mitigated, the query is many bits from the
    map keypoint; the offset search's shift (-3, 0) m brings it within a few (the rest is the
    shift rounded to whole pixels), for every method alike, and the keypoint keeps its unshifted
    pose (its road's refined point)."""
    from interkey.methods import get_method

    cfg = Config()
    angles = np.radians([5, 115, 230])
    method = get_method(name, cfg)
    site = synthetic_site(angles, modality="map")
    kps = method.describe(site).keypoints
    db = _db(np.stack([k.bits for k in kps]), name, xy=np.zeros((len(kps), 2)), yaw=[k.pose.yaw for k in kps])
    moved = [poly + np.array([3.0, 0.0]) for poly in default_buildings(angles)]
    query = synthetic_site(angles, modality="lidar", buildings=moved)
    plain = Matcher(db, cfg).site_matcher(_shift_config(0.0).match)(query)
    searched = Matcher(db, cfg).site_matcher(cfg.match)(query)
    d_plain, d_searched = plain.candidates[0].distance, searched.candidates[0].distance
    assert d_plain >= 5  # measured 7 / 18 / 25 bits (InterKey / Scan Context / BRISK)
    assert d_searched <= d_plain / 3  # measured 0 / 5 / 0
    np.testing.assert_allclose(searched.keypoint.pose.xy, plain.keypoint.pose.xy)
