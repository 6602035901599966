"""The map side (Sec. III-A): read an OSM extract, pick the drivable road graph and its
intersection nodes, and imprint roads and buildings around each of them.

* :func:`read_map` -- ``.osm`` / ``.osm.bz2`` / ``.osm.pbf`` / OSM GeoJSON -> :class:`MapData`.
* :func:`drivable_graph`, :func:`intersection_nodes` -- road presets and nodes of degree >= 3.
* :func:`map_sites` (and :class:`MapImprinter` for streaming) -- one :class:`Site` per
  intersection; :func:`road_imprint`, :func:`building_imprint` draw the two images.
"""

from .graph import drivable_graph, intersection_nodes
from .imprint import BuildingIndex, MapImprinter, RoadAdjacency, building_imprint, map_sites, road_imprint
from .read import read_map

__all__ = [
    "BuildingIndex",
    "MapImprinter",
    "RoadAdjacency",
    "building_imprint",
    "drivable_graph",
    "intersection_nodes",
    "map_sites",
    "read_map",
    "road_imprint",
]
