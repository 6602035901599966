"""How the world's streets differ from OSM's at the scale of one intersection descriptor (tens of
metres), beyond the smooth offset that moves everything (:mod:`.offset`).

Published comparisons of OSM with surveyed or authoritative road data find that OSM centrelines
are displaced by metres, that the displacement varies over short distances and is spatially
clustered, and that junction nodes are where hand tracing errs most (Haklay 2010; Girres & Touya
2010; Helbich et al. 2012; Brovelli et al. 2016; ``docs/simulator.md`` cites them). OSM also draws
a junction as lines meeting in a point, while real junction mouths are flared, and it leaves out
most private paved ground (driveways, forecourts). Each effect here is one configuration key of
:class:`~interkey.config.SimConfig` whose value 0 turns it off:

* :func:`perturb_roads` -- the road graph as it lies in the world: the smooth offset, a
  short-range offset field (``local_offset_sigma_m`` / ``local_offset_correlation_m``), every
  junction node moved (``junction_jitter_m``) and every branch turned about its junction
  (``branch_angle_jitter_deg``), both fading out over :data:`JUNCTION_REACH_M` along the branch
  (nodes are inserted on long edges so that the road bends instead of jumping).
* :class:`RoadCorrespondence` -- where the map holds each point of the world's roads (the
  map-error floor of the benchmark: what OSM's own error allows a localizer).
* :func:`junction_flares` -- carriageway widened towards each junction (``junction_flare_m``).
* :func:`driveways` -- paved strips from the property line to the houses (``driveway_spacing_m``).
* :func:`forecourts` -- paved aprons between the street and large buildings (``forecourt_share``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
import shapely

from ...config import SimConfig
from ...types import RoadGraph
from .constants import S_DISCREPANCY, stream_rng
from .offset import OffsetField

DISCREPANCY_KEYS = (
    "offset_sigma_m",
    "local_offset_sigma_m",
    "junction_jitter_m",
    "branch_angle_jitter_deg",
    "junction_flare_m",
    "driveway_spacing_m",
    "forecourt_share",
    "building_jitter_m",
    "missing_building_share",
    "extra_building_share",
)
"""The :class:`~interkey.config.SimConfig` keys of every way the world's layout differs from the
map's; each one's 0 turns that difference off."""


def exact_map_config(cfg: SimConfig) -> SimConfig:
    """``cfg`` with every world-vs-map difference (:data:`DISCREPANCY_KEYS`) off: the world is
    built exactly on the map (its furniture, the sensor and the segmentation errors unchanged)."""
    return replace(cfg, **dict.fromkeys(DISCREPANCY_KEYS, 0.0))


JUNCTION_REACH_M = 25.0
"""How far along each branch the junction's own displacement and turn fade out, metres."""
_FLARE_LENGTH_M = 12.0
_DRIVEWAY_WIDTH_M = (2.6, 3.6)
_DRIVEWAY_MAX_M = 20.0
_FORECOURT_MIN_AREA_M2 = 400.0
_FORECOURT_DEPTH_M = 15.0


def local_offset(cfg: SimConfig) -> OffsetField | None:
    """The short-range offset field of the world's roads (``None`` when off)."""
    if cfg.local_offset_sigma_m <= 0:
        return None
    rng = stream_rng(cfg.seed, S_DISCREPANCY, 1)
    return OffsetField.random(cfg.local_offset_sigma_m, cfg.local_offset_correlation_m, rng, waves=64)


def perturb_roads(roads: RoadGraph, drive_edge: np.ndarray, offset: OffsetField, cfg: SimConfig) -> RoadGraph:
    """The road graph in the world (frame G, metres): :func:`world_roads` without the map
    positions of its nodes."""
    return world_roads(roads, drive_edge, offset, cfg)[0]


def world_roads(
    roads: RoadGraph, drive_edge: np.ndarray, offset: OffsetField, cfg: SimConfig
) -> tuple[RoadGraph, np.ndarray]:
    """The road graph in the world (frame G, metres) and where the map holds each of its nodes.

    Parameters
    ----------
    roads
        The map's graph (frame G).
    drive_edge
        (E,) bool: the drivable edges, which define the junctions (nodes with >= 3 of them).
    offset
        The world's smooth offset (moves buildings too).
    cfg
        ``local_offset_*``, ``junction_jitter_m`` and ``branch_angle_jitter_deg``.

    Returns
    -------
    The graph with world positions ``xy``; edges near junctions split by new nodes (ids
    negative, after the map's), each keeping the way of the edge it came from. And (N', 2)
    float64 metres, frame G: the map position of every node of that graph (a map node's own
    position; a node inserted on an edge, the point at the same fraction of the map's edge), so
    that a world edge and its map edge correspond point for point (:class:`RoadCorrespondence`).
    """
    xy_map = np.asarray(roads.xy, dtype=float)
    xy = offset.apply(xy_map)
    local = local_offset(cfg)
    if local is not None:
        xy = xy + local.displacement(xy_map)
    if cfg.junction_jitter_m <= 0 and cfg.branch_angle_jitter_deg <= 0:
        return replace(roads, xy=xy), xy_map.copy()
    rng = stream_rng(cfg.seed, S_DISCREPANCY, 2)
    edges = [tuple(e) for e in np.asarray(roads.edges)]
    edge_way = list(np.asarray(roads.edge_way))
    drive = list(np.asarray(drive_edge, dtype=bool))
    pts = [p for p in xy]
    map_pts = [p for p in xy_map]
    adj: dict[int, list[int]] = {}
    for i, (a, b) in enumerate(edges):
        if drive[i]:
            adj.setdefault(a, []).append(i)
            adj.setdefault(b, []).append(i)
    junctions = sorted(n for n, inc in adj.items() if len(inc) >= 3)
    is_junction = set(junctions)
    moves: dict[int, np.ndarray] = {}
    sigma_turn = math.radians(cfg.branch_angle_jitter_deg)
    for j in junctions:
        # Draw every number for every junction and branch, so that one never shifts another.
        shift = rng.normal(0.0, cfg.junction_jitter_m, 2)
        turns = rng.normal(0.0, sigma_turn, len(adj[j]))
        centre = pts[j].copy()
        moves[j] = moves.get(j, np.zeros(2)) + shift
        for e0, turn in zip(list(adj[j]), turns, strict=True):
            for node, dist in _branch(j, e0, edges, edge_way, drive, pts, map_pts, adj, is_junction):
                w = max(0.0, 1.0 - dist / JUNCTION_REACH_M)
                if w <= 0:
                    continue
                v = pts[node] - centre
                c, s = math.cos(turn * w), math.sin(turn * w)
                turned = np.array([c * v[0] - s * v[1], s * v[0] + c * v[1]])
                moves[node] = moves.get(node, np.zeros(2)) + shift * w + (turned - v)
    for node, d in moves.items():
        pts[node] = pts[node] + d
    n_new = len(pts) - roads.n_nodes
    ids = np.concatenate((np.asarray(roads.node_ids), -1 - np.arange(n_new) - np.abs(roads.node_ids).max()))
    graph = RoadGraph(
        node_ids=ids.astype(np.int64),
        xy=np.asarray(pts, dtype=float).reshape(-1, 2),
        edges=np.asarray(edges, dtype=np.int64).reshape(-1, 2),
        edge_way=np.asarray(edge_way, dtype=np.int64),
        ways=roads.ways,
    )
    return graph, np.asarray(map_pts, dtype=float).reshape(-1, 2)


@dataclass(frozen=True)
class RoadCorrespondence:
    """Where the map holds each point of the world's roads: the world's drivable road graph and,
    node for node, the map's (:func:`world_roads`).

    ``world_xy`` and ``map_xy`` (N, 2) float64 metres, frame G; ``edges`` (E, 2) int64 node
    indices of the drivable edges. A world edge and its map edge correspond point for point (the
    same fraction along both). A point off the road moves with the nearest point of the road:
    its displacement is that point's (the car's own lateral place in the street is the same in
    both; a point tens of metres from any mapped road, where a trajectory leaves the map's
    network, is not swung round by a branch's turn)."""

    world_xy: np.ndarray
    map_xy: np.ndarray
    edges: np.ndarray

    def displacement(self, xy: np.ndarray) -> np.ndarray:
        """(M, 2) world positions (metres, G) -> (M, 2) world minus map position of the nearest
        point of the world's drivable roads, metres: the error that the map itself imposes on a
        localizer at each point. Raises ``ValueError`` when the world has no drivable edge."""
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        if len(self.edges) == 0:
            raise ValueError("the world has no drivable road to carry positions onto the map")
        a, b = self.world_xy[self.edges[:, 0]], self.world_xy[self.edges[:, 1]]
        tree = shapely.STRtree(shapely.linestrings(np.stack((a, b), axis=1)))
        src, nearest = tree.query_nearest(shapely.points(xy), all_matches=False)
        e = np.empty(len(xy), dtype=np.int64)
        e[src] = nearest
        wa, wb = a[e], b[e]
        ma, mb = self.map_xy[self.edges[e, 0]], self.map_xy[self.edges[e, 1]]
        t = _fraction_along(xy, wa, wb)[:, None]
        return (wa + t * (wb - wa)) - (ma + t * (mb - ma))

    def map_position(self, xy: np.ndarray) -> np.ndarray:
        """(M, 2) world positions (metres, G) -> (M, 2) where the map puts them
        (:meth:`displacement` taken off): where a localizer that knew every true correspondence
        of the roads would place each point."""
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        return xy - self.displacement(xy)


def _fraction_along(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(M,) the fraction t in [0, 1] of the foot of each row of ``p`` (M, 2) on segment
    ``a``-``b`` (rows of (M, 2))."""
    d = b - a
    length2 = np.maximum((d * d).sum(axis=1), 1e-24)
    return np.clip(((p - a) * d).sum(axis=1) / length2, 0.0, 1.0)


def _branch(
    j: int,
    e0: int,
    edges: list[tuple[int, int]],
    edge_way: list[int],
    drive: list[bool],
    pts: list[np.ndarray],
    map_pts: list[np.ndarray],
    adj: dict[int, list[int]],
    is_junction: set[int],
) -> list[tuple[int, float]]:
    """Nodes (index, path distance from junction ``j``, metres) of the branch that leaves ``j``
    by edge ``e0``, up to :data:`JUNCTION_REACH_M` or the next junction. Long edges are split
    (in place: ``edges``, ``pts``, ``map_pts``, ``adj`` grow) so that the branch has a node every third of
    the reach and one at the reach, where its deformation ends."""
    out: list[tuple[int, float]] = []
    cur, e, dist = j, e0, 0.0
    step = JUNCTION_REACH_M / 3.0
    visited = {e0}
    while True:
        a, b = edges[e]
        nxt = b if a == cur else a
        seg = float(np.hypot(*(pts[nxt] - pts[cur])))
        want = step * (math.floor(dist / step + 1e-9) + 1)  # the next third of the reach
        if seg > 1e-6 and dist + seg > want + 1.5 and want <= JUNCTION_REACH_M:
            # Split the edge at `want`: cur -> new -> nxt.
            t = (want - dist) / seg
            new = len(pts)
            pts.append(pts[cur] + t * (pts[nxt] - pts[cur]))
            map_pts.append(map_pts[cur] + t * (map_pts[nxt] - map_pts[cur]))
            edges[e] = (cur, new) if a == cur else (new, cur)
            edges.append((new, nxt))
            edge_way.append(edge_way[e])
            drive.append(drive[e])
            adj[nxt] = [len(edges) - 1 if x == e else x for x in adj[nxt]]
            adj[new] = [e, len(edges) - 1]
            nxt, seg = new, want - dist
        dist += seg
        if nxt in is_junction or dist >= JUNCTION_REACH_M:
            if nxt not in is_junction:
                out.append((nxt, dist))
            return out
        out.append((nxt, dist))
        nexts = [x for x in adj.get(nxt, []) if x not in visited]
        if len(nexts) != 1:
            return out  # a dead end
        cur, e = nxt, nexts[0]
        visited.add(e)


def junction_flares(
    xy: np.ndarray,
    edges: np.ndarray,
    half_width: np.ndarray,
    junction: np.ndarray,
    flare_m: float,
) -> shapely.Geometry:
    """Wedges that widen every drivable branch towards its junction: ``flare_m`` more half-width
    at the junction node, none :data:`_FLARE_LENGTH_M` along the branch.

    ``xy`` (N, 2) world node positions; ``edges`` (E, 2) the drivable edges; ``half_width`` (E,)
    metres; ``junction`` (N,) bool. Returns a (multi)polygon, empty when ``flare_m`` is 0."""
    if flare_m <= 0 or len(edges) == 0:
        return shapely.Polygon()
    polys = []
    for (a, b), hw in zip(np.asarray(edges), np.asarray(half_width), strict=True):
        for j, o in ((a, b), (b, a)):
            if not junction[j]:
                continue
            d = xy[o] - xy[j]
            length = float(np.hypot(*d))
            if length < 1e-6:
                continue
            u = d / length
            n = np.array([-u[1], u[0]])
            reach = min(_FLARE_LENGTH_M, length)
            end = xy[j] + u * reach
            wide = hw + flare_m * (1.0 - reach / _FLARE_LENGTH_M)
            polys.append(
                shapely.Polygon(
                    [xy[j] + n * (hw + flare_m), end + n * wide, end - n * wide, xy[j] - n * (hw + flare_m)]
                )
            )
    return shapely.union_all(polys) if polys else shapely.Polygon()


def driveways(
    segments: list[tuple[np.ndarray, np.ndarray, float]],
    buildings: shapely.Geometry,
    junctions: np.ndarray,
    spacing_m: float,
    rng: np.random.Generator,
) -> shapely.Geometry:
    """Paved strips (driveways, garage entrances) from the property line to the nearest building.

    ``segments``: per residential street side the (2,) start, (2,) outward unit normal... as
    (start (2,), end (2,), lateral offset of the property line, metres, signed: + left of
    start->end). One candidate every ``spacing_m`` +- 30 %, more than 12 m from a junction; it
    becomes a driveway 2.6-3.6 m wide where a building lies 2-20 m behind the property line
    straight out from the street. Returns their union (world frame), empty when ``spacing_m`` is 0."""
    if spacing_m <= 0 or buildings.is_empty or not segments:
        return shapely.Polygon()
    shapely.prepare(buildings)
    jtree = shapely.STRtree(shapely.points(junctions)) if len(junctions) else None
    polys = []
    for a, b, lat in segments:
        d = b - a
        length = float(np.hypot(*d))
        if length < 1e-6:
            continue
        u = d / length
        n = np.array([-u[1], u[0]]) * math.copysign(1.0, lat)
        s = rng.uniform(0.3, 1.0) * spacing_m
        while s < length:
            width = rng.uniform(*_DRIVEWAY_WIDTH_M)
            base = a + u * s + n * abs(lat)
            s += spacing_m * rng.uniform(0.7, 1.3)
            if jtree is not None:
                _, dist = jtree.query_nearest(shapely.Point(base), return_distance=True)
                if dist[0] < 12.0:
                    continue
            ray = shapely.LineString([base, base + n * _DRIVEWAY_MAX_M])
            hit = shapely.intersection(ray, buildings)
            if hit.is_empty:
                continue
            depth = float(shapely.line_locate_point(ray, shapely.Point(shapely.get_coordinates(hit)[0])))
            if depth < 2.0:
                continue
            half = u * width / 2
            far = base + n * depth
            polys.append(shapely.Polygon([base - half, base + half, far + half, far - half]))
    return shapely.union_all(polys) if polys else shapely.Polygon()


def forecourts(
    buildings: list[shapely.Geometry],
    street: shapely.Geometry,
    share: float,
    rng: np.random.Generator,
) -> shapely.Geometry:
    """Paved aprons (shop fronts, yards, staff parking) between the street and ``share`` of the
    large buildings (footprint >= 400 m^2) that stand within 15 m of it: the ground within 8 m
    of the building and 15 m of the street, outside both. Returns their union (world frame)."""
    if share <= 0 or street.is_empty or not buildings:
        return shapely.Polygon()
    shapely.prepare(street)
    near = shapely.buffer(street, _FORECOURT_DEPTH_M, quad_segs=2)
    polys = []
    for g in buildings:
        pick = rng.random() < share  # drawn for every building: dropping one never shifts another
        if not pick or g.area < _FORECOURT_MIN_AREA_M2 or not near.intersects(g):
            continue
        apron = shapely.intersection(shapely.buffer(g, 8.0, quad_segs=2, join_style="mitre"), near)
        polys.append(shapely.difference(apron, g))
    if not polys:
        return shapely.Polygon()
    return shapely.difference(shapely.union_all(polys), street)
