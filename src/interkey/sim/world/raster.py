"""The world the sensor sees and its tile raster.

:class:`World` holds the vector content of a built world (:mod:`.builder`) and rasterises it
lazily, tile by tile, into the 2.5-D raster the ray caster reads (:class:`RasterView`): a ground
code and two obstacle intervals with a material each per 0.1 m cell (the package docstring
describes the representation). Tiles live in a bounded pool (:class:`TilePool`), least
recently used ones are reused.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import cv2
import numpy as np
import shapely

from ...config import SimConfig
from ...geo import Projection
from ...types import MapData
from .builder import build_parts
from .constants import CELL_M, G_TERRAIN, M_CROWN, M_NONE, MATERIAL_EXTINCTION, TILE_CELLS, TILE_M, TILE_SHIFT
from .discrepancy import RoadCorrespondence
from .offset import OffsetField
from .solids import KIND_NAMES, Crowns, Solids

log = logging.getLogger(__name__)

_SHIFT_BITS = 4  # sub-pixel precision of cv2.fillPoly (1/16 cell)


class World:
    """A simulated world in the map frame G (see the module docstring). Build with :meth:`build`.

    Attributes: ``projection`` (of the map), ``cfg``, ``offset`` (:class:`OffsetField`),
    ``roads`` (:class:`~.discrepancy.RoadCorrespondence`: the drivable roads as they lie in the
    world and where the map holds them; ``None`` for a world made without them),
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
        roads: RoadCorrespondence | None = None,
    ) -> None:
        self.projection = projection
        self.cfg = cfg
        self.offset = offset
        self.roads = roads
        self.extent = np.asarray(extent, dtype=float)
        self.source = source
        self._ground = [(code, geoms, shapely.STRtree(geoms)) for code, geoms in ground if len(geoms)]
        self.solids = solids
        self.crowns = crowns
        self._solid_tree = shapely.STRtree(solids.geoms)
        self.extinction = MATERIAL_EXTINCTION.copy()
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
        self._pool = TilePool(self)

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
        parts = build_parts(data, cfg, clear_path=clear_path)
        world = cls(
            projection=data.projection, cfg=cfg, offset=parts.offset, extent=parts.extent,
            ground=parts.ground, solids=parts.solids, crowns=parts.crowns, source=data.source,
            roads=parts.roads,
        )  # fmt: skip
        log.info("%s: world built: %s", data.source, world.counts)
        return world

    # -- queries -------------------------------------------------------------------------------

    @property
    def counts(self) -> dict[str, int]:
        out = {name: int(np.count_nonzero(self.solids.kind == k)) for k, name in enumerate(KIND_NAMES)}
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
        near = np.sort(self._solid_tree.query(box))
        _fill_each(ids, self.solids.geoms[near], x0, y0, near + 1)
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
    rings = _ring_pixels(geoms, x0, y0)
    if rings is None:
        return
    pix, index, _ = rings
    cuts = np.flatnonzero(np.diff(index)) + 1
    cv2.fillPoly(img, np.split(pix, cuts), int(value), lineType=cv2.LINE_8, shift=_SHIFT_BITS)


def _fill_each(img: np.ndarray, geoms: np.ndarray, x0: float, y0: float, values: np.ndarray) -> None:
    """Paint each polygon of ``geoms`` (K,) with its own value of ``values`` (K,) int, in order
    (a later one over an earlier one): :func:`_fill` of each alone, the rings of all of them
    converted at once (shapely's per-call cost was most of a tile's time)."""
    rings = _ring_pixels(geoms, x0, y0)
    if rings is None:
        return
    pix, index, ring_owner = rings
    starts = np.searchsorted(index, np.arange(len(ring_owner) + 1))
    # Rings come geometry by geometry, so each geometry's rings are one run.
    bounds = np.flatnonzero(np.diff(ring_owner)) + 1
    for first, last in zip(np.r_[0, bounds], np.r_[bounds, len(ring_owner)], strict=True):
        parts = [pix[starts[r] : starts[r + 1]] for r in range(first, last) if starts[r + 1] > starts[r]]
        if parts:
            cv2.fillPoly(img, parts, int(values[ring_owner[first]]), lineType=cv2.LINE_8, shift=_SHIFT_BITS)


def _ring_pixels(geoms: np.ndarray, x0: float, y0: float) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """The rings of the polygons among ``geoms`` (K,) in a tile whose lower-left corner is (x0, y0),
    in cv2's fixed point: (P, 2) int32 vertices, (P,) the ring of each vertex, and (R,) the
    position in ``geoms`` of each ring's geometry; ``None`` when there is no polygon."""
    if len(geoms) == 0:
        return None
    polys, owner = shapely.get_parts(geoms, return_index=True)
    polygon = shapely.get_type_id(polys) == 3
    polys, owner = polys[polygon], owner[polygon]
    if len(polys) == 0:
        return None
    rings, ring_poly = shapely.get_rings(polys, return_index=True)
    coords, index = shapely.get_coordinates(rings, return_index=True)
    # cv2 puts integer coordinates at pixel centres; cell ix's centre is x0 + (ix + 0.5) * CELL_M.
    scale = (1 << _SHIFT_BITS) / CELL_M
    pix = np.round((coords - (x0, y0)) * scale - 0.5 * (1 << _SHIFT_BITS)).astype(np.int32)
    return pix, index, owner[ring_poly]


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


class TilePool:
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
