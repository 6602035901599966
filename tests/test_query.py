"""The window of chosen frames' settings (``query.few_frames_config``)."""

from __future__ import annotations

import dataclasses

import pytest

from interkey.config import Config
from interkey.query import few_frames_config


@pytest.mark.parametrize("n_frames", [3, 5, 10, 21, 40])
def test_few_frames_keep_the_building_filter(n_frames: int) -> None:
    # Three or more frames: a building pixel must still be seen in three of them.
    cfg = Config()
    out, changed = few_frames_config(cfg, n_frames)
    assert out is cfg and changed == []
    assert out.lidar.building_min_keyframes == 3


@pytest.mark.parametrize(("n_frames", "expected"), [(1, 1), (2, 2)])
def test_fewer_frames_than_the_filter_asks_for_cap_it(n_frames: int, expected: int) -> None:
    # Fewer frames than the filter's count would remove every building pixel: it is capped.
    cfg = Config()
    out, changed = few_frames_config(cfg, n_frames)
    assert out.lidar.building_min_keyframes == expected
    assert changed == [("lidar.building_min_keyframes", 3, expected)]
    assert cfg.lidar.building_min_keyframes == 3  # the caller's config is not changed


def test_a_user_filter_of_one_frame_is_left_alone() -> None:
    cfg = Config()
    cfg = cfg.replace(lidar=dataclasses.replace(cfg.lidar, building_min_keyframes=1))
    out, changed = few_frames_config(cfg, 2)
    assert out is cfg and changed == []
