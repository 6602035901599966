"""Pieces every picture shares: the map background around a trajectory, the error classes of
Fig. 4, a round scale-bar length, and latitude / longitude axes beside the metres of the map
frame G."""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
import shapely

from ..config import RoadsConfig
from ..geo import Projection
from ..osm.graph import drivable_graph
from ..types import MapData

if TYPE_CHECKING:
    from matplotlib.axes import Axes


def map_background(
    data: MapData | None, around_xy: np.ndarray, margin_m: float
) -> tuple[np.ndarray, list[shapely.Polygon | shapely.MultiPolygon]]:
    """What the map figures draw beneath a trajectory: the drivable road segments (every road a
    car may use, preset ``drive``) and the building footprints of ``data`` that lie wholly inside
    the bounding box of ``around_xy`` widened by ``margin_m``.

    ``around_xy`` is (N, 2) float metres in frame G (NaN rows ignored). Returns the segments as
    (E, 2, 2) float64 metres in G (``[e, 0]``, ``[e, 1]`` the ends) and the footprints as shapely
    polygons in G; none of either where ``data`` is None."""
    if data is None:
        return np.zeros((0, 2, 2)), []
    graph = drivable_graph(data.roads, RoadsConfig(preset="drive"))
    segments = graph.xy[graph.edges]
    lo = np.nanmin(around_xy, axis=0) - margin_m
    hi = np.nanmax(around_xy, axis=0) + margin_m
    keep = np.all((segments.min(axis=1) > lo) & (segments.max(axis=1) < hi), axis=1)
    buildings = [b.polygon for b in data.buildings if _inside(b.polygon.bounds, lo, hi)]
    return segments[keep], buildings


def _inside(bounds: tuple[float, float, float, float], lo: np.ndarray, hi: np.ndarray) -> bool:
    return bounds[0] > lo[0] and bounds[1] > lo[1] and bounds[2] < hi[0] and bounds[3] < hi[1]


def error_classes(errors: np.ndarray, radii: Sequence[float]) -> np.ndarray:
    """(N,) int64: the class of each position error of ``errors`` ((N,) float metres) as in the
    paper's Fig. 4: ``i`` where ``radii[i - 1] <= error < radii[i]`` (0 below ``radii[0]``,
    ``len(radii)`` at or beyond the last bound), -1 for NaN (no estimate). Strict bounds, as
    Recall@K m's "<": an error equal to a bound falls in the worse class."""
    err = np.asarray(errors, dtype=float).ravel()
    cls = np.full(err.shape, -1, dtype=np.int64)
    ok = np.isfinite(err)
    cls[ok] = np.searchsorted(np.asarray(radii, dtype=float), err[ok], side="right")
    return cls


def scale_bar_length_m(width_m: float) -> float:
    """A round scale-bar length of about a sixth of ``width_m`` (1, 2 or 5 times a power of ten)."""
    target = width_m / 6.0
    power = 10.0 ** np.floor(np.log10(target))
    return float(max(m * power for m in (1.0, 2.0, 5.0) if m * power <= target))


def latlon_axes(ax: Axes, projection: Projection) -> None:
    """Longitude on the top and latitude on the right of a map plot whose data are metres in the
    frame G of ``projection`` (call after the limits are set).

    The scales are read along the lines through the middle of the view; within the few kilometres
    of a plot the meridian convergence of G moves them by well under a tick's precision."""
    from matplotlib.ticker import FormatStrFormatter

    xc, yc = float(np.mean(ax.get_xlim())), float(np.mean(ax.get_ylim()))
    lat_c, lon_c = (float(v[0]) for v in projection.inverse(np.array([[xc, yc]])))

    def along(values: np.ndarray, fn: object) -> np.ndarray:
        v = np.asarray(values, dtype=float)
        return np.asarray(fn(v.ravel()), dtype=float).reshape(v.shape)  # type: ignore[operator]

    def x_to_lon(x: np.ndarray) -> np.ndarray:
        return along(x, lambda v: projection.inverse(np.column_stack((v, np.full(v.size, yc))))[1])

    def lon_to_x(lon: np.ndarray) -> np.ndarray:
        return along(lon, lambda v: projection.forward(np.full(v.size, lat_c), v)[:, 0])

    def y_to_lat(y: np.ndarray) -> np.ndarray:
        return along(y, lambda v: projection.inverse(np.column_stack((np.full(v.size, xc), v)))[0])

    def lat_to_y(lat: np.ndarray) -> np.ndarray:
        return along(lat, lambda v: projection.forward(v, np.full(v.size, lon_c))[:, 1])

    top = ax.secondary_xaxis("top", functions=(x_to_lon, lon_to_x))
    right = ax.secondary_yaxis("right", functions=(y_to_lat, lat_to_y))
    for axis, label in ((top.xaxis, "longitude [°]"), (right.yaxis, "latitude [°]")):
        axis.set_major_formatter(FormatStrFormatter("%.4f"))
        axis.set_label_text(label, fontsize=9)
    top.tick_params(labelsize=7)
    right.tick_params(labelsize=7)
