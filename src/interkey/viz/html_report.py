"""The report's page ``index.html``: one self-contained HTML file that opens with no network.

Everything is inline: the CSS, a small vanilla script, the maps as inline SVG, the PNG figures
of the report folder as ``data:`` URIs. No library is loaded: Leaflet (folium) would need its
script inlined from a package file and, offline, would have no tiles to show, which is what it
is for; our maps are metres in the map frame G, which SVG draws as they are.

Per sequence the page has one interactive map (drag to pan, wheel or buttons to zoom, double
click to reset) with layer toggles: the OSM buildings and drivable roads around the drive, the
map intersections, the ground truth, the estimated trajectory coloured by its position error
(the classes of the paper's Fig. 4, :func:`interkey.viz.common.error_classes`), and the Top-1
matches of the queries, those the matcher accepted and those it refused, each line green where
the ground truth judges the match true and red where false. A method selector switches the
trajectory and the matches between the methods of the report. Below come the tables of
``tables.md`` as HTML tables and the report's PNG figures (which make most of the file's size:
a few MB for ``evaluate`` and ``demo``, tens of MB for a benchmark of every sequence).

Frames and units. Every array taken by the functions here is metres in frame G (x east, y north).
A map's SVG user units are metres too, in the map's frame S: ``x_S = x_G - x0``, ``y_S = y0 - y_G``
(SVG's y axis points down, so north stays up), with the origin ``(x0, y0)`` a round point near
the drive (short numbers in the file); coordinates are written to 0.1 m. Strokes and markers keep
their size on screen at every zoom (``vector-effect: non-scaling-stroke``; the script resizes the
circles).
"""

from __future__ import annotations

import base64
import html
import itertools
import math
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Protocol

import numpy as np
import shapely

from ..config import RECALL_RADII_M
from ..evaluation.evaluate import SequenceEvaluation
from ..evaluation.published import PUBLISHED_LABEL, display_name
from ..fileio import atomic_write_text
from ..geo import Projection
from ..types import MapData
from .common import error_classes, map_background
from .results import (
    BUILDING_EDGE,
    BUILDING_FACE,
    ERROR_COLOURS,
    FALSE_COLOUR,
    MAP_COLOUR,
    OBSERVED_COLOUR,
    ROAD_COLOUR,
    TRUE_COLOUR,
)

PAGE = "index.html"
"""The page's file name in the report folder."""
GROUND_TRUTH_COLOUR = "#ff8c00"
"""The ground truth's line (the start marker's colour in Fig. 4), apart from the error colours."""
BACKGROUND_MARGIN_M = 300.0
"""How far around the ground truth the map's roads and buildings are drawn, metres."""
JUMP_M = 5.0
"""A step of the estimate longer than the ground truth's step by more than this (metres) is a
re-localization jump: the trajectory is not drawn across it."""

LAYERS = (
    ("buildings", "buildings"),
    ("roads", "roads"),
    ("intersections", "map intersections"),
    ("ground-truth", "ground truth"),
    ("trajectory", "trajectory"),
    ("refused", "refused matches"),
    ("accepted", "accepted matches"),
)
"""Every map layer: its ``data-layer`` key and its toggle's label, in drawing order."""


class JudgedRun(Protocol):
    """What the page needs of one method's run on one sequence
    (:class:`interkey.evaluation.accuracy.MethodRun`)."""

    @property
    def evaluation(self) -> SequenceEvaluation: ...


class SequenceMap(Protocol):
    """What the page needs of the map a sequence ran on
    (:class:`interkey.evaluation.accuracy.MapBundle`): the OSM data (None: no background), the
    map intersections ((K, 2) metres, G) and the projection of G."""

    @property
    def data(self) -> MapData | None: ...

    @property
    def intersections_xy(self) -> np.ndarray: ...

    @property
    def projection(self) -> Projection: ...


# ---------------------------------------------------------------------------------------------
# SVG geometry from arrays in G
# ---------------------------------------------------------------------------------------------


def to_svg(xy_G: np.ndarray, origin: Sequence[float]) -> np.ndarray:
    """(N, 2) float metres in G -> (N, 2) float64 metres in the map's SVG frame S:
    ``(x - x0, y0 - y)`` for ``origin = (x0, y0)`` (NaN rows stay NaN)."""
    xy = np.asarray(xy_G, dtype=float).reshape(-1, 2)
    return np.column_stack((xy[:, 0] - origin[0], origin[1] - xy[:, 1]))


def _num(v: float) -> str:
    """A coordinate to 0.1 m without trailing zeros: 10.0 -> ``10``, -0.04 -> ``0``."""
    text = f"{round(float(v), 1) + 0.0:.1f}"
    return text[:-2] if text.endswith(".0") else text


def path_data(xy_G: np.ndarray, *, origin: Sequence[float], closed: bool = False) -> str:
    """The SVG path data of a polyline through ``xy_G`` ((N, 2) float metres, G) in the map's
    frame S (:func:`to_svg`).

    A NaN row breaks the line: every run of finite rows is its own subpath (``M`` then ``L``);
    a run of a single point draws nothing and is left out. ``closed``: each subpath ends with
    ``Z`` (a ring). Example: ``[[10, 20], [20, 20], [20, 30]]`` about origin ``(10, 20)`` is
    ``"M0 0L10 0L10 -10"``."""
    s = to_svg(xy_G, origin)
    ok = np.isfinite(s).all(axis=1)
    parts: list[str] = []
    # Runs of finite rows: starts where ok rises, stops where it falls.
    edges = np.flatnonzero(np.diff(np.r_[0, ok.astype(np.int8), 0]))
    for start, stop in zip(edges[::2], edges[1::2], strict=True):
        if stop - start < 2:
            continue
        pts = [f"{_num(x)} {_num(y)}" for x, y in s[start:stop]]
        parts.append("M" + "L".join(pts) + ("Z" if closed else ""))
    return "".join(parts)


def segments_data(segments_G: np.ndarray, *, origin: Sequence[float]) -> str:
    """The SVG path data of separate straight segments ((E, 2, 2) float metres, G; ``[e, 0]``
    and ``[e, 1]`` the ends of segment e), one ``M…L…`` each, in the map's frame S."""
    seg = np.asarray(segments_G, dtype=float).reshape(-1, 2, 2)
    a, b = to_svg(seg[:, 0], origin), to_svg(seg[:, 1], origin)
    return "".join(f"M{_num(p[0])} {_num(p[1])}L{_num(q[0])} {_num(q[1])}" for p, q in zip(a, b, strict=True))


def polygon_data(polygon: shapely.Polygon | shapely.MultiPolygon, *, origin: Sequence[float]) -> str:
    """The SVG path data of a footprint (metres, G): every exterior and interior ring a closed
    subpath, in the map's frame S (draw with ``fill-rule: evenodd`` so that holes stay open)."""
    parts = getattr(polygon, "geoms", (polygon,))
    rings = [r for p in parts for r in (p.exterior, *p.interiors)]
    return "".join(path_data(np.asarray(r.coords)[:, :2], origin=origin, closed=True) for r in rings)


def trajectory_runs(
    est_xy: np.ndarray,
    errors: np.ndarray,
    radii: Sequence[float] = RECALL_RADII_M,
    *,
    gt_xy: np.ndarray | None = None,
    jump_m: float = JUMP_M,
) -> list[tuple[int, int, int]]:
    """How the estimated trajectory is drawn coloured by its error: ``(cls, first, last)`` per
    polyline, through frames ``first..last`` (inclusive) in colour class ``cls``.

    Segment k joins frames k and k + 1; it is drawn where both have an estimate (finite row of
    ``est_xy``, (N, 2) metres in G, and of ``errors``, (N,) metres) and, where ``gt_xy`` ((N, 2)
    metres in G) is given, where the estimate's step is no more than ``jump_m`` longer than the
    ground truth's (a longer one is a jump to a new fix). Its class is the worse of its two
    frames' (:func:`~interkey.viz.common.error_classes`), so that failures stay visible;
    consecutive drawn segments of one class make one polyline."""
    est = np.asarray(est_xy, dtype=float).reshape(-1, 2)
    cls = error_classes(errors, radii)
    if len(cls) != len(est):
        raise ValueError(f"errors must be ({len(est)},), got {cls.shape}")
    have = np.isfinite(est).all(axis=1) & (cls >= 0)
    drawn = have[:-1] & have[1:]
    if gt_xy is not None:
        gt = np.asarray(gt_xy, dtype=float).reshape(-1, 2)
        step = np.linalg.norm(np.diff(est, axis=0), axis=1)
        with np.errstate(invalid="ignore"):
            drawn &= ~(step > np.linalg.norm(np.diff(gt, axis=0), axis=1) + jump_m)
    seg_cls = np.maximum(cls[:-1], cls[1:])
    runs: list[tuple[int, int, int]] = []
    for k in np.flatnonzero(drawn):
        c = int(seg_cls[k])
        if runs and runs[-1][0] == c and runs[-1][2] == k:
            runs[-1] = (c, runs[-1][1], int(k) + 1)
        else:
            runs.append((c, int(k), int(k) + 1))
    return runs


def class_names(radii: Sequence[float]) -> list[str]:
    """The legend's name of each error class: ``< 2 m``, ``2–5 m``, ``5–10 m``, ``≥ 10 m``."""
    r = [f"{v:g}" for v in radii]
    middle = [f"{a}–{b} m" for a, b in itertools.pairwise(r)]
    return [f"< {r[0]} m", *middle, f"≥ {r[-1]} m"]


def class_colour(cls: int) -> str:
    """The colour of error class ``cls`` (:func:`~interkey.viz.common.error_classes`, 0 and up):
    Fig. 4's blue, cyan, green, black; classes beyond the last bound share black."""
    return ERROR_COLOURS[min(cls, len(ERROR_COLOURS) - 1)]


def latlon_affine(projection: Projection, origin: Sequence[float]) -> tuple[float, ...]:
    """The first-order map from frame G to WGS84 about ``origin`` ((2,) metres, G) that the
    page's cursor readout uses: ``(lat0, lon0, dlat/dx, dlat/dy, dlon/dx, dlon/dy)``, degrees
    and degrees per metre. Within a few kilometres of the origin it is off by well under the
    readout's 1e-5 degree (about a metre)."""
    pts = np.array([origin, np.add(origin, (1.0, 0.0)), np.add(origin, (0.0, 1.0))], dtype=float)
    lat, lon = projection.inverse(pts)
    return (
        float(lat[0]), float(lon[0]),
        float(lat[1] - lat[0]), float(lat[2] - lat[0]),
        float(lon[1] - lon[0]), float(lon[2] - lon[0]),
    )  # fmt: skip


# ---------------------------------------------------------------------------------------------
# Layers of one map
# ---------------------------------------------------------------------------------------------


def _attr(text: str) -> str:
    return html.escape(text, quote=True)


def _group(layer: str, body: str, *, method: str | None = None, extra: str = "") -> str:
    m = f' data-method="{_attr(method)}"' if method is not None else ""
    return f'<g class="layer" data-layer="{layer}"{m}{extra}>{body}</g>'


def _circle(xy_S: np.ndarray, px: float, attrs: str, title: str = "") -> str:
    """A circle at ``xy_S`` ((2,) metres, frame S) of ``px`` screen pixels radius (the script
    sets ``r`` from the zoom; before it runs 1 px counts as 1 m); empty for a NaN position."""
    x, y = float(xy_S[0]), float(xy_S[1])
    if not (math.isfinite(x) and math.isfinite(y)):
        return ""
    inner = f"<title>{html.escape(title)}</title>" if title else ""
    return f'<circle cx="{_num(x)}" cy="{_num(y)}" r="{px:g}" data-px="{px:g}" {attrs}>{inner}</circle>'


def trajectory_layer(
    method: str,
    est_xy: np.ndarray,
    errors: np.ndarray,
    gt_xy: np.ndarray,
    *,
    origin: Sequence[float],
    radii: Sequence[float] = RECALL_RADII_M,
) -> str:
    """The ``trajectory`` layer of one method: one ``<path class="run">`` per polyline of
    :func:`trajectory_runs`, in its error class's colour, the worse classes drawn last (on top).
    ``est_xy``, ``gt_xy`` (N, 2) metres in G, ``errors`` (N,) metres."""
    runs = trajectory_runs(est_xy, errors, radii, gt_xy=gt_xy)
    names = class_names(radii)
    est = np.asarray(est_xy, dtype=float).reshape(-1, 2)
    paths = []
    for c, first, last in sorted(runs, key=lambda r: r[0]):
        d = path_data(est[first : last + 1], origin=origin)
        title = f"{display_name(method)}: frames {first}–{last}, error {names[c]}"
        paths.append(
            f'<path class="run" data-class="{c}" d="{d}" stroke="{class_colour(c)}">'
            f"<title>{html.escape(title)}</title></path>"
        )
    return _group("trajectory", "".join(paths), method=method)


def matches_layers(
    method: str,
    query_xy: np.ndarray,
    match_xy: np.ndarray,
    is_true: np.ndarray,
    accepted: np.ndarray,
    distance: np.ndarray,
    *,
    origin: Sequence[float],
) -> str:
    """The ``accepted`` and ``refused`` layers of one method: per query with a Top-1 candidate a
    ``<g class="match">`` of the line from the query (its refined position moved to G with the
    ground truth, a cyan ring) to its matched map intersection (a magenta ring), green where the
    match is true and red where false; refused matches dashed.

    ``query_xy``, ``match_xy`` (Q, 2) metres in G (NaN rows: no match, skipped), ``is_true``,
    ``accepted`` (Q,) bool, ``distance`` (Q,) Hamming distances of the Top-1 candidates."""
    q = np.asarray(query_xy, dtype=float).reshape(-1, 2)
    m = np.asarray(match_xy, dtype=float).reshape(-1, 2)
    true = np.asarray(is_true, dtype=bool).ravel()
    acc = np.asarray(accepted, dtype=bool).ravel()
    dist = np.asarray(distance, dtype=float).ravel()
    groups: dict[bool, list[str]] = {True: [], False: []}
    for i in np.flatnonzero(np.isfinite(q).all(axis=1) & np.isfinite(m).all(axis=1)):
        gap = float(np.hypot(*(q[i] - m[i])))
        hamming = f"{dist[i]:g}" if math.isfinite(dist[i]) else "-"
        verdict = "true" if true[i] else "false"
        title = (
            f"{display_name(method)} query {i}: {'accepted' if acc[i] else 'refused'}, {verdict} "
            f"(Hamming distance {hamming}, {gap:.1f} m from the matched map intersection)"
        )
        colour = TRUE_COLOUR if true[i] else FALSE_COLOUR
        ends = to_svg(np.stack([q[i], m[i]]), origin)
        groups[bool(acc[i])].append(
            f'<g class="match" data-true="{int(true[i])}"><title>{html.escape(title)}</title>'
            f'<path d="{path_data(np.stack([q[i], m[i]]), origin=origin)}" stroke="{colour}"/>'
            + _circle(ends[1], 5, f'class="mapped" stroke="{MAP_COLOUR}"')
            + _circle(ends[0], 5, f'class="query" stroke="{colour}" fill="{OBSERVED_COLOUR}"')
            + "</g>"
        )
    return _group("refused", "".join(groups[False]), method=method) + _group(
        "accepted", "".join(groups[True]), method=method
    )


def _legend(method: str, ev: SequenceEvaluation, radii: Sequence[float]) -> str:
    """The legend of one method's trajectory (each error class's share of all frames, as Fig. 4)
    and matches (counts by accepted / refused and true / false)."""
    cls = error_classes(ev.errors, radii)
    n = max(len(cls), 1)
    items = [
        f'<span class="swatch" style="background:{class_colour(c)}"></span>'
        f"{html.escape(name)}: {100.0 * np.sum(cls == c) / n:.1f} %"
        for c, name in enumerate(class_names(radii))
    ]
    items.append(f"no estimate (not drawn): {100.0 * np.sum(cls < 0) / n:.1f} %")
    recall = " / ".join(f"{100.0 * v:.1f}" if math.isfinite(v) else "-" for v in ev.recall_km.values())
    ks = "/".join(f"{k:g}" for k in ev.recall_km)
    text = f"<b>{html.escape(display_name(method))}</b> position error per frame: " + ", ".join(items)
    text += f". Recall@{ks} m: {recall} %."
    if ev.matches_intersections:
        have = np.isfinite(ev.top1_xy).all(axis=1) if len(ev.top1_xy) else np.zeros(0, dtype=bool)
        t, a = np.asarray(ev.top1_true, dtype=bool), np.asarray(ev.top1_accepted, dtype=bool)
        counts = {
            (acc, tru): int(np.sum(have & (a == acc) & (t == tru)))
            for acc in (True, False)
            for tru in (True, False)
        }
        text += (
            f" Top-1 matches: accepted {counts[True, True]} true / {counts[True, False]} false,"
            f" refused {counts[False, True]} true / {counts[False, False]} false."
        )
    return f'<p class="legend" data-method="{_attr(method)}">{text}</p>'


KEY = (
    '<p class="key">'
    f'<span class="line" style="border-color:{GROUND_TRUTH_COLOUR};border-style:dashed"></span>ground truth '
    f'<span class="line" style="border-color:{ROAD_COLOUR}"></span>road '
    f'<span class="swatch" style="background:{BUILDING_FACE};border:1px solid {BUILDING_EDGE}"></span>'
    "building "
    f'<span class="dot" style="background:{MAP_COLOUR};opacity:.5"></span>map intersection '
    f'<span class="ring" style="border-color:{TRUE_COLOUR};background:{OBSERVED_COLOUR}"></span>query '
    f'<span class="ring" style="border-color:{MAP_COLOUR}"></span>its matched map intersection '
    f'<span class="line" style="border-color:{TRUE_COLOUR}"></span>true match '
    f'<span class="line" style="border-color:{FALSE_COLOUR}"></span>false match '
    f'<span class="line" style="border-color:{FALSE_COLOUR};border-style:dashed"></span>refused '
    "· drag to pan, wheel to zoom, double click to reset</p>"
)
"""The legend of the layers that do not depend on the method."""


def view_box(
    groups: Sequence[np.ndarray], origin: Sequence[float], *, margin_m: float = 40.0
) -> tuple[float, ...]:
    """The SVG ``viewBox`` (x, y, width, height; metres, frame S) that frames the finite points
    of ``groups`` ((N, 2) metres in G each) with ``margin_m`` around them."""
    pts = np.concatenate([np.asarray(g, dtype=float).reshape(-1, 2) for g in groups] or [np.zeros((0, 2))])
    pts = to_svg(pts[np.isfinite(pts).all(axis=1)], origin)
    if len(pts) == 0:
        pts = np.zeros((1, 2))
    lo, hi = pts.min(axis=0) - margin_m, pts.max(axis=0) + margin_m
    return (
        round(float(lo[0]), 1),
        round(float(lo[1]), 1),
        round(float(hi[0] - lo[0]), 1),
        round(float(hi[1] - lo[1]), 1),
    )


def map_figure(
    key: str,
    evaluations: Mapping[str, SequenceEvaluation],
    *,
    road_segments_G: np.ndarray,
    buildings: Sequence[shapely.Polygon | shapely.MultiPolygon],
    intersections_xy: np.ndarray,
    projection: Projection | None,
    radii: Sequence[float] = RECALL_RADII_M,
) -> str:
    """The interactive map of one sequence (``<figure class="ik-map-figure">``): its controls
    (method selector, layer toggles, zoom buttons), the SVG with every layer of :data:`LAYERS`
    (one ``<g class="layer">`` per layer, and per method for the trajectory and the matches),
    and the legends.

    ``key`` makes the element ids unique on the page; ``evaluations`` maps methods to their
    evaluation on the sequence (the first one is shown first); ``road_segments_G`` (E, 2, 2),
    ``buildings`` (footprints) and ``intersections_xy`` (K, 2) are metres in G (the
    intersections drawn are those within :data:`BACKGROUND_MARGIN_M` of the ground truth's
    bounding box); ``projection`` (None: none known) gives the cursor readout its latitude and
    longitude."""
    first = next(iter(evaluations.values()))
    gt = np.asarray(first.gt_xy, dtype=float).reshape(-1, 2)
    finite = gt[np.isfinite(gt).all(axis=1)]
    centre = (finite.min(axis=0) + finite.max(axis=0)) / 2.0 if len(finite) else np.zeros(2)
    origin = (float(np.round(centre[0], -1)), float(np.round(centre[1], -1)))
    box = view_box([gt, *(ev.est_xy for ev in evaluations.values())], origin)
    nodes = np.asarray(intersections_xy, dtype=float).reshape(-1, 2)
    if len(finite):  # those around the drive, as the background
        lo, hi = finite.min(axis=0) - BACKGROUND_MARGIN_M, finite.max(axis=0) + BACKGROUND_MARGIN_M
        nodes = nodes[np.all((nodes > lo) & (nodes < hi), axis=1)]
    layers = [
        _group("buildings", "".join(f'<path d="{polygon_data(b, origin=origin)}"/>' for b in buildings)),
        _group("roads", f'<path d="{segments_data(road_segments_G, origin=origin)}"/>'),
        _group(
            "intersections",
            "".join(_circle(p, 2, "") for p in to_svg(nodes, origin)),
        ),
        _group(
            "ground-truth",
            f'<path d="{path_data(gt, origin=origin)}"><title>ground truth</title></path>'
            + (_circle(to_svg(finite[:1], origin)[0], 5, 'class="start"', "start") if len(finite) else ""),
        ),
    ]
    for m, ev in evaluations.items():
        layers.append(trajectory_layer(m, ev.est_xy, ev.errors, ev.gt_xy, origin=origin, radii=radii))
        layers.append(
            matches_layers(
                m, ev.query_xy, ev.top1_xy, ev.top1_true, ev.top1_accepted, ev.top1_distance, origin=origin
            )
        )
    name = f"method-{_attr(key)}"
    methods = "".join(
        f'<label><input type="radio" name="{name}" value="{_attr(m)}"{" checked" if i == 0 else ""}>'
        f" {html.escape(display_name(m))}</label>"
        for i, m in enumerate(evaluations)
    )
    toggles = "".join(
        f'<label><input type="checkbox" data-layer="{layer}" checked> {label}</label>'
        for layer, label in LAYERS
    )
    latlon = ""
    if projection is not None:
        latlon = ' data-latlon="' + " ".join(f"{v:.10g}" for v in latlon_affine(projection, origin)) + '"'
    view = " ".join(_num(v) for v in box)
    return (
        f'<figure class="ik-map-figure" id="map-{_attr(key)}" '
        f'data-origin="{_num(origin[0])} {_num(origin[1])}"{latlon}>'
        f'<div class="controls"><span class="methods">{methods}</span>'
        f'<span class="toggles">{toggles}</span>'
        '<span class="zoom"><button type="button" data-zoom="in" title="zoom in">+</button>'
        '<button type="button" data-zoom="out" title="zoom out">−</button>'
        '<button type="button" data-zoom="home" title="back to the whole drive">reset</button></span></div>'
        f'<div class="stage"><svg class="ik-map" viewBox="{view}" data-home="{view}" role="img" '
        f'aria-label="map of the drive">{"".join(layers)}</svg>'
        '<div class="scalebar"><span class="bar"></span><span class="label"></span></div>'
        '<div class="readout"></div></div>'
        f"<figcaption>{''.join(_legend(m, ev, radii) for m, ev in evaluations.items())}{KEY}</figcaption>"
        "</figure>"
    )


# ---------------------------------------------------------------------------------------------
# Tables and figures
# ---------------------------------------------------------------------------------------------


def _cells(line: str) -> list[str]:
    return [c.strip() for c in line.strip().strip("|").split("|")]


_RULE = re.compile(r"\|(\s*:?-+:?\s*\|)+")
"""The line under a pipe table's header: ``|:---|---:|``."""


def _table_html(header: list[str], rule: list[str], rows: list[list[str]]) -> str:
    right = [c.endswith(":") and not c.startswith(":") for c in rule]

    def cell(tag: str, text: str, col: int) -> str:
        num = ' class="num"' if col < len(right) and right[col] else ""
        return f"<{tag}{num}>{html.escape(text)}</{tag}>"

    head = "".join(cell("th", c, j) for j, c in enumerate(header))
    body = "".join(
        ('<tr class="published">' if PUBLISHED_LABEL in r else "<tr>")
        + "".join(cell("td", c, j) for j, c in enumerate(r))
        + "</tr>"
        for r in rows
    )
    return f'<div class="table"><table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table></div>'


def tables_html(markdown: str) -> str:
    """The tables of ``tables.md`` as HTML: each GitHub pipe table a ``<table>`` (cells of the
    columns the Markdown right-aligns, ``---:``, get class ``num``; rows of the paper's published
    numbers class ``published``), each ``**title**`` or ``#`` heading line an ``<h3>``, any other
    line a paragraph. All text is escaped."""
    out: list[str] = []
    lines = [line.strip() for line in markdown.splitlines()]
    i = 0
    while i < len(lines):
        line = lines[i]
        if line.startswith("|") and i + 1 < len(lines) and _RULE.fullmatch(lines[i + 1]):
            j = i + 2
            while j < len(lines) and lines[j].startswith("|"):
                j += 1
            out.append(_table_html(_cells(line), _cells(lines[i + 1]), [_cells(r) for r in lines[i + 2 : j]]))
            i = j
            continue
        bold = re.fullmatch(r"\*\*(.+)\*\*", line)
        if bold or line.startswith("#"):
            out.append(f"<h3>{html.escape(bold.group(1) if bold else line.lstrip('#').strip())}</h3>")
        elif line:
            out.append(f"<p>{html.escape(line)}</p>")
        i += 1
    return "".join(out)


def png_data_uri(png: bytes) -> str:
    """A PNG file's bytes as a ``data:image/png;base64,…`` URI."""
    return "data:image/png;base64," + base64.b64encode(png).decode("ascii")


def figures_html(figures: Sequence[tuple[str, bytes]]) -> str:
    """The PNG figures ``(file name, bytes)`` embedded as images, each captioned with its name."""
    return "".join(
        f'<figure class="png"><img src="{png_data_uri(data)}" alt="{_attr(name)}" loading="lazy">'
        f"<figcaption>{html.escape(name)}</figcaption></figure>"
        for name, data in figures
    )


def page_html(
    title: str, maps: Sequence[tuple[str, str]], tables: str, figures: Sequence[tuple[str, str]]
) -> str:
    """The whole page: ``title``; per sequence ``(name, map figure HTML)``; the tables' HTML; per
    group ``(heading, figures HTML)``. Inline CSS and script, no external resource."""
    nav = " · ".join(
        [f'<a href="#seq-{i}">{html.escape(s)}</a>' for i, (s, _) in enumerate(maps)]
        + ['<a href="#tables">tables</a>', '<a href="#figures">figures</a>']
    )
    body = "".join(
        f'<section id="seq-{i}"><h2>Sequence {html.escape(s)}</h2>{fig}</section>'
        for i, (s, fig) in enumerate(maps)
    )
    body += f'<section id="tables"><h2>Tables</h2>{tables or "<p>no tables.md in the report</p>"}</section>'
    body += (
        '<section id="figures"><h2>Figures</h2>'
        + "".join(f'<h3>{html.escape(h)}</h3><div class="figures">{f}</div>' for h, f in figures if f)
        + "</section>"
    )
    return (
        "<!DOCTYPE html>\n"
        '<html lang="en"><head><meta charset="utf-8">'
        '<meta name="viewport" content="width=device-width, initial-scale=1">'
        f"<title>{html.escape(title)}</title><style>{CSS}</style></head>"
        f'<body><header><h1>interkey report</h1><p class="label">{html.escape(title)}</p>'
        f"<nav>{nav}</nav></header>"
        f"<main>{body}</main><script>{SCRIPT}</script></body></html>\n"
    )


# ---------------------------------------------------------------------------------------------
# The file
# ---------------------------------------------------------------------------------------------


def _sequence_figures(out: Path, sequence: str, methods: Sequence[str]) -> list[Path]:
    """The report's PNGs of one sequence (``<kind>_<sequence>.png``, ``<kind>_<sequence>_<method>.png``,
    :func:`interkey.viz.results.plot_sequence`), method by method, the all-method ones last."""
    order = {f"{sequence}_{m}": i for i, m in enumerate(methods)} | {sequence: len(methods)}
    found = [p for p in out.glob("*.png") if p.stem.partition("_")[2] in order]
    return sorted(found, key=lambda p: (order[p.stem.partition("_")[2]], p.name))


def write_html_report(
    out_dir: str | Path,
    runs: Mapping[str, Mapping[str, JudgedRun]],
    maps: Mapping[str, SequenceMap],
    *,
    title: str,
    radii: Sequence[float] = RECALL_RADII_M,
) -> Path:
    """Write ``index.html`` into the report folder ``out_dir`` (after its ``tables.md`` and PNG
    figures, which it embeds): per sequence of ``runs`` (sequence -> method -> run) the
    interactive map over the roads and buildings of its map in ``maps``, the tables, and every PNG
    of the folder (those of no sequence under "other figures"). Written atomically; returns its
    path."""
    out = Path(out_dir)
    sections: list[tuple[str, str]] = []
    figure_groups: list[tuple[str, str]] = []
    claimed: set[Path] = set()
    for i, (s, by_method) in enumerate(runs.items()):
        evaluations = {m: r.evaluation for m, r in by_method.items()}
        bundle = maps[s]
        segments, buildings = map_background(
            bundle.data, next(iter(evaluations.values())).gt_xy, BACKGROUND_MARGIN_M
        )
        sections.append(
            (
                s,
                map_figure(
                    str(i), evaluations, road_segments_G=segments, buildings=buildings,
                    intersections_xy=bundle.intersections_xy, projection=bundle.projection, radii=radii,
                ),
            )
        )  # fmt: skip
        pngs = _sequence_figures(out, s, list(evaluations))
        claimed.update(pngs)
        figure_groups.append((f"Sequence {s}", figures_html([(p.name, p.read_bytes()) for p in pngs])))
    others = sorted(set(out.glob("*.png")) - claimed)
    figure_groups.append(("Other figures", figures_html([(p.name, p.read_bytes()) for p in others])))
    tables_md = out / "tables.md"
    tables = tables_html(tables_md.read_text(encoding="utf-8")) if tables_md.is_file() else ""
    return atomic_write_text(out / PAGE, page_html(title, sections, tables, figure_groups))


# ---------------------------------------------------------------------------------------------
# The page's style and script (inline: the page loads nothing)
# ---------------------------------------------------------------------------------------------

CSS = f"""
body {{ font: 14px/1.45 system-ui, -apple-system, "Segoe UI", Roboto, sans-serif; margin: 0; color: #222; }}
header {{ padding: 10px 20px 4px; border-bottom: 1px solid #ddd; }}
h1 {{ font-size: 20px; margin: 0; }} h2 {{ font-size: 17px; margin: 18px 0 6px; }} h3 {{ font-size: 15px; }}
header p {{ margin: 2px 0; color: #555; }}
main {{ padding: 0 20px 40px; }}
.controls {{ display: flex; flex-wrap: wrap; gap: 6px 18px; align-items: center; margin: 4px 0; }}
.controls label {{ margin-right: 8px; white-space: nowrap; }}
.controls button {{ font: inherit; min-width: 28px; margin-left: 2px; }}
.stage {{ position: relative; }}
svg.ik-map {{ display: block; width: 100%; height: 620px; background: #fff; border: 1px solid #bbb;
  cursor: grab; touch-action: none; user-select: none; }}
svg.ik-map.dragging {{ cursor: grabbing; }}
svg.ik-map path, svg.ik-map circle {{ vector-effect: non-scaling-stroke; }}
g[data-layer=buildings] path {{ fill: {BUILDING_FACE}; stroke: {BUILDING_EDGE}; stroke-width: .6;
  fill-rule: evenodd; }}
g[data-layer=roads] path {{ fill: none; stroke: {ROAD_COLOUR}; stroke-width: 1.6; stroke-linecap: round; }}
g[data-layer=intersections] circle {{ fill: {MAP_COLOUR}; fill-opacity: .45; stroke: none; }}
g[data-layer=ground-truth] path {{ fill: none; stroke: {GROUND_TRUTH_COLOUR}; stroke-width: 1.5;
  stroke-dasharray: 6 4; }}
g[data-layer=ground-truth] circle {{ fill: {GROUND_TRUTH_COLOUR}; stroke: #000; stroke-width: 1; }}
g[data-layer=trajectory] path {{ fill: none; stroke-width: 3; stroke-linecap: round;
  stroke-linejoin: round; }}
g.match path {{ fill: none; stroke-width: 2.2; }}
g.match circle {{ fill: none; stroke-width: 1.8; }}
g.match circle.query {{ fill-opacity: .6; }}
g[data-layer=refused] g.match {{ opacity: .55; }}
g[data-layer=refused] g.match path {{ stroke-dasharray: 5 3; stroke-width: 1.4; }}
.scalebar, .readout {{ position: absolute; bottom: 10px; background: rgba(255,255,255,.85);
  padding: 2px 6px; font-size: 12px; }}
.scalebar {{ left: 10px; }} .readout {{ right: 10px; font-family: ui-monospace, monospace; }}
.scalebar .bar {{ display: inline-block; height: 6px; border: 2px solid #222; border-top: none;
  margin-right: 6px; vertical-align: middle; }}
.readout:empty {{ display: none; }}
figcaption p {{ margin: 4px 0; }}
.swatch, .dot, .ring, .line {{ display: inline-block; vertical-align: middle; }}
.swatch, .dot, .ring {{ width: 11px; height: 11px; margin: 0 3px 0 8px; }}
.dot, .ring {{ border-radius: 50%; }} .ring {{ border: 2px solid; width: 8px; height: 8px; }}
.line {{ width: 22px; border-top: 3px solid; margin: 0 4px 0 8px; }}
.key {{ color: #444; font-size: 13px; }}
.table {{ overflow-x: auto; }}
table {{ border-collapse: collapse; margin: 4px 0 16px; font-size: 13px; }}
th, td {{ border: 1px solid #ccc; padding: 3px 8px; text-align: left; white-space: nowrap; }}
th {{ background: #f2f2f2; }} td.num, th.num {{ text-align: right; font-variant-numeric: tabular-nums; }}
tr.published td {{ color: #666; font-style: italic; }}
.figures {{ display: grid; grid-template-columns: repeat(auto-fill, minmax(420px, 1fr)); gap: 12px; }}
figure.png {{ margin: 0; }} figure.png img {{ width: 100%; height: auto; border: 1px solid #ddd; }}
figure.png figcaption {{ font-size: 12px; color: #555; }}
figure.ik-map-figure {{ margin: 0; }}
"""

SCRIPT = """
(function () {
  "use strict";
  function nice(m) {  // a round length (1, 2 or 5 times a power of ten) not above m
    var p = Math.pow(10, Math.floor(Math.log10(m)));
    return m >= 5 * p ? 5 * p : m >= 2 * p ? 2 * p : p;
  }
  function numbers(text) { return text.split(" ").map(Number); }
  function setup(fig) {
    var svg = fig.querySelector("svg.ik-map");
    var home = numbers(svg.getAttribute("data-home")), vb = home.slice();
    var origin = numbers(fig.dataset.origin);
    var ll = fig.dataset.latlon ? numbers(fig.dataset.latlon) : null;
    var bar = fig.querySelector(".scalebar .bar"), barLabel = fig.querySelector(".scalebar .label");
    var readout = fig.querySelector(".readout");
    var circles = svg.querySelectorAll("circle[data-px]");
    function box() {  // the drawing area on screen: inside the (even) border, in fractional pixels
      var r = svg.getBoundingClientRect(), bx = svg.clientLeft, by = svg.clientTop;
      return { left: r.left + bx, top: r.top + by, width: r.width - 2 * bx, height: r.height - 2 * by };
    }
    function fit(v) {  // widen the short side so that the view has the element's aspect
      var r = box(), aspect = r.width / Math.max(r.height, 1), cx = v[0] + v[2] / 2, cy = v[1] + v[3] / 2;
      var w = Math.max(v[2], v[3] * aspect), h = w / aspect;
      return [cx - w / 2, cy - h / 2, w, h];
    }
    function mpp() { return vb[2] / Math.max(box().width, 1); }  // metres per screen pixel
    function apply() {
      svg.setAttribute("viewBox", vb.join(" "));
      var m = mpp();
      for (var i = 0; i < circles.length; i++) {
        circles[i].setAttribute("r", (circles[i].dataset.px * m).toFixed(2));
      }
      var len = nice(120 * m);
      bar.style.width = Math.round(len / m) + "px";
      barLabel.textContent = len >= 1000 ? len / 1000 + " km" : len + " m";
      var r = box();  // where the map is on the page, for headless checks
      var where = [r.left + window.scrollX, r.top + window.scrollY, r.width, r.height];
      svg.dataset.box = where.map(Math.round).join(" ");
    }
    function at(e) {  // the event's point in the map's frame S (metres)
      var r = box(), m = mpp();
      return [vb[0] + (e.clientX - r.left) * m, vb[1] + (e.clientY - r.top) * m];
    }
    function zoom(f, p) {
      vb = [p[0] - (p[0] - vb[0]) * f, p[1] - (p[1] - vb[1]) * f, vb[2] * f, vb[3] * f];
      apply();
    }
    svg.addEventListener("wheel", function (e) {
      e.preventDefault();
      zoom(Math.exp(Math.max(-1, Math.min(1, e.deltaY * 0.002))), at(e));
    }, { passive: false });
    var drag = null;
    svg.addEventListener("pointerdown", function (e) {
      drag = { x: e.clientX, y: e.clientY, vb: vb.slice(), m: mpp() };
      try { svg.setPointerCapture(e.pointerId); } catch (err) { /* a pointer that is gone */ }
      svg.classList.add("dragging");
    });
    svg.addEventListener("pointermove", function (e) {
      if (drag) {
        var x = drag.vb[0] - (e.clientX - drag.x) * drag.m, y = drag.vb[1] - (e.clientY - drag.y) * drag.m;
        vb = [x, y, vb[2], vb[3]];
        apply();
      }
      var p = at(e), dx = p[0], dy = -p[1];
      var text = "x " + (origin[0] + dx).toFixed(1) + " m, y " + (origin[1] + dy).toFixed(1) + " m (G)";
      if (ll) {
        var lat = ll[0] + ll[2] * dx + ll[3] * dy, lon = ll[1] + ll[4] * dx + ll[5] * dy;
        text += " · " + lat.toFixed(5) + "°, " + lon.toFixed(5) + "°";
      }
      readout.textContent = text;
    });
    function release() { drag = null; svg.classList.remove("dragging"); }
    svg.addEventListener("pointerup", release);
    svg.addEventListener("pointercancel", release);
    svg.addEventListener("pointerleave", function () { readout.textContent = ""; });
    svg.addEventListener("dblclick", function () { vb = fit(home); apply(); });
    fig.querySelectorAll("button[data-zoom]").forEach(function (b) {
      b.addEventListener("click", function () {
        var k = b.dataset.zoom, c = [vb[0] + vb[2] / 2, vb[1] + vb[3] / 2];
        if (k === "home") { vb = fit(home); apply(); } else { zoom(k === "in" ? 0.5 : 2, c); }
      });
    });
    function refresh() {
      var checked = fig.querySelector(".methods input:checked"), method = checked ? checked.value : null;
      var on = {};
      fig.querySelectorAll("input[data-layer]").forEach(function (c) { on[c.dataset.layer] = c.checked; });
      svg.querySelectorAll("g.layer").forEach(function (g) {
        var shown = on[g.dataset.layer] && (!g.dataset.method || g.dataset.method === method);
        g.style.display = shown ? "" : "none";
      });
      fig.querySelectorAll(".legend").forEach(function (p) {
        p.style.display = p.dataset.method === method ? "" : "none";
      });
    }
    fig.querySelectorAll("input").forEach(function (i) { i.addEventListener("change", refresh); });
    window.addEventListener("resize", function () { vb = fit(vb); apply(); });
    vb = fit(home);
    apply();
    refresh();
  }
  var figures = document.querySelectorAll("figure.ik-map-figure");
  figures.forEach(setup);
  document.body.dataset.mapsReady = String(figures.length);
})();
"""
