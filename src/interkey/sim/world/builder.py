"""Building the vector world from a map: streets in cross-section, buildings (moved, missing and
extra), areas, gardens, barriers along the property lines, street furniture and parked cars (the
module docstring of :mod:`interkey.sim.world` lists what and how much). The result is a
:class:`WorldParts`; :meth:`interkey.sim.world.World.build` turns it into a world.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np
import shapely
from shapely.ops import substring

from ...config import SimConfig
from ...errors import MapError
from ...osm.graph import DRIVE_HIGHWAYS
from ...types import MapData, RoadGraph, Way
from .constants import (
    G_DIRT,
    G_PARKING,
    G_ROAD,
    G_SIDEWALK,
    G_TERRAIN,
    G_WATER,
    M_BUILDING,
    M_BUSH,
    M_CAR,
    M_FENCE,
    M_HEDGE,
    M_NONE,
    M_POLE,
    M_TRUNK,
    M_WALL,
    S_BARRIERS,
    S_BUILDINGS,
    S_CARS,
    S_EXTRA,
    S_PAVED,
    S_POLES,
    S_ROADS,
    S_TREES,
    S_YARD,
    TILE_M,
    stream_rng,
)
from .discrepancy import RoadCorrespondence, driveways, forecourts, junction_flares, world_roads
from .offset import OffsetField
from .solids import (
    K_BUSH,
    K_CAR,
    K_EXTRA_BUILDING,
    K_FENCE,
    K_HEDGE,
    K_OSM_BUILDING,
    K_POLE,
    K_TRUNK,
    K_WALL,
    Crowns,
    Solids,
    Trees,
    make_solids,
)

# Road classes: carriageway width (metres) when the way has no width/lanes tags.
_DRIVE_WIDTH_M = {
    "motorway": 14.0, "trunk": 12.0, "primary": 10.5, "secondary": 9.5, "tertiary": 8.0,
    "unclassified": 5.5, "residential": 5.5, "living_street": 4.5, "service": 4.0, "road": 6.0,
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
_VERGE_SHARE = 0.2
_VERGE_WIDTH_M = (0.8, 1.6)
_FRONT_GARDEN_M = 5.0
_FRONT_GARDEN_FACTOR = 4.5
_HEDGE_HEIGHT_M = (1.2, 2.4)
_BUSH_HEIGHT_M = (0.8, 2.8)
_BUSH_SETBACK_M = 1.5
_BED_REACH_M = 12.0
_KERB_RADIUS_M = 3.0
_NO_PARKING_M = 8.0
_DRIVEWAY_CLASSES = frozenset({"residential", "unclassified", "living_street", "tertiary"})


def road_width(way: Way) -> float:
    """Carriageway (or path) width of a way, metres: its ``width`` tag, else ``lanes`` x 3.25 m
    (never narrower than the class default minus 1 m), else a default by ``highway`` (service
    4 m, residential 5.5 m, tertiary 8 m, secondary 9.5 m, primary 10.5 m, footway 2 m, ...).
    0 for ways that are not drawn (tunnels, unknown classes)."""
    from ...osm.read import parse_number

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


def _union(geoms: Iterable[shapely.Geometry]) -> shapely.Geometry:
    arr = [g for g in geoms if g is not None and not g.is_empty]
    return shapely.union_all(arr) if arr else shapely.Polygon()


def _closing(geom: shapely.Geometry, r: float) -> shapely.Geometry:
    """Fill concave corners with fillets of radius r (positive then negative buffer)."""
    if geom.is_empty:
        return geom
    return shapely.buffer(shapely.buffer(geom, r, quad_segs=4), -r, quad_segs=4)


GREEN_AREAS = ("grass", "park", "forest")
"""Area kinds that OSM maps as unpaved ground: they win over a street's guessed sidewalk band."""


def unpaved_where_mapped_green(
    sidewalks: shapely.Geometry, areas: dict[str, shapely.Geometry]
) -> shapely.Geometry:
    """The sidewalk band (world frame G, metres) less the map's green areas (:data:`GREEN_AREAS`,
    already moved into the world).

    Why: the sidewalk band is a guess from the highway class (both sides of every street), while a
    grass polygon is what OSM actually maps there. Without this, the two one-way carriageways of
    a divided road each get a sidewalk on the median side, their bands close across a median
    narrower than the fillet allows, and a grass median that OSM maps becomes one paved strip,
    which the segmentation errors then turn partly into road (issue 12: KITTI 06)."""
    green = _union([areas[k] for k in GREEN_AREAS if k in areas])
    if sidewalks.is_empty or green.is_empty:
        return sidewalks
    return shapely.difference(sidewalks, green)


def _polygons(geom: shapely.Geometry) -> list[shapely.Polygon]:
    parts = shapely.get_parts(geom)
    return [p for p in parts if isinstance(p, shapely.Polygon) and not p.is_empty]


@dataclass(frozen=True)
class WorldParts:
    """What a build produces, in frame G: the offset field, the map's extent (4,), the ground
    polygons per code in paint order, the solids in draw order, the crowns and the world's
    drivable roads with their map positions (see :class:`~interkey.sim.world.World`)."""

    offset: OffsetField
    extent: np.ndarray
    ground: list[tuple[int, np.ndarray]]
    solids: Solids
    crowns: Crowns
    roads: RoadCorrespondence


def build_parts(data: MapData, cfg: SimConfig, *, clear_path: np.ndarray | None = None) -> WorldParts:
    """The content of the world of ``data`` (:meth:`interkey.sim.world.World.build` documents the
    arguments and what the world holds)."""
    return _Builder(data, cfg).build(clear_path)


class _Builder:
    """One world build: holds the map, the config and the intermediate geometry."""

    def __init__(self, data: MapData, cfg: SimConfig) -> None:
        self.data = data
        self.cfg = cfg
        self.offset = OffsetField.from_config(cfg)

    def build(self, clear_path: np.ndarray | None) -> WorldParts:
        data = self.data
        roads = data.roads
        if roads.n_edges == 0:
            raise MapError(f"{data.source}: the map has no roads; cannot build a world")
        self.extent = map_extent(data)
        widths = np.array([road_width(w) for w in roads.ways], dtype=float)
        drive = np.array([way_kind(w) == "drive" for w in roads.ways], dtype=bool)
        drive_edge = drive[roads.edge_way] & (widths[roads.edge_way] > 0)
        self.roads, roads_map_xy = world_roads(roads, drive_edge, self.offset, self.cfg)
        # Inserted edges keep their way, so the drivable ones follow from the way again.
        world_drive = drive[self.roads.edge_way] & (widths[self.roads.edge_way] > 0)
        correspondence = RoadCorrespondence(self.roads.xy, roads_map_xy, self.roads.edges[world_drive])
        self.xy = self.roads.xy
        self._streets(self.roads)
        if self.carriageway.is_empty and self.paths.is_empty:
            raise MapError(f"{data.source}: no highway of the map can be drawn as a road surface")
        buildings = self._buildings()
        self.building_union = _union(buildings.geoms)
        areas = self._areas()
        self.sidewalks = unpaved_where_mapped_green(self.sidewalks, areas)
        extra = self._extra_buildings(buildings)
        self.building_union = _union([self.building_union, *extra.geoms])
        self.paved = self._paved(buildings)
        barriers = self._barriers()
        mapped = self._mapped_trees()
        trees, cars, poles = self._street_furniture(mapped.xy)
        yard_trees, bushes = self._gardens(areas)
        trees = Trees.concat([mapped, trees, yard_trees, self.area_trees])
        trunks = make_solids(
            list(shapely.buffer(shapely.points(trees.xy), trees.trunk_r, quad_segs=3)),
            np.zeros(len(trees.xy)), trees.base + 0.3 * trees.half, M_TRUNK, K_TRUNK,
        )  # fmt: skip
        crowns = Crowns(trees.xy[:, 0], trees.xy[:, 1], trees.crown_r, trees.base + trees.half, trees.half)
        # Draw order: low clutter first, buildings last (they win where anything overlaps them).
        solids = Solids.concat([bushes, barriers, cars, poles, trunks, extra, buildings])
        if clear_path is not None:
            solids, crowns = _clear(solids, crowns, np.asarray(clear_path, dtype=float).reshape(-1, 2))
        ground = self._ground_layers(areas)
        return WorldParts(
            offset=self.offset, extent=self.extent, ground=ground, solids=solids, crowns=crowns,
            roads=correspondence,
        )  # fmt: skip

    # -- streets -------------------------------------------------------------------------------

    def _streets(self, roads: RoadGraph) -> None:
        """Street cross-sections, from the centreline out: carriageway (road), kerbside parking
        lane (road or parking label), grass verge (terrain, where the street trees stand),
        sidewalk, then the property line. Each band is the union over edges of buffers to its
        outer distance, minus the inner bands."""
        cfg = self.cfg
        rng = stream_rng(cfg.seed, S_ROADS)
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
        flares = junction_flares(self.xy, e[drive], d1[drive], deg >= 3, cfg.junction_flare_m)
        self.carriageway = _closing(
            _union([*shapely.buffer(segs[drive], d1[drive], quad_segs=4), flares]), _KERB_RADIUS_M
        )
        # No kerbside parking within 5 m of the kerb lines' intersection (StVO section 12), i.e.
        # about 8 m from the junction node of a residential street.
        corners = _union(shapely.buffer(shapely.points(self.junctions), _NO_PARKING_M, quad_segs=4))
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
        rng = stream_rng(cfg.seed, S_BUILDINGS)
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
        return make_solids(geoms, np.zeros(len(geoms)), tops, M_BUILDING, K_OSM_BUILDING)

    def _extra_buildings(self, buildings: Solids) -> Solids:
        """Buildings missing from OSM: rectangles in the blocks, 4-40 m behind the street edge,
        facing the nearest road, clear of every other building by 3 m."""
        cfg = self.cfg
        rng = stream_rng(cfg.seed, S_EXTRA)
        want = round(cfg.extra_building_share * len(self.data.buildings))
        if want == 0 or len(self.drive_edges) == 0:
            return make_solids([], [], [], M_BUILDING, K_EXTRA_BUILDING)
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
        return make_solids(geoms, np.zeros(len(geoms)), tops, M_BUILDING, K_EXTRA_BUILDING)

    # -- areas, gardens, furniture ------------------------------------------------------------

    def _areas(self) -> dict[str, shapely.Geometry]:
        by_kind: dict[str, list] = {}
        for a in self.data.areas:
            by_kind.setdefault(a.kind, []).append(self.offset.transform(a.polygon))
        out = {k: _union(v) for k, v in by_kind.items()}
        self.areas = out
        self.water = out.get("water", shapely.Polygon())
        rng = stream_rng(self.cfg.seed, S_TREES, 1)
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
            parts.append(Trees.sample(pts, rng, kind="park"))
        self.area_trees = Trees.concat(parts) if parts else Trees.sample(np.zeros((0, 2)), rng, kind="park")
        return out

    def _gardens(self, areas: dict[str, shapely.Geometry]) -> tuple[Trees, Solids]:
        """Trees and bushes in the space that is neither street, building, water nor parking."""
        cfg = self.cfg
        rng = stream_rng(cfg.seed, S_YARD)
        taken = _union([self.street, areas.get("parking", shapely.Polygon()), self.water, self.paved])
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
        trees = Trees.sample(pts, rng, kind="garden")
        bush_yard = shapely.difference(
            yard_box,
            _union(
                [
                    shapely.buffer(taken, _BUSH_SETBACK_M, quad_segs=2),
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
        r = rng.uniform(0.8, 2.2, len(centres))
        # Shrub beds along the street side of the buildings.
        beds = shapely.intersection(
            shapely.difference(
                shapely.buffer(self.building_union, 1.4, quad_segs=2),
                _union([shapely.buffer(self.building_union, 0.2, quad_segs=2), shapely.buffer(taken, 0.5)]),
            ),
            shapely.buffer(self.outer, _BED_REACH_M, quad_segs=2),
        )
        bed = _poisson(beds, cfg.shrub_bed_density_per_m2, rng)
        centres = np.vstack((centres, bed))
        r = np.concatenate((r, rng.uniform(0.5, 1.0, len(bed))))
        n = len(centres)
        geoms = list(shapely.buffer(shapely.points(centres), r, quad_segs=3)) if n else []
        bushes = make_solids(geoms, np.zeros(n), rng.uniform(*_BUSH_HEIGHT_M, n), M_BUSH, K_BUSH)
        return trees, bushes

    def _paved(self, buildings: Solids) -> shapely.Geometry:
        """Paved ground OSM leaves out: driveways to the houses of residential streets and
        forecourts of large buildings (label parking; :mod:`.discrepancy`)."""
        cfg = self.cfg
        rng = stream_rng(cfg.seed, S_PAVED)
        ways = self.roads.ways
        sides = []
        for ei in self.drive_edges:
            wi = self.roads.edge_way[ei]
            if ways[wi].highway not in _DRIVEWAY_CLASSES or self.sidewalk[wi] <= 0:
                continue
            a, b = self.roads.edges[ei]
            lat = self.way_width[wi] / 2 + self.strip[wi] + self.verge[wi] + self.sidewalk[wi]
            sides += [(self.xy[a], self.xy[b], lat), (self.xy[a], self.xy[b], -lat)]
        ways_paved = driveways(sides, self.building_union, self.junctions, cfg.driveway_spacing_m, rng)
        courts = forecourts(list(buildings.geoms), self.street, cfg.forecourt_share, rng)
        paved = _union([ways_paved, courts])
        return shapely.difference(paved, self.street) if not paved.is_empty else paved

    def _barriers(self) -> Solids:
        """Hedges, fences and low walls along the property line (the outer edge of the
        sidewalks), in pieces with gaps for gates and driveways."""
        cfg = self.cfg
        rng = stream_rng(cfg.seed, S_BARRIERS)
        if self.outer.is_empty:
            return make_solids([], [], [], M_HEDGE, K_HEDGE)
        keep_out = _union(
            [
                self.carriageway,
                self.strips,
                self.paths,
                self.dirt,
                self.water,
                self.paved,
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
        height = {M_HEDGE: _HEDGE_HEIGHT_M, M_FENCE: (0.9, 1.6), M_WALL: (0.6, 1.6)}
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
        kinds = {M_HEDGE: K_HEDGE, M_FENCE: K_FENCE, M_WALL: K_WALL}
        return Solids.concat(
            make_solids(g, np.zeros(len(g)), h, mat, kinds[mat]) for mat, (g, h) in out.items()
        )

    def _mapped_trees(self) -> Trees:
        """The map's own trees (``natural=tree``), moved with the world, where they are not on the
        carriageway or in a building."""
        rng = stream_rng(self.cfg.seed, S_TREES, 2)
        xy = self.offset.apply(self.data.trees) if len(self.data.trees) else np.zeros((0, 2))
        if len(xy):
            keep_out = _union([self.carriageway, shapely.buffer(self.building_union, 1.0, quad_segs=2)])
            shapely.prepare(keep_out)
            xy = xy[~shapely.contains_xy(keep_out, xy[:, 0], xy[:, 1])]
        return Trees.sample(xy, rng, kind="street")

    def _street_furniture(self, mapped_trees: np.ndarray) -> tuple[Trees, Solids, Solids]:
        """Street trees at the kerb (none within 6 m of a mapped tree), parked cars on the
        parking strips and in parking lots, and street lamps along the sidewalks."""
        cfg = self.cfg
        roads = self.roads
        t_rng, c_rng, p_rng = (
            stream_rng(cfg.seed, S_TREES),
            stream_rng(cfg.seed, S_CARS),
            stream_rng(cfg.seed, S_POLES),
        )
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
        if len(mapped_trees) and len(trees_xy):
            _, dist = shapely.STRtree(shapely.points(mapped_trees)).query_nearest(
                shapely.points(trees_xy), return_distance=True, all_matches=False
            )
            ok &= dist > 6.0
        trees = Trees.sample(trees_xy[ok], t_rng, kind="street")
        cars = self._cars(car_xyyaw, trees.xy, c_rng)
        poles_xy = np.asarray(pole_xy, dtype=float).reshape(-1, 2)
        if len(poles_xy):
            ok = ~shapely.contains_xy(keep_out, poles_xy[:, 0], poles_xy[:, 1])
            poles_xy = poles_xy[ok]
        n = len(poles_xy)
        poles = make_solids(
            list(shapely.buffer(shapely.points(poles_xy), 0.12, quad_segs=2)) if n else [],
            np.zeros(n), p_rng.uniform(5.5, 8.0, n), M_POLE, K_POLE,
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
            cars = cars[dist > _NO_PARKING_M + 1.0]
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
                make_solids(bodies, np.full(n, 0.25), body_top, M_CAR, K_CAR),
                make_solids(cabins, np.full(n, 0.25), roof_top, M_CAR, K_CAR),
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
            (G_WATER, self.water), (G_PARKING, parking), (G_PARKING, self.paved), (G_DIRT, self.dirt),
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
