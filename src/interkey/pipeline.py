"""The localization job: one orchestrator that owns the loop over keyframe windows
(Sec. III-B .. III-D) and nothing else.

The work is split so that an evaluation can describe the same LiDAR sites with several methods:

1. :func:`~interkey.query.detect_queries` -- keyframes, windows, accumulation, imprints,
   detection (LiDAR side, :mod:`interkey.lidar`);
2. :func:`~interkey.query.match_queries` -- describe each site and decide on its candidates
   (:class:`interkey.matching.match.Matcher`, which owns how a query is described);
3. :func:`localize_frames` -- eq. 8 for accepted matches, odometry in between
   (:mod:`interkey.pose`).

:func:`run` chains them. The per-window records (:class:`~interkey.query.QuerySite`,
:class:`~interkey.query.QueryRecord`) are defined with the first two stages in
:mod:`interkey.query`, the run's (:class:`RunResult`) here; the run folder they are written to is
:mod:`interkey.run_folder`.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import numpy as np

from .config import Config, LocalizeConfig, RegisterConfig
from .database.ikdb import Database
from .geo import SE2
from .lidar.accumulate import KeyframeCache
from .matching.match import Matcher
from .matching.verify import verifier_for
from .osm.read import read_map
from .pose import Fix, consistent_fixes, track
from .progress import ProgressFn
from .query import QueryRecord, QuerySite, iter_queries, match_queries, without_imprints
from .track.register import MapGeometry
from .track.tracker import Tracking, WindowScan, odometry_distance, track_registered
from .track.verify import Detection, verified_fixes
from .types import MapData, ScanSequence

log = logging.getLogger(__name__)


@dataclass(frozen=True, kw_only=True)
class RunResult:
    """Everything one localization run produced.

    * ``poses`` -- (N, 3) float64 x, y (metres, frame G), yaw (radians) per frame; NaN: none.
    * ``source`` -- (N,) int64 index of the query whose match produced each pose; -1: none.
    * ``non_finite_points`` -- points of the keyframe scans dropped for a non-finite coordinate.
    """

    queries: tuple[QueryRecord, ...]
    poses: np.ndarray
    source: np.ndarray
    method: str
    non_finite_points: int = 0


# ---------------------------------------------------------------------------------------------
# Stages
# ---------------------------------------------------------------------------------------------


def localize_frames(
    records: list[QueryRecord],
    T_O_L: np.ndarray,
    cfg: LocalizeConfig,
    *,
    tracking: Tracking | None = None,
    junctions_xy: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame global poses from the accepted queries (eq. 8); see :func:`interkey.pose.track`,
    or with ``tracking`` (:func:`tracking_for`) the fixes and every window's registration with the
    map fused (:func:`interkey.track.tracker.track_registered`). Which accepted matches become
    fixes is ``cfg.verification``'s check (``sequence`` judges each against the map's junctions
    ``junctions_xy``, (K, 2) metres in G). Returns (N, 3) poses (NaN: none) and (N,) the index of
    the producing query (-1: none)."""
    accepted = [
        Fix(query=r.index, centre=r.centre, available=r.available, T_G_Lc=r.T_G_Lc)
        for r in records
        if r.accepted and r.T_G_Lc is not None
    ]
    if cfg.verification == "sequence":
        fixes = verified_fixes(
            accepted,
            detections_of(records, T_O_L),
            T_O_L,
            np.zeros((0, 2)) if junctions_xy is None else junctions_xy,
            odometry_distance(T_O_L),
            cfg,
        )
    else:
        fixes = consistent_fixes(
            accepted,
            T_O_L,
            min_agreeing=cfg.min_agreeing,
            agree_m=cfg.agree_m,
            agree_rad=math.radians(cfg.agree_deg),
            memory=cfg.memory,
        )
    if tracking is not None:
        poses, src, stats = track_registered(fixes, T_O_L, tracking, causal=cfg.causal)
        log.debug("registration: %s", stats)
    else:
        poses, src = track(fixes, T_O_L, causal=cfg.causal)
    query_of = np.array([f.query for f in fixes] + [-1], dtype=np.int64)
    return poses, query_of[src]


def detections_of(records: Sequence[QueryRecord], T_O_L: np.ndarray) -> list[Detection]:
    """Every record's detected intersection, in the odometry frame O (for :mod:`interkey.track.verify`)."""
    return [
        Detection(
            query=r.index,
            centre=r.centre,
            available=r.available,
            xy_O=SE2.from_matrix(T_O_L[r.centre]).apply(np.asarray(r.detected, dtype=float).reshape(1, 2))[0],
        )
        for r in records
        if r.detected is not None
    ]


def tracking_for(
    sites: Sequence[QuerySite], geometry: MapGeometry | None, cfg: RegisterConfig
) -> Tracking | None:
    """The registration's inputs for a run over ``sites`` (those with points), or ``None`` (the
    paper's odometry between fixes) when ``register.enabled`` is off or no map geometry is at hand."""
    if not cfg.enabled or geometry is None:
        return None
    scans = tuple(
        WindowScan(centre=int(qs.window.centre), available=qs.available, points=qs.scan)
        for qs in sites
        if qs.scan is not None
    )
    return Tracking(geometry=geometry, scans=scans, cfg=cfg)


def wants_map_geometry(cfg: Config) -> bool:
    """Whether a run of ``cfg`` reads the map's geometry: the tracking (``register.enabled``), the
    geometric verification (``match.verify_geometry``) or the sequential verification
    (``localize.verification: sequence``) is on."""
    return cfg.register.enabled or cfg.match.verify_geometry or cfg.localize.verification == "sequence"


def map_geometry(data: MapData | None, db: Database, cfg: Config) -> MapGeometry | None:
    """The map of the tracking (``register.enabled``), the geometric verification
    (``match.verify_geometry``) and the sequential verification (``localize.verification:
    sequence``): ``data``, else the map the database was built from when that file is still there;
    ``None`` when no such feature is on, and (with a warning) when neither map is at hand."""
    if not wants_map_geometry(cfg):
        return None
    if data is None:
        found = db.map_inputs()
        if found is None:
            log.warning(
                "registration, geometric and sequential verification are off: the database's map %s "
                "is not at hand",
                db.source or "(unnamed)",
            )
            return None
        source, buildings = found
        db.check_map(source, buildings=buildings)
        data = read_map(source, buildings=buildings, projection=db.projection)
    return MapGeometry.build(data, cfg.register)


OFF_MAP_START_M = 1000.0
"""A georeferenced drive whose start lies farther than this from the database's map (the box of its
intersections), metres, is not on that map."""


def off_map_distance(seq: ScanSequence, db: Database) -> float | None:
    """How far, metres in frame G, the start of a georeferenced sequence (its ground truth's first
    pose, else W's origin) lies outside the box of the database's intersections; None where the
    sequence has no georeference or the database no intersection."""
    georef = getattr(seq, "georef", None)
    if georef is None or len(db.site_xy) == 0:
        return None
    gt = getattr(seq, "ground_truth", None)
    start = np.asarray(gt[:1] if gt is not None and len(gt) else np.eye(4)[None], dtype=float)
    xy = georef.poses_in(db.projection, start)[0, :2]
    lo, hi = np.nanmin(db.site_xy, axis=0), np.nanmax(db.site_xy, axis=0)
    return float(np.linalg.norm(np.maximum(0.0, np.maximum(lo - xy, xy - hi))))


def warn_if_off_map(seq: ScanSequence, db: Database) -> None:
    """Warn when a georeferenced sequence starts beyond :data:`OFF_MAP_START_M` of the database's
    map: a database of another map matches every query to some intersection, with confidence, and
    every such fix is false."""
    d = off_map_distance(seq, db)
    if d is not None and d > OFF_MAP_START_M:
        log.warning(
            "%s: its georeference puts the drive's start %.1f km from the map of %s: a database of "
            "another map? Every fix would be false",
            seq.name, d / 1000.0, db.source or "the database",
        )  # fmt: skip


def run(
    seq: ScanSequence,
    db: Database,
    cfg: Config,
    *,
    prior_xy: np.ndarray | None = None,
    progress: ProgressFn | None = None,
    map_data: MapData | None = None,
) -> RunResult:
    """The whole localization of one sequence against one database (``prior_xy``: see
    :func:`match_queries`; ``map_data``: the map the registration aligns with, by default the
    database's source file, :func:`map_geometry`). ``cfg``'s describe settings must be the
    database's (:class:`~interkey.matching.match.Matcher` refuses others, naming the keys)."""
    matcher = Matcher(db, cfg)
    warn_if_off_map(seq, db)
    geometry = map_geometry(map_data, db, cfg)
    cache = KeyframeCache(seq, cfg)
    verifier = verifier_for(matcher.method, geometry, cfg)
    sites: list[QuerySite] = []

    def detected() -> Iterator[QuerySite]:
        # Each window's site is matched as it is detected and kept without its imprints, so the
        # run's memory does not grow with the sequence (benchmarks/bench_memory.py).
        for qs in iter_queries(seq, cfg, progress=progress, cache=cache):
            yield qs
            sites.append(without_imprints(qs))

    records = match_queries(
        detected(), matcher, cfg.match, prior_xy=prior_xy, verifier=verifier, odometry=seq.odometry
    )
    tracking = tracking_for(sites, geometry, cfg.register)
    junctions = geometry.junctions if geometry is not None else None
    poses, source = localize_frames(
        records, seq.odometry, cfg.localize, tracking=tracking, junctions_xy=junctions
    )
    return RunResult(
        queries=tuple(records),
        poses=poses,
        source=source,
        method=db.method,
        non_finite_points=cache.non_finite_points,
    )
