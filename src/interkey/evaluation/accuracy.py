"""The accuracy benchmark on KITTI-on-OSM and the evaluation of single runs (Sec. IV): what
``interkey benchmark``, ``interkey evaluate`` and ``interkey demo`` compute. (Speed is measured
apart, in the repository's ``benchmarks/``.)

For each of the paper's eight sequences the real OSM map (``osm/osm_context_geojson``: 00 also
serves 07, 05 serves 06, 09 serves 10) and the real KITTI ground-truth trajectory, placed on it
with the KITTI georeference, drive the simulator; the LiDAR side is thus simulated, the maps and
trajectories are real. InterKey, Scan Context and BRISK describe the SAME detected sites and are
matched against databases built from the same map; every method is also localized (eq. 8).
OSM Context (:data:`~interkey.methods.LOCALIZERS`) localizes the SAME keyframes by their scans'
building points (the same predicted labels), each keyframe on its own, the pose carried by
odometry between keyframes (:func:`interkey.baselines.osm_context.localize_sequence`); the scans
the intersection pass reads are handed to it, so no scan is simulated twice.

The library functions here compute and write; the CLI loops over sequences and shows progress.
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import logging
import math
import subprocess
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .. import config as cfgmod
from ..baselines import osm_context
from ..config import Config
from ..database.ikdb import Database, build_database
from ..datasets.sim import SimulatedSequence
from ..errors import InterkeyError
from ..exports import write_evaluation_files
from ..fileio import atomic_write_text
from ..formats.kitti_odometry import kitti_dir
from ..geo import Projection
from ..matching.match import Matcher
from ..matching.verify import verifier_for
from ..methods import LOCALIZERS, METHODS, decision_threshold, descriptor_bits
from ..osm.graph import drivable_graph, intersection_nodes
from ..osm.read import read_map
from ..pipeline import RunResult, localize_frames, tracking_for, wants_map_geometry
from ..progress import ProgressFn
from ..query import QuerySite, detect_queries, match_queries_by_method
from ..track.register import MapGeometry
from ..types import MapData, Scan, ScanSequence
from . import metrics, report, spread
from .evaluate import SequenceEvaluation, evaluate_run
from .published import display_name

log = logging.getLogger(__name__)

SEQUENCE_MAP = {
    "00": "kitti00",
    "02": "kitti02",
    "05": "kitti05",
    "06": "kitti05",
    "07": "kitti00",
    "08": "kitti08",
    "09": "kitti09",
    "10": "kitti09",
}
"""The paper's eight sequences and the OSM Context map that covers each."""

PAPER_SEQUENCES = tuple(SEQUENCE_MAP)

FLOOR_PREFIX = "map_floor_"
"""The keys of the map-error floor (:func:`map_floor`) in ``results.json``."""

OSM_CONTEXT = LOCALIZERS[0]
"""``"osm-context"``."""


# ---------------------------------------------------------------------------------------------
# Inputs
# ---------------------------------------------------------------------------------------------


def check_data_dir(data_dir: str | Path, sequences: Sequence[str]) -> Path:
    """The data folder, after checking that every file the sequences need is there."""
    root = Path(data_dir)
    unknown = [s for s in sequences if s not in SEQUENCE_MAP]
    if unknown:
        raise InterkeyError(
            f"unknown sequence {unknown[0]!r}: the benchmark has {', '.join(PAPER_SEQUENCES)}"
        )
    needed = [root / "SOURCES.md"]
    for s in sequences:
        needed += [map_path(root, s), root / "kitti_odometry" / "poses" / f"{s}.txt"]
        needed.append(root / "kitti_odometry" / "georef" / f"opal_gps_{s}.npz")
    missing = [p for p in needed if not p.is_file()]
    if missing:
        raise InterkeyError(
            f"{missing[0]}: benchmark data not found (expected the shared data folder with OSM maps "
            "and KITTI poses; pass --data DIR)"
        )
    return root


def map_path(data_dir: Path, sequence: str) -> Path:
    """The GeoJSON roads file of the map covering ``sequence``."""
    return data_dir / "osm" / "osm_context_geojson" / f"{SEQUENCE_MAP[sequence]}_roads.geojson"


@dataclass(frozen=True)
class MapBundle:
    """A map with one database per descriptor method, its intersections ((K, 2) metres in G) and,
    when OSM Context runs, its OSM poses and descriptors.

    ``data`` is ``None`` when only a database is at hand (plots then lack the map background)."""

    data: MapData | None
    databases: dict[str, Database]
    intersections_xy: np.ndarray
    osm_context: osm_context.OsmContextMap | None = None

    @property
    def projection(self) -> Projection:
        if self.databases:
            return next(iter(self.databases.values())).projection
        if self.data is None:
            raise InterkeyError("a map bundle needs a database or map data for its projection")
        return self.data.projection

    @staticmethod
    def from_database(db: Database) -> MapBundle:
        """A bundle of one database; the map it was built from is read again where it still exists."""
        data = None
        found = db.map_inputs()
        if found is not None:
            source, buildings = found
            try:
                db.check_map(source, buildings=buildings)  # a map changed since the build is not drawn
                data = read_map(source, buildings=buildings, projection=db.projection)
            except InterkeyError as exc:
                log.warning("cannot re-read the database's map for plots: %s", exc)
        xy = np.asarray(db.site_xy, dtype=float).reshape(-1, 2)
        return MapBundle(data=data, databases={db.method: db}, intersections_xy=xy)


def prepare_map(
    data: MapData, cfg: Config, methods: Sequence[str] = METHODS, *, progress: ProgressFn | None = None
) -> MapBundle:
    """Databases of every descriptor method of ``methods`` for ``data``, the positions of its
    intersection nodes, and OSM Context's map when ``"osm-context"`` is among ``methods``."""
    graph = drivable_graph(data.roads, cfg.roads)
    nodes = intersection_nodes(graph)
    dbs = {m: build_database(data, cfg, method=m, progress=progress) for m in methods if m in METHODS}
    osm = osm_context.build_map(data, cfg.osm_context) if OSM_CONTEXT in methods else None
    return MapBundle(data=data, databases=dbs, intersections_xy=graph.xy[nodes], osm_context=osm)


def matchable_xy(db: Database) -> np.ndarray:
    """(K, 2) the distinct map positions a query of ``db`` can retrieve (refined keypoint
    positions, metres, G): a query is "near" when it lies within the true-match radius of one."""
    return np.unique(np.asarray(db.xy, dtype=float).reshape(-1, 2), axis=0)


def ground_truth_in(seq: ScanSequence, projection: Projection) -> np.ndarray:
    """(N, 3) ground-truth x, y, yaw of every frame in the frame G of ``projection``."""
    if seq.ground_truth is None or seq.georef is None:
        raise InterkeyError(f"sequence {seq.name}: evaluation needs ground truth and a georeference")
    return seq.georef.poses_in(projection, seq.ground_truth)


# ---------------------------------------------------------------------------------------------
# Running and judging
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class MethodRun:
    """One method on one sequence: the run and its evaluation."""

    run: RunResult
    evaluation: SequenceEvaluation


def evaluate_sites(
    seq: ScanSequence,
    sites: list[QuerySite],
    bundle: MapBundle,
    cfg: Config,
    *,
    extra: Mapping[str, float | int] | None = None,
) -> dict[str, MethodRun]:
    """Match the same detected sites with every method of ``bundle``, localize and evaluate
    (``extra``: figures of the sequence written beside every method's, e.g. :func:`map_floor`)."""
    gt = ground_truth_in(seq, bundle.projection)
    out: dict[str, MethodRun] = {}
    wanted = wants_map_geometry(cfg) and bundle.data is not None
    geometry = MapGeometry.build(bundle.data, cfg.register) if wanted else None
    tracking = tracking_for(sites, geometry, cfg.register)
    junctions = geometry.junctions if geometry is not None else None
    matchers = {}
    for name, db in bundle.databases.items():
        matcher = Matcher(db, cfg)
        matchers[name] = (matcher, verifier_for(matcher.method, geometry, cfg))
    # Site by site, every method in turn: they share each site's mitigation.
    by_method = match_queries_by_method(sites, matchers, cfg.match, odometry=seq.odometry)
    for name, db in bundle.databases.items():
        records = by_method[name]
        poses, source = localize_frames(
            records, seq.odometry, cfg.localize, tracking=tracking, junctions_xy=junctions
        )
        run = RunResult(queries=tuple(records), poses=poses, source=source, method=name)
        ev = evaluate_run(
            records,
            poses,
            gt,
            matchable_xy(db),
            cfg.evaluation,
            sequence=seq.name,
            method=name,
            descriptor_bytes=db.nbytes,
            extra=extra,
            times=seq.times,
        )
        out[name] = MethodRun(run=run, evaluation=ev)
    return out


def map_floor(seq: ScanSequence, projection: Projection, radii: Sequence[float]) -> dict[str, float]:
    """The map-error floor of a simulated sequence (``map_floor_<K>m``, fractions of all frames,
    :func:`interkey.evaluation.metrics.map_error_floor`): the share of frames whose true position
    lies within K m of where the map holds it. Empty for a sequence that is not simulated (real
    data: the map's own error there is unknown)."""
    if not isinstance(seq, SimulatedSequence):
        return {}
    map_xy = seq.map_positions()
    if map_xy is None:
        return {}
    gt = ground_truth_in(seq, projection)
    floor = metrics.map_error_floor(map_xy, gt[:, :2], radii)
    return {metrics.floor_key(k): v for k, v in floor.items()}


def benchmark_sequence(
    seq: ScanSequence, bundle: MapBundle, cfg: Config, *, progress: ProgressFn | None = None
) -> dict[str, MethodRun]:
    """Detect the LiDAR sites of ``seq`` once and run every descriptor method of ``bundle`` on
    them; run OSM Context on the same keyframes when ``bundle`` has its map."""
    out: dict[str, MethodRun] = {}
    seen: dict[int, np.ndarray] = {}
    floor = map_floor(seq, bundle.projection, cfg.evaluation.recall_radii_m)
    if bundle.databases:
        reader: ScanSequence = seq
        if bundle.osm_context is not None:
            reader = _ScanTap(seq, lambda k, scan: seen.setdefault(k, _osm_descriptor(scan, cfg)))
        sites = detect_queries(reader, cfg, progress=progress)
        out.update(evaluate_sites(seq, sites, bundle, cfg, extra=floor))
    if bundle.osm_context is not None:
        # After the intersection pass its descriptors are known: no second progress count.
        shown = None if bundle.databases else progress
        out[OSM_CONTEXT] = evaluate_osm_context(seq, bundle, cfg, known=seen, progress=shown, extra=floor)
    return out


def evaluate_osm_context(
    seq: ScanSequence,
    bundle: MapBundle,
    cfg: Config,
    *,
    known: dict[int, np.ndarray] | None = None,
    progress: ProgressFn | None = None,
    extra: Mapping[str, float | int] | None = None,
) -> MethodRun:
    """OSM Context on ``seq`` (:func:`~interkey.baselines.osm_context.localize_sequence`) and its
    evaluation: Recall@K m over every frame, as for the other methods, and in ``extra`` its
    own figures over the keyframes it localized (each by one scan, the paper's protocol):
    ``keyframes``, ``keyframe_recall_5m`` (share whose estimate lies within 5 m) and
    ``keyframe_stage1_5m`` (share whose stage-1 candidates hold a pose within 5 m)."""
    if bundle.osm_context is None:
        raise InterkeyError("OSM Context needs its map: prepare_map(..., methods with 'osm-context')")
    res = osm_context.localize_sequence(seq, bundle.osm_context, cfg, known=known, progress=progress)
    gt = ground_truth_in(seq, bundle.projection)
    kf_gt = gt[res.keyframes, :2]
    kf_err = metrics.localization_errors(res.search.xy, kf_gt)
    cand_xy = bundle.osm_context.xy[res.search.candidates]
    stage1 = np.any(np.hypot(*np.moveaxis(cand_xy - kf_gt[:, None, :], -1, 0)) < 5.0, axis=1)
    own = {
        **(extra or {}),
        "keyframes": len(res.keyframes),
        "keyframe_recall_5m": metrics.recall_at_k_m(kf_err, (5.0,))[5.0],
        "keyframe_stage1_5m": float(stage1.mean()) if len(stage1) else float("nan"),
    }
    run = RunResult(queries=(), poses=res.poses, source=res.source, method=OSM_CONTEXT)
    ev = evaluate_run(
        [],
        res.poses,
        gt,
        np.zeros((0, 2)),
        cfg.evaluation,
        sequence=seq.name,
        method=OSM_CONTEXT,
        descriptor_bytes=4 * cfg.osm_context.bins,
        extra=own,
        matches_intersections=False,
        times=seq.times,
    )
    return MethodRun(run=run, evaluation=ev)


def _osm_descriptor(scan: Scan, cfg: Config) -> np.ndarray:
    return osm_context.scan_descriptor(scan, cfg.lidar.building_labels, cfg.osm_context)


class _ScanTap:
    """A view of a :class:`~interkey.types.ScanSequence` that hands every scan it reads to
    ``on_scan(k, scan)``: OSM Context takes its descriptors from the keyframe scans that the
    intersection pass reads anyway (a simulated scan costs far more than its descriptor)."""

    def __init__(self, seq: ScanSequence, on_scan: Callable[[int, Scan], object]) -> None:
        self._seq = seq
        self._on_scan = on_scan

    def __getattr__(self, name: str) -> object:
        return getattr(self._seq, name)

    def __len__(self) -> int:
        return len(self._seq)

    def scan(self, k: int) -> Scan:
        s = self._seq.scan(k)
        self._on_scan(int(k), s)
        return s


def longest_first(jobs: Sequence[tuple[str, int]], data_dir: Path) -> list[tuple[str, int]]:
    """The (sequence, seed) jobs ordered by the length of their KITTI drive (frames of
    ``kitti_odometry/poses/NN.txt``), longest first, ties in their given order: on a few workers
    the long drives then start first and the short ones fill in at the end."""
    frames: dict[str, int] = {}
    for sequence, _ in jobs:
        frames.setdefault(sequence, _drive_frames(Path(data_dir), sequence))
    return sorted(jobs, key=lambda job: -frames[job[0]])


def _drive_frames(data_dir: Path, sequence: str) -> int:
    """Lines of the sequence's KITTI poses file in the data folder (found as
    :func:`~interkey.sim.routes.kitti_route` finds it, :func:`~interkey.formats.kitti_odometry.kitti_dir`);
    0 without one (the job itself then says what is missing)."""
    try:
        with open(kitti_dir(data_dir) / "poses" / f"{sequence}.txt", "rb") as fh:
            return sum(1 for _ in fh)
    except OSError:
        return 0


def with_seed(cfg: Config, seed: int) -> Config:
    """``cfg`` with the simulator seeded by ``seed`` (world, sensor, labels, odometry)."""
    return cfg.replace(sim=dataclasses.replace(cfg.sim, seed=int(seed)))


def benchmark_job(
    job: tuple[str, int],
    *,
    bundles: dict[str, MapBundle],
    data_dir: Path,
    cfg: Config,
    progress: ProgressFn | None = None,
) -> dict[str, MethodRun]:
    """One benchmark job, ``(sequence, seed)``: the sequence's KITTI trajectory simulated on its
    map (``bundles[sequence]``) with the simulator seeded by ``seed``, every method run on it
    (:func:`benchmark_sequence`). A module-level function, so that workers can run it
    (:func:`interkey.evaluation.parallel.map_jobs`)."""
    sequence, seed = job
    bundle = bundles[sequence]
    if bundle.data is None:
        raise InterkeyError(f"sequence {sequence}: the benchmark needs the map data to simulate")
    seeded = with_seed(cfg, seed)
    seq = SimulatedSequence.kitti(bundle.data, data_dir, sequence, seeded.sim, name=sequence)
    return benchmark_sequence(seq, bundle, seeded, progress=progress)


# ---------------------------------------------------------------------------------------------
# Report
# ---------------------------------------------------------------------------------------------


def chance_levels(intersections: int) -> dict[str, float]:
    """``chance_top<N>`` of Recall@TopN on a map of ``intersections`` intersections: N / that
    number (at most 1), the recall of a ranking that knows nothing (NaN without intersections)."""
    return {
        f"chance_top{n}": min(1.0, n / intersections) if intersections > 0 else math.nan
        for n in metrics.TOPN_REPORTED
    }


def summarize(
    runs: dict[str, dict[str, MethodRun]], intersections: dict[str, int], cfg: Config | None = None
) -> dict[str, object]:
    """The content of ``results.json``: per method, per sequence and averaged (fractions), each
    Recall@TopN beside its chance level (``chance_top<N>``, :func:`chance_levels`), and with
    ``cfg`` each descriptor method's decision threshold (``threshold``, of ``descriptor_bits``)."""
    methods = list(next(iter(runs.values())).keys()) if runs else []
    out: dict[str, object] = {"methods": {}, "data": {}}
    chance = {s: chance_levels(intersections.get(s, 0)) for s in runs}
    for m in methods:
        # Chance levels stand beside Recall@TopN: the localization baselines have none.
        matches = m not in LOCALIZERS
        per_seq = {s: {**runs[s][m].evaluation.to_dict(), **(chance[s] if matches else {})} for s in runs}
        avg = metrics.average_matching(per_seq)
        avg.update(metrics.average_localization(per_seq))
        if matches:
            avg.update({k: metrics.mean_over(chance[s][k] for s in runs) for k in chance_levels(1)})
        entry: dict[str, object] = {"sequences": per_seq, "average": avg}
        if cfg is not None and m in METHODS:
            entry["threshold"] = decision_threshold(m, cfg.match)
            entry["descriptor_bits"] = descriptor_bits(m, cfg)
        out["methods"][m] = entry  # type: ignore[index]
    for s, by_method in runs.items():
        ev = next(iter(by_method.values())).evaluation
        out["data"][s] = {  # type: ignore[index]
            "distance_km": ev.distance_km,
            "frames": ev.frames,
            "intersections": intersections.get(s, 0),
            **chance[s],
            **{k: v for k, v in ev.extra.items() if k.startswith(FLOOR_PREFIX)},
        }
    floors = {s: d for s, d in out["data"].items() if any(k.startswith(FLOOR_PREFIX) for k in d)}  # type: ignore[attr-defined]
    if floors:
        keys = sorted({k for d in floors.values() for k in d if k.startswith(FLOOR_PREFIX)})
        weights = {s: int(d["frames"]) for s, d in floors.items()}
        out["map_floor"] = {
            k: metrics.weighted_average({s: float(d.get(k, math.nan)) for s, d in floors.items()}, weights)
            for k in keys
        }
    return out


def summarize_seeds(
    runs_by_seed: Mapping[int, dict[str, dict[str, MethodRun]]],
    intersections: dict[str, int],
    cfg: Config | None = None,
) -> dict[str, object]:
    """:func:`summarize` of every seed's runs, merged (:func:`interkey.evaluation.spread.aggregate`):
    every figure the mean over the seeds with ``<key>_std`` beside it; ``per_seed`` keeps each
    seed's averages."""
    per_seed = {seed: summarize(runs, intersections, cfg) for seed, runs in runs_by_seed.items()}
    out = spread.aggregate(list(per_seed.values()))
    out["per_seed"] = {
        str(seed): {m: v["average"] for m, v in summary["methods"].items()}  # type: ignore[attr-defined]
        for seed, summary in per_seed.items()
    }
    return out


def method_label(method: str, entry: Mapping[str, Any]) -> str:
    """A method's name in our table rows: the paper's, with its decision threshold where it has
    one (``"InterKey (τ 50/288)"``)."""
    name = display_name(method)
    if entry.get("threshold") is None or entry.get("descriptor_bits") is None:
        return name
    return f"{name} (τ {int(entry['threshold'])}/{int(entry['descriptor_bits'])})"


NARROW_LABEL = "this run"
"""The "Source" of our rows in :func:`render_tables`'s narrow tables (a line above them says
what ran)."""


def render_tables(
    summary: dict[str, object],
    *,
    fmt: report.Format = "markdown",
    label: str,
    published: bool = True,
    narrow: bool = False,
) -> str:
    """Tables III, IV and I of a summary, ours beside the published numbers (``published``), or
    ours alone with only the sequences we ran (a user's own data); the keyframe windows,
    detections and queries of every sequence; and Recall@TopN per sequence beside its chance
    level. Our rows name each method's threshold; figures over several seeds print as
    ``mean ± std``.

    ``narrow``: the same tables cut to fit 100 columns of a terminal (one seed, sequence names of
    up to 20 characters): a first line ``this run: <label>``, our rows' "Source"
    :data:`NARROW_LABEL`, Table III without its chance row (the per-sequence table has it),
    Table IV with our sequences only (the paper's rows keep their average) and Table I without
    the paper's rows. The full tables are the ones without ``narrow`` (``tables.md``)."""
    methods: dict = dict(summary["methods"])  # type: ignore[call-overload]
    # Table III is intersection matching: the localization baselines have no queries.
    matching = {m: v["average"] for m, v in methods.items() if m not in LOCALIZERS}
    averages = {m: v["average"] for m, v in methods.items()}
    names = {m: method_label(m, v) for m, v in methods.items()}
    by_seq: dict[str, dict[str, dict]] = {}
    for m, v in methods.items():
        for s, r in v["sequences"].items():
            by_seq.setdefault(s, {})[m] = r
    matching_by_seq = {s: {m: r for m, r in by_m.items() if m in matching} for s, by_m in by_seq.items()}
    data: dict = dict(summary["data"])  # type: ignore[call-overload]
    chance = metrics.mean_over(d.get("chance_top1") for d in data.values())
    mean_chance = {k: metrics.mean_over(d.get(k) for d in data.values()) for k in chance_levels(1)}
    source = NARROW_LABEL if narrow else label
    parts = [
        report.table_matching(
            matching, near=True, label=source, fmt=fmt, names=names, published_rows=published,
            chance=mean_chance if math.isfinite(chance) and not narrow else None,
        ),
        report.table_windows(matching_by_seq, label=source, fmt=fmt, names=names),
        report.table_matching_by_sequence(
            matching_by_seq, chance_by_seq=data, averages=matching, label=source, fmt=fmt, names=names,
        ),
        report.table_localization(
            by_seq, label=source, fmt=fmt, names=names, averages=averages, published_rows=published,
            sequences=list(by_seq) if narrow else None,
            floor={s: d for s, d in data.items() if any(k.startswith(FLOOR_PREFIX) for k in d)},
            floor_average=summary.get("map_floor"),  # type: ignore[arg-type]
        ),
        report.table_data(data, label=source, fmt=fmt, published_rows=published and not narrow),
    ]  # fmt: skip
    head = [f"{NARROW_LABEL}: {label}"] if narrow else []
    return "\n\n".join([*head, *parts]) + "\n"


REPORT_MARKER = "interkey_report.json"
"""The marker of a report folder (``evaluate``, ``benchmark``): only a folder holding it is ever
replaced by a report (:func:`interkey.fileio.atomic_dir`)."""


def write_report(
    out_dir: str | Path,
    runs: dict[str, dict[str, MethodRun]],
    bundles: dict[str, MapBundle],
    cfg: Config,
    *,
    label: str,
    extra: dict[str, object] | None = None,
    published: bool = True,
    other_seeds: Mapping[int, dict[str, dict[str, MethodRun]]] | None = None,
) -> dict[str, object]:
    """Write ``results.json``, ``tables.md``, ``config.yaml`` and the GeoJSON / GPX of every run
    (:func:`interkey.exports.write_evaluation_files`) into ``out_dir`` (the figures of the same
    runs: :func:`interkey.viz.results.plot_sequence`).

    ``bundles`` maps each sequence to the map it ran on (its intersection count for Table I);
    ``published``: the paper's rows beside ours (see :func:`render_tables`). ``runs`` are those of
    the first seed, ``cfg.sim.seed`` (their GeoJSON / GPX are written); ``other_seeds`` maps
    further seeds to their runs of the same sequences: every figure is then the mean over all
    seeds with ``<key>_std`` beside it (:func:`summarize_seeds`), and ``meta.seeds`` lists them.
    Returns the summary."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    intersections = {s: len(bundles[s].intersections_xy) for s in runs}
    by_seed = {cfg.sim.seed: runs, **(other_seeds or {})}
    summary = summarize_seeds(by_seed, intersections, cfg)
    summary["meta"] = {
        "date": _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M UTC"),
        "commit": _git_commit(),
        "label": label,
        "seeds": list(by_seed),
        **(extra or {}),
    }
    summary["config"] = cfgmod.to_dict(cfg)
    report.write_results_json(out / "results.json", summary)
    atomic_write_text(out / "config.yaml", cfgmod.dump_yaml(cfg))
    atomic_write_text(out / "tables.md", render_tables(summary, label=label, published=published))
    for s, by_method in runs.items():
        for m, mr in by_method.items():
            write_evaluation_files(
                out, f"{s}_{m}", mr.evaluation, mr.run, bundles[s].projection,
                times=mr.evaluation.times, radii=cfg.evaluation.recall_radii_m,
            )  # fmt: skip
    return summary


def _git_commit() -> str:
    try:
        res = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"],
            capture_output=True,
            text=True,
            check=False,
            cwd=Path(__file__).resolve().parent,
        )
    except OSError:
        return "unknown"
    return res.stdout.strip() or "unknown"


def load_benchmark_map(data_dir: Path, sequence: str) -> MapData:
    """The real OSM map (roads + sibling buildings) covering a benchmark sequence."""
    return read_map(map_path(data_dir, sequence))


def format_seconds(s: float) -> str:
    """``'12 min 5 s'`` style wall times for summaries."""
    m, sec = divmod(round(s), 60)
    return f"{m} min {sec} s" if m else f"{sec} s"


__all__ = [
    "OSM_CONTEXT",
    "PAPER_SEQUENCES",
    "SEQUENCE_MAP",
    "MapBundle",
    "MethodRun",
    "benchmark_job",
    "benchmark_sequence",
    "chance_levels",
    "check_data_dir",
    "evaluate_osm_context",
    "evaluate_sites",
    "format_seconds",
    "ground_truth_in",
    "load_benchmark_map",
    "matchable_xy",
    "method_label",
    "prepare_map",
    "render_tables",
    "summarize",
    "summarize_seeds",
    "with_seed",
    "write_report",
]
