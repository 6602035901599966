"""Keyframe selection (D^p / D^h rule of Sec. III-B) and query windows."""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import pytest

from interkey.config import KeyframeConfig
from interkey.lidar.keyframes import Window, select_keyframes, windows


def poses(xy: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """(N, 4, 4) planar poses from (N, 2) positions and (N,) yaws."""
    T = np.tile(np.eye(4), (len(yaw), 1, 1))
    c, s = np.cos(yaw), np.sin(yaw)
    T[:, 0, 0], T[:, 0, 1], T[:, 1, 0], T[:, 1, 1] = c, -s, s, c
    T[:, :2, 3] = xy
    return T


CFG = KeyframeConfig()


def test_straight_one_metre_steps_give_every_fifth_frame():
    n = 31
    T = poses(np.column_stack((np.arange(n, dtype=float), np.zeros(n))), np.zeros(n))
    assert select_keyframes(T, CFG).tolist() == [0, 5, 10, 15, 20, 25, 30]


def test_decimetre_steps_accumulate_to_the_threshold():
    # 50 steps of 0.1 m sum to 4.999999... m in floating point; they still make 5 m.
    n = 151
    x = np.cumsum(np.full(n, 0.1)) - 0.1
    T = poses(np.column_stack((x, np.zeros(n))), np.zeros(n))
    assert select_keyframes(T, CFG).tolist() == [0, 50, 100, 150]


def test_turn_in_place_uses_the_heading_rule_across_the_wrap():
    n = 25
    yaw = np.radians(170.0 + 2.0 * np.arange(n))  # crosses +180 deg at frame 5
    T = poses(np.zeros((n, 2)), yaw)
    assert select_keyframes(T, CFG).tolist() == [0, 5, 10, 15, 20]


def test_position_measured_from_the_last_keyframe_not_the_last_frame():
    # Back and forth within 3 m never reaches D^p from frame 0.
    x = np.array([0.0, 3.0, 0.0, 3.0, 0.0, 6.0])
    T = poses(np.column_stack((x, np.zeros(6))), np.zeros(6))
    assert select_keyframes(T, CFG).tolist() == [0, 5]


def test_height_counts_in_the_distance():
    T = poses(np.zeros((3, 2)), np.zeros(3))
    T[:, 2, 3] = [0.0, 3.0, 6.0]
    assert select_keyframes(T, CFG).tolist() == [0, 2]


def test_available_frames_restrict_the_choice():
    n = 31
    T = poses(np.column_stack((np.arange(n, dtype=float), np.zeros(n))), np.zeros(n))
    available = np.zeros(n, bool)
    available[[1, 4, 7, 12, 13, 30]] = True
    # From frame 1: 7 is the first available frame at >= 5 m, then 12 (5 m from 7), then 30.
    assert select_keyframes(T, CFG, available=available).tolist() == [1, 7, 12, 30]
    assert select_keyframes(T, CFG, available=np.zeros(n, bool)).tolist() == []


def test_rejects_wrong_shape():
    with pytest.raises(ValueError):
        select_keyframes(np.zeros((5, 3, 3)), CFG)


@pytest.mark.parametrize(("n", "stride", "expected"), [(21, 1, 1), (30, 1, 10), (30, 3, 4), (20, 1, 0)])
def test_window_count_and_centring(n, stride, expected):
    keys = np.arange(n) * 5 + 2
    cfg = dataclasses.replace(CFG, stride=stride)
    ws = windows(keys, cfg)
    assert len(ws) == expected == max(0, (n - 21) // stride + 1)
    for w in ws:
        assert isinstance(w, Window)
        assert len(w.frames) == 21
        assert w.frames[10] == w.centre == keys[w.index]
        assert list(w.frames) == keys[w.index - 10 : w.index + 11].tolist()
    if ws:
        assert ws[0].index == 10
        assert all(b.index - a.index == stride for a, b in itertools.pairwise(ws))


def test_single_keyframe_windows():
    cfg = dataclasses.replace(CFG, window=1)
    ws = windows(np.array([0, 7, 9]), cfg)
    assert [(w.centre, w.frames) for w in ws] == [(0, (0,)), (7, (7,)), (9, (9,))]
