"""The point-cloud side of Sec. III-B: keyframes, accumulation, imprints and intersection detection.

Typical use over a :class:`~interkey.types.ScanSequence` ``seq`` and a
:class:`~interkey.config.Config` ``cfg``::

    keys = select_keyframes(seq.odometry, cfg.keyframes)
    cache = KeyframeCache()
    for window in windows(keys, cfg.keyframes):
        site = detect_site(accumulate(seq, window, cfg, cache=cache), cfg)  # Site | None

See ``docs/lidar.md`` for the choices made where the paper is terse.
"""

from __future__ import annotations

from .accumulate import Cloud, KeyframeCache, KeyframePoints, accumulate, keyframe_points
from .detect import (
    Detection,
    detect,
    detect_site,
    harris_corners,
    recentred_site,
    refine_junction,
    site_from,
    translated,
    window_site,
)
from .imprint import LidarImprints, centreline, make_imprints, rasterize, road_surface, thin
from .keyframes import Window, select_keyframes, windows

__all__ = [
    "Cloud",
    "Detection",
    "KeyframeCache",
    "KeyframePoints",
    "LidarImprints",
    "Window",
    "accumulate",
    "centreline",
    "detect",
    "detect_site",
    "harris_corners",
    "keyframe_points",
    "make_imprints",
    "rasterize",
    "recentred_site",
    "refine_junction",
    "road_surface",
    "select_keyframes",
    "site_from",
    "thin",
    "translated",
    "window_site",
    "windows",
]
