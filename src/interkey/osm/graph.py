"""The localizer's road graph and its intersection nodes (Sec. III-A1, Sec. IV-A).

:func:`drivable_graph` keeps the ways of a road preset (``cfg.roads.preset``):

* ``paper``  -- ``highway`` in {residential, service, tertiary} with a non-empty ``name``: the
  filter of the paper's experiments (Sec. IV-A).
* ``drive``  -- every highway a car may use: motorway, trunk, primary, secondary, tertiary, their
  ``*_link`` ramps, unclassified, residential, living_street, service and ``road`` (OSM's "unknown
  type", open to cars). Not footway, path, cycleway, steps, track, pedestrian, bridleway,
  construction, proposed or anything else.
* ``custom`` -- ``highway`` in ``cfg.roads.highways``, with a name if ``cfg.roads.require_name``.

:func:`intersection_nodes` then returns the nodes with at least three incident edges. Because the
graph is split at every node and each segment is stored once, a node's degree is its number of
distinct neighbours: a way that passes through a node twice (a loop) counts once per distinct
neighbour, and two ways drawn over the same segment count once.
"""

from __future__ import annotations

import numpy as np

from ..config import RoadsConfig
from ..errors import ConfigError, MapError
from ..types import RoadGraph, Way

PAPER_HIGHWAYS = frozenset({"residential", "service", "tertiary"})
DRIVE_HIGHWAYS = frozenset(
    {
        "motorway", "trunk", "primary", "secondary", "tertiary",
        "motorway_link", "trunk_link", "primary_link", "secondary_link", "tertiary_link",
        "unclassified", "residential", "living_street", "service", "road",
    }
)  # fmt: skip


def way_filter(cfg: RoadsConfig) -> tuple[frozenset[str], bool]:
    """The (highway values, name required) pair of a preset."""
    if cfg.preset == "paper":
        return PAPER_HIGHWAYS, True
    if cfg.preset == "drive":
        return DRIVE_HIGHWAYS, False
    if cfg.preset == "custom":
        return frozenset(cfg.highways), cfg.require_name
    raise ConfigError(f"roads.preset: unknown preset {cfg.preset!r} (choose from paper, drive, custom)")


def keeps(way: Way, cfg: RoadsConfig) -> bool:
    """Whether the preset of ``cfg`` keeps ``way``."""
    highways, need_name = way_filter(cfg)
    return way.highway in highways and (not need_name or bool(way.name.strip()))


def subgraph(roads: RoadGraph, edge_mask: np.ndarray) -> RoadGraph:
    """The graph of the edges where ``edge_mask`` (E,) bool is true, without unused nodes and
    ways; node, edge and way order are kept."""
    edge_mask = np.asarray(edge_mask, dtype=bool)
    edges = roads.edges[edge_mask]
    used = np.unique(edges)
    remap = np.full(roads.n_nodes, -1, dtype=np.int64)
    remap[used] = np.arange(len(used), dtype=np.int64)
    ways_used, edge_way = np.unique(roads.edge_way[edge_mask], return_inverse=True)
    return RoadGraph(
        node_ids=roads.node_ids[used],
        xy=roads.xy[used],
        edges=remap[edges].reshape(-1, 2),
        edge_way=edge_way.astype(np.int64).reshape(-1),
        ways=tuple(roads.ways[k] for k in ways_used),
    )


def drivable_graph(roads: RoadGraph, cfg: RoadsConfig, *, source: str = "map") -> RoadGraph:
    """The road graph of the localizer: the edges of the ways the preset keeps (module doc).

    ``roads`` is :attr:`MapData.roads` (every highway of the map); ``source`` names the map in
    error messages. The result has the same layout as ``roads`` (frame G, metres) with unused
    nodes dropped. Raises :class:`MapError` ("no drivable roads") when nothing is kept."""
    way_ok = np.array([keeps(w, cfg) for w in roads.ways], dtype=bool)
    edge_mask = way_ok[roads.edge_way] if len(way_ok) else np.zeros(roads.n_edges, dtype=bool)
    if not edge_mask.any():
        raise MapError(f"{source}: no drivable roads with the '{cfg.preset}' road preset")
    return subgraph(roads, edge_mask)


def intersection_nodes(graph: RoadGraph, *, source: str = "map", preset: str | None = None) -> np.ndarray:
    """(K,) int64 indices into ``graph.node_ids`` of the nodes with >= 3 incident edges
    (Sec. III-A1), ascending. Raises :class:`MapError` when there are none; ``source`` and
    ``preset`` name the map and road preset in the message."""
    nodes = np.flatnonzero(graph.degree() >= 3).astype(np.int64)
    if len(nodes) == 0:
        with_preset = f" with the '{preset}' road preset" if preset else ""
        raise MapError(f"{source}: the road graph has no intersections (nodes with >= 3 edges){with_preset}")
    return nodes
