"""Figures of results in the style of the paper's Fig. 4 (localization on the map) and Fig. 5
(matches and the Recall@TopN / precision-recall curves), written as PNG;
:func:`plot_sequence` draws all of them for one sequence's evaluations.

Figures are drawn on a :class:`matplotlib.figure.Figure` with the Agg canvas directly, never
through ``pyplot``: no global state, no display needed, safe to call from any thread. Every PNG
is rendered in memory and written atomically (temporary sibling file, then rename), so a failed
plot leaves no half-written image. The image has exactly ``size_px`` pixels (width, height).

All positions are metres in the map frame G (x east, y north); map plots use equal aspect and
frame the trajectory (and matches), not the whole map. The road segments of a
:class:`~interkey.types.RoadGraph` are ``graph.xy[graph.edges]``, (E, 2, 2).
"""

from __future__ import annotations

import io
import math
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import LineCollection, PolyCollection
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from ..config import RECALL_RADII_M
from ..errors import InterkeyError
from ..evaluation.evaluate import SequenceEvaluation
from ..evaluation.metrics import PRCurve, average_precision, localization_errors, recall_at_k_m
from ..evaluation.published import display_name
from ..fileio import atomic_write_bytes
from ..geo import Projection
from ..types import MapData
from .common import error_classes, latlon_axes, map_background

# Fig. 4 of the paper: blue < 2 m, cyan < 5 m, green < 10 m, black worse.
ERROR_COLOURS = ("#1f3fd6", "#00c5dc", "#2ca02c", "#000000")
NO_ESTIMATE_COLOUR = "#c8c8c8"
ROAD_COLOUR = "#a9a9a9"
BUILDING_FACE, BUILDING_EDGE = "#e3dccf", "#c2b8a3"
# Fig. 5 of the paper.
TRAJECTORY_COLOUR = "#0a1f6b"
OBSERVED_COLOUR = "#00c8e6"
MAP_COLOUR = "#e000e0"
TRUE_COLOUR = "#32cd32"
FALSE_COLOUR = "#e41a1c"
METHOD_COLOURS = {
    "interkey": "#d62728",
    "scan-context": "#1f77b4",
    "brisk": "#2ca02c",
    "osm-context": "#9467bd",
}
_FALLBACK_COLOURS = ("#9467bd", "#ff7f0e", "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22", "#17becf")

BuildingLike = Any
"""A building outline: a (K, 2) array of vertices (metres, G), a shapely Polygon or MultiPolygon,
or an :class:`interkey.types.Building`."""


# ---------------------------------------------------------------------------------------------
# Fig. 4: localization on the map
# ---------------------------------------------------------------------------------------------


def plot_localization(
    path: str | Path,
    *,
    road_segments_G: np.ndarray,
    gt_xy: np.ndarray,
    est_xy: np.ndarray,
    errors: np.ndarray | None = None,
    buildings: Iterable[BuildingLike] | None = None,
    radii: Sequence[float] = RECALL_RADII_M,
    title: str = "Global localization",
    projection: Projection | None = None,
    size_px: tuple[int, int] = (1200, 1200),
    dpi: int = 150,
) -> Path:
    """The map with the ground-truth trajectory coloured by the position error of each frame
    (paper Fig. 4): error < radii[0] blue, < radii[1] cyan, < radii[2] green, worse black
    (strict bounds, as Recall@K m); frames without an estimate light grey. The legend gives each
    class's share of ALL frames; the title adds Recall@K m.

    Parameters
    ----------
    path
        Output PNG file (written whatever its suffix).
    road_segments_G
        (E, 2, 2) float, metres, frame G: road segments, ``[e, 0]`` and ``[e, 1]`` their ends.
    gt_xy, est_xy
        (F, 2) float, metres, frame G: ground-truth and estimated positions (est NaN: none).
    errors
        (F,) float metres (NaN: no estimate); default :func:`localization_errors` of the two.
    buildings
        Optional building outlines drawn beneath the roads.
    radii
        The three error bounds of the colour classes, metres, increasing.
    title, size_px, dpi
        Figure title; image size in pixels (width, height); resolution of the text.
    projection
        The map frame's projection: where given, longitude and latitude label the top and right
        axes beside the metres of G.

    Returns
    -------
    The path written.
    """
    gt = _points(gt_xy, "gt_xy")
    err = localization_errors(est_xy, gt) if errors is None else np.asarray(errors, dtype=float).ravel()
    if err.shape != (len(gt),):
        raise ValueError(f"errors must be ({len(gt)},), got {err.shape}")
    if not (0 < radii[0] < radii[1] < radii[2]):
        raise ValueError(f"radii must be increasing and positive, got {radii}")
    fig, ax = _map_figure(size_px, dpi)
    _draw_map(ax, road_segments_G, buildings)
    ax.plot(gt[:, 0], gt[:, 1], color=NO_ESTIMATE_COLOUR, lw=0.8, zorder=2)

    n = max(len(gt), 1)
    cls = error_classes(err, radii)  # -1: no estimate
    names = (
        f"< {radii[0]:g} m",
        f"{radii[0]:g}–{radii[1]:g} m",
        f"{radii[1]:g}–{radii[2]:g} m",
        f"≥ {radii[2]:g} m",
    )
    handles = []
    # Worse classes on top, so that failures stay visible where the route overlaps itself.
    for c, colour, name in [
        (-1, NO_ESTIMATE_COLOUR, "no estimate"),
        *zip(range(4), ERROR_COLOURS, names, strict=True),
    ]:
        sel = cls == c
        ax.scatter(gt[sel, 0], gt[sel, 1], s=10, color=colour, linewidths=0, zorder=3 + c)
        handles.append(_dot(colour, f"{name}: {100.0 * sel.sum() / n:.1f} %"))
    if len(gt):
        ax.plot(*gt[0], marker="^", ms=9, color="#ff8c00", mec="black", mew=0.6, zorder=9, ls="none")
        handles.append(
            Line2D([], [], marker="^", ms=8, color="#ff8c00", mec="black", ls="none", label="start")
        )
    recall = recall_at_k_m(err, radii)
    ks = "/".join(f"{k:g}" for k in radii)
    subtitle = (
        f"Recall@{ks} m: "
        + " / ".join(f"{100.0 * v:.1f}" if math.isfinite(v) else "-" for v in recall.values())
        + " %"
    )
    ax.set_title(f"{title}\n{subtitle}  ({len(gt)} frames)", fontsize=10)
    _set_extent(ax, [gt], size_px[0] / size_px[1])
    ax.legend(
        handles=handles,
        loc=_clearest_corner(ax, [gt]),
        fontsize=8,
        title="position error",
        title_fontsize=8,
        framealpha=0.9,
    )
    if projection is not None:
        latlon_axes(ax, projection)
    return _save(fig, path, dpi)


# ---------------------------------------------------------------------------------------------
# Fig. 5a-c: Top-1 matches on the map
# ---------------------------------------------------------------------------------------------


def plot_matches(
    path: str | Path,
    *,
    road_segments_G: np.ndarray,
    gt_xy: np.ndarray,
    query_xy_G: np.ndarray,
    match_xy_G: np.ndarray,
    is_true: np.ndarray,
    map_xy_G: np.ndarray | None = None,
    buildings: Iterable[BuildingLike] | None = None,
    title: str = "Top-1 intersection matches",
    projection: Projection | None = None,
    size_px: tuple[int, int] = (1200, 1200),
    dpi: int = 150,
) -> Path:
    """The Top-1 match of every query on the map (paper Fig. 5a-c): the vehicle trajectory in dark
    blue above the roads, observed intersections as cyan circles, their matched map intersections
    as magenta circles, joined by a lime-green line for a true match and a red one for a false
    match.

    Parameters
    ----------
    path
        Output PNG file.
    road_segments_G
        (E, 2, 2) float, metres, frame G.
    gt_xy
        (F, 2) float, metres, frame G: ground-truth trajectory.
    query_xy_G
        (Q, 2) float, metres, frame G: observed (refined) intersections moved to G with the
        ground truth; NaN rows are skipped.
    match_xy_G
        (Q, 2) float, metres, frame G: map intersection of each query's Top-1 candidate; NaN: none.
    is_true
        (Q,) bool: whether the Top-1 match is true.
    map_xy_G
        Optional (L, 2) float, metres, frame G: every map intersection, drawn as small magenta dots.
    buildings, title, size_px, dpi, projection
        As for :func:`plot_localization`.
    """
    gt = _points(gt_xy, "gt_xy")
    q = _points(query_xy_G, "query_xy_G")
    m = _points(match_xy_G, "match_xy_G")
    t = np.asarray(is_true, dtype=bool).ravel()
    if not (len(q) == len(m) == len(t)):
        raise ValueError(f"query_xy_G {q.shape}, match_xy_G {m.shape} and is_true {t.shape} differ in length")
    fig, ax = _map_figure(size_px, dpi)
    _draw_map(ax, road_segments_G, buildings)
    ax.plot(gt[:, 0], gt[:, 1], color=TRAJECTORY_COLOUR, lw=1.6, zorder=2, solid_capstyle="round")
    if map_xy_G is not None:
        mx = _points(map_xy_G, "map_xy_G")
        ax.scatter(mx[:, 0], mx[:, 1], s=6, color=MAP_COLOUR, alpha=0.45, linewidths=0, zorder=2.5)
    have_q = np.all(np.isfinite(q), axis=1)
    have = have_q & np.all(np.isfinite(m), axis=1)
    for sel, colour, lw, z in ((have & ~t, FALSE_COLOUR, 1.2, 3), (have & t, TRUE_COLOUR, 2.0, 3.5)):
        ax.add_collection(
            LineCollection(np.stack([q[sel], m[sel]], axis=1), colors=colour, linewidths=lw, zorder=z)
        )
    # A true match joins points < 5 m apart, too short a line to see on a town-sized map: a halo
    # in the line's colour around the observed intersection shows the verdict of every query.
    for sel, colour in ((have & ~t, FALSE_COLOUR), (have & t, TRUE_COLOUR)):
        ax.scatter(
            q[sel, 0], q[sel, 1], s=170, facecolors="none", edgecolors=colour, linewidths=2.4, zorder=4
        )
    circle = {"s": 55, "facecolors": "none", "linewidths": 1.6, "zorder": 5}
    ax.scatter(m[have, 0], m[have, 1], edgecolors=MAP_COLOUR, **circle)
    ax.scatter(q[have_q, 0], q[have_q, 1], edgecolors=OBSERVED_COLOUR, **circle)
    handles = [
        Line2D([], [], color=TRAJECTORY_COLOUR, lw=1.6, label="trajectory"),
        _ring(OBSERVED_COLOUR, f"observed intersection ({int(have_q.sum())})"),
        _ring(MAP_COLOUR, "matched map intersection"),
        _match_handle(TRUE_COLOUR, 2.0, f"true Top-1 match ({int((have & t).sum())})"),
        _match_handle(FALSE_COLOUR, 1.2, f"false Top-1 match ({int((have & ~t).sum())})"),
    ]
    if map_xy_G is not None:
        handles.insert(3, _dot(MAP_COLOUR, "map intersection"))
    n_q = max(int(have_q.sum()), 1)
    ax.set_title(
        f"{title}\n{100.0 * (have & t).sum() / n_q:.1f} % of {int(have_q.sum())} queries true at Top-1",
        fontsize=10,
    )
    _set_extent(ax, [gt, q[have_q], m[have]], size_px[0] / size_px[1])
    ax.legend(handles=handles, loc=_clearest_corner(ax, [gt, q[have_q], m[have]]), fontsize=8, framealpha=0.9)
    if projection is not None:
        latlon_axes(ax, projection)
    return _save(fig, path, dpi)


# ---------------------------------------------------------------------------------------------
# Fig. 5d: Recall@TopN and precision-recall curves
# ---------------------------------------------------------------------------------------------


def plot_curves(
    path: str | Path,
    *,
    recall_topn_by_method: Mapping[str, np.ndarray],
    pr_by_method: Mapping[str, PRCurve],
    title: str = "Intersection matching",
    size_px: tuple[int, int] = (1500, 650),
    dpi: int = 150,
) -> Path:
    """Recall@TopN (N = 1..n, left, percent) and the Top-1 precision-recall curve (right,
    fractions, drawn as the step function whose area is :func:`average_precision`, AP in the
    legend) of several methods in one figure (paper Fig. 5d). Methods keep the same colour in
    both panels; known method keys get the paper's names.

    Parameters
    ----------
    path
        Output PNG file.
    recall_topn_by_method
        method key -> (n,) float fractions: Recall@Top1..n (:func:`metrics.recall_at_top_n`).
    pr_by_method
        method key -> :class:`PRCurve` (:func:`metrics.precision_recall`).
    title, size_px, dpi
        As for :func:`plot_localization`.
    """
    fig = Figure(figsize=(size_px[0] / dpi, size_px[1] / dpi), dpi=dpi, layout="constrained")
    FigureCanvasAgg(fig)
    ax_r, ax_p = fig.subplots(1, 2)
    colours = _method_colours([*recall_topn_by_method, *pr_by_method])
    for method, r in recall_topn_by_method.items():
        r = np.asarray(r, dtype=float).ravel()
        n = np.arange(1, len(r) + 1)
        ax_r.plot(
            n, 100.0 * r, marker="o", ms=4, lw=_lw(method), color=colours[method], label=display_name(method)
        )
    ax_r.set(xlabel="N (top candidates)", ylabel="Recall@TopN [%]", ylim=(0, 100), title="Recall@TopN")
    n_max = max((len(np.ravel(r)) for r in recall_topn_by_method.values()), default=10)
    ax_r.set_xticks(np.arange(1, n_max + 1))
    for method, c in pr_by_method.items():
        rec, prec = np.asarray(c.recall, dtype=float), np.asarray(c.precision, dtype=float)
        ap = average_precision(c)
        label = (
            f"{display_name(method)} (AP {ap:.2f})" if math.isfinite(ap) else f"{display_name(method)} (AP -)"
        )
        if len(rec) and np.all(np.isfinite(rec)):
            # steps-pre: precision P_k holds on (R_{k-1}, R_k], the area counted by average_precision.
            ax_p.plot(
                np.r_[0.0, rec],
                np.r_[prec[0], prec],
                drawstyle="steps-pre",
                lw=_lw(method),
                color=colours[method],
                label=label,
            )
        else:
            ax_p.plot([], [], color=colours[method], label=label)
    ax_p.set(
        xlabel="Recall", ylabel="Precision", xlim=(0, 1.0), ylim=(0, 1.02), title="Precision-recall (Top-1)"
    )
    for ax in (ax_r, ax_p):
        ax.grid(True, lw=0.5, alpha=0.5)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8, loc="lower right" if ax is ax_r else "lower left")
        else:
            ax.text(0.5, 0.5, "no data", ha="center", va="center", transform=ax.transAxes, color="grey")
    fig.suptitle(title, fontsize=11)
    return _save(fig, path, dpi)


# ---------------------------------------------------------------------------------------------
# Helpers
# ---------------------------------------------------------------------------------------------


def _points(a: np.ndarray, name: str) -> np.ndarray:
    p = np.asarray(a, dtype=float)
    if p.size == 0:
        return np.zeros((0, 2))
    if p.ndim != 2 or p.shape[1] != 2:
        raise ValueError(f"{name} must be (N, 2), got {p.shape}")
    return p


def _map_figure(size_px: tuple[int, int], dpi: int) -> tuple[Figure, Axes]:
    fig = Figure(figsize=(size_px[0] / dpi, size_px[1] / dpi), dpi=dpi, layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x east [m]", fontsize=9)
    ax.set_ylabel("y north [m]", fontsize=9)
    ax.tick_params(labelsize=8)
    ax.set_facecolor("white")
    return fig, ax


def _draw_map(ax: Axes, road_segments_G: np.ndarray, buildings: Iterable[BuildingLike] | None) -> None:
    rings = [r for b in buildings or () for r in _rings(b)]
    if rings:
        ax.add_collection(
            PolyCollection(
                rings, facecolors=BUILDING_FACE, edgecolors=BUILDING_EDGE, linewidths=0.4, zorder=0
            )
        )
    seg = np.asarray(road_segments_G, dtype=float)
    if seg.size:
        if seg.ndim != 3 or seg.shape[1:] != (2, 2):
            raise ValueError(f"road_segments_G must be (E, 2, 2), got {seg.shape}")
        ax.add_collection(LineCollection(seg, colors=ROAD_COLOUR, linewidths=1.2, zorder=1, capstyle="round"))


def _rings(b: BuildingLike) -> list[np.ndarray]:
    """Exterior rings (K, 2) of one building outline."""
    geom = getattr(b, "polygon", b)
    if hasattr(geom, "geoms"):  # MultiPolygon
        return [np.asarray(g.exterior.coords)[:, :2] for g in geom.geoms]
    if hasattr(geom, "exterior"):
        return [np.asarray(geom.exterior.coords)[:, :2]]
    ring = np.asarray(geom, dtype=float)
    if ring.ndim != 2 or ring.shape[1] < 2:
        raise ValueError(f"a building outline must be (K, 2), got {ring.shape}")
    return [ring[:, :2]]


def _set_extent(ax: Axes, groups: Sequence[np.ndarray], aspect: float) -> None:
    """Frame the given points (not the whole map) with a margin, widened along the shorter side
    so that the frame has about the ``aspect`` (width / height) of the figure: with equal axis
    scales the map then fills the figure instead of leaving bands of white."""
    pts = np.concatenate([g for g in groups if len(g)] or [np.zeros((1, 2))])
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    if len(pts) == 0:
        pts = np.zeros((1, 2))
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    margin = max(40.0, 0.05 * float(np.max(hi - lo)))
    lo, hi = lo - margin, hi + margin
    centre, half = (lo + hi) / 2.0, (hi - lo) / 2.0
    half = np.maximum(half, [half[1] * aspect, half[0] / aspect])
    ax.set_xlim(centre[0] - half[0], centre[0] + half[0])
    ax.set_ylim(centre[1] - half[1], centre[1] + half[1])


_CORNERS = ("upper right", "upper left", "lower left", "lower right")


def _clearest_corner(ax: Axes, groups: Sequence[np.ndarray], share: float = 0.4) -> str:
    """The legend location among the four corners whose box (``share`` of the axes' width and
    height) holds the fewest of the given points ((K, 2) metres, the axes' data frame); ties go
    in matplotlib's order (upper right first). It stands in for ``loc="best"``, which tests the
    legend against every segment of the road map and took about 2 s per figure."""
    pts = np.concatenate([np.asarray(g, dtype=float).reshape(-1, 2) for g in groups] or [np.zeros((0, 2))])
    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
    u = (pts[:, 0] - x0) / (x1 - x0)
    v = (pts[:, 1] - y0) / (y1 - y0)
    right, left, top, bottom = u > 1.0 - share, u < share, v > 1.0 - share, v < share
    counts = [np.sum(top & right), np.sum(top & left), np.sum(bottom & left), np.sum(bottom & right)]
    return _CORNERS[int(np.argmin(counts))]


def _dot(colour: str, label: str) -> Line2D:
    return Line2D([], [], marker="o", ms=6, color=colour, ls="none", label=label)


def _ring(colour: str, label: str) -> Line2D:
    return Line2D([], [], marker="o", ms=8, mfc="none", mec=colour, mew=1.6, ls="none", label=label)


def _match_handle(colour: str, lw: float, label: str) -> Line2D:
    return Line2D(
        [], [], color=colour, lw=lw, marker="o", ms=10, mfc="none", mec=colour, mew=2.0, label=label
    )


def _lw(method: str) -> float:
    return 2.4 if method == "interkey" else 1.6


def _method_colours(methods: Iterable[str]) -> dict[str, str]:
    out: dict[str, str] = {}
    spare = iter(_FALLBACK_COLOURS * 10)
    for m in dict.fromkeys(methods):
        out[m] = METHOD_COLOURS.get(m) or next(spare)
    return out


def _save(fig: Figure, path: str | Path, dpi: int) -> Path:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    try:
        return atomic_write_bytes(path, buf.getvalue())
    except OSError as exc:
        raise InterkeyError(f"{path}: cannot write plot ({exc.strerror or exc})") from exc


# ---------------------------------------------------------------------------------------------
# All figures of one sequence
# ---------------------------------------------------------------------------------------------


def plot_sequence(
    out_dir: str | Path,
    sequence: str,
    evaluations: Mapping[str, SequenceEvaluation],
    *,
    data: MapData | None,
    intersections_xy: np.ndarray,
    projection: Projection | None = None,
) -> list[Path]:
    """Every figure of one sequence's evaluations, one per method where it is per method:
    ``localization_<seq>_<method>.png`` (Fig. 4), ``matches_<seq>_<method>.png`` (Fig. 5a-c) and
    ``curves_<seq>.png`` (Fig. 5d), in ``out_dir``. Methods without intersection queries (OSM
    Context) get the localization figure only.

    ``evaluations`` maps method names to their :class:`SequenceEvaluation` on the sequence; the
    map background is the drivable roads and buildings of ``data`` around the trajectory (none
    when ``data`` is None); ``intersections_xy`` (K, 2) metres in G are the map's intersections;
    ``projection`` (default: ``data``'s) adds latitude and longitude to the map plots' axes.
    Returns the paths written."""
    projection = projection or (data.projection if data is not None else None)
    out = Path(out_dir)
    segments, buildings = map_background(data, next(iter(evaluations.values())).gt_xy, 150.0)
    written = []
    for method, ev in evaluations.items():
        title = display_name(method)
        written.append(
            plot_localization(
                out / f"localization_{sequence}_{method}.png",
                road_segments_G=segments,
                buildings=buildings,
                gt_xy=ev.gt_xy,
                est_xy=ev.est_xy,
                errors=ev.errors,
                title=f"{sequence} · {title}: position error per frame",
                projection=projection,
            )
        )
        if not ev.matches_intersections:
            continue  # OSM Context localizes scans: no intersection matches to draw
        written.append(
            plot_matches(
                out / f"matches_{sequence}_{method}.png",
                road_segments_G=segments,
                buildings=buildings,
                gt_xy=ev.gt_xy,
                query_xy_G=ev.query_xy,
                match_xy_G=ev.top1_xy,
                is_true=ev.top1_true,
                map_xy_G=intersections_xy,
                title=f"{sequence} · {title}: Top-1 matches",
                projection=projection,
            )
        )
    matching = {m: ev for m, ev in evaluations.items() if ev.matches_intersections}
    if matching:
        written.append(
            plot_curves(
                out / f"curves_{sequence}.png",
                recall_topn_by_method={m: ev.recall_topn for m, ev in matching.items()},
                pr_by_method={m: ev.pr for m, ev in matching.items()},
                title=f"{sequence}: Recall@TopN and precision-recall",
            )
        )
    return written


def plot_sequences(
    out_dir: str | Path,
    figures: Mapping[str, Mapping[str, Any]],
    *,
    workers: int = 1,
) -> list[Path]:
    """:func:`plot_sequence` of every sequence of ``figures`` (sequence -> its keyword arguments:
    ``evaluations``, ``data``, ``intersections_xy``, ``projection``), on up to ``workers`` processes
    (each figure is drawn by one single-threaded matplotlib; a benchmark of eight sequences spends
    about a minute and a half drawing them one after the other). Returns the paths written, in
    the order of ``figures``."""
    n = min(int(workers), len(figures))
    if n <= 1:
        return [p for s, kw in figures.items() for p in plot_sequence(out_dir, s, **kw)]
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    # spawn, not fork: the parent may hold Dask's or numba's threads, which fork does not copy.
    with ProcessPoolExecutor(n, mp_context=multiprocessing.get_context("spawn")) as pool:
        futures = [pool.submit(plot_sequence, out_dir, s, **kw) for s, kw in figures.items()]
        return [p for f in futures for p in f.result()]
