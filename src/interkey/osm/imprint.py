"""Road and building imprints of map intersections: the map side of the unified representation
(Sec. III-A2, III-A3).

Every imprint is an (M, M) bool image of a site frame S whose origin is the intersection node and
whose axes are those of G (x east, y north), laid out by :func:`interkey.geo.metric_to_pixel`
(origin at the image centre, +x along columns, +y up). Lines are one pixel wide (8-connected)
and clipped to the image. A point lands in the pixel that contains it: with M even, the node at
the origin lies on the corner shared by pixels (M/2 - 1, M/2 - 1) .. (M/2, M/2), so a road
running east from it fills row M/2 from column M/2 on, and one running north fills column M/2
from row M/2 up.

The indices (:class:`RoadAdjacency`, :class:`BuildingIndex`) are built once per map;
:class:`MapImprinter` holds both and makes the :class:`~interkey.types.Site` of any intersection.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import cv2
import numpy as np
import shapely
from scipy.spatial import cKDTree

from ..config import Config, ImageConfig
from ..errors import InterkeyError
from ..geo import SE2, metric_to_pixel
from ..progress import ProgressFn
from ..types import Building, MapData, RoadGraph, Site
from .graph import drivable_graph, intersection_nodes

_SHIFT = 4
"""Fractional bits of the fixed-point coordinates handed to OpenCV (1/16 px)."""


def _cv_points(xy_S: np.ndarray, m: int, resolution: float) -> np.ndarray:
    """(N, 2) metres in an imprint's frame -> (N, 2) int32 OpenCV fixed-point (x=col, y=row).

    OpenCV puts integer coordinates at pixel centres and rounds half up, so subtracting half a
    pixel makes it draw into the pixel that contains the point (metric_to_pixel's convention)."""
    rc = metric_to_pixel(xy_S, m, resolution)
    scale = float(1 << _SHIFT)
    cr = np.floor((rc[:, ::-1] - 0.5) * scale + 0.5)
    # Far-away nodes of long edges: keep the numbers inside int32; clipping happens in OpenCV.
    np.clip(cr, -(2.0**30), 2.0**30, out=cr)
    return cr.astype(np.int32)


# ---------------------------------------------------------------------------------------------
# Roads
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class RoadAdjacency:
    """Incidence lists of a road graph in CSR form, for the depth-first search.

    ``indptr`` (N + 1,) int64; for node i, ``nbr_node[indptr[i]:indptr[i+1]]`` are its neighbours
    and ``nbr_edge[...]`` the connecting edge indices (both (2E,) int64)."""

    graph: RoadGraph
    indptr: np.ndarray
    nbr_node: np.ndarray
    nbr_edge: np.ndarray

    @staticmethod
    def build(graph: RoadGraph) -> RoadAdjacency:
        e = graph.edges
        src = np.concatenate((e[:, 0], e[:, 1]))
        dst = np.concatenate((e[:, 1], e[:, 0]))
        eid = np.concatenate((np.arange(len(e)), np.arange(len(e))))
        order = np.argsort(src, kind="stable")
        indptr = np.zeros(graph.n_nodes + 1, dtype=np.int64)
        np.cumsum(np.bincount(src, minlength=graph.n_nodes), out=indptr[1:])
        return RoadAdjacency(graph, indptr, dst[order].astype(np.int64), eid[order].astype(np.int64))

    def local_edges(self, node_index: int, half_size_m: float) -> np.ndarray:
        """(K,) int64 edge indices reached by a depth-first search from ``node_index`` that
        traverses every edge at most once and does not continue from nodes outside the square
        of half side ``half_size_m`` centred on the start (edges to them are kept, and clipped
        when drawn). Dead ends stop the search by themselves."""
        xy = self.graph.xy
        cx, cy = float(xy[node_index, 0]), float(xy[node_index, 1])
        indptr, nbr_node, nbr_edge = self.indptr, self.nbr_node, self.nbr_edge
        seen_edges: set[int] = set()
        expanded = {node_index}
        stack = [node_index]
        while stack:
            u = stack.pop()
            lo, hi = int(indptr[u]), int(indptr[u + 1])
            for v, e in zip(nbr_node[lo:hi].tolist(), nbr_edge[lo:hi].tolist(), strict=True):
                if e in seen_edges:
                    continue
                seen_edges.add(e)
                if v in expanded:
                    continue
                vx, vy = xy[v]
                if abs(vx - cx) <= half_size_m and abs(vy - cy) <= half_size_m:
                    expanded.add(v)
                    stack.append(v)
        return np.fromiter(sorted(seen_edges), dtype=np.int64, count=len(seen_edges))


def road_imprint(
    graph: RoadGraph,
    node_index: int,
    image: ImageConfig,
    *,
    adjacency: RoadAdjacency | None = None,
) -> np.ndarray:
    """The road imprint I^mr of an intersection node (Sec. III-A2).

    ``graph`` is the drivable graph (frame G, metres), ``node_index`` an index into its nodes.
    The local subgraph is found by :meth:`RoadAdjacency.local_edges` and its segments are drawn
    1 px wide in the site frame (origin at the node, axes of G). Pass ``adjacency`` (built once
    with :meth:`RoadAdjacency.build`) when imprinting many nodes of one graph.

    Returns (M, M) bool, M = ``image.pixels``."""
    if adjacency is None:
        adjacency = RoadAdjacency.build(graph)
    elif adjacency.graph is not graph:
        raise InterkeyError("road_imprint: the adjacency was built for another graph")
    m = image.pixels
    img = np.zeros((m, m), dtype=np.uint8)
    edges = adjacency.local_edges(node_index, image.size_m / 2.0)
    if len(edges):
        ends = graph.edges[edges].reshape(-1)
        pts = _cv_points(graph.xy[ends] - graph.xy[node_index], m, image.resolution)
        cv2.polylines(img, pts.reshape(-1, 2, 2), False, 1, 1, cv2.LINE_8, _SHIFT)
    return img.view(bool)


# ---------------------------------------------------------------------------------------------
# Buildings
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class BuildingIndex:
    """Every ring (exterior and inner) of a map's buildings, with a k-d tree over their vertices.

    * ``vertices`` (V, 2) float64 -- ring vertices, metres, frame G; each ring is closed (its
      first vertex repeated at the end), rings of one building are consecutive.
    * ``ring_start`` (R + 1,) int64 -- ring r is ``vertices[ring_start[r]:ring_start[r+1]]``.
    * ``building_ring`` (B + 1,) int64 -- building b owns rings ``building_ring[b]:building_ring[b+1]``.
    * ``vertex_building`` (V,) int64 -- the building of every vertex.
    """

    vertices: np.ndarray
    ring_start: np.ndarray
    building_ring: np.ndarray
    vertex_building: np.ndarray
    tree: cKDTree

    @staticmethod
    def build(buildings: Sequence[Building]) -> BuildingIndex:
        rings: list[np.ndarray] = []
        per_building: list[int] = []
        for b in buildings:
            polys = b.polygon.geoms if isinstance(b.polygon, shapely.MultiPolygon) else [b.polygon]
            n = 0
            for p in polys:
                for ring in (p.exterior, *p.interiors):
                    rings.append(np.asarray(ring.coords, dtype=float)[:, :2])
                    n += 1
            per_building.append(n)
        lengths = np.array([len(r) for r in rings], dtype=np.int64)
        ring_start = np.zeros(len(rings) + 1, dtype=np.int64)
        np.cumsum(lengths, out=ring_start[1:])
        building_ring = np.zeros(len(per_building) + 1, dtype=np.int64)
        np.cumsum(np.asarray(per_building, dtype=np.int64), out=building_ring[1:])
        ring_building = np.repeat(np.arange(len(per_building), dtype=np.int64), per_building)
        vertices = np.concatenate(rings) if rings else np.empty((0, 2))
        vertex_building = np.repeat(ring_building, lengths)
        return BuildingIndex(vertices, ring_start, building_ring, vertex_building, cKDTree(vertices))

    @property
    def n_buildings(self) -> int:
        return int(len(self.building_ring) - 1)

    def near(self, centre_xy: np.ndarray, half_size_m: float) -> np.ndarray:
        """(K,) int64 ascending indices of the buildings with at least one vertex in the square
        of half side ``half_size_m`` (metres) centred on ``centre_xy`` (2,) (frame G)."""
        if len(self.vertices) == 0:
            return np.empty(0, dtype=np.int64)
        hits = self.tree.query_ball_point(np.asarray(centre_xy, dtype=float), half_size_m, p=math.inf)
        return np.unique(self.vertex_building[np.asarray(hits, dtype=np.int64)])

    def rings_of(self, building_indices: np.ndarray) -> list[np.ndarray]:
        """The rings (each (n, 2) float64, frame G, closed) of the given buildings."""
        out: list[np.ndarray] = []
        for b in np.asarray(building_indices, dtype=np.int64).tolist():
            for r in range(int(self.building_ring[b]), int(self.building_ring[b + 1])):
                out.append(self.vertices[self.ring_start[r] : self.ring_start[r + 1]])
        return out


def building_imprint(index: BuildingIndex, centre_xy: np.ndarray, image: ImageConfig) -> np.ndarray:
    """The building imprint I^mb of a site centred on ``centre_xy`` (2,) metres, frame G
    (Sec. III-A3): the outlines (exterior and inner rings) of the buildings with at least one
    vertex within the image range, 1 px wide, in the frame with origin ``centre_xy`` and the
    axes of G.

    Returns (M, M) bool, M = ``image.pixels``."""
    m = image.pixels
    img = np.zeros((m, m), dtype=np.uint8)
    centre = np.asarray(centre_xy, dtype=float).reshape(2)
    rings = index.rings_of(index.near(centre, image.size_m / 2.0))
    if rings:
        lengths = np.array([len(r) for r in rings])
        pts = _cv_points(np.concatenate(rings) - centre, m, image.resolution)
        curves = np.split(pts, np.cumsum(lengths)[:-1])
        cv2.polylines(img, curves, False, 1, 1, cv2.LINE_8, _SHIFT)
    return img.view(bool)


# ---------------------------------------------------------------------------------------------
# Sites of a whole map
# ---------------------------------------------------------------------------------------------


class MapImprinter:
    """Everything needed to imprint the intersections of one map, built once.

    * ``graph`` -- the drivable graph of ``cfg.roads`` (frame G).
    * ``nodes`` -- (K,) int64 indices into ``graph`` of its intersection nodes (Sec. III-A1).
    """

    def __init__(self, data: MapData, cfg: Config) -> None:
        self.data = data
        self.image = cfg.image
        self.graph = drivable_graph(data.roads, cfg.roads, source=data.source)
        self.nodes = intersection_nodes(self.graph, source=data.source, preset=cfg.roads.preset)
        self.adjacency = RoadAdjacency.build(self.graph)
        self.buildings = BuildingIndex.build(data.buildings)

    @property
    def node_ids(self) -> np.ndarray:
        """(K,) int64 OSM ids of the intersection nodes."""
        return self.graph.node_ids[self.nodes]

    def index_of(self, node_ids: Sequence[int]) -> np.ndarray:
        """(len(node_ids),) int64 graph indices of intersection nodes given by OSM id, in the
        order given; an id that is not an intersection of this graph is an :class:`InterkeyError`."""
        ids = self.node_ids
        order = np.argsort(ids)
        wanted = np.asarray(list(node_ids), dtype=np.int64).reshape(-1)
        pos = np.searchsorted(ids, wanted, sorter=order)
        pos = np.minimum(pos, len(ids) - 1)
        found = ids[order[pos]] == wanted
        if not found.all():
            bad = int(wanted[np.flatnonzero(~found)[0]])
            raise InterkeyError(
                f"{self.data.source}: node {bad} is not an intersection of the drivable road graph"
            )
        return self.nodes[order[pos]]

    def site(self, node_index: int) -> Site:
        """The map site of graph node ``node_index``: both imprints in the frame S with origin at
        the node and the axes of G, ``position`` = (0, 0), ``T_ref_S`` = T_G_S (a translation)."""
        x, y = (float(v) for v in self.graph.xy[node_index])
        return Site(
            road=road_imprint(self.graph, node_index, self.image, adjacency=self.adjacency),
            building=building_imprint(self.buildings, np.array([x, y]), self.image),
            resolution=self.image.resolution,
            position=np.zeros(2),
            T_ref_S=SE2(x, y, 0.0),
            modality="map",
            node_id=int(self.graph.node_ids[node_index]),
        )

    def sites(
        self, node_ids: Sequence[int] | None = None, *, progress: ProgressFn | None = None
    ) -> Iterator[Site]:
        """The sites of the given intersection ids (default: all, ascending index), lazily:
        each holds two M x M images (1.1 MB at M = 750), so a large map is best streamed."""
        todo = self.nodes if node_ids is None else self.index_of(node_ids)
        for done, i in enumerate(todo.tolist(), start=1):
            yield self.site(i)
            if progress is not None:
                progress(done, len(todo))


def map_sites(
    data: MapData,
    cfg: Config,
    *,
    node_ids: Sequence[int] | None = None,
    progress: ProgressFn | None = None,
) -> list[Site]:
    """One map :class:`Site` per intersection node of ``drivable_graph(data.roads, cfg.roads)``
    (Sec. III-A), or per id of ``node_ids`` in that order. See :meth:`MapImprinter.site`."""
    return list(MapImprinter(data, cfg).sites(node_ids, progress=progress))
