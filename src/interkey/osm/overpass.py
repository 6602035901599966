"""Overpass API JSON (``[out:json]``): its elements as located ways and polygon rings (degrees).

The layout (OSM JSON, as the Overpass API writes it)::

    {"version": 0.6, "generator": "Overpass API ...", "osm3s": {...}, "remark": "...",
     "elements": [{"type": "node", "id": 1, "lat": 49.0, "lon": 8.4, "tags": {...}},
                  {"type": "way", "id": 10, "nodes": [1, 2, ...], "tags": {...},
                   "geometry": [{"lat": .., "lon": ..}, ...]},
                  {"type": "relation", "id": 20, "members": [{"type": "way", "ref": 10,
                   "role": "outer", "geometry": [...]}, ...], "tags": {...}}]}

Read here (the tags' meaning -- which ways are roads, which polygons count -- is
:mod:`interkey.osm.read`'s, as for the other formats):

* A way's node positions come from the file's nodes, else from its own ``geometry`` (``out
  geom``; a ``null`` entry is a node outside the query's box); a node with neither has no
  location (NaN), as in an OSM extract that lacks it. A way without ``nodes`` (``out tags``) is
  skipped.
* Polygons: closed ways (four or more refs, first = last, no ``area=no``) and ``type=multipolygon``
  or ``boundary`` relations, whose member ways (the file's, else the member's ``geometry``) are
  joined end to end into rings; each ``inner`` ring goes to the first outer ring that covers its
  first vertex (the polygons equal pyosmium's areas of the same map, up to the rings' first vertex
  and direction). A polygon with a node or member way missing or a ring that does not close is
  skipped and counted in one warning (pyosmium's area assembly skips such polygons too).
* Elements of other types (``area``, ``count``) are skipped; an element given twice (same type
  and id) counts once, the first; Overpass' ``remark`` (a timeout or memory error: the result is
  incomplete) becomes a warning.

Every value is checked before numpy sees it; a malformed element is an
:class:`~interkey.errors.InputFileError` naming the file, the element and the problem.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import shapely

from ..errors import InputFileError, brief, clip

_INT64 = (-(2**63), 2**63 - 1)


@dataclass(frozen=True)
class OverpassWay:
    """A way: ``node_ids`` (n,) int64 and ``latlon`` (n, 2) float64 degrees, NaN where missing."""

    osm_id: int
    tags: dict[str, str]
    node_ids: np.ndarray
    latlon: np.ndarray


@dataclass(frozen=True)
class OverpassPolygon:
    """A closed way or a multipolygon relation: per outer ring ``(exterior, [inner, ...])``, each
    (n, 2) float64 (lat, lon) degrees, closed (first = last)."""

    osm_id: int
    tags: dict[str, str]
    parts: list[tuple[np.ndarray, list[np.ndarray]]]


@dataclass
class OverpassMap:
    """What :func:`parse_overpass` read: every way, the polygons asked for, the located tagged
    nodes as ``(lat, lon, tags)``, and the warnings to log once the map is read."""

    ways: list[OverpassWay] = field(default_factory=list)
    polygons: list[OverpassPolygon] = field(default_factory=list)
    points: list[tuple[float, float, dict[str, str]]] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    moved: list[int] = field(default_factory=list)  # ids of nodes given again at another position


def is_overpass(doc: Any) -> bool:
    """Whether parsed JSON is Overpass JSON (an object with ``elements`` and no ``features``)."""
    return isinstance(doc, dict) and "elements" in doc and "features" not in doc


class _Bad(Exception):
    """An element that cannot be read; its message says why (the caller names the file)."""


def parse_overpass(
    doc: dict[str, Any], path: Path, *, polygon: Callable[[dict[str, str]], bool]
) -> OverpassMap:
    """The ways, polygons and tagged nodes of parsed Overpass JSON ``doc`` read from ``path``.

    ``polygon(tags)`` says which closed ways and relations to assemble into polygons (the others
    are never assembled, so a broken ring of an unwanted one is no warning)."""
    elements = doc["elements"]
    if not isinstance(elements, list):
        raise InputFileError(
            path, f"not valid Overpass JSON ('elements' is not a list but {brief(elements)})"
        )
    nodes: dict[int, tuple[float, float]] = {}
    ways: dict[int, tuple[dict[str, str], list[int], list[tuple[float, float] | None] | None]] = {}
    relations: dict[int, tuple[dict[str, str], list[tuple[str, int, str, list[Any] | None]]]] = {}
    out = OverpassMap()
    for i, element in enumerate(elements):
        try:
            _element(element, nodes, ways, relations, out)
        except _Bad as exc:
            raise InputFileError(path, f"not valid Overpass JSON: element {i}: {exc}") from None
    located: dict[int, np.ndarray] = {}
    for wid, (tags, refs, geometry) in ways.items():
        latlon = np.full((len(refs), 2), np.nan)
        for j, ref in enumerate(refs):
            pos = nodes.get(ref) or (geometry[j] if geometry is not None else None)
            if pos is not None:
                latlon[j] = pos
        located[wid] = latlon
        out.ways.append(OverpassWay(wid, tags, np.asarray(refs, dtype=np.int64), latlon))
    incomplete = 0
    for wid, (tags, refs, _) in ways.items():
        if len(refs) >= 4 and refs[0] == refs[-1] and tags.get("area") != "no" and polygon(tags):
            if np.isfinite(located[wid]).all():
                out.polygons.append(OverpassPolygon(wid, tags, [(located[wid], [])]))
            else:
                incomplete += 1
    for rid, (tags, members) in relations.items():
        if tags.get("type") in ("multipolygon", "boundary") and polygon(tags):
            parts = _multipolygon(members, located)
            if parts:
                out.polygons.append(OverpassPolygon(rid, tags, parts))
            else:
                incomplete += 1
    if incomplete:
        out.warnings.append(
            f"{path}: {incomplete} polygon(s) are incomplete in the extract (a node or member way "
            "missing, or a ring that does not close); they are skipped"
        )
    if out.moved:
        out.warnings.append(
            f"{path}: node id {out.moved[0]} is given more than once at different positions "
            f"({len(out.moved)} such elements); the first location of each is used"
        )
    remark = doc.get("remark")
    if isinstance(remark, str) and remark.strip():
        out.warnings.append(f"{path}: Overpass remark: {clip(remark.strip())}")
    return out


def _element(
    element: Any,
    nodes: dict[int, tuple[float, float]],
    ways: dict[int, Any],
    relations: dict[int, Any],
    out: OverpassMap,
) -> None:
    if not isinstance(element, dict):
        raise _Bad(f"not an object but {brief(element)}")
    kind = element.get("type")
    if not isinstance(kind, str):
        raise _Bad(f"'type' is not a string but {brief(kind)}")
    if kind not in ("node", "way", "relation"):
        return
    oid = _int(element.get("id"), "id")
    tags = _tags(element.get("tags"))
    if kind == "node":
        if "lat" not in element and "lon" not in element:
            return  # without a location (out ids / out tags)
        if oid in nodes:  # given twice (merged queries): the first is kept; say so if they differ
            if _position(element, "the node") != nodes[oid]:
                out.moved.append(oid)
            return
        nodes[oid] = _position(element, "the node")
        if tags:
            out.points.append((*nodes[oid], tags))
    elif kind == "way":
        if oid in ways or "nodes" not in element:
            return
        refs = [_int(r, "node ref") for r in _list(element["nodes"], "nodes")]
        geometry = None
        if element.get("geometry") is not None:
            geometry = _geometry(element["geometry"])
            if len(geometry) != len(refs):
                raise _Bad(f"'geometry' has {len(geometry)} positions for {len(refs)} nodes")
        ways[oid] = (tags, refs, geometry)
    elif oid not in relations:
        relations[oid] = (
            tags,
            [_member(m, j) for j, m in enumerate(_list(element.get("members", []), "members"))],
        )


def _member(member: Any, j: int) -> tuple[str, int, str, list[Any] | None]:
    if not isinstance(member, dict):
        raise _Bad(f"member {j} is not an object but {brief(member)}")
    kind, role = member.get("type"), member.get("role", "")
    if not isinstance(kind, str) or not isinstance(role, str):
        raise _Bad(f"member {j}: 'type' and 'role' must be strings, got {brief(kind)}, {brief(role)}")
    geometry = member.get("geometry")
    return (
        kind,
        _int(member.get("ref"), f"member {j} ref"),
        role,
        None if geometry is None else _geometry(geometry),
    )


def _int(value: Any, what: str) -> int:
    if type(value) is not int or not _INT64[0] <= value <= _INT64[1]:
        raise _Bad(f"{what} {brief(value)} is not a 64-bit integer")
    return value


def _list(value: Any, what: str) -> list[Any]:
    if not isinstance(value, list):
        raise _Bad(f"'{what}' is not a list but {brief(value)}")
    return value


def _tags(value: Any) -> dict[str, str]:
    if value is None:
        return {}
    if not isinstance(value, dict) or not all(isinstance(v, str) for v in value.values()):
        raise _Bad(f"'tags' is not an object of strings but {brief(value)}")
    return dict(value)


def _position(obj: dict[str, Any], what: str) -> tuple[float, float]:
    """(lat, lon) degrees of an object with ``lat`` and ``lon``: finite, |lat| <= 90, |lon| <= 180."""
    lat, lon = obj.get("lat"), obj.get("lon")
    ok = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in (lat, lon))
    try:
        flat, flon = (float(lat), float(lon)) if ok else (math.nan, math.nan)  # type: ignore[arg-type]
    except OverflowError:  # an integer beyond any float
        flat = flon = math.nan
    if not (-90.0 <= flat <= 90.0 and -180.0 <= flon <= 180.0):  # False for NaN
        raise _Bad(
            f"{what} has lat {brief(lat)}, lon {brief(lon)}: not a latitude within +-90 and a "
            "longitude within +-180 degrees"
        )
    return flat, flon


def _geometry(value: Any) -> list[tuple[float, float] | None]:
    """The positions of an ``out geom`` geometry (``None`` for a ``null`` entry)."""
    out: list[tuple[float, float] | None] = []
    for j, pos in enumerate(_list(value, "geometry")):
        if pos is None:
            out.append(None)
        elif isinstance(pos, dict):
            out.append(_position(pos, f"geometry position {j}"))
        else:
            raise _Bad(f"geometry position {j} is not an object but {brief(pos)}")
    return out


def _multipolygon(
    members: list[tuple[str, int, str, list[Any] | None]], located: dict[int, np.ndarray]
) -> list[tuple[np.ndarray, list[np.ndarray]]]:
    """The parts of a multipolygon relation (module docstring); [] when it is incomplete."""
    segments: dict[str, list[np.ndarray]] = {"outer": [], "inner": []}
    for kind, ref, role, geometry in members:
        if kind != "way":
            continue
        if ref in located:
            line = located[ref]
        elif geometry is not None:
            line = np.array(
                [(math.nan, math.nan) if p is None else p for p in geometry], dtype=float
            ).reshape(-1, 2)
        else:
            return []
        if not np.isfinite(line).all():
            return []
        segments["inner" if role == "inner" else "outer"].append(line)
    outers, inners = _rings(segments["outer"]), _rings(segments["inner"])
    if not outers or inners is None:
        return []
    shapes = [shapely.Polygon(o[:, ::-1]) for o in outers]
    parts: list[tuple[np.ndarray, list[np.ndarray]]] = [(o, []) for o in outers]
    for ring in inners:
        lat, lon = ring[0]
        k = next((k for k, s in enumerate(shapes) if shapely.intersects_xy(s, lon, lat)), None)
        if k is not None:
            parts[k][1].append(ring)
    return parts


def _rings(lines: list[np.ndarray]) -> list[np.ndarray] | None:
    """Closed rings (n >= 4, first = last) of way segments joined end to end, a segment turned
    where needed; ``None`` when one does not close."""
    left = [line for line in lines if len(line) >= 2]
    rings = []
    while left:
        ring = [left.pop(0)]
        start = tuple(ring[0][0])
        while tuple(ring[-1][-1]) != start:
            end = tuple(ring[-1][-1])
            for j, line in enumerate(left):
                if tuple(line[0]) == end or tuple(line[-1]) == end:
                    nxt = left.pop(j)
                    ring.append(nxt if tuple(nxt[0]) == end else nxt[::-1])
                    break
            else:
                return None
        joined = np.concatenate([ring[0], *(seg[1:] for seg in ring[1:])])
        if len(joined) < 4:
            return None
        rings.append(joined)
    return rings
