"""The simulated world: what the sensor sees, built from an OSM map but deliberately not equal to it.

The package has five parts and their shared vocabulary:

* :mod:`.offset`    -- the smooth map-to-world displacement (:class:`OffsetField`);
* :mod:`.discrepancy` -- how the streets differ from OSM at the descriptor's scale (junction
  jitter, branch turns, a short-range offset, flared mouths, driveways, forecourts), each effect
  one configuration key whose 0 turns it off (:func:`~.discrepancy.exact_map_config`);
* :mod:`.solids`    -- what stands in the world as vectors: :class:`Solids` and :class:`Crowns`;
* :mod:`.raster`    -- :class:`World` and its lazily built tile raster (:class:`RasterView`);
* :mod:`.builder`   -- building a world's content from a map (:func:`road_width`, :func:`way_kind`,
  :func:`map_extent`);
* :mod:`.constants` -- the raster grid, ground codes, materials and random streams they share.

:meth:`World.build` turns :class:`~interkey.types.MapData` into a seeded 2.5-D world. It is never
shown to the localizer; only the simulated scans are. The world differs from the map the way the
real world differs from OSM:

* **Smooth offset.** A random displacement field (:class:`OffsetField`, std
  ``cfg.offset_sigma_m`` per axis, correlation length ``cfg.offset_correlation_m``) moves every
  map coordinate: OSM is shifted by about half a metre, coherently over hundreds of metres.
* **Streets at the descriptor's scale** (:mod:`.discrepancy`): a short-range offset of the roads,
  junction nodes misplaced by metres and branches turned, flared junction mouths, and paved
  ground OSM leaves out (driveways, forecourts; label parking).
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
* **Occluders.** Street trees (``cfg.tree_spacing_m``) and the map's own trees, trees and bushes
  in the gardens (dense in the front gardens) and parks, shrub beds along the buildings, hedges,
  fences and walls along the property lines, street lamps, parked cars. ``docs/simulator.md``
  lists every size and share.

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

from .builder import map_extent, road_width, way_kind
from .constants import (
    CELL_M,
    G_DIRT,
    G_PARKING,
    G_ROAD,
    G_SIDEWALK,
    G_TERRAIN,
    G_WATER,
    GROUND_HEIGHT_M,
    GROUND_LABEL,
    GROUND_RETURNS,
    M_BUILDING,
    M_BUSH,
    M_CAR,
    M_CROWN,
    M_FENCE,
    M_HEDGE,
    M_NONE,
    M_POLE,
    M_TRUNK,
    M_WALL,
    MATERIAL_LABEL,
    TILE_CELLS,
    TILE_M,
    TILE_SHIFT,
)
from .discrepancy import RoadCorrespondence
from .offset import OffsetField
from .raster import RasterView, World
from .solids import Crowns, Solids

__all__ = [
    "CELL_M",
    "GROUND_HEIGHT_M",
    "GROUND_LABEL",
    "GROUND_RETURNS",
    "G_DIRT",
    "G_PARKING",
    "G_ROAD",
    "G_SIDEWALK",
    "G_TERRAIN",
    "G_WATER",
    "MATERIAL_LABEL",
    "M_BUILDING",
    "M_BUSH",
    "M_CAR",
    "M_CROWN",
    "M_FENCE",
    "M_HEDGE",
    "M_NONE",
    "M_POLE",
    "M_TRUNK",
    "M_WALL",
    "TILE_CELLS",
    "TILE_M",
    "TILE_SHIFT",
    "Crowns",
    "OffsetField",
    "RasterView",
    "RoadCorrespondence",
    "Solids",
    "World",
    "map_extent",
    "road_width",
    "way_kind",
]
