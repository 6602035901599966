"""One keyframe window -> one query: the LiDAR site of each window and its match (Sec. III-B ..
III-D2), the records they produce, and the windows of chosen frames (``interkey query``).

1. :func:`detect_queries` -- keyframes, windows, accumulation, imprints, detection (LiDAR side,
   :mod:`interkey.lidar`);
2. :func:`match_queries` -- describe each site and decide on its candidates
   (:class:`interkey.matching.match.Matcher`, which owns how a query is described), with the
   geometric verification and the landmark memory where they are on.

:mod:`interkey.pipeline` chains them with the localization (eq. 8) and the tracking.
"""

from __future__ import annotations

import dataclasses
import itertools
import logging
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from .config import Config, MatchConfig
from .errors import InterkeyError, SequenceError
from .geo import SE2
from .lidar.accumulate import KeyframeCache, accumulate
from .lidar.detect import window_site
from .lidar.imprint import LidarImprints
from .lidar.keyframes import Window, sequence_keyframes, windows
from .matching.landmark_memory import remember
from .matching.match import Candidate, Matcher, SiteMatch
from .matching.verify import GeometricVerifier
from .pose import georeference
from .progress import ProgressFn
from .track.register import ScanPoints
from .types import ScanSequence, Site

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
    * ``accepted`` -- the best candidate passed the decision (:func:`interkey.matching.match.decide`).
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

    @property
    def matched(self) -> bool:
        """The window is a query: its detected site was described and candidates were retrieved
        (what Recall@TopN counts, :class:`WindowCounts`)."""
        return bool(self.candidates) and self.T_Lc_I is not None


@dataclass(frozen=True)
class WindowCounts:
    """The three counts of a run's records, one meaning per word (``docs/evaluation.md``):

    * ``windows`` -- keyframe windows processed (one :class:`QueryRecord` each);
    * ``detected`` -- windows in which a junction was detected (``detected`` is set);
    * ``queries`` -- detected windows that were matched (:attr:`QueryRecord.matched`): the
      records Recall@TopN counts.

    ``str()`` is the line that ``localize``, ``evaluate`` and ``demo`` print."""

    windows: int
    detected: int
    queries: int

    @classmethod
    def of(cls, records: Iterable[QueryRecord]) -> WindowCounts:
        """The counts of ``records`` (a run's, every window in order)."""
        rs = list(records)
        return cls(
            windows=len(rs),
            detected=sum(r.detected is not None for r in rs),
            queries=sum(r.matched for r in rs),
        )

    def __str__(self) -> str:
        return f"windows: {self.windows}, detected: {self.detected}, queries: {self.queries}"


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
    """Keyframe windows of ``seq`` and the intersection site detected in each (Sec. III-B): the
    list of :func:`iter_queries`.

    A sequence without any scan (:func:`~interkey.lidar.keyframes.sequence_keyframes`), or whose
    keyframe scans hold no finite point, is a :class:`~interkey.errors.SequenceError` (a run of it
    would be empty, not a result); points with a non-finite coordinate are dropped with a warning
    that counts them (``cache`` keeps the counts: :attr:`KeyframeCache.non_finite_points`)."""
    return list(iter_queries(seq, cfg, progress=progress, cache=cache))


def iter_queries(
    seq: ScanSequence,
    cfg: Config,
    *,
    progress: ProgressFn | None = None,
    cache: KeyframeCache | None = None,
) -> Iterator[QuerySite]:
    """:func:`detect_queries` one window at a time, for a consumer that matches each site as it
    comes and keeps no imprint (:func:`without_imprints`): a run's memory then does not grow
    with the sequence by two (M, M) imprints per detected window. The checks of
    :func:`detect_queries` are raised, and its warnings logged, when the last window is taken."""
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
    for i, win in enumerate(wins):
        imprints, site = window_site(accumulate(seq, win, cfg, cache=cache), cfg)
        reason = None if site is not None else "no intersection detected"
        scan = None
        if cfg.register.enabled or cfg.match.verify_geometry:
            scan = window_points(imprints, cfg)
        del imprints  # the site holds the two imprints it needs, not the window's others
        yield QuerySite(index=i, window=win, site=site, reason=reason, scan=scan)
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


_NO_IMPRINT = np.zeros((0, 0), dtype=bool)
_NO_IMPRINT.flags.writeable = False


def without_imprints(qs: QuerySite) -> QuerySite:
    """``qs`` with its site's road and building imprints dropped ((0, 0) arrays): what the
    records, the landmark memory and the tracking read of a site once it has been matched (its
    position and frame), without the 2 M^2 bytes of its imprints."""
    if qs.site is None:
        return qs
    return dataclasses.replace(qs, site=dataclasses.replace(qs.site, road=_NO_IMPRINT, building=_NO_IMPRINT))


def match_queries(
    sites: Iterable[QuerySite],
    matcher: Matcher,
    cfg: MatchConfig,
    *,
    prior_xy: np.ndarray | None = None,
    verifier: GeometricVerifier | None = None,
    odometry: np.ndarray | None = None,
) -> list[QueryRecord]:
    """Describe every detected site as ``matcher``'s database does, retrieve the top-N candidates
    and decide (:meth:`~interkey.matching.match.Matcher.site_matcher`; ``prior_xy``, (2,) metres in G,
    restricts the candidates to ``cfg.prior_radius_m`` around it); with ``verifier``
    (:func:`~interkey.matching.verify.verifier_for`) the candidates are re-ranked and decided by
    how well the window's points fit the map at each, and with ``odometry`` ((N, 4, 4) ``T_O_L``
    of every frame) and ``cfg.landmark_memory`` each window's also by what the earlier windows of
    the same intersection registered (:func:`~interkey.matching.landmark_memory.remember`)."""
    [records] = match_queries_by_method(
        sites, {"": (matcher, verifier)}, cfg, prior_xy=prior_xy, odometry=odometry
    ).values()
    return records


def match_queries_by_method(
    sites: Iterable[QuerySite],
    matchers: Mapping[str, tuple[Matcher, GeometricVerifier | None]],
    cfg: MatchConfig,
    *,
    prior_xy: np.ndarray | None = None,
    odometry: np.ndarray | None = None,
) -> dict[str, list[QueryRecord]]:
    """:func:`match_queries` of the same sites with several matchers (method name -> its matcher
    and verifier), site by site: each site is matched by every method in turn before the next,
    so that the methods share the work they have in common on it (the mitigation,
    :func:`interkey.methods.mitigated`) and a stream of sites is read once. The records of each
    method are those :func:`match_queries` gives it alone."""
    fns = {name: _site_matcher(m, cfg, prior_xy, v) for name, (m, v) in matchers.items()}
    kept: list[QuerySite] = []
    matched: dict[str, list[SiteMatch | None]] = {name: [] for name in fns}
    # One site at a time, kept without its imprints once matched (``sites`` may be a stream,
    # :func:`iter_queries`): what follows reads only the sites' positions and frames.
    for qs in sites:
        for name, match_site in fns.items():
            matched[name].append(match_site(qs.site, qs.scan) if qs.site is not None else None)
        kept.append(without_imprints(qs))
    return {
        name: _remembered(kept, matched[name], verifier, odometry, cfg)
        for name, (_, verifier) in matchers.items()
    }


def _remembered(
    kept: list[QuerySite],
    matches: list[SiteMatch | None],
    verifier: GeometricVerifier | None,
    odometry: np.ndarray | None,
    cfg: MatchConfig,
) -> list[QueryRecord]:
    """The records of one method's matches, each window's decision also weighed by what the
    earlier windows of the same intersection registered where ``cfg.landmark_memory`` asks."""
    if verifier is not None and odometry is not None and cfg.landmark_memory > 0:
        matches = remember(
            [qs.site for qs in kept],
            matches,
            [qs.index for qs in kept],
            [int(qs.window.centre) for qs in kept],
            odometry,
            cfg,
            verifier.threshold,
        )
    return [_record(qs, m) for qs, m in zip(kept, matches, strict=True)]


def _site_matcher(
    matcher: Matcher, cfg: MatchConfig, prior_xy: np.ndarray | None, verifier: GeometricVerifier | None
) -> Callable[[Site, ScanPoints | None], SiteMatch]:
    """Match one site (:meth:`~interkey.matching.match.Matcher.site_matcher`) and, with ``verifier``, verify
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
    """``cfg`` for one window of ``n_frames`` frames instead of ``keyframes.window`` keyframes,
    and the list of ``(key, old, new)`` it changed.

    The building persistence filter (``lidar.building_min_keyframes`` = k: a building pixel must
    be seen in k frames) is kept as it is, capped at the number of frames: with one or two frames
    it asks for one or two. An earlier rule asked for the same *share* of the frames (3 of 21 ->
    1 of 3); on the real KITTI windows and on the simulator at the same poses it made every
    method's true intersection farther (``docs/real_windows.md``, "The few-frames mode"), so
    nearly identical scans are no reason to trust a pixel only one of them shows."""
    min_kf = cfg.lidar.building_min_keyframes
    kept = max(1, min(min_kf, n_frames))
    if kept == min_kf:
        return cfg, []
    out = cfg.replace(lidar=dataclasses.replace(cfg.lidar, building_min_keyframes=kept))
    return out, [("lidar.building_min_keyframes", min_kf, kept)]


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
