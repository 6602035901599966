"""The simulated world: what the sensor sees, built from an OSM map but deliberately not equal to it.

:meth:`World.build` turns :class:`~interkey.types.MapData` into a seeded 2.5-D world. It is never
shown to the localizer; only the simulated scans are. The world differs from the map the way the
real world differs from OSM:

* **Smooth offset.** A random displacement field (:class:`OffsetField`, std
  ``cfg.offset_sigma_m`` per axis, correlation length ``cfg.offset_correlation_m``) moves every
  map coordinate: OSM is locally shifted by a metre or two, coherently over hundreds of metres.
* **Buildings.** Every outline moves again by its own rigid jitter (``cfg.building_jitter_m``), a
  share of OSM buildings does not exist (``cfg.missing_building_share``), and buildings absent from
  OSM are added in the blocks (``cfg.extra_building_share``). Buildings are flat-roofed prisms
  ``building:levels`` x 3 m + 1 m high (or ``height``; otherwise a random height by footprint).
* **Streets.** Every highway way is buffered to a width by type, ``lanes`` and ``width``
  (:func:`road_width`); junction corners are rounded (a positive-then-negative buffer, kerb radius
  3 m). From the centreline out a street has its carriageway (road), on a share of the streets
  kerbside parking lanes (``cfg.parking_strip_share``; labelled road, 40 % of them parking) with
  parked cars, on some a grass verge (terrain) with the street trees, sidewalks
  (``cfg.sidewalk_width_m`` +- 30 %, residential classes and up), then the property line.
  Footways are sidewalk, tracks terrain, ``amenity=parking`` is parking with rows of cars, water
  returns nothing, everything else is terrain (gardens, parks).
* **Occluders.** Street trees (``cfg.tree_spacing_m``), trees and bushes in the gardens (dense in
  the front gardens) and parks, hedges, fences and walls along the property lines, street lamps,
  parked cars. ``docs/simulator.md`` lists every size and share.

Representation for ray casting: a 2.5-D raster of ``CELL_M`` = 0.1 m cells, built lazily in tiles
of 256 x 256 cells (25.6 m) only where a scan looks. A cell holds a ground code (its label and kerb
height follow from tables) and two obstacle intervals ``[bottom, top]`` (centimetres above the
road surface) with a material each: layer A for solids (buildings, trunks, cars, fences, hedges,
bushes, poles), layer B for tree crowns (ellipsoids, so each cell has its own interval). Materials
carry a SemanticKITTI label and an extinction coefficient: crowns, hedges and mesh fences are
porous, the rest opaque. Tiles live in a bounded pool (least recently used ones are dropped), so
memory stays at ~0.7 MB per tile whatever the map size.

Heights: the road surface is z = 0 of the world; sidewalks, kerbs and gardens are 0.12 m above it.
The sensor rides ``cfg.sensor_height_m`` above the road surface. (In the exported ground truth the
LiDAR frame origin has z = 0, so the road lies at z = -sensor height in frame W.)
"""

from __future__ import annotations

import logging
import math
from collections.abc import Iterable
from dataclasses import dataclass

import cv2
import numpy as np
import shapely
from shapely.ops import substring

from ..config import SimConfig
from ..errors import MapError
from ..geo import Projection
from ..osm.graph import DRIVE_HIGHWAYS
from ..types import MapData, RoadGraph, Way

log = logging.getLogger(__name__)

CELL_M = 0.1
"""Side of a raster cell, metres."""
TILE_CELLS = 256
"""Cells per tile side (a power of two: the ray caster finds a tile by shifting)."""
TILE_SHIFT = 8
TILE_M = CELL_M * TILE_CELLS

_SHIFT_BITS = 4  # sub-pixel precision of cv2.fillPoly (1/16 cell)

# Ground codes of the raster. Their label, height above the road surface and whether a beam
# returns from them are the tables below (indexed by code).
G_TERRAIN, G_ROAD, G_SIDEWALK, G_PARKING, G_WATER, G_DIRT = range(6)
GROUND_LABEL = np.array([72, 40, 48, 44, 0, 72], dtype=np.uint8)
GROUND_HEIGHT_M = np.array([0.12, 0.0, 0.12, 0.0, 0.0, 0.05], dtype=np.float32)
GROUND_RETURNS = np.array([True, True, True, True, False, True])

# Obstacle materials: label and default extinction (1/m; 0 = opaque) per material.
M_NONE, M_BUILDING, M_WALL, M_FENCE, M_HEDGE, M_BUSH, M_CROWN, M_TRUNK, M_CAR, M_POLE = range(10)
MATERIAL_LABEL = np.array([0, 50, 51, 51, 70, 70, 70, 71, 10, 80], dtype=np.uint8)
_MATERIAL_EXTINCTION = np.array([0.0, 0.0, 0.0, 2.5, 3.0, 2.0, 0.5, 0.0, 0.0, 0.0], dtype=np.float32)

# Road classes: carriageway width (metres) when the way has no width/lanes tags.
_DRIVE_WIDTH_M = {
    "motorway": 14.0, "trunk": 12.0, "primary": 10.5, "secondary": 9.5, "tertiary": 8.0,
    "unclassified": 6.0, "residential": 6.0, "living_street": 5.0, "service": 4.0, "road": 6.0,
}  # fmt: skip
_LINK_WIDTH_M = 6.0
_LANE_WIDTH_M = 3.25
_SERVICE_WIDTH_M = {"parking_aisle": 5.5, "driveway": 3.0, "alley": 3.5, "drive-through": 3.5}
_FOOT_WIDTH_M = {
    "footway": 2.0,
    "pedestrian": 4.0,
    "cycleway": 2.0,
    "path": 1.5,
    "steps": 2.0,
    "bridleway": 2.0,
}
_DIRT_WIDTH_M = {"track": 3.0}
_SIDEWALK_CLASSES = frozenset({"primary", "secondary", "tertiary", "residential", "unclassified"})
_STRIP_CLASSES = frozenset({"tertiary", "residential", "unclassified"})
_STRIP_WIDTH_M = 2.0
_STRIP_PARKING_LABEL_SHARE = 0.4
_VERGE_SHARE = 0.35
_VERGE_WIDTH_M = (0.8, 1.6)
_FRONT_GARDEN_M = 5.0
_FRONT_GARDEN_FACTOR = 8.0
_KERB_RADIUS_M = 3.0


def road_width(way: Way) -> float:
    """Carriageway (or path) width of a way, metres: its ``width`` tag, else ``lanes`` x 3.25 m
    (never narrower than the class default minus 1 m), else a default by ``highway`` (service
    4 m, residential 6.5 m, tertiary 8.5 m, secondary 9.5 m, primary 10.5 m, footway 2 m, ...).
    0 for ways that are not drawn (tunnels, unknown classes)."""
    from ..osm.read import parse_number

    tags = way.tags
    if tags.get("tunnel", "no") not in ("no", "") or tags.get("location") == "underground":
        return 0.0
    hw = way.highway
    width = parse_number(tags.get("width"))
    if width is not None and 1.0 <= width <= 60.0:
        return float(width)
    if hw in _FOOT_WIDTH_M:
        return _FOOT_WIDTH_M[hw]
    if hw in _DIRT_WIDTH_M:
        return _DIRT_WIDTH_M[hw]
    if hw == "service":
        return _SERVICE_WIDTH_M.get(tags.get("service", ""), _DRIVE_WIDTH_M["service"])
    base = _LINK_WIDTH_M if hw.endswith("_link") else _DRIVE_WIDTH_M.get(hw)
    if base is None:
        return 0.0
    lanes = parse_number(tags.get("lanes"))
    if lanes is not None and 1 <= lanes <= 10:
        return float(max(lanes * _LANE_WIDTH_M, base - 1.0))
    return base


def way_kind(way: Way) -> str:
    """``"drive"`` (carriageway, label road), ``"foot"`` (sidewalk label), ``"dirt"`` (terrain
    label) or ``"none"`` (not drawn)."""
    if way.highway in DRIVE_HIGHWAYS:
        return "drive"
    if way.highway in _FOOT_WIDTH_M:
        return "foot"
    if way.highway in _DIRT_WIDTH_M:
        return "dirt"
    return "none"


# ---------------------------------------------------------------------------------------------
# The smooth map-to-world offset
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class OffsetField:
    """A smooth random displacement of the plane: ``world = map + d(map)``.

    ``d`` is a sum of K random plane waves per axis, ``d_c(p) = A sum_i cos(k_i . p + phi_ic)``,
    with wave vectors ``k_i`` (K, 2) rad/m drawn from N(0, 1/L^2) per component and amplitude
    ``A = sigma sqrt(2 / K)``: in expectation over seeds each component has std ``sigma`` and the
    covariance ``sigma^2 exp(-r^2 / 2 L^2)`` (Gaussian, correlation length L)."""

    wavevectors: np.ndarray
    phases: np.ndarray
    amplitude: float

    @staticmethod
    def random(
        sigma_m: float, correlation_m: float, rng: np.random.Generator, *, waves: int = 16
    ) -> OffsetField:
        k = rng.normal(0.0, 1.0 / correlation_m, size=(waves, 2))
        phases = rng.uniform(0.0, 2.0 * math.pi, size=(waves, 2))
        return OffsetField(k, phases, float(sigma_m) * math.sqrt(2.0 / waves))

    @staticmethod
    def from_config(cfg: SimConfig) -> OffsetField:
        """The field of the world that :meth:`World.build` makes with ``cfg`` (same seed)."""
        return OffsetField.random(cfg.offset_sigma_m, cfg.offset_correlation_m, _rng(cfg.seed, _S_OFFSET))

    def displacement(self, xy: np.ndarray) -> np.ndarray:
        """(N, 2) metres in G -> (N, 2) displacement, metres."""
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        arg = xy @ self.wavevectors.T
        return self.amplitude * np.column_stack(
            (np.cos(arg + self.phases[:, 0]).sum(axis=1), np.cos(arg + self.phases[:, 1]).sum(axis=1))
        )

    def apply(self, xy: np.ndarray) -> np.ndarray:
        """Map coordinates (N, 2) -> world coordinates (N, 2), frame G, metres."""
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        return xy + self.displacement(xy)

    def apply_poses(self, poses: np.ndarray) -> np.ndarray:
        """(N, 3) planar poses (x, y, yaw) in the map -> the same poses carried into the world:
        positions displaced, yaw turned by the field's local rotation (a point 1 m ahead is
        displaced too)."""
        poses = np.asarray(poses, dtype=float).reshape(-1, 3)
        p = self.apply(poses[:, :2])
        ahead = self.apply(poses[:, :2] + np.column_stack((np.cos(poses[:, 2]), np.sin(poses[:, 2]))))
        d = ahead - p
        return np.column_stack((p, np.arctan2(d[:, 1], d[:, 0])))

    def transform(self, geom: shapely.Geometry) -> shapely.Geometry:
        """A shapely geometry (or array of them) with every vertex displaced."""
        return shapely.transform(geom, self.apply)


def _rng(seed: int, *stream: int) -> np.random.Generator:
    """An independent generator per (seed, stream ids): adding a stream never shifts another."""
    return np.random.default_rng([int(seed), *map(int, stream)])


# Stream ids of the random generators (fixed: changing one would change every world).
_S_OFFSET, _S_ROADS, _S_BUILDINGS, _S_EXTRA, _S_TREES, _S_YARD, _S_CARS, _S_BARRIERS, _S_POLES = range(1, 10)


# ---------------------------------------------------------------------------------------------
# Vector content of the world
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Solids:
    """Opaque or porous prisms of raster layer A, in draw order (later ones win where they
    overlap): ``geoms`` (K,) shapely polygons (frame G, metres), ``bottom`` / ``top`` (K,) float64
    metres above the road surface, ``material`` (K,) uint8 (``M_*``), ``kind`` (K,) uint8 (an
    object class used for counting and clearing: see ``_K_*``)."""

    geoms: np.ndarray
    bottom: np.ndarray
    top: np.ndarray
    material: np.ndarray
    kind: np.ndarray

    @staticmethod
    def concat(parts: Iterable[Solids]) -> Solids:
        parts = list(parts)
        return Solids(*(np.concatenate([getattr(p, f) for p in parts]) for f in Solids.__dataclass_fields__))

    def subset(self, mask: np.ndarray) -> Solids:
        return Solids(*(getattr(self, f)[mask] for f in Solids.__dataclass_fields__))

    def __len__(self) -> int:
        return len(self.geoms)


# Object kinds (for statistics and for clearing the vehicle's path).
_K_OSM_BUILDING, _K_EXTRA_BUILDING, _K_CAR, _K_TRUNK, _K_POLE, _K_HEDGE, _K_FENCE, _K_WALL, _K_BUSH = range(9)
_KIND_NAMES = (
    "osm buildings", "extra buildings", "car parts", "trunks", "poles", "hedges", "fences", "walls", "bushes"
)  # fmt: skip


def _solids(geoms: list, bottom: Iterable[float], top: Iterable[float], material: int, kind: int) -> Solids:
    n = len(geoms)
    arr = np.empty(n, dtype=object)
    arr[:] = geoms
    return Solids(
        arr,
        np.asarray(list(bottom), dtype=float).reshape(n),
        np.asarray(list(top), dtype=float).reshape(n),
        np.full(n, material, dtype=np.uint8),
        np.full(n, kind, dtype=np.uint8),
    )


@dataclass(frozen=True)
class Crowns:
    """Tree crowns (raster layer B): ellipsoids of revolution, all arrays (T,) float64 metres --
    centre ``x``, ``y`` (frame G), horizontal ``radius``, centre height ``zc`` and vertical
    half-axis ``half`` (the crown spans ``zc - half`` .. ``zc + half`` above the road)."""

    x: np.ndarray
    y: np.ndarray
    radius: np.ndarray
    zc: np.ndarray
    half: np.ndarray

    def __len__(self) -> int:
        return len(self.x)

    def subset(self, mask: np.ndarray) -> Crowns:
        return Crowns(*(getattr(self, f)[mask] for f in Crowns.__dataclass_fields__))


_TREE_SHAPES = {  # (crown radius range, crown base height range), metres
    "street": ((2.0, 3.5), (2.4, 3.4)),
    "garden": ((1.5, 3.5), (0.8, 2.2)),
    "park": ((2.5, 5.0), (1.5, 3.5)),
}


@dataclass(frozen=True)
class _Trees:
    """Trees before they become a trunk solid and a crown."""

    xy: np.ndarray  # (T, 2)
    trunk_r: np.ndarray
    crown_r: np.ndarray
    base: np.ndarray
    half: np.ndarray

    @staticmethod
    def sample(xy: np.ndarray, rng: np.random.Generator, *, kind: str) -> _Trees:
        """Random trees at (n, 2) positions. ``kind``: ``street`` (crowns from 2.4-3.4 m up,
        clear of traffic), ``garden`` (lower, bushier crowns from 0.8-2.2 m) or ``park`` (big)."""
        n = len(xy)
        (r_lo, r_hi), (b_lo, b_hi) = _TREE_SHAPES[kind]
        crown_r = rng.uniform(r_lo, r_hi, n)
        base = rng.uniform(b_lo, b_hi, n)
        half = crown_r * rng.uniform(0.9, 1.4, n)
        trunk_r = np.clip(0.02 * crown_r + rng.uniform(0.0, 0.05, n), 0.06, 0.2)
        return _Trees(np.asarray(xy, dtype=float).reshape(n, 2), trunk_r, crown_r, base, half)

    @staticmethod
    def concat(parts: Iterable[_Trees]) -> _Trees:
        parts = list(parts)
        return _Trees(*(np.concatenate([getattr(p, f) for p in parts]) for f in _Trees.__dataclass_fields__))


# ---------------------------------------------------------------------------------------------
# The world
# ---------------------------------------------------------------------------------------------


class World:
    """A simulated world in the map frame G (see the module docstring). Build with :meth:`build`.

    Attributes: ``projection`` (of the map), ``cfg``, ``offset`` (:class:`OffsetField`),
    ``extent`` (4,) ``xmin, ymin, xmax, ymax`` of the map's data in G (trajectories must stay
    inside), ``counts`` (how many objects of each kind the world holds) and ``source``."""

    def __init__(
        self,
        *,
        projection: Projection,
        cfg: SimConfig,
        offset: OffsetField,
        extent: np.ndarray,
        ground: list[tuple[int, np.ndarray]],
        solids: Solids,
        crowns: Crowns,
        source: str,
    ) -> None:
        self.projection = projection
        self.cfg = cfg
        self.offset = offset
        self.extent = np.asarray(extent, dtype=float)
        self.source = source
        self._ground = [(code, geoms, shapely.STRtree(geoms)) for code, geoms in ground if len(geoms)]
        self.solids = solids
        self.crowns = crowns
        self._solid_tree = shapely.STRtree(solids.geoms)
        self.extinction = _MATERIAL_EXTINCTION.copy()
        self.extinction[M_CROWN] = cfg.crown_extinction_per_m
        # Tile grid: covers the world's content with one tile of margin; beyond it the world is
        # plain terrain.
        bounds = [self.extent]
        if len(solids):
            bounds.append(np.asarray(shapely.total_bounds(solids.geoms)))
        b = np.vstack(bounds)
        lo = np.floor(b[:, :2].min(axis=0) / TILE_M) - 1
        hi = np.ceil(b[:, 2:].max(axis=0) / TILE_M) + 1
        self.origin = lo * TILE_M
        self.grid_tiles = (int(hi[1] - lo[1]), int(hi[0] - lo[0]))  # (ny, nx)
        self._pool = _TilePool(self)

    # -- construction --------------------------------------------------------------------------

    @classmethod
    def build(cls, data: MapData, cfg: SimConfig, *, clear_path: np.ndarray | None = None) -> World:
        """Build the world of a map (seeded by ``cfg.seed``; the module docstring lists what is in it).

        Parameters
        ----------
        data
            The map (frame G), e.g. from :func:`interkey.osm.read.read_map`.
        cfg
            Simulator configuration.
        clear_path
            Optional (N, 2) float64 positions (metres, frame G, world coordinates) of the vehicle:
            every obstacle within 2 m of the polyline through them is cut away, so the simulated
            vehicle never drives through a parked car, a hedge, or a building that the offsets
            moved onto its real path.

        Raises
        ------
        MapError
            The map has no roads to build streets from.
        """
        return _Builder(data, cfg).build(clear_path)

    # -- queries -------------------------------------------------------------------------------

    @property
    def counts(self) -> dict[str, int]:
        out = {name: int(np.count_nonzero(self.solids.kind == k)) for k, name in enumerate(_KIND_NAMES)}
        out["cars"] = out.pop("car parts") // 2
        out["tree crowns"] = len(self.crowns)
        return out

    def raster(self, centre_xy: np.ndarray, radius_m: float) -> RasterView:
        """The raster (see :class:`RasterView`) with every tile within ``radius_m`` of
        ``centre_xy`` (2,) built."""
        return self._pool.view(np.asarray(centre_xy, dtype=float), float(radius_m))

    def ground_code(self, xy: np.ndarray) -> np.ndarray:
        """(N,) uint8 ground codes (``G_*``) at positions (N, 2) in G; for tests and plots."""
        return self._sample(xy)[0]

    def obstacles(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Obstacles at positions (N, 2): layer A material (N,) uint8 and top (N,) metres, layer B
        (crown) material and top; material 0 / top 0 where there is nothing."""
        _, am, at, bm, bt = self._sample(xy)
        return am, at, bm, bt

    def _sample(self, xy: np.ndarray) -> tuple[np.ndarray, ...]:
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        n = len(xy)
        out = (np.zeros(n, np.uint8), np.zeros(n, np.uint8), np.zeros(n), np.zeros(n, np.uint8), np.zeros(n))
        for i, p in enumerate(xy):
            v = self.raster(p, 0.0)
            ix, iy = v.cell_of(p)
            slot = v.slot_at(ix, iy)
            if slot < 0:
                continue
            lx, ly = ix & (TILE_CELLS - 1), iy & (TILE_CELLS - 1)
            pool = self._pool
            out[0][i] = pool.ground[slot, ly, lx]
            out[1][i] = pool.a_mat[slot, ly, lx]
            out[2][i] = pool.a_top[slot, ly, lx] / 100.0
            out[3][i] = pool.b_mat[slot, ly, lx]
            out[4][i] = pool.b_top[slot, ly, lx] / 100.0
        return out

    # -- rasterising one tile ------------------------------------------------------------------

    def _rasterise(self, ty: int, tx: int, out: tuple[np.ndarray, ...]) -> None:
        """Fill the arrays of one tile (ground, a_bot, a_top, a_mat, b_bot, b_top, b_mat)."""
        ground, a_bot, a_top, a_mat, b_bot, b_top, b_mat = out
        x0 = self.origin[0] + tx * TILE_M
        y0 = self.origin[1] + ty * TILE_M
        box = shapely.box(x0, y0, x0 + TILE_M, y0 + TILE_M)
        ground[:] = G_TERRAIN
        for code, geoms, tree in self._ground:
            idx = tree.query(box)
            if len(idx):
                _fill(ground, geoms[np.sort(idx)], x0, y0, code)
        # Layer A: each solid's index + 1, painted in draw order, then looked up.
        ids = np.zeros((TILE_CELLS, TILE_CELLS), dtype=np.int32)
        for i in np.sort(self._solid_tree.query(box)):
            _fill(ids, self.solids.geoms[i : i + 1], x0, y0, int(i) + 1)
        hit = ids > 0
        k = ids[hit] - 1
        a_bot[:] = 0
        a_top[:] = 0
        a_mat[:] = M_NONE
        a_bot[hit] = np.round(self.solids.bottom[k] * 100.0).astype(np.uint16)
        a_top[hit] = np.round(self.solids.top[k] * 100.0).astype(np.uint16)
        a_mat[hit] = self.solids.material[k]
        # Layer B: crown ellipsoids, merged into one interval per cell where they overlap.
        b_bot[:] = 0
        b_top[:] = 0
        b_mat[:] = M_NONE
        c = self.crowns
        if len(c):
            near = (
                (c.x + c.radius > x0) & (c.x - c.radius < x0 + TILE_M)
                & (c.y + c.radius > y0) & (c.y - c.radius < y0 + TILE_M)
            )  # fmt: skip
            lo = np.full((TILE_CELLS, TILE_CELLS), np.inf)
            hi = np.full((TILE_CELLS, TILE_CELLS), -np.inf)
            for j in np.flatnonzero(near):
                _crown(lo, hi, c.x[j] - x0, c.y[j] - y0, c.radius[j], c.zc[j], c.half[j])
            some = hi > lo
            b_bot[some] = np.round(lo[some] * 100.0).astype(np.uint16)
            b_top[some] = np.round(hi[some] * 100.0).astype(np.uint16)
            b_mat[some] = M_CROWN


def _fill(img: np.ndarray, geoms: np.ndarray, x0: float, y0: float, value: int) -> None:
    """Paint polygons (array of shapely geometries, frame G) into a tile whose lower-left corner is
    (x0, y0): cell (row iy, col ix) covers x0 + [ix, ix + 1) * CELL_M, y0 + [iy, iy + 1) * CELL_M.
    Inner rings are holes (cv2's even-odd fill)."""
    polys = shapely.get_parts(geoms)
    polys = polys[shapely.get_type_id(polys) == 3]
    if len(polys) == 0:
        return
    rings = shapely.get_rings(polys)
    coords, index = shapely.get_coordinates(rings, return_index=True)
    # cv2 puts integer coordinates at pixel centres; cell ix's centre is x0 + (ix + 0.5) * CELL_M.
    scale = (1 << _SHIFT_BITS) / CELL_M
    pix = np.round((coords - (x0, y0)) * scale - 0.5 * (1 << _SHIFT_BITS)).astype(np.int32)
    cuts = np.flatnonzero(np.diff(index)) + 1
    cv2.fillPoly(img, np.split(pix, cuts), int(value), lineType=cv2.LINE_8, shift=_SHIFT_BITS)


def _crown(lo: np.ndarray, hi: np.ndarray, cx: float, cy: float, r: float, zc: float, half: float) -> None:
    """Merge one crown ellipsoid (centre (cx, cy) in tile metres) into the per-cell intervals."""
    i0 = max(math.floor((cx - r) / CELL_M), 0)
    i1 = min(math.ceil((cx + r) / CELL_M), TILE_CELLS)
    j0 = max(math.floor((cy - r) / CELL_M), 0)
    j1 = min(math.ceil((cy + r) / CELL_M), TILE_CELLS)
    if i0 >= i1 or j0 >= j1:
        return
    xs = (np.arange(i0, i1) + 0.5) * CELL_M - cx
    ys = (np.arange(j0, j1) + 0.5) * CELL_M - cy
    rho2 = (xs[None, :] ** 2 + ys[:, None] ** 2) / (r * r)
    inside = rho2 < 1.0
    h = half * np.sqrt(np.clip(1.0 - rho2, 0.0, 1.0))
    sub_lo = lo[j0:j1, i0:i1]
    sub_hi = hi[j0:j1, i0:i1]
    np.minimum(sub_lo, np.where(inside, zc - h, np.inf), out=sub_lo)
    np.maximum(sub_hi, np.where(inside, zc + h, -np.inf), out=sub_hi)


# ---------------------------------------------------------------------------------------------
# The tile pool handed to the ray caster
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class RasterView:
    """The arrays the ray caster reads (all owned by the world's tile pool; read only).

    * ``origin`` (2,) -- G coordinates of the grid's lower-left corner; cell (iy, ix) covers
      ``origin + [ix, ix + 1) x [iy, iy + 1) * CELL_M``.
    * ``slot_of`` (ny, nx) int32 -- pool slot of each tile, -1 where not built (plain terrain).
    * ``ground`` (S, 256, 256) uint8 ground codes; ``a_bot``, ``a_top``, ``b_bot``, ``b_top``
      (S, 256, 256) uint16 centimetres above the road surface; ``a_mat``, ``b_mat`` uint8 materials.
    """

    origin: np.ndarray
    slot_of: np.ndarray
    ground: np.ndarray
    a_bot: np.ndarray
    a_top: np.ndarray
    a_mat: np.ndarray
    b_bot: np.ndarray
    b_top: np.ndarray
    b_mat: np.ndarray

    def cell_of(self, xy: np.ndarray) -> tuple[int, int]:
        c = np.floor((np.asarray(xy, dtype=float) - self.origin) / CELL_M).astype(np.int64)
        return int(c[0]), int(c[1])

    def slot_at(self, ix: int, iy: int) -> int:
        tx, ty = ix >> TILE_SHIFT, iy >> TILE_SHIFT
        if 0 <= ty < self.slot_of.shape[0] and 0 <= tx < self.slot_of.shape[1]:
            return int(self.slot_of[ty, tx])
        return -1


class _TilePool:
    """Tiles built on demand into preallocated slot arrays; least recently used tiles are reused."""

    _INITIAL_SLOTS = 32
    _MAX_SLOTS = 1024

    def __init__(self, world: World) -> None:
        self.world = world
        ny, nx = world.grid_tiles
        self.slot_of = np.full((ny, nx), -1, dtype=np.int32)
        self.tile_of_slot: list[tuple[int, int] | None] = []
        self.last_used = np.zeros(0, dtype=np.int64)
        self.clock = 0
        self._alloc(0)

    def _alloc(self, n: int) -> None:
        shape = (n, TILE_CELLS, TILE_CELLS)
        old = getattr(self, "ground", None)
        arrays = {
            "ground": np.uint8, "a_bot": np.uint16, "a_top": np.uint16, "a_mat": np.uint8,
            "b_bot": np.uint16, "b_top": np.uint16, "b_mat": np.uint8,
        }  # fmt: skip
        for name, dtype in arrays.items():
            new = np.zeros(shape, dtype=dtype)
            if old is not None:
                prev = getattr(self, name)
                new[: len(prev)] = prev
            setattr(self, name, new)
        self.tile_of_slot += [None] * (n - len(self.tile_of_slot))
        self.last_used = np.concatenate((self.last_used, np.zeros(n - len(self.last_used), dtype=np.int64)))

    def view(self, centre: np.ndarray, radius: float) -> RasterView:
        self.clock += 1
        ny, nx = self.slot_of.shape
        o = self.world.origin
        reach = radius + TILE_M * 0.75  # a tile's half diagonal
        tx0 = max(math.floor((centre[0] - radius - o[0]) / TILE_M), 0)
        tx1 = min(math.floor((centre[0] + radius - o[0]) / TILE_M), nx - 1)
        ty0 = max(math.floor((centre[1] - radius - o[1]) / TILE_M), 0)
        ty1 = min(math.floor((centre[1] + radius - o[1]) / TILE_M), ny - 1)
        needed = []
        for ty in range(ty0, ty1 + 1):
            for tx in range(tx0, tx1 + 1):
                c = o + (np.array([tx, ty]) + 0.5) * TILE_M
                if np.hypot(*(c - centre)) <= reach:
                    needed.append((ty, tx))
        missing = [t for t in needed if self.slot_of[t] < 0]
        for t in needed:
            if self.slot_of[t] >= 0:
                self.last_used[self.slot_of[t]] = self.clock
        free = [s for s, t in enumerate(self.tile_of_slot) if t is None]
        if len(missing) > len(free):
            evictable = [
                s for s in np.argsort(self.last_used, kind="stable")
                if self.tile_of_slot[s] is not None and self.last_used[s] < self.clock
            ]  # fmt: skip
            short = len(missing) - len(free)
            for s in evictable[:short]:
                self.slot_of[self.tile_of_slot[s]] = -1
                self.tile_of_slot[s] = None
                free.append(int(s))
            if len(missing) > len(free):
                cap = len(self.tile_of_slot)
                grow = max(len(missing) - len(free), min(cap, self._MAX_SLOTS - cap), self._INITIAL_SLOTS)
                self._alloc(cap + grow)
                free += list(range(cap, cap + grow))
        free.sort()
        for t, s in zip(missing, free, strict=False):
            layers = (self.ground, self.a_bot, self.a_top, self.a_mat, self.b_bot, self.b_top, self.b_mat)
            self.world._rasterise(t[0], t[1], tuple(a[s] for a in layers))
            self.slot_of[t] = s
            self.tile_of_slot[s] = t
            self.last_used[s] = self.clock
        return RasterView(
            self.world.origin, self.slot_of, self.ground, self.a_bot, self.a_top, self.a_mat,
            self.b_bot, self.b_top, self.b_mat,
        )  # fmt: skip


# ---------------------------------------------------------------------------------------------
# Building the vector world from a map
# ---------------------------------------------------------------------------------------------


def _union(geoms: Iterable[shapely.Geometry]) -> shapely.Geometry:
    arr = [g for g in geoms if g is not None and not g.is_empty]
    return shapely.union_all(arr) if arr else shapely.Polygon()


def _closing(geom: shapely.Geometry, r: float) -> shapely.Geometry:
    """Fill concave corners with fillets of radius r (positive then negative buffer)."""
    if geom.is_empty:
        return geom
    return shapely.buffer(shapely.buffer(geom, r, quad_segs=4), -r, quad_segs=4)


def _polygons(geom: shapely.Geometry) -> list[shapely.Polygon]:
    parts = shapely.get_parts(geom)
    return [p for p in parts if isinstance(p, shapely.Polygon) and not p.is_empty]


class _Builder:
    """One world build: holds the map, the config and the intermediate geometry."""

    def __init__(self, data: MapData, cfg: SimConfig) -> None:
        self.data = data
        self.cfg = cfg
        self.offset = OffsetField.from_config(cfg)

    def build(self, clear_path: np.ndarray | None) -> World:
        data, cfg = self.data, self.cfg
        roads = data.roads
        if roads.n_edges == 0:
            raise MapError(f"{data.source}: the map has no roads; cannot build a world")
        self.extent = map_extent(data)
        self.xy = self.offset.apply(roads.xy)
        self._streets(roads)
        if self.carriageway.is_empty and self.paths.is_empty:
            raise MapError(f"{data.source}: no highway of the map can be drawn as a road surface")
        buildings = self._buildings()
        self.building_union = _union(buildings.geoms)
        areas = self._areas()
        extra = self._extra_buildings(buildings)
        self.building_union = _union([self.building_union, *extra.geoms])
        barriers = self._barriers()
        trees, cars, poles = self._street_furniture()
        yard_trees, bushes = self._gardens(areas)
        trees = _Trees.concat([trees, yard_trees, self.area_trees])
        trunks = _solids(
            list(shapely.buffer(shapely.points(trees.xy), trees.trunk_r, quad_segs=3)),
            np.zeros(len(trees.xy)), trees.base + 0.3 * trees.half, M_TRUNK, _K_TRUNK,
        )  # fmt: skip
        crowns = Crowns(trees.xy[:, 0], trees.xy[:, 1], trees.crown_r, trees.base + trees.half, trees.half)
        # Draw order: low clutter first, buildings last (they win where anything overlaps them).
        solids = Solids.concat([bushes, barriers, cars, poles, trunks, extra, buildings])
        if clear_path is not None:
            solids, crowns = _clear(solids, crowns, np.asarray(clear_path, dtype=float).reshape(-1, 2))
        ground = self._ground_layers(areas)
        world = World(
            projection=data.projection, cfg=cfg, offset=self.offset, extent=self.extent,
            ground=ground, solids=solids, crowns=crowns, source=data.source,
        )  # fmt: skip
        log.info("%s: world built: %s", data.source, world.counts)
        return world

    # -- streets -------------------------------------------------------------------------------

    def _streets(self, roads: RoadGraph) -> None:
        """Street cross-sections, from the centreline out: carriageway (road), kerbside parking
        lane (road or parking label), grass verge (terrain, where the street trees stand),
        sidewalk, then the property line. Each band is the union over edges of buffers to its
        outer distance, minus the inner bands."""
        cfg = self.cfg
        rng = _rng(cfg.seed, _S_ROADS)
        ways = roads.ways
        nw = len(ways)
        kind = np.array([way_kind(w) for w in ways], dtype=object)
        width = np.array([road_width(w) for w in ways], dtype=float)
        drive_way = kind == "drive"
        has_sidewalk = (
            np.array(
                [
                    w.highway in _SIDEWALK_CLASSES
                    and w.tags.get("sidewalk", "both") not in ("no", "none", "separate")
                    for w in ways
                ],
                dtype=bool,
            )
            & drive_way
        )
        sidewalk = np.where(has_sidewalk, cfg.sidewalk_width_m * rng.uniform(0.7, 1.3, nw), 0.0)
        strip_way = np.array([w.highway in _STRIP_CLASSES for w in ways], dtype=bool) & drive_way
        strip_way &= rng.random(nw) < cfg.parking_strip_share
        strip = np.where(strip_way, _STRIP_WIDTH_M, 0.0)
        # Most kerbside parking is annotated as road in SemanticKITTI; marked bays as parking.
        strip_is_parking = rng.random(nw) < _STRIP_PARKING_LABEL_SHARE
        verge = np.where(
            has_sidewalk & (rng.random(nw) < _VERGE_SHARE), rng.uniform(*_VERGE_WIDTH_M, nw), 0.0
        )
        self.street_trees = drive_way & (rng.random(nw) < cfg.street_tree_share)
        self.street_trees &= np.array([w.highway != "service" for w in ways])
        self.way_kind, self.way_width, self.sidewalk, self.strip, self.verge = (
            kind,
            width,
            sidewalk,
            strip,
            verge,
        )

        e = roads.edges
        ew = roads.edge_way
        segs = shapely.linestrings(np.stack((self.xy[e[:, 0]], self.xy[e[:, 1]]), axis=1))
        self.segs = segs
        w = width[ew]
        drive = drive_way[ew] & (w > 0)
        self.drive_edges = np.flatnonzero(drive)
        deg = np.bincount(e[drive].ravel(), minlength=roads.n_nodes)
        self.junctions = self.xy[deg >= 3]

        def band(radius: np.ndarray, mask: np.ndarray, fillet: float) -> shapely.Geometry:
            if not mask.any():
                return shapely.Polygon()
            return _closing(_union(shapely.buffer(segs[mask], radius[mask], quad_segs=4)), fillet)

        d1 = w / 2
        d2 = d1 + strip[ew]
        d3 = d2 + verge[ew]
        d4 = d3 + sidewalk[ew]
        self.carriageway = band(d1, drive, _KERB_RADIUS_M)
        corners = _union(shapely.buffer(shapely.points(self.junctions), 12.0, quad_segs=4))
        lanes = {}
        for label_parking in (False, True):
            m = drive & (strip[ew] > 0) & (strip_is_parking[ew] == label_parking)
            g = band(d2, m, 1.0)
            # No parking at corners: the corners stay sidewalk.
            lanes[label_parking] = (
                shapely.difference(g, _union([self.carriageway, corners])) if not g.is_empty else g
            )
        self.strips_road, self.strips_parking = lanes[False], lanes[True]
        self.strips = _union([self.strips_road, self.strips_parking])
        m = drive & (verge[ew] > 0)
        inner = band(d2, m, 1.0)
        g = band(d3, m, 1.0)
        self.verges = shapely.difference(g, _union([inner, self.carriageway])) if not g.is_empty else g
        m = drive & (sidewalk[ew] > 0)
        outer = band(d4, m, 2.0)
        self.sidewalks = shapely.difference(outer, self.carriageway) if not outer.is_empty else outer
        foot = (kind[ew] == "foot") & (w > 0)
        self.paths = band(d1, foot, 0.5)
        dirt = (kind[ew] == "dirt") & (w > 0)
        self.dirt = band(d1, dirt, 0.5)
        self.street = _union([outer, self.carriageway, self.strips, self.paths, self.dirt])
        self.outer = outer

    # -- buildings -----------------------------------------------------------------------------

    def _buildings(self) -> Solids:
        cfg = self.cfg
        rng = _rng(cfg.seed, _S_BUILDINGS)
        geoms, tops = [], []
        for b in self.data.buildings:
            # Draw every number for every building, so that dropping one never changes another.
            shift = rng.normal(0.0, cfg.building_jitter_m / math.sqrt(2.0), 2)
            turn = rng.normal(0.0, math.radians(2.0) * cfg.building_jitter_m)
            gone = rng.random() < cfg.missing_building_share
            u = rng.random()
            if gone:
                continue
            g = self.offset.transform(b.polygon)
            c = np.asarray(g.centroid.coords[0])
            cs, sn = math.cos(turn), math.sin(turn)
            rot = np.array([[cs, sn], [-sn, cs]])
            g = shapely.transform(g, lambda p, c=c, rot=rot, shift=shift: (p - c) @ rot + c + shift)
            if not g.is_valid:
                g = shapely.make_valid(g)
            polys = _polygons(g)
            if not polys:
                continue
            geom = polys[0] if len(polys) == 1 else shapely.MultiPolygon(polys)
            geoms.append(geom)
            tops.append(_building_height(b.levels, b.height, geom.area, u))
        return _solids(geoms, np.zeros(len(geoms)), tops, M_BUILDING, _K_OSM_BUILDING)

    def _extra_buildings(self, buildings: Solids) -> Solids:
        """Buildings missing from OSM: rectangles in the blocks, 4-40 m behind the street edge,
        facing the nearest road, clear of every other building by 3 m."""
        cfg = self.cfg
        rng = _rng(cfg.seed, _S_EXTRA)
        want = round(cfg.extra_building_share * len(self.data.buildings))
        if want == 0 or len(self.drive_edges) == 0:
            return _solids([], [], [], M_BUILDING, _K_EXTRA_BUILDING)
        near = shapely.buffer(self.street, 40.0, quad_segs=2)
        blocked = _union(
            [
                shapely.buffer(self.street, 4.0, quad_segs=2),
                shapely.buffer(self.building_union, 3.0, quad_segs=2),
                self.water,
            ]
        )
        shapely.prepare(blocked)
        shapely.prepare(near)
        tree = shapely.STRtree(self.segs[self.drive_edges])
        e = self.extent
        geoms: list[shapely.Polygon] = []
        tops: list[float] = []
        for _ in range(40 * want):
            if len(geoms) >= want:
                break
            p = rng.uniform(e[:2], e[2:])
            lx, ly, h = rng.uniform(6.0, 13.0), rng.uniform(5.0, 10.0), rng.uniform(3.0, 9.0)
            pt = shapely.Point(p)
            if not near.contains(pt):
                continue
            seg = self.segs[self.drive_edges[tree.nearest(pt)]]
            (ax, ay), (bx, by) = shapely.get_coordinates(seg)[:2]
            yaw = math.atan2(by - ay, bx - ax)
            poly = _rect(p[0], p[1], yaw, lx, ly, 0.0)
            if blocked.intersects(poly) or (geoms and shapely.distance(poly, geoms).min() < 3.0):
                continue
            geoms.append(poly)
            tops.append(h)
        return _solids(geoms, np.zeros(len(geoms)), tops, M_BUILDING, _K_EXTRA_BUILDING)

    # -- areas, gardens, furniture ------------------------------------------------------------

    def _areas(self) -> dict[str, shapely.Geometry]:
        by_kind: dict[str, list] = {}
        for a in self.data.areas:
            by_kind.setdefault(a.kind, []).append(self.offset.transform(a.polygon))
        out = {k: _union(v) for k, v in by_kind.items()}
        self.areas = out
        self.water = out.get("water", shapely.Polygon())
        rng = _rng(self.cfg.seed, _S_TREES, 1)
        parts = []
        for kind, density in (
            ("park", self.cfg.park_tree_density_per_ha),
            ("forest", 10 * self.cfg.park_tree_density_per_ha),
        ):
            g = out.get(kind)
            if g is None or g.is_empty:
                continue
            region = shapely.difference(
                g, _union([self.street, shapely.buffer(self.building_union, 2.0), self.water])
            )
            pts = _poisson(region, density / 1e4, rng)
            parts.append(_Trees.sample(pts, rng, kind="park"))
        self.area_trees = _Trees.concat(parts) if parts else _Trees.sample(np.zeros((0, 2)), rng, kind="park")
        return out

    def _gardens(self, areas: dict[str, shapely.Geometry]) -> tuple[_Trees, Solids]:
        """Trees and bushes in the space that is neither street, building, water nor parking."""
        cfg = self.cfg
        rng = _rng(cfg.seed, _S_YARD)
        taken = _union([self.street, areas.get("parking", shapely.Polygon()), self.water])
        yard_box = shapely.box(*self.extent)
        yard = shapely.difference(
            yard_box,
            _union(
                [
                    shapely.buffer(taken, 1.0, quad_segs=2),
                    shapely.buffer(self.building_union, 1.5, quad_segs=2),
                ]
            ),
        )
        pts = _poisson(yard, cfg.garden_tree_density_per_ha / 1e4, rng)
        trees = _Trees.sample(pts, rng, kind="garden")
        bush_yard = shapely.difference(
            yard_box,
            _union(
                [
                    shapely.buffer(taken, 1.5, quad_segs=2),
                    shapely.buffer(self.building_union, 0.5, quad_segs=2),
                ]
            ),
        )
        centres = _poisson(bush_yard, cfg.bush_density_per_ha / 1e4, rng)
        # Front gardens (the first metres behind the property line) are the most planted.
        front = shapely.intersection(bush_yard, shapely.buffer(self.outer, _FRONT_GARDEN_M, quad_segs=2))
        centres = np.vstack(
            (centres, _poisson(front, _FRONT_GARDEN_FACTOR * cfg.bush_density_per_ha / 1e4, rng))
        )
        n = len(centres)
        r = rng.uniform(0.8, 2.2, n)
        geoms = list(shapely.buffer(shapely.points(centres), r, quad_segs=3)) if n else []
        bushes = _solids(geoms, np.zeros(n), rng.uniform(0.8, 2.8, n), M_BUSH, _K_BUSH)
        return trees, bushes

    def _barriers(self) -> Solids:
        """Hedges, fences and low walls along the property line (the outer edge of the
        sidewalks), in pieces with gaps for gates and driveways."""
        cfg = self.cfg
        rng = _rng(cfg.seed, _S_BARRIERS)
        if self.outer.is_empty:
            return _solids([], [], [], M_HEDGE, _K_HEDGE)
        keep_out = _union(
            [
                self.carriageway,
                self.strips,
                self.paths,
                self.dirt,
                self.water,
                shapely.buffer(self.building_union, 0.5, quad_segs=2),
            ]
        )
        line = shapely.difference(shapely.buffer(self.outer, 0.6, quad_segs=4).boundary, keep_out)
        pieces = []
        for part in shapely.get_parts(shapely.line_merge(line)):
            length = part.length
            s = rng.uniform(0.0, 5.0)
            while s < length:
                piece = rng.uniform(6.0, 30.0)
                gap = rng.uniform(2.5, 6.0)
                pieces.append((part, s, min(s + piece, length)))
                s += piece + gap
        hedge_p, fence_p, wall_p = cfg.hedge_share, cfg.fence_share, cfg.wall_share
        styles = rng.choice(
            4,
            size=len(pieces),
            p=_normalise([hedge_p, fence_p, wall_p, max(0.0, 1.0 - hedge_p - fence_p - wall_p)]),
        )
        out: dict[int, tuple[list, list]] = {M_HEDGE: ([], []), M_FENCE: ([], []), M_WALL: ([], [])}
        thickness = {M_HEDGE: (0.35, 0.6), M_FENCE: (0.1, 0.12), M_WALL: (0.12, 0.18)}
        height = {M_HEDGE: (1.2, 2.4), M_FENCE: (0.9, 1.6), M_WALL: (0.6, 1.6)}
        mats = (M_HEDGE, M_FENCE, M_WALL, M_NONE)
        for (ring, s0, s1), style in zip(pieces, styles, strict=True):
            mat = mats[style]
            t_lo, t_hi = thickness.get(mat, (0, 0))
            h_lo, h_hi = height.get(mat, (0, 0))
            t, h = rng.uniform(t_lo, t_hi), rng.uniform(h_lo, h_hi)
            if mat == M_NONE or s1 - s0 < 1.0:
                continue
            poly = shapely.buffer(substring(ring, s0, s1), t, cap_style="flat", quad_segs=2)
            for p in _polygons(poly):
                if p.area > 0.2:
                    out[mat][0].append(p)
                    out[mat][1].append(h)
        kinds = {M_HEDGE: _K_HEDGE, M_FENCE: _K_FENCE, M_WALL: _K_WALL}
        return Solids.concat(_solids(g, np.zeros(len(g)), h, mat, kinds[mat]) for mat, (g, h) in out.items())

    def _street_furniture(self) -> tuple[_Trees, Solids, Solids]:
        """Street trees at the kerb, parked cars on the parking strips and in parking lots, and
        street lamps along the sidewalks."""
        cfg = self.cfg
        roads = self.data.roads
        t_rng, c_rng, p_rng = _rng(cfg.seed, _S_TREES), _rng(cfg.seed, _S_CARS), _rng(cfg.seed, _S_POLES)
        tree_xy: list[np.ndarray] = []
        car_xyyaw: list[tuple[float, float, float]] = []
        pole_xy: list[np.ndarray] = []
        junction_tree = shapely.STRtree(shapely.points(self.junctions)) if len(self.junctions) else None
        for ei in self.drive_edges:
            a, b = roads.edges[ei]
            pa, pb = self.xy[a], self.xy[b]
            d = pb - pa
            length = float(np.hypot(*d))
            if length < 1e-6:
                continue
            u = d / length
            nrm = np.array([-u[1], u[0]])  # left of a -> b
            wi = roads.edge_way[ei]
            half = self.way_width[wi] / 2
            strip = self.strip[wi]
            for sign in (1.0, -1.0):
                # Street trees: in the verge, else between the parked cars, else at the kerb.
                if self.street_trees[wi] and cfg.tree_spacing_m > 0:
                    verge = self.verge[wi]
                    if verge > 0:
                        lat = half + strip + verge / 2
                    elif strip > 0:
                        lat = half + strip / 2
                    else:
                        lat = half + (0.7 if self.sidewalk[wi] > 0 else 1.2)
                    for s in _along(length, cfg.tree_spacing_m, t_rng):
                        tree_xy.append(pa + u * s + nrm * sign * lat)
                if strip > 0 and cfg.parked_car_share > 0:
                    slot = 5.6
                    p_occ = min(1.0, cfg.parked_car_share * slot / 4.6)
                    s = c_rng.uniform(0.0, slot)
                    while s + 2.5 < length:
                        if c_rng.random() < p_occ:
                            c = pa + u * s + nrm * sign * (half + strip / 2)
                            yaw = math.atan2(u[1], u[0]) + (0.0 if sign < 0 else math.pi)
                            car_xyyaw.append((c[0], c[1], yaw + c_rng.normal(0.0, 0.02)))
                        s += slot
            if self.sidewalk[wi] > 0 and cfg.pole_spacing_m > 0:
                lat = half + strip + self.verge[wi] + 0.4
                for s in _along(length, cfg.pole_spacing_m, p_rng):
                    pole_xy.append(pa + u * s + nrm * (1.0 if p_rng.random() < 0.5 else -1.0) * lat)
        trees_xy = np.asarray(tree_xy, dtype=float).reshape(-1, 2)
        keep_out = _union(
            [self.carriageway, shapely.buffer(self.building_union, 1.5, quad_segs=2), self.water]
        )
        shapely.prepare(keep_out)
        ok = (
            ~shapely.contains_xy(keep_out, trees_xy[:, 0], trees_xy[:, 1])
            if len(trees_xy)
            else np.zeros(0, bool)
        )
        if junction_tree is not None and len(trees_xy):
            _, dist = junction_tree.query_nearest(
                shapely.points(trees_xy), return_distance=True, all_matches=False
            )
            ok &= dist > 10.0
        trees = _Trees.sample(trees_xy[ok], t_rng, kind="street")
        cars = self._cars(car_xyyaw, trees.xy, c_rng)
        poles_xy = np.asarray(pole_xy, dtype=float).reshape(-1, 2)
        if len(poles_xy):
            ok = ~shapely.contains_xy(keep_out, poles_xy[:, 0], poles_xy[:, 1])
            poles_xy = poles_xy[ok]
        n = len(poles_xy)
        poles = _solids(
            list(shapely.buffer(shapely.points(poles_xy), 0.12, quad_segs=2)) if n else [],
            np.zeros(n), p_rng.uniform(5.5, 8.0, n), M_POLE, _K_POLE,
        )  # fmt: skip
        return trees, cars, poles

    def _cars(
        self, street_cars: list[tuple[float, float, float]], trees_xy: np.ndarray, rng: np.random.Generator
    ) -> Solids:
        cars = np.asarray(street_cars, dtype=float).reshape(-1, 3)
        if len(cars) and len(trees_xy):
            _, dist = shapely.STRtree(shapely.points(trees_xy)).query_nearest(
                shapely.points(cars[:, :2]), return_distance=True, all_matches=False
            )
            cars = cars[dist > 3.0]
        if len(cars) and len(self.junctions):
            _, dist = shapely.STRtree(shapely.points(self.junctions)).query_nearest(
                shapely.points(cars[:, :2]), return_distance=True, all_matches=False
            )
            cars = cars[dist > 14.0]
        lots = [c for c in self._lot_cars(rng)]
        if lots:
            cars = np.vstack((cars, np.asarray(lots)))
        n = len(cars)
        length = rng.uniform(3.9, 4.9, n)
        width = rng.uniform(1.7, 1.9, n)
        van = rng.random(n) < 0.1
        body_top = np.where(van, rng.uniform(1.8, 2.1, n), rng.uniform(0.85, 1.0, n))
        roof_top = np.where(van, body_top, rng.uniform(1.4, 1.55, n))
        bodies, cabins = [], []
        for i in range(n):
            x, y, yaw = cars[i]
            bodies.append(_rect(x, y, yaw, length[i], width[i], 0.0))
            cabins.append(_rect(x, y, yaw, 0.5 * length[i], 0.92 * width[i], -0.08 * length[i]))
        return Solids.concat(
            [
                _solids(bodies, np.full(n, 0.25), body_top, M_CAR, _K_CAR),
                _solids(cabins, np.full(n, 0.25), roof_top, M_CAR, _K_CAR),
            ]
        )

    def _lot_cars(self, rng: np.random.Generator) -> list[tuple[float, float, float]]:
        """Rows of parked cars in OSM parking lots (5.5 m x 2.6 m bays along the lot's long side)."""
        out = []
        for lot in _polygons(self.areas.get("parking", shapely.Polygon())):
            rect = lot.minimum_rotated_rectangle
            c = shapely.get_coordinates(rect)[:4]
            e1, e2 = c[1] - c[0], c[2] - c[1]
            along = e1 if np.hypot(*e1) >= np.hypot(*e2) else e2
            yaw = math.atan2(along[1], along[0])
            cs, sn = math.cos(yaw), math.sin(yaw)
            u, v = np.array([cs, sn]), np.array([-sn, cs])
            inner = shapely.buffer(lot, -1.0)
            shapely.prepare(inner)
            centre = np.asarray(lot.centroid.coords[0])
            ext = max(np.hypot(*e1), np.hypot(*e2))
            for i in np.arange(-ext, ext, 2.6):
                for j in np.arange(-ext, ext, 6.5):
                    p = centre + u * i + v * j
                    if rng.random() < min(1.0, 2 * self.cfg.parked_car_share) and inner.contains(
                        shapely.Point(p)
                    ):
                        out.append((p[0], p[1], yaw + math.pi / 2 + rng.normal(0.0, 0.03)))
        return out

    def _ground_layers(self, areas: dict[str, shapely.Geometry]) -> list[tuple[int, np.ndarray]]:
        """Ground polygons per code in paint order (later codes win), cut into 4 x 4-tile chunks
        so that rasterising a tile touches only small polygons."""
        parking = areas.get("parking", shapely.Polygon())
        layers = [
            (G_WATER, self.water), (G_PARKING, parking), (G_DIRT, self.dirt),
            (G_SIDEWALK, self.sidewalks), (G_TERRAIN, self.verges), (G_ROAD, self.strips_road),
            (G_PARKING, self.strips_parking),
            (G_SIDEWALK, self.paths),
            (G_ROAD, self.carriageway),
        ]  # fmt: skip
        return [(code, _chunks(g, 4 * TILE_M)) for code, g in layers if not g.is_empty]


def _normalise(p: list[float]) -> np.ndarray:
    a = np.asarray(p, dtype=float)
    return a / a.sum() if a.sum() > 0 else np.full(len(a), 1.0 / len(a))


def _along(length: float, spacing: float, rng: np.random.Generator) -> np.ndarray:
    """Positions (arc length, metres) every ``spacing`` +- 20 % along a segment, random start."""
    out = []
    s = rng.uniform(0.0, spacing)
    while s < length:
        out.append(s)
        s += spacing * rng.uniform(0.8, 1.2)
    return np.asarray(out, dtype=float)


def _rect(x: float, y: float, yaw: float, length: float, width: float, shift: float) -> shapely.Polygon:
    cs, sn = math.cos(yaw), math.sin(yaw)
    local = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * (length / 2, width / 2) + (shift, 0.0)
    return shapely.Polygon(local @ np.array([[cs, sn], [-sn, cs]]) + (x, y))


def _building_height(levels: float | None, height: float | None, area: float, u: float) -> float:
    """Metres: ``height`` if tagged, else ``levels`` x 3 m + 1 m, else random by footprint."""
    if height is not None and 2.0 <= height <= 300.0:
        return float(height)
    if levels is not None and 0 < levels <= 100:
        return float(levels) * 3.0 + 1.0
    if area < 40.0:  # garages, sheds
        return 2.4 + 0.8 * u
    if area < 150.0:
        return 5.0 + 4.0 * u
    if area < 600.0:
        return 7.0 + 6.0 * u
    return 9.0 + 9.0 * u


def _poisson(region: shapely.Geometry, per_m2: float, rng: np.random.Generator) -> np.ndarray:
    """(n, 2) points of a Poisson process of intensity ``per_m2`` restricted to ``region``."""
    if region.is_empty or per_m2 <= 0:
        return np.zeros((0, 2))
    x0, y0, x1, y1 = region.bounds
    n = rng.poisson(per_m2 * (x1 - x0) * (y1 - y0))
    pts = rng.uniform((x0, y0), (x1, y1), size=(n, 2))
    shapely.prepare(region)
    return pts[shapely.contains_xy(region, pts[:, 0], pts[:, 1])]


def _chunks(geom: shapely.Geometry, block: float) -> np.ndarray:
    """Polygonal pieces of ``geom`` cut on a ``block``-metre grid (aligned to multiples of it)."""
    if geom.is_empty:
        return np.zeros(0, dtype=object)
    x0, y0, x1, y1 = geom.bounds
    xs = np.arange(math.floor(x0 / block), math.ceil(x1 / block) + 1) * block
    ys = np.arange(math.floor(y0 / block), math.ceil(y1 / block) + 1) * block
    gx, gy = np.meshgrid(xs[:-1], ys[:-1])
    gx, gy = gx.ravel(), gy.ravel()
    shapely.prepare(geom)
    pieces = shapely.intersection(geom, shapely.box(gx, gy, gx + block, gy + block))
    parts = shapely.get_parts(pieces[~shapely.is_empty(pieces)])
    return parts[shapely.get_type_id(parts) == 3]


def _clear(solids: Solids, crowns: Crowns, path_xy: np.ndarray) -> tuple[Solids, Crowns]:
    """Cut every solid 2 m around the vehicle's path; drop crowns low enough to hit the sensor."""
    if len(path_xy) == 0:
        return solids, crowns
    path = shapely.LineString(path_xy) if len(path_xy) > 1 else shapely.Point(path_xy[0])
    corridor = shapely.buffer(path, 2.0, quad_segs=4)
    shapely.prepare(corridor)
    hit = shapely.intersects(corridor, solids.geoms)
    geoms = solids.geoms.copy()
    geoms[hit] = shapely.difference(solids.geoms[hit], corridor)
    keep = ~shapely.is_empty(geoms) & (shapely.area(geoms) > 0.01)
    cleared = Solids(geoms, solids.bottom, solids.top, solids.material, solids.kind).subset(keep)
    if len(crowns):
        low = (crowns.zc - crowns.half) < 2.3
        near = shapely.intersects(
            corridor,
            shapely.buffer(shapely.points(np.column_stack((crowns.x, crowns.y))), crowns.radius, quad_segs=3),
        )
        crowns = crowns.subset(~(low & near))
    return cleared, crowns


def map_extent(data: MapData) -> np.ndarray:
    """(4,) xmin, ymin, xmax, ymax of everything in the map (frame G)."""
    b = [np.concatenate((data.roads.xy.min(axis=0), data.roads.xy.max(axis=0)))] if data.roads.n_nodes else []
    geoms = [x.polygon for x in data.buildings] + [a.polygon for a in data.areas]
    if geoms:
        b.append(np.asarray(shapely.total_bounds(np.asarray(geoms, dtype=object))))
    if not b:
        raise MapError(f"{data.source}: the map is empty")
    a = np.vstack(b)
    return np.concatenate((a[:, :2].min(axis=0), a[:, 2:].max(axis=0)))
