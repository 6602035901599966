"""Synthetic intersection Sites with known answers, for the tests of every stage.

A *scene* is a junction at the origin of its own frame W: straight road branches leaving it at
given angles (counter-clockwise from W's +x axis, radians) and building outlines given in W. The
scene is placed in the site's frame S by ``T_S_W = SE2(*junction_m, rotation_rad)``: the true
junction lies at ``junction_m`` (metres, frame S) and every direction is turned by
``rotation_rad``. Roads are drawn 1 px wide (8-connected) and buildings as closed 1-px outlines,
the way the map side draws its imprints.

``bend_m`` imitates a skeleton from a point cloud: within ``bend_m`` of the true junction each
branch is bent towards the preprocessed ``position_m`` instead of the true centre.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import cv2
import numpy as np

from interkey.config import ImageConfig
from interkey.database.ikdb import Database
from interkey.geo import SE2, Projection, metric_to_pixel
from interkey.types import Modality, Site

SMALL_IMAGE = ImageConfig(size_m=60.0, resolution=0.2)
"""A 300 x 300 px imprint for tests whose property does not depend on size (pair it with
:data:`SMALL_DESCRIBE`)."""


def small_describe_config():
    """A :class:`~interkey.config.DescribeConfig` scaled to :data:`SMALL_IMAGE` (R^o 20 m, R^i 5 m)."""
    from interkey.config import DescribeConfig

    return DescribeConfig(outer_radius_m=20.0, inner_radius_m=5.0, min_branch_length_m=1.5)


def box(centre: Sequence[float], half_size: Sequence[float], yaw: float = 0.0) -> np.ndarray:
    """(4, 2) float64 corners of a rectangle (metres) centred on ``centre``, turned by ``yaw``."""
    hx, hy = half_size
    corners = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]], dtype=float)
    return SE2(float(centre[0]), float(centre[1]), yaw).apply(corners)


def default_buildings(branch_angles_rad: Sequence[float], *, distance_m: float = 25.0) -> list[np.ndarray]:
    """One box per gap between consecutive branches, on the gap's bisector at ``distance_m``,
    sized by the gap so that different junction shapes get different building layouts."""
    a = np.sort(np.mod(np.asarray(branch_angles_rad, dtype=float), 2 * math.pi))
    gaps = np.diff(np.append(a, a[0] + 2 * math.pi))
    out = []
    for start, gap in zip(a, gaps, strict=True):
        mid = start + gap / 2
        half = min(0.35 * distance_m * math.sin(min(gap, math.pi) / 2), 0.3 * distance_m)
        c = distance_m * np.array([math.cos(mid), math.sin(mid)])
        out.append(box(c, (half, 0.6 * half), mid))
    return out


def synthetic_site(
    branch_angles_rad: Sequence[float],
    *,
    image: ImageConfig = ImageConfig(),
    junction_m: Sequence[float] = (0.0, 0.0),
    rotation_rad: float = 0.0,
    position_m: Sequence[float] | None = None,
    bend_m: float = 0.0,
    buildings: Sequence[np.ndarray] | str | None = "default",
    branch_length_m: float | None = None,
    modality: Modality = "map",
    node_id: int | None = None,
) -> Site:
    """Draw a junction Site.

    * ``branch_angles_rad`` -- directions of the branches in the scene frame W.
    * ``image`` -- imprint size and resolution (default: the paper's 750 x 750 px).
    * ``junction_m``, ``rotation_rad`` -- ``T_S_W`` as above.
    * ``position_m`` -- (2,) the preprocessed intersection point in S; default: the true junction.
    * ``bend_m`` -- see the module docstring; 0 draws straight branches.
    * ``buildings`` -- polygons (n, 2) in metres, frame W; ``"default"``: :func:`default_buildings`;
      ``None``: no buildings.
    * ``branch_length_m`` -- branch length from the junction; default: beyond the image border.
    """
    m = image.pixels
    res = image.resolution
    T_S_W = SE2(float(junction_m[0]), float(junction_m[1]), rotation_rad)
    junction = T_S_W.xy
    position = junction if position_m is None else np.asarray(position_m, dtype=float)
    length = image.size_m * 2.0 if branch_length_m is None else branch_length_m

    road = np.zeros((m, m), np.uint8)
    for a in branch_angles_rad:
        u = np.array([math.cos(a + rotation_rad), math.sin(a + rotation_rad)])
        if bend_m > 0.0:
            pts = [position, junction + bend_m * u, junction + length * u]
        else:
            pts = [junction, junction + length * u]
        _polyline(road, np.asarray(pts), m, res, closed=False)

    building = np.zeros((m, m), np.uint8)
    polys = default_buildings(branch_angles_rad) if isinstance(buildings, str) else (buildings or [])
    for poly in polys:
        _polyline(building, T_S_W.apply(poly), m, res, closed=True)

    return Site(
        road=road.astype(bool),
        building=building.astype(bool),
        resolution=res,
        position=np.asarray(position, dtype=float).copy(),
        T_ref_S=SE2.identity(),
        modality=modality,
        node_id=node_id,
    )


_SHIFT = 4  # cv2 sub-pixel bits


def _polyline(img: np.ndarray, xy: np.ndarray, m: int, res: float, *, closed: bool) -> None:
    """Draw metric points (n, 2) of frame S as a 1-px 8-connected polyline into ``img`` in place."""
    rc = metric_to_pixel(xy, m, res)
    # cv2 puts integer coordinates at pixel centres; ours are at +0.5.
    pts = np.round((rc[:, ::-1] - 0.5) * (1 << _SHIFT)).astype(np.int64)
    pts = np.clip(pts, -(1 << 26), 1 << 26).astype(np.int32)
    cv2.polylines(img, [pts.reshape(-1, 1, 2)], closed, 1, thickness=1, lineType=cv2.LINE_8, shift=_SHIFT)


# ---------------------------------------------------------------------------------------------
# A tiny map file
# ---------------------------------------------------------------------------------------------

TINY_MAP_ORIGIN = (49.0, 8.4)
"""(lat, lon) degrees of the local origin of :func:`write_tiny_map`."""


def write_tiny_map(folder, *, name: str = "tiny") -> tuple:
    """Write ``<name>_roads.geojson`` and ``<name>_buildings.geojson`` into ``folder``: a street
    grid with three four-way intersections and one T (local metres: horizontal streets y = 0 and
    100, x in [-80, 200]; vertical streets x = 0, y in [-80, 180], and x = 120, y in [0, 180],
    which makes the T at (120, 0)), all residential with a name, and one building per block side.

    Returns (roads path, buildings path, (4, 2) float64 local metres of the intersections)."""
    import json
    from pathlib import Path

    lat0, lon0 = TINY_MAP_ORIGIN
    m_per_deg_lat = 111_200.0
    m_per_deg_lon = m_per_deg_lat * math.cos(math.radians(lat0))

    def lonlat(points) -> list[list[float]]:
        return [[round(lon0 + x / m_per_deg_lon, 7), round(lat0 + y / m_per_deg_lat, 7)] for x, y in points]

    streets = {
        "Erste Strasse": [(-80, 0), (0, 0), (120, 0), (200, 0)],
        "Zweite Strasse": [(-80, 100), (0, 100), (120, 100), (200, 100)],
        "Dritte Strasse": [(0, -80), (0, 0), (0, 100), (0, 180)],
        "Vierte Strasse": [(120, 0), (120, 100), (120, 180)],
    }
    features = [
        {
            "type": "Feature",
            "properties": {"osm_id": str(1000 + i), "name": n, "highway": "residential"},
            "geometry": {"type": "LineString", "coordinates": lonlat(pts)},
        }
        for i, (n, pts) in enumerate(streets.items())
    ]
    blocks = [(30, 20, 18, 10), (80, 30, 12, 12), (25, 75, 10, 14), (-35, 40, 14, 20), (60, -30, 20, 12),
              (150, 50, 14, 24), (-40, -35, 16, 12), (60, 140, 25, 14), (160, 140, 12, 12)]  # fmt: skip
    buildings = []
    for i, (cx, cy, hx, hy) in enumerate(blocks):
        ring = [
            (cx - hx, cy - hy),
            (cx + hx, cy - hy),
            (cx + hx, cy + hy),
            (cx - hx, cy + hy),
            (cx - hx, cy - hy),
        ]
        buildings.append(
            {
                "type": "Feature",
                "properties": {"osm_way_id": str(2000 + i), "building": "yes"},
                "geometry": {"type": "Polygon", "coordinates": [lonlat(ring)]},
            }
        )
    folder = Path(folder)
    roads = folder / f"{name}_roads.geojson"
    bld = folder / f"{name}_buildings.geojson"
    roads.write_text(json.dumps({"type": "FeatureCollection", "features": features}), encoding="utf-8")
    bld.write_text(json.dumps({"type": "FeatureCollection", "features": buildings}), encoding="utf-8")
    return roads, bld, np.array([[0.0, 0.0], [0.0, 100.0], [120.0, 0.0], [120.0, 100.0]])


def keypoint_database(
    bits: np.ndarray,
    *,
    xy: np.ndarray,
    yaw: np.ndarray,
    node_ids: np.ndarray,
    method: str = "interkey",
    source: str = "test",
    config: dict | None = None,
) -> Database:
    """A database of one keypoint per intersection from given arrays: ``bits`` (N, nbytes) uint8,
    ``xy`` (N, 2) metres in G, ``yaw`` (N,) radians, ``node_ids`` (N,) int64; ``config`` the
    (partial) settings it says it was built with (default: the defaults)."""
    n = len(bits)
    return Database(
        method=method,
        node_id=np.asarray(node_ids, dtype=np.int64),
        xy=xy,
        latlon=np.zeros((n, 2)),
        yaw=np.asarray(yaw, dtype=float),
        bits=bits,
        symmetric=np.zeros(n, bool),
        site_node_id=np.asarray(node_ids, dtype=np.int64),
        site_xy=xy,
        site_keypoints=np.ones(n, np.int32),
        site_branches=np.full(n, 3, np.int32),
        site_reason=np.full(n, "", dtype="<U1"),
        projection=Projection(49.0, 8.4),
        config={} if config is None else config,
        source=source,
    )


def assert_detected_at(position: np.ndarray | None, junction_m: Sequence[float] | None) -> None:
    """A LiDAR detection's ``position`` ((2,) metres, L_c, or None) lies within 2 m of
    ``junction_m``, or there is none when ``junction_m`` is None."""
    if junction_m is None:
        assert position is None
    else:
        assert position is not None
        assert np.linalg.norm(np.asarray(position) - np.asarray(junction_m, dtype=float)) < 2.0
