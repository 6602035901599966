"""The baselines under the paper's protocol (Sec. IV-B, issue 35): OpenCV's BRISK with its own
orientation (``brisk-cv``) and the binary Scan Context with the exhaustive column-shift search."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from interkey.baselines import brisk, brisk_cv, scan_context
from interkey.config import BaselinesConfig, Config, paper_mode, to_dict
from interkey.geo import SE2, metric_to_pixel, wrap_angle
from interkey.matching.match import Matcher, building_shifts, yaw_turns
from interkey.methods import get_method
from synthetic import keypoint_database

pytestmark = pytest.mark.skipif(
    not hasattr(cv2, "BRISK_create"),
    reason=f"OpenCV {cv2.__version__} has no BRISK (pip install -e '.[test]')",
)

M, RES, R = 750, 0.16, 40.0  # the paper's imprint: 750 px at 0.16 m/px, pattern radius 40 m


def _hamming(a: np.ndarray, b: np.ndarray) -> int:
    return int(np.unpackbits(a ^ b).sum())


def _annulus(radius_px: float, width_px: float = 2.0, centre_m=(0.0, 0.0)) -> np.ndarray:
    """(M, M) bool: pixels whose centres lie within width/2 of a circle around ``centre_m``."""
    rows, cols = np.mgrid[0:M, 0:M] + 0.5
    r0, c0 = metric_to_pixel(np.asarray(centre_m, float), M, RES)[0]
    return np.abs(np.hypot(rows - r0, cols - c0) - radius_px) <= width_px / 2


def _scene(turn: float) -> np.ndarray:
    """(M, M) bool: two filled blocks and three 1-px roads around the origin, all turned by
    ``turn`` radians about it (drawn from the turned geometry, not by resampling an image)."""
    img = np.zeros((M, M), np.uint8)
    T = SE2(0.0, 0.0, turn)

    def px(points) -> np.ndarray:
        rc = metric_to_pixel(T.apply(np.asarray(points, float)), M, RES)
        return np.round(rc[:, ::-1] * 16).astype(np.int32)  # (x, y) with 4 fractional bits

    cv2.fillPoly(img, [px([[15, 5], [35, 5], [35, 20], [15, 20]])], 1, lineType=cv2.LINE_8, shift=4)
    cv2.fillPoly(img, [px([[-30, -10], [-20, -10], [-20, -25], [-30, -25]])], 1, lineType=cv2.LINE_8, shift=4)
    for a in (0.2, 1.9, 4.0):
        end = [45 * math.cos(a), 45 * math.sin(a)]
        cv2.polylines(img, [px([[0, 0], end])], False, 1, lineType=cv2.LINE_8, shift=4)
    return img.astype(bool)


def test_pattern_scale_puts_the_outer_ring_at_40_m():
    # Outer ring radius = 0.85 * 10.8 * patternScale px at keypoint size 7.2 (scale factor 1).
    assert brisk_cv.pattern_scale(R, RES) == pytest.approx(250.0 / (0.85 * 10.8))
    r_px = R / RES
    sigma = 1.3 * r_px * math.sin(math.pi / 20)  # the outer ring's box half-width, 50.8 px
    assert brisk_cv.border_px(R, RES) == math.ceil(r_px + sigma) + 1 == 302
    # A thin ring just inside R + sigma lies in every outer point's box: the descriptor sees it.
    inside, _ = brisk_cv.encode(_annulus(r_px + sigma - 4), np.zeros(2), RES, R)
    assert np.unpackbits(inside).sum() > 20
    # Just beyond R + sqrt(2) sigma (the boxes' farthest corner) nothing is read: every box has the
    # same (zero) mean and no bit is set; our BRISK's extent is the same reach.
    reach_px = brisk.pattern_extent_m(R) / RES
    assert reach_px == pytest.approx(r_px + math.sqrt(2) * sigma, abs=0.5)
    outside, _ = brisk_cv.encode(_annulus(reach_px + 3), np.zeros(2), RES, R)
    assert np.unpackbits(outside).sum() == 0
    # With half the pattern scale the ring just inside R + sigma would be unseen: the test binds.
    half, _ = brisk_cv.encode(_annulus(r_px + sigma - 4), np.zeros(2), RES, R / 2)
    assert np.unpackbits(half).sum() == 0


def test_a_keypoint_near_the_border_is_kept_and_reads_zeros_beyond_it():
    centre = np.array([52.0, -47.04])  # 8 m and 13 m from two borders; whole pixels from the centre
    img = _annulus(60.0, 6.0, centre) | _annulus(200.0, 3.0, centre)
    # OpenCV itself drops it (closer than 302 px to the border) ...
    row, col = metric_to_pixel(centre, M, RES)[0]
    extractor = brisk_cv.extractor(brisk_cv.pattern_scale(R, RES))
    kps, _ = extractor.compute(img.astype(np.uint8) * 255, [cv2.KeyPoint(col - 0.5, row - 0.5, 7.2)])
    assert len(kps) == 0
    # ... the padded image keeps it, and gives what a canvas with the keypoint at its centre gives.
    bits, yaw = brisk_cv.encode(img, centre, RES, R)
    big = 2 * M
    canvas = np.zeros((big, big), bool)
    r0, c0 = round(big / 2 - row), round(big / 2 - col)
    canvas[r0 : r0 + M, c0 : c0 + M] = img
    shifted = np.array([(col + c0 - big / 2) * RES, (big / 2 - row - r0) * RES])  # the keypoint there
    assert np.allclose(shifted, 0.0)
    ref, ref_yaw = brisk_cv.encode(canvas, np.zeros(2), RES, R)
    assert _hamming(bits, ref) == 0 and yaw == pytest.approx(ref_yaw)
    assert np.unpackbits(bits).sum() > 0


def test_a_keypoint_outside_the_imprint_is_described_from_the_part_its_pattern_covers():
    # A refined point may lie beyond the imprint (here 2 m past its left edge, as in the demo's
    # drive): it is described, and what it sees is the imprint's part within its pattern, the same
    # as the keypoint inside a larger imprint that holds that part.
    centre = np.array([-62.0, 0.32])
    img = _annulus(80.0, 6.0, centre) | _annulus(180.0, 3.0, centre)
    bits, yaw = brisk_cv.encode(img, centre, RES, R)
    assert np.unpackbits(bits).sum() > 0
    big = 2 * M
    canvas = np.zeros((big, big), bool)
    canvas[M // 2 : M // 2 + M, M // 2 : M // 2 + M] = img  # the same pixels, the image's centre moved
    ref, ref_yaw = brisk_cv.encode(canvas, centre, RES, R)
    assert _hamming(bits, ref) == 0 and yaw == pytest.approx(ref_yaw, abs=1e-3)
    # Far beyond any pixel the pattern sees only zeros, and is still described.
    empty, _ = brisk_cv.encode(img, np.array([500.0, -300.0]), RES, R)
    assert np.unpackbits(empty).sum() == 0


def test_opencv_orientation_follows_a_rotation():
    b0, y0 = brisk_cv.encode(_scene(0.0), np.zeros(2), RES, R)
    mirror, _ = brisk_cv.encode(np.fliplr(_scene(0.0)).copy(), np.zeros(2), RES, R)
    rng = np.random.default_rng(0)
    random = min(_hamming(b0, rng.integers(0, 256, 64, dtype=np.uint8)) for _ in range(5))
    assert _hamming(b0, mirror) > 150 and random > 200
    # Exact quarter turns of the image and arbitrary turns of the redrawn scene: nearly the same
    # descriptor and the orientation turned with it. Not exactly: OpenCV's integer box means and
    # truncated gradient sums move its estimate by a few degrees even under an exact quarter turn
    # (26-51 bits and 3-7 degrees here), on a binary image with few grey levels.
    for k in (1, 2, 3):
        b, y = brisk_cv.encode(np.rot90(_scene(0.0), k).copy(), np.zeros(2), RES, R)
        assert _hamming(b0, b) <= 64, k
        assert abs(math.degrees(wrap_angle(y - y0 - k * math.pi / 2))) < 10.0, k
    for turn in (0.6, 1.6, 2.1):
        b, y = brisk_cv.encode(_scene(turn), np.zeros(2), RES, R)
        assert _hamming(b0, b) <= 64, turn
        assert abs(math.degrees(wrap_angle(y - y0 - turn))) < 10.0, turn


def test_brisk_cv_method_one_keypoint_with_opencv_orientation():
    from synthetic import synthetic_site

    site = synthetic_site(np.radians([10, 100, 230]), junction_m=(1.0, 0.5))
    cv = get_method("brisk-cv", Config())
    ours = get_method("brisk", Config())
    d = cv.describe(site, turns=(0.0, 0.1))  # turns do not apply: OpenCV orients it itself
    assert d.ok and len(d.keypoints) == 1 and d.keypoints[0].bits.shape == (64,)
    assert np.allclose(d.refined, ours.describe(site).refined)
    bits, yaw = brisk_cv.encode(cv._mitigate(site, brisk.pattern_extent_m(R)).combined, d.refined, RES, R)
    assert _hamming(bits, d.keypoints[0].bits) == 0 and d.keypoints[0].pose.yaw == pytest.approx(yaw)
    assert len(cv.describe(site, shifts=((0.0, 0.0), (1.0, 0.0))).keypoints) == 2


def test_paper_mode_scan_context_is_the_exhaustive_min_over_shifts_hamming():
    paper = paper_mode()
    assert paper.match.scan_context_search == "exhaustive"
    assert yaw_turns(paper.match) == (0.0,) and building_shifts(paper.match) == ((0.0, 0.0),)
    assert (paper.baselines.scan_context_radius_m, paper.baselines.scan_context_rings) == (40.0, 8)
    assert paper.baselines.scan_context_sectors == 60
    # A tiny hand example: 2 rings x 4 sectors, grids written out (ring-major, ring 0 innermost).
    cfg = paper.replace(baselines=BaselinesConfig(scan_context_rings=2, scan_context_sectors=4))
    query = np.array([[1, 0, 0, 0], [1, 1, 0, 0]], np.uint8)
    db = [
        np.array([[0, 1, 0, 0], [0, 1, 1, 0]], np.uint8),  # the query turned by one sector: 0
        np.array([[1, 0, 1, 0], [0, 0, 1, 1]], np.uint8),  # best shift 2: 1 bit off
        np.array([[0, 1, 1, 1], [0, 0, 1, 1]], np.uint8),  # best shift 2: 2 bits off
    ]
    by_hand = [0, 1, 2]
    brute = [min(int(np.sum(query != np.roll(d, -s, axis=1))) for s in range(4)) for d in db]
    assert brute == by_hand
    pack = lambda g: np.packbits(g.ravel(), bitorder="big")  # noqa: E731
    bits = np.stack([pack(g) for g in db])
    method = get_method("scan-context", cfg)
    assert method.distances(pack(query), bits).tolist() == by_hand
    # The matcher of the paper mode ranks the database by it and turns the pose by the best shift.
    database = keypoint_database(
        bits, xy=np.zeros((3, 2)), yaw=np.zeros(3), node_ids=np.arange(3), method="scan-context",
        config=to_dict(cfg),
    )  # fmt: skip
    cands, _ = Matcher(database, cfg).query_keypoints(pack(query).reshape(1, -1), top_n=3)
    assert [c.distance for c in cands] == by_hand and [c.node_id for c in cands] == [0, 1, 2]
    assert scan_context.shift_to_yaw(1, cfg.baselines) == pytest.approx(math.pi / 2)
