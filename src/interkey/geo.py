"""Geometry shared by every stage: SE(2) poses, the map projection, georeferences, and the one
pixel <-> metric mapping of imprints.

Frames (see ``docs/conventions.md``):

* ``G``   -- the database's projected map frame: x east, y north, metres (a transverse Mercator
  projection centred on the map, recorded in :class:`Projection`).
* ``L_k`` -- the vehicle (LiDAR) frame of frame k: x forward, y left, z up.
* ``W``   -- the local world frame of a sequence's ground truth (for KITTI: the Velodyne frame of
  frame 0). A :class:`Georeference` ties ``W`` to WGS84.

Poses are named ``T_a_b``: they map points given in frame b to frame a.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import Literal

import numba
import numpy as np
import pyproj

from .errors import InterkeyError, brief

EARTH_RADIUS_M = 6378137.0
"""Equatorial radius used by KITTI's spherical-Mercator pose convention."""


# ---------------------------------------------------------------------------------------------
# SE(2)
# ---------------------------------------------------------------------------------------------


def wrap_angle(a: float | np.ndarray) -> float | np.ndarray:
    """Wrap radians to [-pi, pi); works on floats and arrays alike."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@dataclass(frozen=True)
class SE2:
    """A rigid transform of the plane: rotation by ``yaw`` (radians, counter-clockwise) then
    translation by ``(x, y)`` (metres). As ``T_a_b`` it maps points of frame b into frame a."""

    x: float = 0.0
    y: float = 0.0
    yaw: float = 0.0

    @staticmethod
    def identity() -> SE2:
        return SE2(0.0, 0.0, 0.0)

    @staticmethod
    def from_matrix(m: np.ndarray) -> SE2:
        """From a (3, 3) homogeneous matrix, or the planar part of a (4, 4) one (yaw from its
        rotation's first column, translation from its x and y)."""
        m = np.asarray(m, dtype=float)
        if m.shape == (4, 4):
            return SE2(float(m[0, 3]), float(m[1, 3]), math.atan2(m[1, 0], m[0, 0]))
        if m.shape == (3, 3):
            return SE2(float(m[0, 2]), float(m[1, 2]), math.atan2(m[1, 0], m[0, 0]))
        raise ValueError(f"expected a (3, 3) or (4, 4) matrix, got {m.shape}")

    def matrix(self) -> np.ndarray:
        """(3, 3) float64 homogeneous matrix."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return np.array([[c, -s, self.x], [s, c, self.y], [0.0, 0.0, 1.0]])

    def matrix4(self) -> np.ndarray:
        """(4, 4) float64 homogeneous matrix of the same motion in 3-D (z and roll/pitch zero)."""
        m = np.eye(4)
        m[:2, :2] = self.matrix()[:2, :2]
        m[:2, 3] = (self.x, self.y)
        return m

    def __matmul__(self, other: SE2) -> SE2:
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return SE2(
            self.x + c * other.x - s * other.y,
            self.y + s * other.x + c * other.y,
            float(wrap_angle(self.yaw + other.yaw)),
        )

    def inverse(self) -> SE2:
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return SE2(-(c * self.x + s * self.y), s * self.x - c * self.y, float(wrap_angle(-self.yaw)))

    def apply(self, points: np.ndarray) -> np.ndarray:
        """Map (N, 2) points of frame b into frame a; returns (N, 2) float64."""
        p = np.asarray(points, dtype=float).reshape(-1, 2)
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return np.column_stack((c * p[:, 0] - s * p[:, 1] + self.x, s * p[:, 0] + c * p[:, 1] + self.y))

    @property
    def xy(self) -> np.ndarray:
        """(2,) float64 translation."""
        return np.array([self.x, self.y])


def planar(T: np.ndarray) -> np.ndarray:
    """Planar part of a stack of 3-D poses: (N, 4, 4) -> (N, 3) float64 columns x, y, yaw."""
    T = np.asarray(T, dtype=float)
    return np.column_stack((T[:, 0, 3], T[:, 1, 3], np.arctan2(T[:, 1, 0], T[:, 0, 0])))


# ---------------------------------------------------------------------------------------------
# Map projection
# ---------------------------------------------------------------------------------------------


def check_latlon(lat: float, lon: float, *, what: str) -> None:
    """Raise :class:`InterkeyError` ``"{what}: ..."`` unless ``lat``, ``lon`` are finite degrees
    with |lat| <= 90 and |lon| <= 180 (pyproj raises ``CRSError`` or returns infinities for
    others, far from where the number came from)."""
    ok = (
        isinstance(lat, (int, float))
        and isinstance(lon, (int, float))
        and math.isfinite(lat)
        and math.isfinite(lon)
        and -90.0 <= lat <= 90.0
        and -180.0 <= lon <= 180.0
    )
    if not ok:
        raise InterkeyError(
            f"{what}: ({brief(lat)}, {brief(lon)}) is not a latitude within +-90 and a longitude "
            "within +-180 degrees"
        )


@dataclass(frozen=True)
class Projection:
    """A transverse Mercator projection (WGS84, scale 1) centred on ``(lat0, lon0)`` degrees; it
    defines the metric frame G of a map and of the database built from it (x east, y north, m).

    Within the few kilometres of a map the scale error is below 1e-6; meridian convergence is
    accounted for where headings are converted (:meth:`Georeference.poses_in`)."""

    lat0: float
    lon0: float

    def __post_init__(self) -> None:
        check_latlon(self.lat0, self.lon0, what="projection centre")

    @property
    def proj_string(self) -> str:
        return (
            f"+proj=tmerc +lat_0={self.lat0:.9f} +lon_0={self.lon0:.9f} +k=1 +x_0=0 +y_0=0 "
            "+ellps=WGS84 +units=m +no_defs"
        )

    @staticmethod
    def centred_on(lat: np.ndarray, lon: np.ndarray) -> Projection:
        """The projection centred on the middle of the bounding box of the given degrees."""
        lat = np.asarray(lat, dtype=float)
        lon = np.asarray(lon, dtype=float)
        if lat.size == 0:
            raise InterkeyError("cannot centre a projection on no coordinates")
        return Projection(
            round(float(lat.min() + lat.max()) / 2.0, 7), round(float(lon.min() + lon.max()) / 2.0, 7)
        )

    def forward(self, lat: np.ndarray, lon: np.ndarray) -> np.ndarray:
        """WGS84 degrees -> (N, 2) float64 metres in G."""
        x, y = _transformer(self.proj_string, forward=True).transform(
            np.asarray(lon, dtype=float), np.asarray(lat, dtype=float)
        )
        return np.column_stack((np.atleast_1d(x), np.atleast_1d(y)))

    def inverse(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N, 2) metres in G -> (lat, lon) degrees, each (N,) float64."""
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        lon, lat = _transformer(self.proj_string, forward=False).transform(xy[:, 0], xy[:, 1])
        return np.atleast_1d(lat), np.atleast_1d(lon)

    def to_dict(self) -> dict[str, object]:
        return {"kind": "tmerc", "lat0": self.lat0, "lon0": self.lon0, "proj": self.proj_string}

    @staticmethod
    def from_dict(d: dict[str, object], *, source: str = "projection") -> Projection:
        """The inverse of :meth:`to_dict`; a malformed one is an :class:`InterkeyError` naming
        ``source``."""
        try:
            return Projection(_number(d["lat0"]), _number(d["lon0"]))
        except (KeyError, TypeError, ValueError, InterkeyError) as exc:
            raise InterkeyError(f"{source}: not a valid projection ({_why(exc)})") from None


MAP_MAX_HALF_WIDTH_M = 200_000.0
"""How far a map may reach east or west of its projection's central meridian, metres: frame G's
transverse Mercator (scale 1 on the central meridian) stretches distances by about
``x^2 / (2 R^2)`` at ``x`` metres from it, 4.9e-4 at 200 km, i.e. 3 cm across the 60 m half of an
imprint (a fifth of a 0.16 m pixel). A map may be at most 400 km wide (at its lowest latitude)."""

MAP_MAX_CONVERGENCE_DEG = 5.0
"""The largest angle between frame G's y axis and a meridian within a map, degrees (about
``dlon * sin(lat)`` at longitude ``dlon`` from the central meridian): the tiled build's overlap
(1.1 x the imprint's half size, ``database/tiles.py``) covers an imprint turned by up to 5 degrees
(cos 5 + sin 5 = 1.08)."""


def map_projection(
    lat_range: tuple[float, float], lon_range: tuple[float, float], *, source: str
) -> Projection:
    """Frame G of a map whose located nodes span ``lat_range`` x ``lon_range`` (min, max) degrees:
    the projection centred on that box (:meth:`Projection.centred_on`), refused with an
    :class:`InterkeyError` naming ``source`` when the map crosses the antimeridian or spans more than
    the projection's stated accuracy allows (:data:`MAP_MAX_HALF_WIDTH_M`,
    :data:`MAP_MAX_CONVERGENCE_DEG`; ``docs/map.md``). Every reader of a whole map -- the direct one
    and the tiled build -- chooses frame G here."""
    lat_lo, lat_hi = (float(v) for v in lat_range)
    lon_lo, lon_hi = (float(v) for v in lon_range)
    span = lon_hi - lon_lo
    where = f"latitudes {lat_lo:.4f} to {lat_hi:.4f}, longitudes {lon_lo:.4f} to {lon_hi:.4f}"
    if span > 180.0:
        raise InterkeyError(
            f"{source}: the map crosses the antimeridian or spans more than half the globe ({where}); "
            "interkey projects a map onto one plane: cut it at 180 degrees into maps of at most "
            f"{2 * MAP_MAX_HALF_WIDTH_M / 1000:.0f} km across"
        )
    # The point farthest from the central meridian lies at the box's latitude nearest the equator.
    nearest = 0.0 if lat_lo <= 0.0 <= lat_hi else min(abs(lat_lo), abs(lat_hi))
    half_width = EARTH_RADIUS_M * math.cos(math.radians(nearest)) * math.radians(span / 2.0)
    convergence = span / 2.0 * math.sin(math.radians(max(abs(lat_lo), abs(lat_hi))))
    if half_width > MAP_MAX_HALF_WIDTH_M or convergence > MAP_MAX_CONVERGENCE_DEG:
        raise InterkeyError(
            f"{source}: the map is {2 * half_width / 1000:.0f} km wide east-west, its meridians up to "
            f"{convergence:.1f} degrees off frame G's north ({where}); its projection holds its stated "
            f"accuracy within {2 * MAP_MAX_HALF_WIDTH_M / 1000:.0f} km and {MAP_MAX_CONVERGENCE_DEG:g} "
            "degrees only: split it into smaller maps"
        )
    return Projection.centred_on(np.array([lat_lo, lat_hi]), np.array([lon_lo, lon_hi]))


@lru_cache(maxsize=32)
def _transformer(proj_string: str, *, forward: bool) -> pyproj.Transformer:
    crs = pyproj.CRS.from_proj4(proj_string)
    wgs84 = pyproj.CRS.from_epsg(4326)
    src, dst = (wgs84, crs) if forward else (crs, wgs84)
    return pyproj.Transformer.from_crs(src, dst, always_xy=True)


# ---------------------------------------------------------------------------------------------
# Georeference of a sequence's ground-truth world frame W
# ---------------------------------------------------------------------------------------------

Convention = Literal["mercator", "enu", "tmerc"]


@dataclass(frozen=True)
class Georeference:
    """Ties a sequence's ground-truth world frame ``W`` to WGS84.

    ``T_local_W`` (4, 4) maps W into a local metric frame (x east, y north, z up, metres) whose
    origin is ``(lat0, lon0, alt0)``. The local frame is turned into degrees by ``convention``:

    * ``"mercator"`` -- KITTI's spherical Mercator (devkit ``convertOxtsToPose``): scale cos(lat0),
      R = 6378137 m. The KITTI odometry ground truth is in this metric.
    * ``"enu"``      -- WGS84 topocentric east-north-up.
    * ``"tmerc"``    -- the transverse Mercator :class:`Projection` centred on (lat0, lon0); the
      simulator writes this one, so that W is exactly the frame G of its map.
    """

    lat0: float
    lon0: float
    alt0: float
    convention: Convention
    T_local_W: np.ndarray

    def __post_init__(self) -> None:
        check_latlon(self.lat0, self.lon0, what="georeference origin")
        if not math.isfinite(self.alt0):
            raise InterkeyError(f"georeference origin: altitude {brief(self.alt0)} is not finite")
        if self.convention == "mercator" and abs(self.lat0) > MERCATOR_MAX_LAT:
            raise InterkeyError(
                f"georeference origin: latitude {self.lat0} is beyond the +-{MERCATOR_MAX_LAT} degrees "
                "where KITTI's Mercator convention is defined"
            )
        T = np.asarray(self.T_local_W)
        if T.shape != (4, 4) or not np.isfinite(T).all():
            raise InterkeyError("georeference: T_local_W must be a 4x4 matrix of finite numbers")
        R = T[:3, :3]
        rigid = (  # magnitudes first: R.T @ R of entries of 1e200 would overflow
            float(np.abs(T).max()) <= MAX_OFFSET_M
            and np.allclose(R.T @ R, np.eye(3), atol=1e-3)
            and np.linalg.det(R) > 0
            and np.allclose(T[3], (0.0, 0.0, 0.0, 1.0))
        )
        if not rigid:
            raise InterkeyError(
                "georeference: T_local_W must be a rigid transform (a rotation and a translation "
                f"within {MAX_OFFSET_M:g} m)"
            )

    def local_to_latlon(self, en: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N, 2) east/north metres of the local frame -> (lat, lon) degrees, (N,) each."""
        en = np.asarray(en, dtype=float).reshape(-1, 2)
        if self.convention == "tmerc":
            return Projection(self.lat0, self.lon0).inverse(en)
        if self.convention == "mercator":
            s = math.cos(math.radians(self.lat0))
            x0 = s * EARTH_RADIUS_M * math.radians(self.lon0)
            y0 = s * EARTH_RADIUS_M * math.log(math.tan(math.pi / 4 + math.radians(self.lat0) / 2))
            lon = np.degrees((x0 + en[:, 0]) / (s * EARTH_RADIUS_M))
            lat = np.degrees(2.0 * np.arctan(np.exp((y0 + en[:, 1]) / (s * EARTH_RADIUS_M))) - math.pi / 2)
            return lat, lon
        if self.convention == "enu":
            t = _enu_transformer(self.lat0, self.lon0, self.alt0)
            lon, lat, _ = t.transform(en[:, 0], en[:, 1], np.zeros(len(en)), direction="INVERSE")
            return np.atleast_1d(lat), np.atleast_1d(lon)
        raise InterkeyError(f"unknown georeference convention {self.convention!r}")

    def world_to_latlon(self, p_W: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N, 3) points in W (or (N, 2), taken at z = 0 in W) -> (lat, lon) degrees.

        W may be tilted against the local level frame (KITTI's W is the first scan's Velodyne
        frame, with its roll and pitch), so a point's height in W moves it horizontally."""
        p_W = np.asarray(p_W, dtype=float)
        p_W = p_W.reshape(-1, p_W.shape[-1] if p_W.ndim > 1 else 2)
        if p_W.shape[1] == 2:
            p_W = np.column_stack((p_W, np.zeros(len(p_W))))
        p = np.column_stack((p_W[:, :3], np.ones(len(p_W))))
        local = p @ np.asarray(self.T_local_W, dtype=float).T
        return self.local_to_latlon(local[:, :2])

    def poses_in(self, projection: Projection, T_W_L: np.ndarray) -> np.ndarray:
        """Vehicle poses (N, 4, 4) in W -> (N, 3) float64 x, y, yaw in the frame G of
        ``projection`` (metres, radians). Yaw is the heading of the vehicle's x axis, measured in G
        by projecting a point 10 m ahead, so meridian convergence and scale are accounted for."""
        T = np.asarray(T_W_L, dtype=float).reshape(-1, 4, 4)
        origin = T[:, :3, 3]
        ahead = (T @ np.array([10.0, 0.0, 0.0, 1.0]))[:, :3]
        lat, lon = self.world_to_latlon(np.vstack((origin, ahead)))
        g = projection.forward(lat, lon)
        n = len(T)
        d = g[n:] - g[:n]
        return np.column_stack((g[:n], np.arctan2(d[:, 1], d[:, 0])))

    def to_dict(self) -> dict[str, object]:
        return {
            "lat0": self.lat0,
            "lon0": self.lon0,
            "alt0": self.alt0,
            "convention": self.convention,
            "T_local_W": np.asarray(self.T_local_W, dtype=float).tolist(),
        }

    @staticmethod
    def from_dict(d: dict[str, object], *, source: str = "georeference") -> Georeference:
        try:
            T = np.asarray(d["T_local_W"], dtype=float)
            conv = d["convention"]
            if T.shape != (4, 4):
                raise ValueError("T_local_W must be a 4x4 matrix")
            if conv not in ("mercator", "enu", "tmerc"):
                raise ValueError(f"unknown convention {brief(conv)}")
            return Georeference(
                _number(d["lat0"]),
                _number(d["lon0"]),
                _number(d.get("alt0", 0.0)),
                conv,  # type: ignore[arg-type]
                T,
            )
        except (KeyError, TypeError, ValueError, OverflowError, InterkeyError) as exc:
            raise InterkeyError(f"{source}: not a valid georeference ({_why(exc)})") from None


MERCATOR_MAX_LAT = 85.0
"""KITTI's spherical Mercator scales by cos(lat0): it is refused beyond this latitude."""

MAX_OFFSET_M = 1.0e7
"""A georeference's local frame lies within this distance of its origin (a quarter of the Earth)."""


def _number(value: object) -> float:
    """A JSON number as float; strings, booleans and nulls are refused (``float("nan")`` would
    accept the string "nan")."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{brief(value)} is not a number")
    return float(value)


def _why(exc: BaseException) -> str:
    """The reason of a refusal, for a message: a missing key is named as such."""
    if isinstance(exc, KeyError):
        return f"no {brief(exc.args[0] if exc.args else '')}"
    return " ".join(str(exc).split())


@lru_cache(maxsize=16)
def _enu_transformer(lat0: float, lon0: float, alt0: float) -> pyproj.Transformer:
    topo = (
        f"+proj=pipeline +step +proj=cart +ellps=WGS84 +step +proj=topocentric +ellps=WGS84 "
        f"+lat_0={lat0} +lon_0={lon0} +h_0={alt0}"
    )
    geo = "+proj=pipeline +step +proj=unitconvert +xy_in=deg +xy_out=rad +step "
    return pyproj.Transformer.from_pipeline(geo + topo.removeprefix("+proj=pipeline +step "))


# ---------------------------------------------------------------------------------------------
# Imprint pixels <-> metres. The only place that knows how an imprint is laid out.
# ---------------------------------------------------------------------------------------------


def pixels(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(rows, cols), each (n,) int64 in raster order, of the set pixels of an (M, M) bool or
    uint8 image. (``np.nonzero`` takes milliseconds on a sparse 750 x 750 image, OpenCV's
    ``findNonZero`` half a millisecond; :func:`_set_pixels` skips eight empty pixels at a time.)"""
    img = np.ascontiguousarray(mask)
    if img.dtype == bool:
        img = img.view(np.uint8)
    if img.ndim != 2 or img.dtype != np.uint8:
        raise ValueError(f"pixels: expected an (H, W) bool or uint8 image, got {img.dtype} {img.shape}")
    if img.size == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    return _set_pixels(img.reshape(-1), img.shape[1])


@numba.njit(cache=True)
def _set_pixels(flat: np.ndarray, width: int) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover
    """(rows, cols) (n,) int64 of the non-zero bytes of the flat (H * W,) uint8 image, in raster
    order. Two passes (count, then fill) over 8-byte words, each word's bytes looked at only when
    the word is not 0: a centreline imprint has one pixel set in a few hundred."""
    n = flat.shape[0]
    whole = n - n % 8
    words = flat[:whole].view(np.uint64)
    count = 0
    for i in range(words.shape[0]):
        if words[i] != 0:
            for j in range(8 * i, 8 * i + 8):
                if flat[j] != 0:
                    count += 1
    for j in range(whole, n):
        if flat[j] != 0:
            count += 1
    rows = np.empty(count, np.int64)
    cols = np.empty(count, np.int64)
    k = 0
    for i in range(words.shape[0]):
        if words[i] != 0:
            r = (8 * i) // width
            c = 8 * i - r * width
            for j in range(8 * i, 8 * i + 8):
                if flat[j] != 0:
                    rows[k] = r
                    cols[k] = c
                    k += 1
                c += 1
                if c == width:
                    c = 0
                    r += 1
    for j in range(whole, n):
        if flat[j] != 0:
            rows[k] = j // width
            cols[k] = j % width
            k += 1
    return rows, cols


RIM_PX = 1.5
"""Pixels: a 1-px line that crosses a circle has a pixel centre within sqrt(2) px outside it, so a
piece "reaches" a circle of radius r (pixels) when one of its pixel centres lies within r + RIM_PX
of the centre (eq. 3's branches and the detector's refinement alike)."""


def metric_to_pixel(xy: np.ndarray, m: int, resolution: float) -> np.ndarray:
    """(N, 2) metres (x, y) in an imprint's frame -> (N, 2) float64 (row, col), continuous.

    The frame's origin is the image centre; +x points along increasing columns, +y along
    decreasing rows (up). Pixel (row, col) covers [row, row + 1) x [col, col + 1), so its centre
    is at (row + 0.5, col + 0.5)."""
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    half = m / 2.0
    return np.column_stack((half - xy[:, 1] / resolution, half + xy[:, 0] / resolution))


def pixel_to_metric(rc: np.ndarray, m: int, resolution: float) -> np.ndarray:
    """Inverse of :func:`metric_to_pixel`: (N, 2) (row, col) -> (N, 2) metres (x, y). Integer
    indices give the metric position of the pixel's corner; add 0.5 for its centre."""
    rc = np.asarray(rc, dtype=float).reshape(-1, 2)
    half = m / 2.0
    return np.column_stack(((rc[:, 1] - half) * resolution, (half - rc[:, 0]) * resolution))


def pixel_centres_to_metric(rows: np.ndarray, cols: np.ndarray, m: int, resolution: float) -> np.ndarray:
    """Metric (x, y) of the centres of integer pixels: (N,) rows, (N,) cols -> (N, 2) metres."""
    return pixel_to_metric(np.column_stack((np.asarray(rows) + 0.5, np.asarray(cols) + 0.5)), m, resolution)


def angle_in_image(v: np.ndarray) -> np.ndarray:
    """Direction angle of (N, 2) metric vectors of an imprint's frame in [0, 2 pi), counter-
    clockwise from +x (image right). It is the "angle in the image coordinate system" that breaks
    ties between symmetric orientations (Sec. III-C2)."""
    v = np.asarray(v, dtype=float).reshape(-1, 2)
    return np.mod(np.arctan2(v[:, 1], v[:, 0]), 2.0 * math.pi)
