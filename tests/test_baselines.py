"""The baselines of Sec. IV-B and the method registry."""

from __future__ import annotations

import dataclasses
import math

import cv2
import numpy as np
import pytest

from interkey.baselines import brisk, scan_context
from interkey.config import BaselinesConfig, Config
from interkey.errors import InterkeyError
from interkey.geo import wrap_angle
from interkey.methods import METHODS, get_method
from synthetic import SMALL_IMAGE, small_describe_config, synthetic_site

SMALL_CFG = Config(
    image=SMALL_IMAGE,
    describe=small_describe_config(),
    baselines=BaselinesConfig(scan_context_radius_m=20.0, brisk_radius_m=20.0),
)


def _rot90(site, k: int = 1):
    """The site turned by k quarter turns counter-clockwise about the image centre (exact)."""
    return dataclasses.replace(
        site, road=np.rot90(site.road, k).copy(), building=np.rot90(site.building, k).copy()
    )


def test_registry():
    assert METHODS == ("interkey", "scan-context", "brisk", "brisk-cv")
    sizes = {name: get_method(name, Config()).nbytes for name in METHODS}
    assert sizes == {"interkey": 36, "scan-context": 60, "brisk": 64, "brisk-cv": 64}
    with pytest.raises(InterkeyError, match="interkey, scan-context, brisk, brisk-cv"):
        get_method("orb", Config())


def test_all_methods_get_the_same_refined_point_and_reasons():
    site = synthetic_site(
        np.radians([10, 100, 230]), image=SMALL_IMAGE, junction_m=(1.0, 0.5), position_m=(0, 0)
    )
    refined = []
    for name in METHODS:
        m = get_method(name, SMALL_CFG)
        d = m.describe(site, symmetric_policy="all")  # the paper's map rule: one keypoint here
        assert d.ok and len(d.keypoints) == 1
        assert d.keypoints[0].bits.shape == (m.nbytes,) and d.keypoints[0].bits.dtype == np.uint8
        refined.append(d.refined)
        assert m.distances(d.keypoints[0].bits, np.stack([d.keypoints[0].bits] * 3)).tolist() == [0, 0, 0]
    assert np.allclose(refined[0], refined[1]) and np.allclose(refined[0], refined[2])
    dead_end = synthetic_site(np.radians([10]), image=SMALL_IMAGE)
    reasons = {get_method(n, SMALL_CFG).describe(dead_end).reason for n in METHODS}
    assert reasons == {"fewer than two branches"}


def test_scan_context_layout_and_exact_shift():
    cfg = BaselinesConfig()
    assert scan_context.descriptor_bytes(cfg) == 60
    # Points in the middle of cells (ring r, sector s): ring-major bit r * 60 + s.
    rng = np.random.default_rng(3)
    rings, sectors = rng.integers(0, 8, 40), rng.integers(0, 60, 40)
    rho = (rings + 0.5) * 5.0
    k = 7  # the query sees the scene turned by 7 sectors = 42 degrees
    for turn in (0, k):
        phi = np.radians((sectors + 0.5 + turn) * 6.0)
        bits = scan_context.encode(np.column_stack((rho * np.cos(phi), rho * np.sin(phi))), cfg)
        if turn == 0:
            db = bits
            on = np.flatnonzero(np.unpackbits(db))
            assert set(on.tolist()) == set((rings * 60 + sectors).tolist())
        else:
            query = bits
    method = get_method("scan-context", Config())
    index = method.index(db.reshape(1, -1))
    per_shift = index.all_shifts(query)[:, 0]
    assert per_shift[-k % 60] == 0 and np.count_nonzero(per_shift == 0) == 1
    assert method.distances(query, db.reshape(1, -1)).tolist() == [0]
    # The query frame is the database frame turned by -42 degrees.
    assert method.relative_yaw(query, db) == pytest.approx(math.radians(-42.0))


@pytest.mark.parametrize("rings, sectors", [(3, 7), (8, 60), (1, 63), (5, 1), (2, 100)])
def test_scan_context_shifted_rows_are_the_grid_rolled_by_each_sector(rings: int, sectors: int) -> None:
    """Row s of the shifted query is the (rings, sectors) grid rolled by s sectors: grids that
    are not square, bit counts that do not fill the last byte, the default 8 x 60, the most
    sectors a ring word holds (63) and more (100, numpy's gather)."""
    cfg = BaselinesConfig(scan_context_rings=rings, scan_context_sectors=sectors)
    rng = np.random.default_rng(5)
    n = rings * sectors
    grids = rng.integers(0, 2, (4, rings, sectors)).astype(np.uint8)
    queries = np.stack([np.packbits(g.ravel()) for g in grids])
    many = scan_context.shifted(queries, cfg)
    assert many.shape == (4, sectors, (n + 7) // 8)
    for k, grid in enumerate(grids):
        one = scan_context.shifted(queries[k], cfg)
        assert np.array_equal(one, many[k])
        for s in range(sectors):
            bits = np.unpackbits(one[s])
            assert np.array_equal(bits[:n].reshape(rings, sectors), np.roll(grid, s, axis=1)), s
            assert not bits[n:].any()


def test_scan_context_of_a_quarter_turned_site():
    site = synthetic_site(np.radians([10, 100, 230]), image=SMALL_IMAGE)
    method = get_method("scan-context", SMALL_CFG)
    db = method.describe(site).keypoints[0].bits
    q = method.describe(_rot90(site)).keypoints[0].bits
    assert int(np.bitwise_count(q ^ db).sum()) > 20  # not rotation invariant by itself ...
    assert method.distances(q, db.reshape(1, -1))[0] == 0  # ... but the shift search finds it
    assert method.relative_yaw(q, db) == pytest.approx(-math.pi / 2)


def test_brisk_pattern():
    pts, _sig, short, long_ = brisk._pattern()
    assert pts.shape == (60, 2) and len(short) == 512 and len(long_) == 870
    # The outer ring reaches the configured radius: 40 m at 0.16 m/px is 250 px.
    assert np.linalg.norm(pts, axis=1).max() * 40.0 / 0.16 / brisk._RADII[-1] == pytest.approx(250.0)
    assert brisk.pattern_extent_m(40.0) > 40.0


def test_brisk_follows_rotation_of_a_smooth_image():
    m = 400
    rng = np.random.default_rng(0)
    img = cv2.GaussianBlur(rng.random((m, m)).astype(np.float32), (0, 0), 25)
    img = ((img - img.min()) / (img.max() - img.min()) * 255).astype(np.uint8)
    bits0, a0 = brisk.encode(img, np.zeros(2), 0.1, 12.0)
    assert bits0.shape == (64,)
    for deg in (30.0, 90.0, 200.0):
        rot = cv2.warpAffine(img, cv2.getRotationMatrix2D(((m - 1) / 2, (m - 1) / 2), deg, 1.0), (m, m))
        bits, a = brisk.encode(rot, np.zeros(2), 0.1, 12.0)
        assert abs(wrap_angle(a - a0 - math.radians(deg))) < math.radians(5.0)
        assert int(np.bitwise_count(bits ^ bits0).sum()) < 40  # of 512; measured 1-8


def test_brisk_turned_in_one_pass_is_each_angle_encoded_alone():
    """encode_turned (one integral image, every angle's boxes at once) gives, row for row,
    encode() at that angle, its own orientation (None) included; no angle gives no rows."""
    rng = np.random.default_rng(2)
    img = np.zeros((300, 300), bool)
    for _ in range(12):
        r, c = rng.integers(0, 300, 2)
        img[r : r + rng.integers(3, 60), c : c + rng.integers(3, 60)] = True
    centre = np.array([1.3, -2.1])
    alphas = (0.4, None, -2.9, 0.4)
    rows, angles = brisk.encode_turned(img, centre, 0.1, 12.0, alphas)
    assert rows.shape == (4, 64) and angles[0] == angles[3] == 0.4
    for k, a in enumerate(alphas):
        bits, alpha = brisk.encode(img, centre, 0.1, 12.0, alpha=a)
        assert np.array_equal(rows[k], bits) and angles[k] == alpha
    assert np.array_equal(rows[0], rows[3]) and not np.array_equal(rows[0], rows[2])
    empty, none = brisk.encode_turned(img, centre, 0.1, 12.0, ())
    assert empty.shape == (0, 64) and none == ()


def test_brisk_turned_pixels_are_each_angle_turned_alone():
    """The stacked product of every angle gives, bit for bit, the pattern turned by one
    ``pts @ R`` per angle (the product the per-angle code computed), at any angle."""
    pts = brisk._pattern()[0]
    rng = np.random.default_rng(5)
    centre = np.array([374.6, 375.2])
    for _ in range(50):
        angles = tuple(rng.uniform(-7.0, 7.0, rng.integers(1, 30)))
        got = brisk.turned_pixels(centre, 29.4, angles)
        for k, a in enumerate(angles):
            xy = pts @ np.array([[math.cos(a), math.sin(a)], [-math.sin(a), math.cos(a)]])
            ref = np.column_stack((centre[0] - xy[:, 1] * 29.4, centre[1] + xy[:, 0] * 29.4))
            assert np.array_equal(got[k], ref)
    assert brisk.turned_pixels(centre, 29.4, ()).shape == (0, 60, 2)


def test_brisk_on_a_site():
    """BRISK describes the refined combined imprint at the refined point with its own orientation.
    (On sparse 1-px imprints that orientation is fragile: a quarter turn of this site moves it by
    about 120 degrees, not 90 -- one reason BRISK does poorly in the paper's Table III.)"""
    site = synthetic_site(np.radians([10, 100, 230]), image=SMALL_IMAGE)
    method = get_method("brisk", SMALL_CFG)
    d = method.describe(site)
    kp = d.keypoints[0]
    assert kp.bits.shape == (64,) and kp.bits.dtype == np.uint8
    assert (kp.pose.x, kp.pose.y) == pytest.approx(tuple(d.refined))
    again = method.describe(site).keypoints[0]
    assert np.array_equal(again.bits, kp.bits) and again.pose == kp.pose
    assert method.relative_yaw(kp.bits, kp.bits) == 0.0
    blank = dataclasses.replace(site, building=np.zeros_like(site.building))
    assert not np.array_equal(method.describe(blank).keypoints[0].bits, kp.bits)


def test_brisk_turned_to_the_branches_follows_a_quarter_turn():
    # With InterKey's orientations (the default), a quarter turn of the site gives the same bits
    # for the same branch, and a query gets one keypoint per branch (every-branch), as InterKey's.
    site = synthetic_site(np.radians([10, 100, 230]), image=SMALL_IMAGE)
    method = get_method("brisk", SMALL_CFG)
    kp = method.describe(site).keypoints[0]
    turned = method.describe(_rot90(site)).keypoints[0]
    assert np.count_nonzero(np.unpackbits(kp.bits ^ turned.bits)) <= 16
    assert wrap_angle(turned.pose.yaw - kp.pose.yaw - math.pi / 2) == pytest.approx(0.0, abs=0.05)
    every = method.describe(site, symmetric_policy="every-branch")
    assert len(every.keypoints) == 3
    interkey = get_method("interkey", SMALL_CFG).describe(site, symmetric_policy="every-branch")
    assert [k.pose.yaw for k in every.keypoints] == pytest.approx([k.pose.yaw for k in interkey.keypoints])
    gradient = dataclasses.replace(SMALL_CFG.baselines, brisk_orientation="gradient")
    own = get_method("brisk", SMALL_CFG.replace(baselines=gradient)).describe(
        site, symmetric_policy="every-branch"
    )
    assert len(own.keypoints) == 1
