"""The localization job: one orchestrator that owns the loop over keyframe windows
(Sec. III-B .. III-D) and nothing else.

The work is split so that an evaluation can describe the same LiDAR sites with several methods:

1. :func:`detect_queries` -- keyframes, windows, accumulation, imprints, detection (LiDAR side,
   :mod:`interkey.lidar`);
2. :func:`match_queries` -- describe each site and decide on its candidates
   (:class:`interkey.match.Matcher`, which owns how a query is described);
3. :func:`localize_frames` -- eq. 8 for accepted matches, odometry in between
   (:mod:`interkey.localize`).

:func:`run` chains them. The records the loop produces (:class:`QuerySite`, :class:`QueryRecord`,
:class:`RunResult`) are defined here; the run folder they are written to is
:mod:`interkey.run_folder`.
"""

from __future__ import annotations

import dataclasses
import itertools
import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .config import Config, LocalizeConfig, MatchConfig, RegisterConfig
from .database import Database
from .errors import InterkeyError, SequenceError
from .geo import SE2
from .landmark_memory import remember
from .lidar.accumulate import KeyframeCache, accumulate
from .lidar.detect import window_site
from .lidar.imprint import LidarImprints
from .lidar.keyframes import Window, sequence_keyframes, windows
from .localize import Fix, consistent_fixes, georeference, track
from .match import Candidate, Matcher, SiteMatch
from .osm.read import read_map
from .progress import ProgressFn
from .track.register import MapGeometry, ScanPoints
from .track.tracker import Tracking, WindowScan, odometry_distance, track_registered
from .track.verify import Detection, verified_fixes
from .types import MapData, ScanSequence, Site
from .verify_geometry import GeometricVerifier, verifier_for

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class QuerySite:
    """One keyframe window and the intersection site the LiDAR side found in it.

    ``site`` is ``None`` when no intersection was detected; ``reason`` then says why. ``scan``
    holds the window's thinned centreline and building points for the registration between
    intersections (``register.enabled``; ``None`` otherwise)."""

    index: int
    window: Window
    site: Site | None
    reason: str | None = None
    scan: ScanPoints | None = None

    @property
    def available(self) -> int:
        """First frame at which the query can be made online (the window's last keyframe)."""
        return int(self.window.frames[-1])


@dataclass(frozen=True, kw_only=True)
class QueryRecord:
    """The outcome of one query (built with keywords; the optional fields default to "nothing").

    * ``index``, ``centre``, ``available`` -- the query's number, its window's middle keyframe
      L_c and the first frame at which it can be made online.
    * ``detected`` -- (2,) metres in L_c: the detected intersection point (None: nothing found).
    * ``T_Lc_I`` -- the query keypoint's pose (refined point + characteristic orientation) in L_c.
    * ``symmetric`` -- the query keypoint was judged symmetric (eq. 6).
    * ``candidates`` -- top-N map keypoints, best first.
    * ``accepted`` -- the best candidate passed the decision (:func:`interkey.match.decide`).
    * ``T_G_Lc`` -- the vehicle pose at L_c implied by the best candidate (eq. 8), or None.
    * ``reason`` -- why there is no keypoint or no candidate (detection, description or
      retrieval failed), else None.
    """

    index: int
    centre: int
    available: int
    detected: np.ndarray | None = None
    T_Lc_I: SE2 | None = None
    symmetric: bool = False
    candidates: tuple[Candidate, ...] = ()
    accepted: bool = False
    T_G_Lc: SE2 | None = None
    reason: str | None = None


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


def window_points(imprints: LidarImprints, cfg: Config) -> ScanPoints:
    """The window's centreline and building points (frame L_c, thinned by ``register``) that the
    registration and the geometric verification align with the map."""
    return ScanPoints.from_imprints(imprints.skeleton, imprints.building, imprints.resolution, cfg.register)


def detect_queries(
    seq: ScanSequence,
    cfg: Config,
    *,
    progress: ProgressFn | None = None,
    cache: KeyframeCache | None = None,
) -> list[QuerySite]:
    """Keyframe windows of ``seq`` and the intersection site detected in each (Sec. III-B).

    A sequence without any scan (:func:`~interkey.lidar.keyframes.sequence_keyframes`), or whose
    keyframe scans hold no finite point, is a :class:`~interkey.errors.SequenceError` (a run of it
    would be empty, not a result); points with a non-finite coordinate are dropped with a warning
    that counts them (``cache`` keeps the counts: :attr:`KeyframeCache.non_finite_points`)."""
    where = getattr(seq, "path", None) or seq.name
    keyframes = sequence_keyframes(seq, cfg.keyframes)
    wins = windows(keyframes, cfg.keyframes)
    if not wins:
        log.warning(
            "%s: %d keyframes, fewer than the %d of one query window (keyframes.window): no queries",
            where,
            len(keyframes),
            cfg.keyframes.window,
        )
    cache = cache if cache is not None else KeyframeCache(seq, cfg)
    out: list[QuerySite] = []
    for i, win in enumerate(wins):
        imprints, site = window_site(accumulate(seq, win, cfg, cache=cache), cfg)
        reason = None if site is not None else "no intersection detected"
        scan = None
        if cfg.register.enabled or cfg.match.verify_geometry:
            scan = window_points(imprints, cfg)
        out.append(QuerySite(index=i, window=win, site=site, reason=reason, scan=scan))
        if progress is not None:
            progress(i + 1, len(wins))
    if cache.misses and cache.finite_points == 0:
        raise SequenceError(
            f"{where}: none of the {cache.misses} keyframe scans read holds a point with finite coordinates"
        )
    if cache.non_finite_points:
        log.warning(
            "%s: dropped %d points with non-finite coordinates (NaN or infinite) from the %d "
            "keyframe scans read",
            where,
            cache.non_finite_points,
            cache.misses,
        )
    return out


def match_queries(
    sites: list[QuerySite],
    matcher: Matcher,
    cfg: MatchConfig,
    *,
    prior_xy: np.ndarray | None = None,
    verifier: GeometricVerifier | None = None,
    odometry: np.ndarray | None = None,
) -> list[QueryRecord]:
    """Describe every detected site as ``matcher``'s database does, retrieve the top-N candidates
    and decide (:meth:`~interkey.match.Matcher.site_matcher`; ``prior_xy``, (2,) metres in G,
    restricts the candidates to ``cfg.prior_radius_m`` around it); with ``verifier``
    (:func:`~interkey.verify_geometry.verifier_for`) the candidates are re-ranked and decided by
    how well the window's points fit the map at each, and with ``odometry`` ((N, 4, 4) ``T_O_L``
    of every frame) and ``cfg.landmark_memory`` each window's also by what the earlier windows of
    the same intersection registered (:func:`~interkey.landmark_memory.remember`)."""
    match_site = _site_matcher(matcher, cfg, prior_xy, verifier)
    matches = [match_site(qs.site, qs.scan) if qs.site is not None else None for qs in sites]
    if verifier is not None and odometry is not None and cfg.landmark_memory > 0:
        matches = remember(
            [qs.site for qs in sites],
            matches,
            [qs.index for qs in sites],
            [int(qs.window.centre) for qs in sites],
            odometry,
            cfg,
            verifier.threshold,
        )
    return [_record(qs, m) for qs, m in zip(sites, matches, strict=True)]


def _site_matcher(
    matcher: Matcher, cfg: MatchConfig, prior_xy: np.ndarray | None, verifier: GeometricVerifier | None
) -> Callable[[Site, ScanPoints | None], SiteMatch]:
    """Match one site (:meth:`~interkey.match.Matcher.site_matcher`) and, with ``verifier``, verify
    its candidates with the window's points; the verifier tries a pool of ``cfg.verify_pool``
    candidates and keeps the best ``cfg.top_n``."""
    if verifier is None:
        plain = matcher.site_matcher(cfg, prior_xy=prior_xy)
        return lambda site, _scan: plain(site)
    # The pool keeps every keypoint: an intersection's other orientations imply other poses, and
    # the verifier registers the one of best rough fit; it makes the top-N distinct itself.
    pooled = matcher.site_matcher(cfg, prior_xy=prior_xy, pool=verifier.pool)
    return lambda site, scan: verifier(site, pooled(site), scan)


def _record(qs: QuerySite, match: SiteMatch | None) -> QueryRecord:
    """The record of one query: its window, and where a site was detected, its match."""
    where = {"index": qs.index, "centre": int(qs.window.centre), "available": qs.available}
    if qs.site is None or match is None:
        return QueryRecord(**where, reason=qs.reason)
    detected = qs.site.T_ref_S.apply(qs.site.position)[0]
    if match.keypoint is None:
        return QueryRecord(**where, detected=detected, reason=match.reason)
    T_Lc_I = qs.site.T_ref_S @ match.keypoint.pose
    return QueryRecord(
        **where,
        detected=detected,
        T_Lc_I=T_Lc_I,
        symmetric=match.keypoint.symmetric,
        candidates=match.candidates,
        accepted=match.accepted,
        T_G_Lc=georeference(match.candidates[0].pose, T_Lc_I) if match.candidates else None,
        reason=match.reason,
    )


def localize_frames(
    records: list[QueryRecord],
    T_O_L: np.ndarray,
    cfg: LocalizeConfig,
    *,
    tracking: Tracking | None = None,
    junctions_xy: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame global poses from the accepted queries (eq. 8); see :func:`interkey.localize.track`,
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
        source = Path(db.source) if db.source else None
        if source is None or not source.is_file():
            log.warning(
                "registration, geometric and sequential verification are off: the database's map %s "
                "is not at hand",
                db.source or "(unnamed)",
            )
            return None
        data = read_map(source, projection=db.projection)
    return MapGeometry.build(data, cfg.register)


# ---------------------------------------------------------------------------------------------
# One window of chosen frames (``interkey query``)
# ---------------------------------------------------------------------------------------------


def frames_window(frames: Sequence[int]) -> Window:
    """One window made of the given frame indices (increasing, distinct), centred on the middle
    one (for an even count, the later of the two middle frames)."""
    f = tuple(int(k) for k in frames)
    if not f:
        raise InterkeyError("a window needs at least one frame")
    if any(b <= a for a, b in itertools.pairwise(f)):
        raise InterkeyError(f"frames must be distinct and increasing, got {', '.join(map(str, f))}")
    return Window(centre=f[len(f) // 2], frames=f, index=0)


def few_frames_config(cfg: Config, n_frames: int) -> tuple[Config, list[tuple[str, object, object]]]:
    """``cfg`` relaxed for one window of ``n_frames`` frames instead of ``keyframes.window``
    keyframes, and the list of ``(key, old, new)`` it changed.

    The building persistence filter asks for ``lidar.building_min_keyframes`` of K keyframes;
    with fewer frames it asks for the same share of them, rounded, at least 1 (3 of 21 -> 1 of
    3): a pixel that three nearly identical scans agree on is no more trustworthy than one that
    one of them shows."""
    k = cfg.keyframes.window
    min_kf = cfg.lidar.building_min_keyframes
    relaxed = max(1, min(min_kf, round(min_kf * n_frames / k))) if n_frames < k else min_kf
    if relaxed == min_kf:
        return cfg, []
    out = cfg.replace(lidar=dataclasses.replace(cfg.lidar, building_min_keyframes=relaxed))
    return out, [("lidar.building_min_keyframes", min_kf, relaxed)]


@dataclass(frozen=True)
class WindowQuery:
    """One window's query (:func:`query_window`): its site, the match and the record.

    ``match`` is ``None`` when nothing was detected."""

    site: QuerySite
    match: SiteMatch | None
    record: QueryRecord


def query_window(
    seq: ScanSequence,
    window: Window,
    matcher: Matcher,
    cfg: Config,
    *,
    prior_xy: np.ndarray | None = None,
    verifier: GeometricVerifier | None = None,
) -> WindowQuery:
    """Accumulate, detect, describe and match one window (Sec. III-B .. III-D; ``prior_xy`` and
    ``verifier``: see :func:`match_queries`)."""
    imprints, site = window_site(accumulate(seq, window, cfg), cfg)
    scan = None
    if verifier is not None:
        scan = window_points(imprints, cfg)
    qs = QuerySite(
        index=window.index,
        window=window,
        site=site,
        reason=None if site is not None else "no intersection detected",
        scan=scan,
    )
    match_site = _site_matcher(matcher, cfg.match, prior_xy, verifier)
    match = match_site(site, scan) if site is not None else None
    return WindowQuery(site=qs, match=match, record=_record(qs, match))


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
    database's (:class:`~interkey.match.Matcher` refuses others, naming the keys)."""
    matcher = Matcher(db, cfg)
    geometry = map_geometry(map_data, db, cfg)
    cache = KeyframeCache(seq, cfg)
    sites = detect_queries(seq, cfg, progress=progress, cache=cache)
    verifier = verifier_for(matcher.method, geometry, cfg)
    records = match_queries(
        sites, matcher, cfg.match, prior_xy=prior_xy, verifier=verifier, odometry=seq.odometry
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
