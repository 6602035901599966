"""Tables in the shape of the paper's Tables I, III and IV, and the results JSON.

Every table function returns a string, Markdown (``fmt="markdown"``, for files and docs) or plain
aligned text (``fmt="text"``, for the terminal). Our numbers come in as FRACTIONS (the dicts of
:mod:`interkey.evaluation.metrics`, or any dict with the same keys) and are printed in PERCENT with
two decimals, as in the paper; a missing or NaN value prints as ``-``. The paper's own numbers
(:mod:`interkey.evaluation.published`) are printed beside ours in rows labelled
``published (real KITTI)``, never mixed into our averages.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any, Literal

import numpy as np

from ..config import RECALL_RADII_M
from ..errors import InputFileError
from ..fileio import atomic_write_text
from . import metrics, published
from .published import PUBLISHED_LABEL, display_name

Format = Literal["markdown", "text"]
MISSING = "-"
"""What a table prints for a missing or NaN value."""
FLOOR_LABEL = "map-error floor"
"""The rows of Table IV with the Recall@K m that the map's own error allows (``map_floor_<K>m``)."""
CHANCE_LABEL = "chance (N / map intersections)"
"""The row of the chance level of Recall@TopN."""

NEAR_SHARE = "near_share"
NEAR_SHARE_LABEL = "near share (ceiling)"
"""The key and the "N" cell of the per-sequence rows of each method's share of near queries
(:func:`interkey.evaluation.metrics.near_share`): the ceiling of its Recall@TopN over all queries."""


# ---------------------------------------------------------------------------------------------
# Rendering
# ---------------------------------------------------------------------------------------------


def render_table(
    header: Sequence[str],
    rows: Sequence[Sequence[str]],
    *,
    fmt: Format = "markdown",
    align: str | None = None,
    title: str | None = None,
) -> str:
    """A table as a string.

    Parameters
    ----------
    header
        Column titles.
    rows
        Cells, already formatted; every row as long as ``header``.
    fmt
        ``"markdown"`` (a GitHub pipe table) or ``"text"`` (columns padded with spaces under a
        dashed rule).
    align
        One letter per column, ``l`` or ``r``; default: first column left, the rest right.
    title
        A line above the table (Markdown: bold).
    """
    n = len(header)
    if any(len(r) != n for r in rows):
        raise ValueError(f"every row needs {n} cells")
    align = align or "l" + "r" * (n - 1)
    if len(align) != n or set(align) - {"l", "r"}:
        raise ValueError(f"align must be {n} letters of 'l'/'r', got {align!r}")
    lines: list[str] = []
    if fmt == "markdown":
        if title:
            lines += [f"**{title}**", ""]
        lines.append("| " + " | ".join(header) + " |")
        lines.append("|" + "|".join(":---" if a == "l" else "---:" for a in align) + "|")
        lines += ["| " + " | ".join(r) + " |" for r in rows]
    elif fmt == "text":
        widths = [max(len(c) for c in col) for col in zip(header, *rows, strict=True)]

        def line(cells: Sequence[str]) -> str:
            cols = zip(cells, widths, align, strict=True)
            return "  ".join(c.ljust(w) if a == "l" else c.rjust(w) for c, w, a in cols).rstrip()

        if title:
            lines.append(title)
        lines.append(line(header))
        lines.append("  ".join("-" * w for w in widths))
        lines += [line(r) for r in rows]
    else:
        raise ValueError(f"fmt must be 'markdown' or 'text', got {fmt!r}")
    return "\n".join(lines) + "\n"


def pct(fraction: float | None) -> str:
    """A fraction as percent with two decimals (0.6781 -> ``"67.81"``); ``-`` for None/NaN."""
    if fraction is None or not math.isfinite(fraction):
        return MISSING
    return f"{100.0 * fraction:.2f}"


def pct_pm(fraction: float | None, std: float | None) -> str:
    """:func:`pct` with the spread over seeds: ``"67.81 ± 1.20"`` (both in percent); the plain
    figure where ``std`` is None or NaN (one seed)."""
    if std is None or not math.isfinite(std) or fraction is None or not math.isfinite(fraction):
        return pct(fraction)
    return f"{pct(fraction)} ± {100.0 * std:.2f}"


def _fig(r: Mapping[str, Any], key: str) -> str:
    """The figure ``key`` of a result dict in percent, with ``key + "_std"`` beside where present."""
    return pct_pm(r.get(key), r.get(f"{key}_std"))


def _fraction(v: Any) -> float:
    return math.nan if v is None else float(v)


def _pub(percent: float | None) -> str:
    return MISSING if percent is None else f"{percent:.2f}"


def _int(v: Any) -> str:
    """A count; ``-`` for None, NaN or a negative "unknown" marker."""
    if v is None or (isinstance(v, float) and not math.isfinite(v)) or int(v) < 0:
        return MISSING
    return str(int(v))


def _ordered(keys: Iterable[str], first: Iterable[str]) -> list[str]:
    """``first`` (the paper's order) where present in ``keys``, then the rest of ``keys`` in their order."""
    keys = list(dict.fromkeys(keys))
    return [k for k in first if k in keys] + [k for k in keys if k not in first]


# ---------------------------------------------------------------------------------------------
# Table III: intersection matching
# ---------------------------------------------------------------------------------------------


def table_matching(
    results_by_method: Mapping[str, Any],
    *,
    published_rows: bool = True,
    near: bool = False,
    label: str = "this run",
    fmt: Format = "markdown",
    title: str | None = "Recall@TopN (%) of intersection matching and feature size (bytes)",
    names: Mapping[str, str] | None = None,
    chance: Mapping[str, Any] | None = None,
) -> str:
    """Table III: Recall@Top1/5/10 (%) averaged over sequences, and the feature size.

    Parameters
    ----------
    results_by_method
        method key -> one already averaged result: a :class:`~metrics.MatchingResult` (one
        sequence) or a dict with ``recall_top1/5/10`` (fractions), ``descriptor_bytes`` and
        ``queries``, e.g. :func:`metrics.average_matching` of the method's sequences.
    published_rows
        Add the paper's Table III rows (all three methods), labelled ``published (real KITTI)``,
        each right after our row of the same method.
    near
        Add a row per method with the recall over the near queries only (``recall_near_top*``,
        the queries within the true-match radius of some map intersection), where the result
        has those keys.
    label
        The "Source" of our rows (say what data they come from, e.g. ``"simulated KITTI 00"``).
    fmt, title
        See :func:`render_table`.
    names
        method key -> the name of our rows (e.g. with its decision threshold); default the
        paper's name (:func:`display_name`).
    chance
        ``chance_top1/5/10`` (fractions): a last row with the chance level of Recall@TopN
        (N / intersections of the map, averaged as the recalls are).

    A figure with a spread over seeds (``<key>_std`` beside ``<key>``) prints as ``mean ± std``.
    """
    ours = {m: metrics.result_dict(r) for m, r in results_by_method.items()}
    names = names or {}
    methods = _ordered([*ours, *(published.TABLE_III if published_rows else ())], published.TABLE_III)
    rows: list[list[str]] = []
    for m in methods:
        name = display_name(m)
        if m in ours:
            r = ours[m]
            ours_name = names.get(m, name)
            recalls = [_fig(r, f"recall_top{n}") for n in metrics.TOPN_REPORTED]
            rows.append([ours_name, label, *recalls, _int(r.get("descriptor_bytes")), _int(r.get("queries"))])
            if near and any(r.get(f"recall_near_top{n}") is not None for n in metrics.TOPN_REPORTED):
                recalls = [_fig(r, f"recall_near_top{n}") for n in metrics.TOPN_REPORTED]
                queries = _int(r.get("queries_near"))
                rows.append([ours_name, f"{label}, near queries", *recalls, MISSING, queries])
        if published_rows and m in published.TABLE_III:
            p = published.TABLE_III[m]
            recalls = [_pub(p.recall_top1), _pub(p.recall_top5), _pub(p.recall_top10)]
            rows.append([name, PUBLISHED_LABEL, *recalls, str(p.descriptor_bytes), MISSING])
    if chance is not None:
        cells = [pct(chance.get(f"chance_top{n}")) for n in metrics.TOPN_REPORTED]
        rows.append([CHANCE_LABEL, label, *cells, MISSING, MISSING])
    header = ["Method", "Source", "Top 1", "Top 5", "Top 10", "Feature size [B]", "Queries"]
    return render_table(header, rows, fmt=fmt, align="llrrrrr", title=title)


# ---------------------------------------------------------------------------------------------
# Table IV: global localization
# ---------------------------------------------------------------------------------------------


def table_localization(
    results_by_seq_method: Mapping[str, Mapping[str, Any]],
    *,
    radii: Sequence[float] = RECALL_RADII_M,
    sequences: Sequence[str] | None = None,
    published_rows: bool = True,
    label: str = "this run",
    fmt: Format = "markdown",
    title: str | None = "Recall@K m (%) of global localization per sequence and the frame-weighted average",
    names: Mapping[str, str] | None = None,
    averages: Mapping[str, Mapping[str, Any]] | None = None,
    floor: Mapping[str, Mapping[str, Any]] | None = None,
    floor_average: Mapping[str, Any] | None = None,
) -> str:
    """Table IV: Recall@K m (%) per sequence and the frame-weighted average, one row per method
    and K (the paper prints K = 5 m only; we add 2 m and 10 m), and the map-error floor's rows.

    Parameters
    ----------
    results_by_seq_method
        sequence -> method key -> :class:`~metrics.LocalizationResult` or a dict with
        ``recall_<K>m`` (fractions, see :func:`metrics.recall_key`) and ``frames``.
    radii
        The K printed for our methods.
    sequences
        Column order; default: our sequences in the order given, then (with ``published_rows``)
        the paper's sequences we lack.
    published_rows
        Add the paper's Table IV rows (OSM Context, BDF, InterKey; Recall@5 m only), labelled
        ``published (real KITTI)``; their "Average" is the paper's printed value.
    label, fmt, title, names
        As for :func:`table_matching` (figures with ``<key>_std`` print as ``mean ± std``).
    averages
        method key -> its "Average" dict (``recall_<K>m`` and ``recall_<K>m_std``, the spread
        of the per-seed averages), printed instead of the average computed here.
    floor, floor_average
        sequence -> a dict with ``map_floor_<K>m`` (:func:`metrics.floor_key`, fractions): one
        last row per K, :data:`FLOOR_LABEL`, the Recall@K m that a localizer knowing every true
        correspondence would reach on the map (what OSM's own error allows); its "Average" is
        ``floor_average``'s (else the frame-weighted one of the printed sequences).

    The "Average" of our rows is :func:`metrics.weighted_average` over the printed sequences,
    weighted by their ``frames`` (sequences without a value skipped), as in the paper; the
    published rows' "Average" is the paper's own, over its eight sequences.
    """
    names = names or {}
    ours: dict[str, dict[str, dict[str, Any]]] = {}
    for seq, by_method in results_by_seq_method.items():
        for m, r in by_method.items():
            ours.setdefault(m, {})[seq] = metrics.result_dict(r)
    if sequences is None:
        extra = published.SEQUENCES if published_rows else ()
        sequences = list(dict.fromkeys([*results_by_seq_method, *extra]))
    methods = _ordered([*ours, *(published.TABLE_IV if published_rows else ())], published.TABLE_IV)
    rows: list[list[str]] = []
    for m in methods:
        name = display_name(m)
        for k in radii if m in ours else ():
            key = metrics.recall_key(k)
            by_seq = ours[m]
            values = {s: _fraction(r.get(key)) for s, r in by_seq.items()}
            weights = {s: int(r.get("frames", 0)) for s, r in by_seq.items()}
            cells = [_fig(by_seq[s], key) if s in by_seq else MISSING for s in sequences]
            if averages is not None and m in averages:
                avg_cell = _fig(averages[m], key)
            else:
                avg = metrics.weighted_average({s: values[s] for s in sequences if s in values}, weights)
                avg_cell = pct(avg)
            rows.append([names.get(m, name), label, f"{k:g} m", *cells, avg_cell])
        if published_rows and m in published.TABLE_IV:
            p = published.TABLE_IV[m]
            cells = [_pub(p.recall_5m.get(s)) for s in sequences]
            rows.append([name, PUBLISHED_LABEL, "5 m", *cells, _pub(p.average)])
    for k in radii if floor else ():
        key = metrics.floor_key(k)
        cells = [_fig(floor[s], key) if s in floor else MISSING for s in sequences]
        if floor_average is not None:
            avg_cell = _fig(floor_average, key)
        else:
            values = {s: _fraction(floor[s].get(key)) for s in sequences if s in floor}
            weights = {s: int(floor[s].get("frames", 0)) for s in sequences if s in floor}
            avg_cell = pct(metrics.weighted_average(values, weights))
        rows.append([FLOOR_LABEL, label, f"{k:g} m", *cells, avg_cell])
    header = ["Method", "Source", "K", *sequences, "Average"]
    return render_table(header, rows, fmt=fmt, align="lll" + "r" * (len(sequences) + 1), title=title)


def table_matching_by_sequence(
    results_by_seq_method: Mapping[str, Mapping[str, Any]],
    *,
    chance_by_seq: Mapping[str, Mapping[str, Any]] | None = None,
    averages: Mapping[str, Mapping[str, Any]] | None = None,
    label: str = "this run",
    fmt: Format = "markdown",
    title: str | None = "Recall@TopN (%) per sequence, beside the chance level N / map intersections",
    names: Mapping[str, str] | None = None,
) -> str:
    """Recall@Top1/5/10 (%) of every method per sequence and the plain mean over sequences (as in
    Table III), each N beside the chance level of that map: N / its intersections; then, for each
    method whose results hold it, its ``near_share`` row (%): the share of its queries near a map
    intersection, which no Recall@TopN over all queries can exceed.

    ``results_by_seq_method`` as for :func:`table_localization` (dicts with ``recall_top<N>``
    and optional ``recall_top<N>_std``); ``chance_by_seq`` sequence -> ``chance_top<N>``;
    ``averages`` method -> its Table III dict (the "Average" column, with its spread)."""
    names = names or {}
    ours: dict[str, dict[str, dict[str, Any]]] = {}
    for seq, by_method in results_by_seq_method.items():
        for m, r in by_method.items():
            ours.setdefault(m, {})[seq] = metrics.result_dict(r)
    sequences = list(results_by_seq_method)
    rows: list[list[str]] = []
    for n in metrics.TOPN_REPORTED:
        key = f"recall_top{n}"
        for m in _ordered(ours, published.TABLE_III):
            average = averages.get(m) if averages is not None else None
            cells = _over_sequences(ours[m], key, sequences, average)
            rows.append([names.get(m, display_name(m)), label, f"Top {n}", *cells])
        if chance_by_seq is not None:
            ck = f"chance_top{n}"
            values = [chance_by_seq.get(s, {}).get(ck) for s in sequences]
            rows.append(
                [CHANCE_LABEL, "map", f"Top {n}", *(pct(v) for v in values), pct(metrics.mean_over(values))]
            )
    # The ceiling of every row above: a query no map intersection is near has no true candidate.
    for m in _ordered(ours, published.TABLE_III):
        if any(_near_share_known(r) for r in ours[m].values()):
            average = averages.get(m) if averages is not None else None
            cells = _over_sequences(ours[m], NEAR_SHARE, sequences, average)
            rows.append([names.get(m, display_name(m)), label, NEAR_SHARE_LABEL, *cells])
    header = ["Method", "Source", "N", *sequences, "Average"]
    return render_table(header, rows, fmt=fmt, align="lll" + "r" * (len(sequences) + 1), title=title)


def _over_sequences(
    by_seq: Mapping[str, Mapping[str, Any]],
    key: str,
    sequences: Sequence[str],
    average: Mapping[str, Any] | None,
) -> list[str]:
    """The cells of figure ``key`` per sequence (``-`` where a sequence has no result) and its
    "Average": ``average``'s (with its spread) where it holds ``key``, else the plain mean over
    the sequences."""
    cells = [_fig(by_seq[s], key) if s in by_seq else MISSING for s in sequences]
    if average is not None and key in average:
        return [*cells, _fig(average, key)]
    return [*cells, pct(metrics.mean_over(by_seq[s].get(key) for s in sequences if s in by_seq))]


def _near_share_known(r: Mapping[str, Any]) -> bool:
    v = r.get(NEAR_SHARE)
    return v is not None and math.isfinite(float(v))


# ---------------------------------------------------------------------------------------------
# Windows, detections and queries
# ---------------------------------------------------------------------------------------------

WINDOW_COUNTS = ("windows", "detected", "queries")
"""The keys of :func:`table_windows` (:class:`interkey.query.WindowCounts`)."""


def table_windows(
    results_by_seq_method: Mapping[str, Mapping[str, Any]],
    *,
    label: str = "this run",
    fmt: Format = "markdown",
    title: str | None = "Keyframe windows, those with a detected junction, and queries (detected, matched)",
    names: Mapping[str, str] | None = None,
) -> str:
    """Per sequence and method: ``windows`` (keyframe windows processed), ``detected`` (those with
    a detected junction) and ``queries`` (detected windows that were matched: what Recall@TopN
    counts), the words ``interkey localize`` and ``interkey evaluate`` print.

    ``results_by_seq_method`` as for :func:`table_localization`; a count over several seeds prints
    as ``mean ± std`` with one decimal, unless every seed had the same."""
    names = names or {}
    rows: list[list[str]] = []
    for seq, by_method in results_by_seq_method.items():
        for m in _ordered(by_method, published.TABLE_III):
            r = metrics.result_dict(by_method[m])
            rows.append([names.get(m, display_name(m)), label, seq, *(_count(r, k) for k in WINDOW_COUNTS)])
    header = ["Method", "Source", "Sequence", "Windows", "Detected", "Queries"]
    return render_table(header, rows, fmt=fmt, align="lllrrr", title=title)


def _count(r: Mapping[str, Any], key: str) -> str:
    """A count of a result dict: the integer, or over seeds that differ, ``mean ± std``."""
    v, std = r.get(key), r.get(f"{key}_std")
    if v is None or not math.isfinite(float(v)):
        return MISSING
    if float(v).is_integer() and not std:
        return str(int(v))
    spread = f" ± {float(std):.1f}" if std is not None and math.isfinite(float(std)) else ""
    return f"{float(v):.1f}{spread}"


# ---------------------------------------------------------------------------------------------
# Table I: data
# ---------------------------------------------------------------------------------------------

_DATA_ROWS = (
    ("distance_km", "Traveled distance [km]"),
    ("frames", "#LiDAR point clouds"),
    ("intersections", "#OSM intersection nodes"),
)


def table_data(
    ours_by_seq: Mapping[str, Any],
    *,
    sequences: Sequence[str] | None = None,
    published_rows: bool = True,
    label: str = "this run",
    fmt: Format = "markdown",
    title: str | None = "Experimental data",
) -> str:
    """Table I: travelled distance (km), number of LiDAR point clouds (frames) and number of OSM
    intersection nodes per sequence; each quantity as our row, then the paper's.

    Parameters
    ----------
    ours_by_seq
        sequence -> a dict (or object with ``to_dict``) with any of ``distance_km`` (float, km),
        ``frames`` (int) and ``intersections`` (int, intersection nodes of the sequence's map).
    sequences, published_rows, label, fmt, title
        As for :func:`table_localization` (published values from :data:`published.TABLE_I`).
    """
    ours = {s: metrics.result_dict(r) for s, r in ours_by_seq.items()}
    if sequences is None:
        extra = published.SEQUENCES if published_rows else ()
        sequences = list(dict.fromkeys([*ours, *extra]))
    rows: list[list[str]] = []
    for key, name in _DATA_ROWS:
        if ours:
            rows.append([name, label, *(_data_cell(key, ours.get(s, {}).get(key)) for s in sequences)])
        if published_rows:
            cells = []
            for s in sequences:
                p = published.TABLE_I.get(s)
                cells.append(MISSING if p is None else _data_cell(key, getattr(p, key)))
            rows.append([name, PUBLISHED_LABEL, *cells])
    header = ["Sequence", "Source", *sequences]
    return render_table(header, rows, fmt=fmt, align="ll" + "r" * len(sequences), title=title)


def _data_cell(key: str, v: Any) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return MISSING
    return f"{float(v):.2f}" if key == "distance_km" else str(int(v))


# ---------------------------------------------------------------------------------------------
# Results JSON
# ---------------------------------------------------------------------------------------------


def to_jsonable(obj: Any) -> Any:
    """A structure of plain JSON types: objects with ``to_dict`` are converted, numpy arrays become
    lists, numpy scalars Python numbers, tuples lists, non-string keys strings; NaN and inf become
    ``None`` (JSON has no NaN)."""
    if hasattr(obj, "to_dict") and callable(obj.to_dict):
        return to_jsonable(obj.to_dict())
    if isinstance(obj, Mapping):
        return {_key(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return float(obj) if math.isfinite(obj) else None
    if obj is None or isinstance(obj, str):
        return obj
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"cannot write {type(obj).__name__} to JSON")


def _key(k: Any) -> str:
    return k if isinstance(k, str) else (f"{float(k):g}" if isinstance(k, (float, np.floating)) else str(k))


def write_results_json(path: str | Path, results: Any) -> Path:
    """Write ``results`` (see :func:`to_jsonable`) as indented JSON, atomically (a temporary file in
    the same folder, then a rename). Raises :class:`InputFileError` naming the file when it cannot
    be written. Returns the path."""
    text = json.dumps(to_jsonable(results), indent=2, allow_nan=False) + "\n"
    return atomic_write_text(path, text)


def read_results_json(path: str | Path) -> Any:
    """Read a file written by :func:`write_results_json` (``null`` stays ``None``); raises
    :class:`InputFileError` when it is missing or not JSON."""
    p = Path(path)
    try:
        return json.loads(p.read_text(encoding="utf-8"))
    except OSError as exc:
        raise InputFileError(p, f"cannot read results ({exc.strerror or exc})") from exc
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InputFileError(p, f"not valid JSON ({exc})") from exc
    except RecursionError:
        raise InputFileError(p, "not valid JSON (nested too deeply)") from None
