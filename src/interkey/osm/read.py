"""Read an OpenStreetMap extract into projected :class:`~interkey.types.MapData` (Sec. III-A).

Three kinds of input are understood:

* OSM files -- ``.osm`` (XML), ``.osm.bz2``, ``.osm.gz``, ``.osm.pbf`` (also plain ``.pbf``) --
  read with pyosmium (``osmium.FileProcessor``) with node locations and area assembly, so that
  closed ways and multipolygon relations (inner rings kept) become polygons.
* GeoJSON exported from OSM with GDAL's OSM driver (``.geojson`` / ``.json``): roads are
  LineString / MultiLineString features with the columns ``osm_id``, ``name``, ``highway`` and an
  hstore string ``other_tags``; buildings are (Multi)Polygon features with a ``building`` column.
  A roads file ``X_roads.geojson`` takes its buildings from ``X_buildings.geojson`` beside it
  unless another file is named.
* Overpass API JSON (``[out:json]``, :mod:`interkey.osm.overpass`), told from GeoJSON by its
  content (an object with ``elements``) under the same suffixes: nodes, ways and multipolygon
  relations, with the tags read as for an OSM file.

Everything is projected to the metric frame G of one :class:`~interkey.geo.Projection` (default:
centred on the bounding box of every node of the roads, buildings and areas read).

Choices where OSM leaves room (documented in ``docs/map.md``):

* The road graph holds every ``highway`` way, split at every node: one edge per pair of
  consecutive nodes. Repeated consecutive nodes are skipped; a segment shared by several ways
  is kept once, attributed to the way with the smallest OSM id. Nodes whose location is missing
  from the extract cut their way there.
* GeoJSON lines carry no node ids: a vertex gets the negative id ``-(((lat7 + 9e8) << 32) |
  (lon7 + 1.8e9)) - 1`` from its coordinates in units of 1e-7 degree (OSM's precision), so vertices
  that features share become one node, and ids are stable and never collide with real (positive)
  ids. Where the roads file has a Point feature with a positive node id (property ``@id``,
  ``osm_id`` or ``id``, or the Feature's ``id``; ``123`` or ``"node/123"``) at a vertex's rounded
  coordinates, the vertex keeps that id (the smallest, where several Points share a position; an
  id given at two positions is not used, with a warning). A feature without ``osm_way_id`` and
  ``osm_id`` takes its way or relation id from ``@id``, ``id`` or the Feature's ``id`` the same way.
* A map without buildings is read, with one warning (:func:`no_buildings_message`).
* ``Way.tags`` holds every tag of the way except ``highway`` and ``name``, which are fields.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import re
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import shapely

from ..errors import InputFileError, MapError, brief, clip
from ..geo import Projection, map_projection
from ..types import Area, Building, MapData, RoadGraph, Way
from .overpass import is_overpass, parse_overpass

log = logging.getLogger(__name__)

OSM_SUFFIXES = (".osm", ".osm.bz2", ".osm.gz", ".osm.pbf", ".pbf")
GEOJSON_SUFFIXES = (".geojson", ".json")

MapFormat = Literal["osm", "geojson"]


# ---------------------------------------------------------------------------------------------
# Intermediate, unprojected records (degrees)
# ---------------------------------------------------------------------------------------------


@dataclass
class _RawRoad:
    osm_id: int
    tags: dict[str, str]
    # (n,) int64 node ids and (n, 2) float64 (lat, lon) degrees; NaN marks a missing location.
    node_ids: np.ndarray
    latlon: np.ndarray


@dataclass
class _RawPolygon:
    osm_id: int
    tags: dict[str, str]
    # One entry per outer ring: (exterior, [inner, ...]), each (n, 2) float64 (lat, lon) degrees.
    parts: list[tuple[np.ndarray, list[np.ndarray]]] = field(default_factory=list)


@dataclass
class _RawTree:
    lat: float
    lon: float


@dataclass
class _Raw:
    roads: list[_RawRoad] = field(default_factory=list)
    polygons: list[_RawPolygon] = field(default_factory=list)
    # (lat, lon) degrees of natural=tree nodes.
    trees: list[tuple[float, float]] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)  # logged once the whole map is read


# ---------------------------------------------------------------------------------------------
# Public entry point
# ---------------------------------------------------------------------------------------------


def map_format(path: str | Path) -> MapFormat:
    """``"osm"`` or ``"geojson"`` from the file name; anything else is an :class:`InputFileError`."""
    name = Path(path).name.lower()
    if name.endswith(OSM_SUFFIXES):
        return "osm"
    if name.endswith(GEOJSON_SUFFIXES):
        return "geojson"
    raise InputFileError(
        path, f"unsupported map format (expected one of {', '.join(OSM_SUFFIXES + GEOJSON_SUFFIXES)})"
    )


def default_buildings_path(roads_path: str | Path) -> Path | None:
    """The sibling buildings file of a GeoJSON roads file: the last ``_roads`` in the name
    replaced by ``_buildings`` (``kitti00_roads.geojson`` -> ``kitti00_buildings.geojson``);
    ``None`` when the name has no ``_roads``."""
    p = Path(roads_path)
    stem, sep, tail = p.name.rpartition("_roads")
    if not sep:
        return None
    return p.with_name(f"{stem}_buildings{tail}")


def map_files(path: str | Path, *, buildings: str | Path | None = None) -> tuple[Path, ...]:
    """The files a map is read from: ``path``, then ``buildings`` if given, else for a GeoJSON
    (``.geojson`` / ``.json``) map its :func:`default_buildings_path` where that file exists."""
    path = Path(path)
    if buildings is None and map_format(path) == "geojson":
        sibling = default_buildings_path(path)
        buildings = sibling if sibling is not None and sibling.is_file() else None
    return (path,) if buildings is None else (path, Path(buildings))


def map_sha256(files: Sequence[Path]) -> str:
    """SHA-256 (64 hex digits) of the bytes of ``files`` one after the other (as ``cat FILES |
    sha256sum``), read in 1 MiB blocks; :class:`InputFileError` for a file that cannot be read."""
    digest = hashlib.sha256()
    for f in files:
        try:
            with open(f, "rb") as fh:
                while block := fh.read(1 << 20):
                    digest.update(block)
        except OSError as exc:
            raise InputFileError(f, f"cannot read file ({exc.strerror or exc})") from exc
    return digest.hexdigest()


def no_buildings_message(path: str | Path, buildings: Path | None, *, required: bool = False) -> str:
    """The one line every reader of a map says of a map without buildings (``buildings``: the
    buildings file it was read with, or ``None``): a warning, or with ``required`` the refusal of
    a command that needs buildings."""
    path = Path(path)
    if buildings is not None:
        why = f"{buildings} holds no building polygons"
    elif map_format(path) == "geojson":
        sibling = default_buildings_path(path)
        why = (
            f"none in it and no buildings file {sibling}"
            if sibling
            else "none in it and no buildings file given"
        )
    else:
        why = "no building=* ways or relations in it"
    if required:
        return f"{path}: the map has no buildings ({why}), and buildings are required"
    return f"{path}: the map has no buildings ({why}); building imprints will be empty"


def is_building_record(record: _RawRoad | _RawPolygon) -> bool:
    """Whether a raw record of :func:`iter_map_records` is a building that :func:`read_map`
    keeps (an outer ring with three located vertices), so that a streamed build counts the
    buildings of the map without assembling it."""
    return (
        isinstance(record, _RawPolygon)
        and _is_building(record.tags)
        and any(np.isfinite(ext).all(axis=1).sum() >= 3 for ext, _ in record.parts)
    )


def read_map(
    path: str | Path,
    *,
    buildings: str | Path | None = None,
    projection: Projection | None = None,
    require_buildings: bool = False,
) -> MapData:
    """Read an OSM extract (``.osm``, ``.osm.bz2``, ``.osm.pbf``), OSM GeoJSON or Overpass JSON
    into map data.

    Parameters
    ----------
    path
        The map file. For GeoJSON it is the roads file (it may hold polygons, too).
    buildings
        A file to take the buildings from instead of the map's own (any supported format). For
        a GeoJSON map it defaults to :func:`default_buildings_path`; if that file is absent only
        the map's own building polygons count. A map without buildings is read, and the warning
        of :func:`no_buildings_message` is logged.
    projection
        The projection to frame G; default: centred on the bounding box of all nodes read.
    require_buildings
        Refuse a map without buildings (a :class:`MapError`, no warning).

    Returns
    -------
    MapData
        ``roads`` holds every highway way (see the module docstring), ``buildings`` every
        ``building=*`` polygon, ``areas`` the parks, grass, forest, parking and water polygons.
        Node, way and building order is by OSM id, so the same data read from any of the
        formats gives identical arrays.

    Raises
    ------
    InputFileError
        Missing, unreadable, truncated or malformed file.
    MapError
        The file is valid but holds no roads (or no buildings, with ``require_buildings``).
    """
    path = Path(path)
    fmt = map_format(path)
    raw = _read_raw(path, fmt)
    files = map_files(path, buildings=buildings)
    buildings = files[1] if len(files) > 1 else None
    if buildings is not None:
        extra = _read_raw(Path(buildings), map_format(buildings))
        own = [p for p in raw.polygons if not _is_building(p.tags)]
        raw.polygons = own + [p for p in extra.polygons if _is_building(p.tags)]
        raw.warnings.extend(extra.warnings)
    if not raw.roads:
        raise MapError(f"{path}: the map has no roads (no highway ways)")
    if projection is None:
        projection = _centred_projection(raw, path)
    data = _assemble(raw, projection, source=str(path))
    if not data.buildings:
        if require_buildings:
            raise MapError(no_buildings_message(path, buildings, required=True))
        raw.warnings.append(no_buildings_message(path, buildings))
    # Warnings only for a map that could be read: a refused file gets its one error line alone.
    for text in raw.warnings:
        log.warning("%s", text)
    return data


def iter_map_records(
    path: str | Path, *, buildings: str | Path | None = None, warnings: list[str] | None = None
) -> Iterator[_RawRoad | _RawPolygon]:
    """The raw road and polygon records (degrees, unprojected) that :func:`read_map` would
    assemble, in reading order, streamed from an OSM file (a GeoJSON file is parsed whole): the
    tiled build splits them into tiles (:mod:`interkey.database.tiles`) and :func:`assemble_records` turns
    a tile's into :class:`MapData`. ``buildings`` as in :func:`read_map`.

    ``warnings`` receives, once the records are all read, the warnings :func:`read_map` logs for
    the same files (nodes without a location, ids given twice, ...), from the same code: the
    caller logs them once the map proved usable."""
    path = Path(path)
    fmt = map_format(path)
    files = map_files(path, buildings=buildings)
    buildings = files[1] if len(files) > 1 else None
    said: list[str] = [] if warnings is None else warnings
    own = _iter_records(path, fmt, said)
    if buildings is None:
        yield from own
        return
    yield from (r for r in own if isinstance(r, _RawRoad) or not _is_building(r.tags))
    extra = _iter_records(Path(buildings), map_format(buildings), said)
    yield from (r for r in extra if isinstance(r, _RawPolygon) and _is_building(r.tags))


def assemble_records(
    records: Iterable[_RawRoad | _RawPolygon], projection: Projection, *, source: str
) -> MapData:
    """:class:`MapData` in frame G of ``projection`` from raw records (a tile's, or a whole
    map's): exactly what :func:`read_map` makes of the same records."""
    raw = _Raw()
    for rec in records:
        (raw.roads if isinstance(rec, _RawRoad) else raw.polygons).append(rec)
    if not raw.roads:
        raise MapError(f"{source}: the map has no roads (no highway ways)")
    return _assemble(raw, projection, source=source)


def _iter_records(path: Path, fmt: MapFormat, warnings: list[str]) -> Iterator[_RawRoad | _RawPolygon]:
    if fmt == "osm":
        _check_file(path)
        yield from _osm_stream(path, warnings, trees=False)  # type: ignore[misc]
        return
    raw = _read_raw(path, fmt)
    warnings.extend(raw.warnings)
    yield from raw.roads
    yield from raw.polygons


def _check_file(path: Path) -> None:
    if not path.exists():
        raise InputFileError(path, "no such file")
    if not path.is_file():
        raise InputFileError(path, "not a file")


def _read_raw(path: Path, fmt: MapFormat) -> _Raw:
    _check_file(path)
    if fmt == "osm":
        return _read_osm(path)
    return _read_json(path)


# ---------------------------------------------------------------------------------------------
# OSM through pyosmium
# ---------------------------------------------------------------------------------------------

_POLYGON_KEYS = ("building", "leisure", "landuse", "natural", "amenity", "water")


def _osmium_errors() -> tuple[type[BaseException], ...]:
    """What pyosmium raises on a malformed file: ``RuntimeError`` for the format (bad XML, a
    truncated bzip2 or PBF, an unknown element), ``osmium.InvalidLocationError`` for a coordinate
    it cannot parse (``lat="1000"``, ``<bounds minlon="348">``), ``ValueError`` for an illegal id
    or version or a tag longer than OSM allows, ``UnicodeDecodeError`` for a PBF string that is
    not UTF-8, ``OverflowError`` for a number beyond 64 bits (found by the fuzzer,
    ``tests/test_fuzz.py``)."""
    import osmium

    return (RuntimeError, ValueError, OverflowError, UnicodeDecodeError, osmium.InvalidLocationError)


def _read_osm(path: Path) -> _Raw:
    raw = _Raw()
    for rec in _osm_stream(path, raw.warnings, trees=True):
        if isinstance(rec, _RawTree):
            raw.trees.append((rec.lat, rec.lon))
        else:
            (raw.roads if isinstance(rec, _RawRoad) else raw.polygons).append(rec)
    return raw


def _osm_stream(
    path: Path, warnings: list[str], *, trees: bool
) -> Iterator[_RawRoad | _RawPolygon | _RawTree]:
    """:func:`iter_osm_records`, and once they are all read the file's warnings appended to
    ``warnings``: the one path of both the direct reader and the tiled build, so that both say
    the same of the same file (way nodes without a location: ``lat="91"``, a node missing from
    the extract; node ids given twice)."""
    missing = 0
    for rec in iter_osm_records(path, trees=trees):
        if isinstance(rec, _RawRoad):
            missing += int(np.isnan(rec.latlon[:, 0]).sum())
        yield rec
    if missing:
        warnings.append(_missing_locations_message(path, missing))
    twice = _duplicate_nodes_message(path)
    if twice:
        warnings.append(twice)


def _warn_missing_locations(raw: _Raw, path: Path) -> None:
    missing = sum(int(np.isnan(r.latlon[:, 0]).sum()) for r in raw.roads)
    if missing:
        raw.warnings.append(_missing_locations_message(path, missing))


def _missing_locations_message(path: Path, missing: int) -> str:
    return f"{path}: {missing} way nodes have no location in the extract; their ways are cut there"


_XML_SUFFIXES = (".osm", ".osm.bz2", ".osm.gz")


def _duplicate_nodes_message(path: Path) -> str | None:
    """The warning for an OSM XML file that gives one node id more than once (pyosmium keeps the
    first location, silently), or None. A hand-edited or concatenated XML file may; a PBF file is
    not checked (the extracts' writers never repeat an id, and a pass over a country's nodes in
    Python would take minutes)."""
    if not path.name.lower().endswith(_XML_SUFFIXES):
        return None
    import osmium

    last = None
    dup, first = 0, None
    try:
        # OSM files are sorted by id: a repeated id follows itself, and no set of ids is needed.
        for node in osmium.FileProcessor(str(path), osmium.osm.NODE):
            nid = node.id
            if last is not None and nid <= last:
                if nid < last:  # unsorted: count with a set, in a second pass
                    dup, first = _count_twice(path)
                    break
                dup, first = dup + 1, first if first is not None else nid
            last = nid
    except _osmium_errors():
        return None  # the main pass reports the file
    if not dup:
        return None
    return (
        f"{path}: node id {first} is given more than once ({dup} repeated node elements); the first "
        "location of each is used"
    )


def _count_twice(path: Path) -> tuple[int, int | None]:
    """(repeated node elements, the first repeated id) of an unsorted OSM file."""
    import osmium

    seen: set[int] = set()
    dup, first = 0, None
    for n in osmium.FileProcessor(str(path), osmium.osm.NODE):
        if n.id in seen:
            dup, first = dup + 1, first if first is not None else n.id
        seen.add(n.id)
    return dup, first


def iter_osm_records(path: Path, *, trees: bool = False) -> Iterator[_RawRoad | _RawPolygon | _RawTree]:
    """The raw road and polygon records of an OSM file in reading order, streamed (the tiled
    build splits them without holding the map), and with ``trees`` the ``natural=tree`` nodes
    too (the simulator's world plants them; the database never needs them);
    :class:`InputFileError` for an unreadable file."""
    import osmium  # deferred: importing it costs ~0.1 s, and GeoJSON users never need it

    errors = _osmium_errors()

    # Locations are stored for every node before the filter runs, so the filter only spares the
    # Python loop the untagged nodes; relations are handed to the area assembler regardless.
    entities = osmium.osm.WAY | osmium.osm.AREA
    if trees:
        entities = entities | osmium.osm.NODE
    processor = (
        osmium.FileProcessor(str(path))
        .with_locations()
        .with_areas(osmium.filter.KeyFilter(*_POLYGON_KEYS))
        .with_filter(osmium.filter.EntityFilter(entities))
        .with_filter(osmium.filter.KeyFilter("highway", *_POLYGON_KEYS))
    )
    try:
        for obj in processor:
            if obj.is_node():
                if obj.tags.get("natural") == "tree" and obj.location.valid():
                    yield _RawTree(obj.location.lat, obj.location.lon)
            elif obj.is_way():
                if "highway" in obj.tags:
                    yield _osm_road(obj)
            elif obj.is_area():
                tags = {t.k: t.v for t in obj.tags}
                if _is_building(tags) or _area_kind(tags) is not None:
                    yield _osm_polygon(obj, tags)
    except errors as exc:
        raise InputFileError(path, f"not a readable OSM file ({clip(str(exc))})") from exc


def _osm_road(way: Any) -> _RawRoad:
    """A highway way; a node without a location is NaN (counted by :func:`_read_osm`)."""
    n = len(way.nodes)
    ids = np.empty(n, dtype=np.int64)
    latlon = np.full((n, 2), np.nan)
    for i, nr in enumerate(way.nodes):
        ids[i] = nr.ref
        loc = nr.location
        if loc.valid():
            latlon[i] = (loc.lat, loc.lon)
    tags = {t.k: t.v for t in way.tags}
    return _RawRoad(int(way.id), tags, ids, latlon)


def _osm_polygon(area: Any, tags: dict[str, str]) -> _RawPolygon:
    poly = _RawPolygon(int(area.orig_id()), tags)
    for outer in area.outer_rings():
        ext = np.array([(n.lat, n.lon) for n in outer], dtype=float)
        inners = [np.array([(n.lat, n.lon) for n in inner], dtype=float) for inner in area.inner_rings(outer)]
        poly.parts.append((ext, inners))
    return poly


# ---------------------------------------------------------------------------------------------
# GeoJSON exported from OSM (GDAL OSM driver layout)
# ---------------------------------------------------------------------------------------------

_HSTORE = re.compile(r'"((?:[^"\\]|\\.)*)"=>"((?:[^"\\]|\\.)*)"')
_GEOJSON_SKIP = frozenset({"osm_id", "osm_way_id", "other_tags", "z_order", "@id", "id"})


def parse_hstore(text: str | None) -> dict[str, str]:
    """The tags of a GDAL ``other_tags`` hstore string (``"k"=>"v","k2"=>"v2"``)."""
    if not text:
        return {}
    return {_unescape(k): _unescape(v) for k, v in _HSTORE.findall(text)}


def _unescape(s: str) -> str:
    return re.sub(r"\\(.)", r"\1", s)


def _read_json(path: Path) -> _Raw:
    """A ``.geojson`` / ``.json`` file: GeoJSON, or Overpass JSON (told by its content)."""
    try:
        data = json.loads(path.read_bytes())
    except OSError as exc:
        raise InputFileError(path, f"cannot read file ({exc.strerror or exc})") from exc
    except (UnicodeDecodeError, ValueError) as exc:
        raise InputFileError(path, f"not valid GeoJSON ({clip(str(exc))})") from exc
    except RecursionError:
        raise InputFileError(path, "not valid GeoJSON (nested too deeply)") from None
    if is_overpass(data):
        return _read_overpass(data, path)
    if not isinstance(data, dict) or not isinstance(data.get("features"), list):
        raise InputFileError(
            path,
            "not valid GeoJSON (expected a FeatureCollection with a 'features' list, "
            "or Overpass JSON with an 'elements' list)",
        )
    _check_crs(data.get("crs"), path)
    raw = _Raw()
    points: list[tuple[int, int]] = []
    for i, feature in enumerate(data["features"]):
        try:
            _geojson_feature(feature, i, raw, points)
        except _BadFeature as exc:
            raise InputFileError(path, f"not valid GeoJSON: feature {i}: {exc}") from None
    _keep_node_ids(raw, points, path)
    return raw


_WGS84_CRS = re.compile(r"(?:.*[^0-9])?(?:CRS84|EPSG(?:[:/][0-9.]*)*[:/]4326)", re.IGNORECASE)


def _check_crs(crs: Any, path: Path) -> None:
    """Refuse a GeoJSON ``crs`` member (GeoJSON 2008; RFC 7946 dropped it) that names anything but
    WGS84 longitude, latitude (``urn:ogc:def:crs:OGC:1.3:CRS84``, ``EPSG:4326`` and their
    spellings): its coordinates would be read as degrees -- metres of EPSG:3857 are refused as
    beyond +-180, but small projected numbers would pass as a map somewhere else. Absent or null:
    WGS84, as RFC 7946 says."""
    if crs is None:
        return
    props = crs.get("properties") if isinstance(crs, dict) else None
    name = props.get("name") if isinstance(props, dict) else None
    if isinstance(name, str) and _WGS84_CRS.fullmatch(name.strip()):
        return
    said = brief(name) if isinstance(name, str) else f"the CRS {brief(crs)}"
    raise InputFileError(
        path,
        f"its 'crs' member names {said}; interkey reads GeoJSON coordinates as WGS84 longitude, "
        "latitude only (RFC 7946): reproject it (e.g. ogr2ogr -t_srs EPSG:4326 out.geojson IN) "
        "or remove the member if the coordinates are WGS84",
    )


def _read_overpass(data: dict[str, Any], path: Path) -> _Raw:
    """Overpass JSON's records, with the tags read as for an OSM file (:func:`iter_osm_records`)."""
    parsed = parse_overpass(
        data, path, polygon=lambda tags: _is_building(tags) or _area_kind(tags) is not None
    )
    raw = _Raw(warnings=parsed.warnings)
    raw.roads = [_RawRoad(w.osm_id, w.tags, w.node_ids, w.latlon) for w in parsed.ways if "highway" in w.tags]
    raw.polygons = [_RawPolygon(p.osm_id, p.tags, p.parts) for p in parsed.polygons]
    raw.trees = [(lat, lon) for lat, lon, tags in parsed.points if tags.get("natural") == "tree"]
    _warn_missing_locations(raw, path)
    return raw


class _BadFeature(Exception):
    """A GeoJSON feature that cannot be read; its message says why (the caller names the file)."""


_INT64 = (-(2**63), 2**63 - 1)


def _geojson_feature(feature: Any, index: int, raw: _Raw, points: list[tuple[int, int]]) -> None:
    """Append the feature's road, polygon or tree to ``raw``, and the (coordinate id, node id) of
    a Point with a node id to ``points``."""
    if not isinstance(feature, dict):
        raise _BadFeature(f"not an object but {brief(feature)}")
    props = feature.get("properties") or {}
    geom = feature.get("geometry")
    if not isinstance(props, dict):
        raise _BadFeature(f"'properties' is not an object but {brief(props)}")
    if geom is None:
        return
    if not isinstance(geom, dict):
        raise _BadFeature(f"'geometry' is not an object but {brief(geom)}")
    other = props.get("other_tags")
    tags = parse_hstore(other if isinstance(other, str) else None)
    tags.update({str(k): str(v) for k, v in props.items() if v is not None and k not in _GEOJSON_SKIP})
    given = props.get("osm_way_id") or props.get("osm_id")
    osm_id = _osm_id(given, index)
    kind = geom.get("type")
    ids = (props.get("@id"), given, props.get("id"), feature.get("id"))
    if kind == "Point":
        node_id = _given_id(ids, ("node",))
        if tags.get("natural") == "tree" or node_id is not None:
            lonlat = _positions([geom.get("coordinates")])
            if tags.get("natural") == "tree":
                raw.trees.append((float(lonlat[0, 1]), float(lonlat[0, 0])))
            if node_id is not None:
                points.append((int(geojson_node_ids(lonlat)[0]), node_id))
        return
    if given in (None, ""):
        osm_id = (
            _given_id(ids, ("way", "relation") if kind in ("Polygon", "MultiPolygon") else ("way",)) or osm_id
        )
    if kind in ("LineString", "MultiLineString"):
        if "highway" not in tags:
            return
        lines = [geom.get("coordinates")] if kind == "LineString" else _list(geom.get("coordinates"), "lines")
        for line in lines:
            lonlat = _positions(line)
            raw.roads.append(_RawRoad(osm_id, tags, geojson_node_ids(lonlat), lonlat[:, ::-1].copy()))
    elif kind in ("Polygon", "MultiPolygon"):
        if not (_is_building(tags) or _area_kind(tags) is not None):
            return
        polys = [geom.get("coordinates")] if kind == "Polygon" else _list(geom.get("coordinates"), "polygons")
        poly = _RawPolygon(osm_id, tags)
        for rings in polys:
            arrs = [_positions(r)[:, ::-1].copy() for r in _list(rings, "rings")]
            if arrs:
                poly.parts.append((arrs[0], arrs[1:]))
        raw.polygons.append(poly)


_GIVEN_ID = re.compile(r"(?:(node|way|relation)/)?([0-9]{1,19})")


def _given_id(values: Iterable[Any], kinds: tuple[str, ...]) -> int | None:
    """The first of ``values`` that is a positive 64-bit OSM id of an element of one of ``kinds``:
    an integer, a string of one, or ``"way/123"`` (osmtogeojson, Overpass turbo); values of
    another kind or form are passed over (they are not an error: ``id`` may be anything)."""
    for value in values:
        if isinstance(value, str):
            m = _GIVEN_ID.fullmatch(value.strip())
            if m is None or m.group(1) not in (None, *kinds):
                continue
            value = int(m.group(2))
        if type(value) is int and 0 < value <= _INT64[1]:
            return value
    return None


def _keep_node_ids(raw: _Raw, points: list[tuple[int, int]], path: Path) -> None:
    """Give road vertices the node ids of the Points at their coordinates (``points``: (coordinate
    id of :func:`geojson_node_ids`, node id)): the smallest id of a position; an id given at two
    positions is not used."""
    if not points:
        return
    key, nid = np.array(points, dtype=np.int64).T
    order = np.lexsort((nid, key))
    key, nid = key[order], nid[order]
    first = np.concatenate(([True], key[1:] != key[:-1]))
    key, nid = key[first], nid[first]
    ids, counts = np.unique(nid, return_counts=True)
    if (counts > 1).any():
        twice = ids[counts > 1]
        raw.warnings.append(
            f"{path}: node id {twice[0]} is given to Points at {counts[counts > 1][0]} positions "
            f"({len(twice)} such ids); their vertices keep ids made from their coordinates"
        )
        keep = ~np.isin(nid, twice)
        key, nid = key[keep], nid[keep]
        if not len(key):
            return
    for road in raw.roads:
        pos = np.minimum(np.searchsorted(key, road.node_ids), len(key) - 1)
        road.node_ids = np.where(key[pos] == road.node_ids, nid[pos], road.node_ids)


def _osm_id(value: Any, index: int) -> int:
    """The feature's OSM id (an integer, or a string of one, within 64 bits), or ``-1 - index``."""
    if value in (None, ""):
        return -1 - index
    try:
        number = int(value) if not isinstance(value, (bool, float)) else None
    except (TypeError, ValueError):
        number = None
    if number is None or not _INT64[0] <= number <= _INT64[1]:
        raise _BadFeature(f"osm_id {brief(value)} is not a 64-bit integer")
    return number


def _list(value: Any, what: str) -> list[Any]:
    if not isinstance(value, list):
        raise _BadFeature(f"'coordinates' must be a list of {what}, got {brief(value)}")
    return value


def _positions(line: Any) -> np.ndarray:
    """(N, 2) float64 lon, lat of a GeoJSON list of positions ``[lon, lat]`` or ``[lon, lat,
    alt]`` (the altitude is dropped), each checked: finite, |lat| <= 90, |lon| <= 180."""
    positions = _list(line, "positions")
    out = np.empty((len(positions), 2))
    for j, pos in enumerate(positions):
        if (
            not isinstance(pos, list)
            or len(pos) not in (2, 3)
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in pos)
        ):
            raise _BadFeature(f"position {j} is not [longitude, latitude]: {brief(pos)}")
        try:
            lon, lat = float(pos[0]), float(pos[1])
        except OverflowError:  # an integer beyond any float
            lon = lat = math.nan
        in_range = -90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0  # False for NaN
        if not in_range:
            raise _BadFeature(
                f"position {j} [{brief(pos[0])}, {brief(pos[1])}] is not a longitude within +-180 "
                "and a latitude within +-90 degrees"
            )
        out[j] = (lon, lat)
    return out


def geojson_node_ids(lonlat: np.ndarray) -> np.ndarray:
    """Stable negative node ids of coordinates without OSM ids.

    ``lonlat`` (N, 2) float64 degrees -> (N,) int64. Coordinates are rounded to 1e-7 degree
    (OSM's storage precision); equal rounded coordinates give equal ids, different ones
    different ids (the packing is exact: 31 bits of latitude above 32 bits of longitude)."""
    q = np.rint(np.asarray(lonlat, dtype=float).reshape(-1, 2) * 1e7).astype(np.int64)
    lon7 = q[:, 0] + 1_800_000_000
    lat7 = q[:, 1] + 900_000_000
    return -((lat7 << 32) | lon7) - 1


# ---------------------------------------------------------------------------------------------
# Tags
# ---------------------------------------------------------------------------------------------


def _is_building(tags: dict[str, str]) -> bool:
    return tags.get("building", "no") not in ("no", "")


_AREA_RULES: tuple[tuple[str, frozenset[str], str], ...] = (
    ("leisure", frozenset({"park", "garden", "playground"}), "park"),
    ("landuse", frozenset({"grass", "meadow", "village_green", "recreation_ground", "greenfield"}), "grass"),
    ("natural", frozenset({"grassland", "heath", "scrub"}), "grass"),
    ("landuse", frozenset({"forest"}), "forest"),
    ("natural", frozenset({"wood"}), "forest"),
    ("amenity", frozenset({"parking"}), "parking"),
    ("natural", frozenset({"water"}), "water"),
    ("landuse", frozenset({"reservoir", "basin"}), "water"),
)


def _area_kind(tags: dict[str, str]) -> str | None:
    """``park``, ``grass``, ``forest``, ``parking`` or ``water`` for a non-building area."""
    for key, values, kind in _AREA_RULES:
        if tags.get(key) in values:
            return kind
    return None


_NUMBER = re.compile(r"^\s*([0-9]+(?:[.,][0-9]+)?)")


def parse_number(text: str | None) -> float | None:
    """The leading non-negative number of a tag value (``"2"``, ``"12.5 m"``, ``"3;4"``, ``"2,5"``),
    or ``None``; units other than metres are not converted."""
    if not text:
        return None
    m = _NUMBER.match(text)
    return float(m.group(1).replace(",", ".")) if m else None


# ---------------------------------------------------------------------------------------------
# Assembly in frame G
# ---------------------------------------------------------------------------------------------


def _all_latlon(raw: _Raw) -> Iterator[np.ndarray]:
    for r in raw.roads:
        yield r.latlon
    for p in raw.polygons:
        for ext, inners in p.parts:
            yield ext
            yield from inners


def _centred_projection(raw: _Raw, path: Path) -> Projection:
    ll = np.concatenate(list(_all_latlon(raw)))
    ll = ll[np.isfinite(ll).all(axis=1)]
    if len(ll) == 0:
        raise MapError(f"{path}: no node of the map has a location")
    lat, lon = ll[:, 0], ll[:, 1]
    return map_projection((lat.min(), lat.max()), (lon.min(), lon.max()), source=str(path))


def _assemble(raw: _Raw, projection: Projection, *, source: str) -> MapData:
    roads = _road_graph(raw.roads, projection, source=source)
    buildings: list[Building] = []
    areas: list[Area] = []
    for p in sorted(raw.polygons, key=lambda p: p.osm_id):
        geom = _project_polygon(p, projection)
        if geom is None:
            continue
        if _is_building(p.tags):
            buildings.append(
                Building(
                    p.osm_id,
                    geom,
                    levels=parse_number(p.tags.get("building:levels")),
                    height=parse_number(p.tags.get("height")),
                )
            )
        else:
            kind = _area_kind(p.tags)
            if kind is not None:
                areas.append(Area(p.osm_id, kind, geom))
    trees = np.asarray(raw.trees, dtype=float).reshape(-1, 2)
    trees_xy = projection.forward(trees[:, 0], trees[:, 1]) if len(trees) else np.zeros((0, 2))
    return MapData(projection, roads, tuple(buildings), tuple(areas), source, trees=trees_xy)


def _road_graph(roads: Sequence[_RawRoad], projection: Projection, *, source: str) -> RoadGraph:
    order = sorted(range(len(roads)), key=lambda i: roads[i].osm_id)
    roads = [roads[i] for i in order]
    ids = np.concatenate([r.node_ids for r in roads])
    latlon = np.concatenate([r.latlon for r in roads])
    way_of = np.concatenate([np.full(len(r.node_ids), k, dtype=np.int64) for k, r in enumerate(roads)])
    ok = np.isfinite(latlon).all(axis=1)
    # A segment joins positions j and j + 1 of the concatenation when both belong to one way,
    # both have locations and they are different nodes.
    seg = np.flatnonzero((way_of[:-1] == way_of[1:]) & ok[:-1] & ok[1:] & (ids[:-1] != ids[1:]))
    if len(seg) == 0:
        raise MapError(f"{source}: the map has no road segments (highway ways with two located nodes)")
    a, b = ids[seg], ids[seg + 1]
    used_ids, first = np.unique(np.concatenate((a, b)), return_index=True)
    pos = np.concatenate((seg, seg + 1))[first]
    xy = projection.forward(latlon[pos, 0], latlon[pos, 1])
    ia = np.searchsorted(used_ids, a)
    ib = np.searchsorted(used_ids, b)
    pairs = np.column_stack((np.minimum(ia, ib), np.maximum(ia, ib)))
    # np.unique keeps the first occurrence, i.e. the way with the smallest OSM id.
    pairs, keep = np.unique(pairs, axis=0, return_index=True)
    seg_way = way_of[seg][keep]
    contributing, edge_way = np.unique(seg_way, return_inverse=True)
    ways = tuple(_way(roads[k]) for k in contributing)
    return RoadGraph(
        node_ids=used_ids.astype(np.int64),
        xy=xy,
        edges=pairs.astype(np.int64).reshape(-1, 2),
        edge_way=edge_way.astype(np.int64).reshape(-1),
        ways=ways,
    )


def _way(r: _RawRoad) -> Way:
    tags = {k: v for k, v in r.tags.items() if k not in ("highway", "name")}
    return Way(r.osm_id, r.tags["highway"], r.tags.get("name", "").strip(), tags)


def _project_ring(ring: np.ndarray, projection: Projection) -> np.ndarray | None:
    ring = ring[np.isfinite(ring).all(axis=1)]
    if len(ring) < 3:
        return None
    return projection.forward(ring[:, 0], ring[:, 1])


def _project_polygon(p: _RawPolygon, projection: Projection) -> shapely.Polygon | shapely.MultiPolygon | None:
    polys: list[shapely.Polygon] = []
    for ext, inners in p.parts:
        e = _project_ring(ext, projection)
        if e is None:
            continue
        holes = [h for h in (_project_ring(i, projection) for i in inners) if h is not None]
        polys.append(shapely.Polygon(e, holes))
    if not polys:
        return None
    geom: shapely.Geometry = polys[0] if len(polys) == 1 else shapely.MultiPolygon(polys)
    if not geom.is_valid:
        geom = _polygonal(shapely.make_valid(geom))
    if geom is None or geom.is_empty:
        return None
    return geom


def _polygonal(geom: shapely.Geometry) -> shapely.Polygon | shapely.MultiPolygon | None:
    """The polygonal part of what ``make_valid`` returned (it may add stray lines or points)."""
    if isinstance(geom, (shapely.Polygon, shapely.MultiPolygon)):
        return geom
    parts: Iterable[shapely.Geometry] = getattr(geom, "geoms", ())
    polys = [g for g in parts if isinstance(g, shapely.Polygon) and not g.is_empty]
    if not polys:
        return None
    return polys[0] if len(polys) == 1 else shapely.MultiPolygon(polys)
