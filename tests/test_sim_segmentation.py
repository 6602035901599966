"""The segmentation-error model: errors fixed in the world (same place, same wrong label from
another viewpoint and another sweep), rates that scale, and RangeNet++'s per-class IoU on a drive."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from interkey.config import SimConfig
from interkey.datasets.sim import SimulatedSequence
from interkey.evaluation.realism import label_iou
from interkey.geo import SE2
from interkey.osm.read import read_map
from interkey.sim import segmentation as seg

ROWS, COLS = 64, 2000
TAN_E = np.tan(np.radians(np.linspace(-23.5, 2.5, ROWS)))
AZ = -math.pi + np.arange(COLS) * (2 * math.pi / COLS)


def wall_image(pose: SE2, *, x_wall: float = 12.0) -> tuple[np.ndarray, np.ndarray]:
    """Labels and horizontal ranges of a vegetation wall along x = x_wall (frame G) seen from
    ``pose``: every column looking towards +x hits it; the others see nothing."""
    a = AZ + pose.yaw
    with np.errstate(divide="ignore"):
        r = (x_wall - pose.x) / np.cos(a)
    hit = (np.cos(a) > 0.3) & (r < 60)
    labels = np.zeros((ROWS, COLS), np.uint16)
    labels[:, hit] = 70
    horiz = np.where(hit, r, np.nan).astype(np.float32)[None, :].repeat(ROWS, axis=0)
    return labels, horiz


def world_points(horiz: np.ndarray, pose: SE2) -> np.ndarray:
    """(ROWS, COLS, 3) world x, y, z of every pixel (z above the road, sensor at 1.73 m)."""
    a = AZ[None, :] + pose.yaw
    return np.stack(
        (pose.x + horiz * np.cos(a), pose.y + horiz * np.sin(a), 1.73 + horiz * TAN_E[:, None]), axis=-1
    )


def model(**kw) -> seg.SegmentationModel:
    return seg.SegmentationModel.from_config(dataclasses.replace(SimConfig(), **kw))


def predict(m, pose, labels, horiz, frame_seed):
    return seg.predict_labels(labels, horiz, AZ, TAN_E, pose, 1.73, m, frame_seed=frame_seed)


def test_persistent_errors_stay_on_the_same_world_points():
    # 2.5 m regions: enough of them on one wall for the shares below to be steady.
    m = model(label_error_persistence=1.0, label_error_blob_m=2.5)
    a, b = SE2(0.0, 0.0, 0.0), SE2(0.0, 2.0, 0.05)  # two viewpoints 2 m apart, another heading
    la, ha = wall_image(a)
    lb, hb = wall_image(b)
    pa, pb = predict(m, a, la, ha, 1), predict(m, b, lb, hb, 2)
    wrong_a, wrong_b = (pa != la) & (la > 0), (pb != lb) & (lb > 0)
    assert 0.03 < wrong_a.sum() / (la > 0).sum() < 0.4
    # For every error of view b, is the nearest world point of view a wrong too?
    from scipy.spatial import cKDTree

    xa, xb = world_points(ha, a), world_points(hb, b)
    tree = cKDTree(xa[la > 0])
    _, idx = tree.query(xb[wrong_b])
    shared = wrong_a[la > 0][idx].mean()
    assert shared > 0.8
    # Same view, another sweep: identical.
    np.testing.assert_array_equal(predict(m, a, la, ha, 1), predict(m, a, la, ha, 99))


def test_default_errors_do_not_flicker():
    """By default every error is fixed in the world (issue 35: the simulator's building labels
    flickered far more than RangeNet++'s on the real 06 and 07): the same view in another sweep
    gets the same labels, and some are wrong."""
    m = model()
    assert m.persistence == 1.0 and m.blob_m == 10.0
    pose = SE2(0.0, 0.0, 0.0)
    labels, horiz = wall_image(pose)
    p1 = predict(m, pose, labels, horiz, 1)
    np.testing.assert_array_equal(p1, predict(m, pose, labels, horiz, 2))
    assert (p1 != labels).any()


def test_flickering_errors_change_from_sweep_to_sweep():
    m = model(label_error_persistence=0.0)
    pose = SE2(0.0, 0.0, 0.0)
    labels, horiz = wall_image(pose)
    p1, p2 = predict(m, pose, labels, horiz, 1), predict(m, pose, labels, horiz, 2)
    w1, w2 = p1 != labels, p2 != labels
    # Independent draws overlap about as much as chance allows.
    assert (w1 & w2).sum() < 0.5 * min(w1.sum(), w2.sum())


def test_error_count_scales_and_zero_is_off():
    pose = SE2(0.0, 0.0, 0.0)
    labels, horiz = wall_image(pose)

    def errors(scale: float) -> int:
        # Flickering errors summed over sweeps: the expected count, not one field's few blobs.
        m = model(label_error_scale=scale, label_error_persistence=0.0)
        return sum(int((predict(m, pose, labels, horiz, s) != labels).sum()) for s in range(30))

    counts = [errors(s) for s in (0.0, 1.0, 2.0)]
    assert counts[0] == 0
    assert 1.7 < counts[2] / counts[1] < 2.3
    wrong = predict(model(), pose, labels, horiz, 3)
    assert set(np.unique(wrong[wrong != labels])) <= set(seg.CONFUSION[70][0])


def test_errors_grow_with_range():
    pose = SE2(0.0, 0.0, 0.0)
    rates = []
    for x_wall in (8.0, 40.0):
        labels, horiz = wall_image(pose, x_wall=x_wall)
        p = predict(model(label_error_persistence=0.0), pose, labels, horiz, 5)
        rates.append((p != labels).sum() / (labels > 0).sum())
    assert rates[1] > 1.8 * rates[0]


def test_simulated_iou_is_rangenets(shared_data):
    """Along the KITTI 07 drive (the calibration used random drives elsewhere, never a benchmark
    trajectory), the per-class IoU of the predictions is RangeNet++'s within 4 points, parking
    within 6. (IoU depends on the class mix: on a drive with a third of vegetation and 6 %
    buildings, building IoU is ~78; docs/simulator.md)."""
    from interkey.config import Config
    from interkey.lidar.keyframes import select_keyframes

    roads = shared_data / "osm" / "osm_context_geojson" / "kitti00_roads.geojson"
    seq = SimulatedSequence.kitti(read_map(roads), shared_data, "07", SimConfig())
    frames = select_keyframes(seq.odometry, Config().keyframes)[::3]
    truth = np.concatenate([seq.true_scan(int(k)).semantic for k in frames])
    pred = np.concatenate([seq.scan(int(k)).semantic for k in frames])
    iou = label_iou(truth, pred, list(seg.RANGENET_IOU))
    for label in (40, 48, 44, 72, 50, 70, 10):
        # Parking is a few parking lanes along 07: with errors fixed in 10 m regions a drive holds
        # few independent ones, and its IoU moves most (60.2 on this seed against 65.0).
        tolerance = 0.06 if label == 44 else 0.04
        assert abs(iou[label] - seg.RANGENET_IOU[label]) < tolerance, (label, iou[label])
