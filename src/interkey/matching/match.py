"""Intersection matching (Sec. III-D): exact top-N retrieval of map keypoints by descriptor
distance, and the decisions taken on the candidates.

The paper organises the database "into a hash table"; what matters is exact Hamming retrieval, so
the matcher scans the whole database with XOR + popcount over 64-bit words in the database's
search layout (:class:`~interkey.database.search.SearchIndex`): every variant of a query -- its branch
orientations, Scan Context's sector shifts -- in one pass over memory, and with a prior only the
grid cells around it. A top-10 query of a million InterKey keypoints takes about as long as one
read of the descriptors (``benchmarks/bench_match.py``, which also times faiss
``IndexBinaryFlat``). Ties are broken by database index, so a ranking is deterministic. Scan
Context's sector shifts are searched with an exact pruning: the set cells per ring, which no shift
changes, bound the distance of every shift from below, and rows whose bound cannot rank are not
compared (:meth:`~interkey.database.search.SearchIndex.topk_bounded`).

The :class:`Matcher` is the one owner of how a query is described: it describes LiDAR sites with
the database's own method and describe settings (those stored in the database file), and refuses
a run configuration whose describe settings differ from them, since such descriptors are not
comparable. On the candidates it decides (:meth:`Matcher.site_matcher`): the best candidate
over all query orientations (:meth:`Matcher.query_keypoints`), accepted when its distance is within
the method's threshold (:func:`accept`, Sec. III-D2: tau^h for InterKey; each baseline has its
own, :func:`~interkey.methods.decision_threshold`) and, beyond the paper, when it is distinctive
(:func:`distinctive`). Beyond the paper too, a query's orientation can be refined
(``match.yaw_search_deg``, :func:`yaw_turns`): every orientation is also described turned by a
few degrees, so that a characteristic orientation that eq. 6 got a few degrees wrong (a branch
seen in part) no longer moves the imprint across the 5.6 degree cells of the outer ring; the best
distance over the turns counts, and the turn that gave it is the refined yaw of the fix. Every
method gets the same turns (Scan Context's below its 6 degree sectors, whose shifts it already
searches). Beyond the paper as well, the offset search (``match.building_shift_m``,
:func:`building_shifts`): the query is also described with its building imprint shifted a few
metres against its road imprint in several directions (OSM traces roads and buildings apart, and
a junction node sits metres off the real junction, so the map's buildings can lie displaced
against its road where the LiDAR sees them together); the best distance over the shifts counts,
and the keypoint keeps its pose (the road's refined point). Every method gets the same shifts.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import cached_property, partial

import numpy as np

from ..config import Config, MatchConfig
from ..database.ikdb import Database
from ..database.search import map_threads, nearest_features, segment_counts
from ..describe.orient import SymmetricPolicy
from ..errors import DatabaseError, InterkeyError
from ..geo import SE2
from ..methods import NO_SHIFT, decision_threshold, describe_settings_differences, get_method
from ..types import Keypoint, Site


@dataclass(frozen=True, eq=False, kw_only=True)
class Candidate:
    """One retrieved map keypoint.

    * ``rank`` -- 1 for the best candidate of a query.
    * ``index`` -- row of the keypoint in the database.
    * ``node_id`` -- OSM id of its intersection.
    * ``distance`` -- descriptor distance to the query (Hamming bits; the minimum over shifts for
      Scan Context).
    * ``xy`` -- (2,) float64 refined map intersection position, metres, frame G.
    * ``pose`` -- ``T_G_Y``: that position and the keypoint's orientation in G, turned by the
      method's relative yaw, so that it is the map pose of the query's keypoint frame (eq. 8 uses
      it with the query's ``T_Lc_I``).
    * ``fit`` -- share of the window's points that fit the map at the pose this candidate implies,
      in [0, 1] (:mod:`interkey.matching.verify`); ``None`` when it was not tried.
    """

    rank: int
    index: int
    node_id: int
    distance: int
    xy: np.ndarray
    pose: SE2
    fit: float | None = None


@dataclass(frozen=True, kw_only=True)
class SiteMatch:
    """What matching one query site gave.

    * ``keypoint`` -- the query keypoint (pose in the site's frame S) whose orientation produced
      the best candidate; ``None`` when the site gave no keypoint.
    * ``candidates`` -- the top-N map keypoints over all orientations, best first.
    * ``accepted`` -- the best candidate passed the decision (:func:`decide`).
    * ``reason`` -- why there is no keypoint or no candidate, else ``None``.
    * ``keypoints`` -- every query keypoint (one per orientation queried), ``keypoint`` among them.
    * ``sources`` -- for each candidate, the position in ``keypoints`` of the query keypoint that
      retrieved it.
    """

    keypoint: Keypoint | None = None
    candidates: tuple[Candidate, ...] = ()
    accepted: bool = False
    reason: str | None = None
    keypoints: tuple[Keypoint, ...] = ()
    sources: tuple[int, ...] = ()


def accept(candidate: Candidate, threshold: int) -> bool:
    """The decision of Sec. III-D2: accept when the distance is at most tau^h (``threshold``)."""
    return candidate.distance <= threshold


def distinctive(cands: tuple[Candidate, ...], ratio: float | None) -> bool:
    """The distinctiveness test (beyond the paper): the best distance is at most ``ratio`` times
    the best distance to ANOTHER intersection among the candidates (a symmetric intersection's
    other orientations do not count). True when ``ratio`` is None or no other intersection was
    retrieved."""
    if ratio is None:
        return True
    others = [c.distance for c in cands[1:] if c.node_id != cands[0].node_id]
    return not others or cands[0].distance <= ratio * min(others)


def first_per_intersection(node_ids: Sequence[int | None], n: int, *, after: int = 0) -> list[int]:
    """Positions, after the first ``after`` of ``node_ids`` (candidates best first), of the first
    candidate of each intersection not seen before, until ``n`` distinct intersections are
    listed (those first ``after`` counted). With ``after = 0``: a top-N of distinct
    intersections, each at its best-ranked keypoint."""
    seen = set(node_ids[:after])
    out: list[int] = []
    for i in range(after, len(node_ids)):
        if len(seen) >= n:
            break
        if node_ids[i] not in seen:
            seen.add(node_ids[i])
            out.append(i)
    return out


def yaw_turns(cfg: MatchConfig) -> tuple[float, ...]:
    """The turns (radians) of a query's orientation refinement: 0 first (it wins ties), then
    +-k/steps of ``cfg.yaw_search_deg`` for k = 1..``cfg.yaw_search_steps``; ``(0.0,)`` when the
    search is off (0 degrees, the paper)."""
    if cfg.yaw_search_deg <= 0:
        return (0.0,)
    step = math.radians(cfg.yaw_search_deg) / cfg.yaw_search_steps
    return (0.0, *(sign * k * step for k in range(1, cfg.yaw_search_steps + 1) for sign in (1.0, -1.0)))


def building_shifts(cfg: MatchConfig) -> tuple[tuple[float, float], ...]:
    """The shifts (dx, dy) metres, frame S, of a query's offset search: (0, 0) first (it wins
    ties), then ``cfg.building_shift_m`` in each of ``cfg.building_shift_directions`` directions
    evenly spaced from +x; ``((0.0, 0.0),)`` when the search is off (0 m, the paper)."""
    if cfg.building_shift_m <= 0:
        return NO_SHIFT
    n, r = cfg.building_shift_directions, cfg.building_shift_m
    ring = tuple((r * math.cos(2 * math.pi * k / n), r * math.sin(2 * math.pi * k / n)) for k in range(n))
    return (*NO_SHIFT, *ring)


def decide(cands: tuple[Candidate, ...], cfg: MatchConfig, *, threshold: int | None = None) -> bool:
    """Whether the best of ``cands`` (best first) is accepted: within the method's threshold
    (:func:`accept`; ``threshold``, default ``cfg.threshold`` = InterKey's tau^h) and distinctive
    (:func:`distinctive`, ``cfg.ratio``). False without candidates."""
    tau = cfg.threshold if threshold is None else threshold
    return bool(cands) and accept(cands[0], tau) and distinctive(cands, cfg.ratio)


class Matcher:
    """Exact top-N retrieval from one database; build once, query many times.

    The query method is the database's, configured with the database's stored configuration.
    ``cfg``, the run's configuration, is checked against it: where the sections that decide the
    method's descriptors (:attr:`~interkey.methods.DescriptorMethod.sections`) differ, a
    :class:`~interkey.errors.DatabaseError` names every differing key."""

    def __init__(self, db: Database, cfg: Config | None = None) -> None:
        self.db = db
        db_cfg = db.resolved_config()
        self.method = get_method(db.method, db_cfg)
        if cfg is not None:
            differ = describe_settings_differences(self.method, cfg, db_cfg)
            if differ:
                keys = "; ".join(f"{k} is {a!r} here but {b!r} in the database" for k, a, b in differ)
                raise DatabaseError(
                    f"{db.source}: the configuration would describe queries differently from the "
                    f"database ({keys}); use the database's settings or rebuild the database"
                )
        if self.method.nbytes != db.nbytes:
            raise DatabaseError(
                f"{db.source}: database descriptors have {db.nbytes} bytes, "
                f"the method makes {self.method.nbytes}"
            )
        self._search = db.search_index()
        match_cfg = (cfg if cfg is not None else db_cfg).match
        self._ring_key = self.method.name == "scan-context" and match_cfg.scan_context_search == "ring-key"
        self._candidates = match_cfg.ring_key_candidates
        self._ring_features: np.ndarray | None = None
        sc = db_cfg.baselines
        self._ring_lengths = np.full(sc.scan_context_rings, sc.scan_context_sectors)
        self._shift_bounded = self.method.name == "scan-context"

    def distances(self, bits: np.ndarray) -> np.ndarray:
        """(N,) int64 distance of ``bits`` (nbytes,) uint8 to every database keypoint (a plain
        method index; the queries do not use it)."""
        return self.method.index(self.db.bits).distances(bits)

    def query(
        self,
        bits: np.ndarray,
        *,
        top_n: int = 10,
        prior_xy: np.ndarray | None = None,
        prior_radius_m: float | None = None,
    ) -> list[Candidate]:
        """The ``top_n`` nearest keypoints to the query ``bits`` (nbytes,) uint8, best first.

        With ``prior_xy`` (2,) metres in G and ``prior_radius_m``, only keypoints within that
        distance of the prior are candidates (a rough GNSS or cellular fix); both or neither must
        be given. Fewer than ``top_n`` candidates come back when fewer exist."""
        q = np.asarray(bits, dtype=np.uint8).reshape(1, -1)
        return self.query_keypoints(q, top_n=top_n, prior_xy=prior_xy, prior_radius_m=prior_radius_m)[0]

    def query_keypoints(
        self,
        bits: np.ndarray,
        *,
        top_n: int = 10,
        prior_xy: np.ndarray | None = None,
        prior_radius_m: float | None = None,
        distinct: bool = False,
        fill: int = 0,
    ) -> tuple[list[Candidate], np.ndarray]:
        """The top-N over several query keypoints (rows of ``bits`` (K, nbytes) uint8, e.g. one
        per branch orientation) in one pass: every database row once, at its smallest distance to
        any of them; and (len,) int64 the query keypoint that gave each candidate (the first one
        on ties). With ``distinct``, N distinct intersections, each at its best keypoint (the
        database rows of the best ``top_n`` times the most keypoints of one intersection are
        ranked, which holds N intersections whenever the database has them). With ``fill`` (and
        not ``distinct``) the ``top_n`` keypoints are followed by the best keypoint of each further
        intersection until ``fill`` intersections are listed (a verification pool that must hold
        a top-``fill`` of distinct intersections). Other options as :meth:`query`."""
        if top_n < 1:
            raise InterkeyError(f"top_n must be at least 1, got {top_n}")
        q = np.asarray(bits, dtype=np.uint8)
        if q.ndim != 2 or q.shape[1] != self.db.nbytes or len(q) == 0:
            raise InterkeyError(
                f"query has shape {q.shape}, the database descriptors have {self.db.nbytes} bytes"
            )
        variants = self.method.variants(q)  # (K, V, nbytes)
        per = variants.shape[1]
        rows = self._rows_near(prior_xy, prior_radius_m)
        if self._ring_key:
            rows = self._preselect(q, rows)
        flat = variants.reshape(-1, q.shape[1])
        k = top_n * self.keypoints_per_intersection if distinct else top_n
        if fill and not distinct:
            k = max(k, fill * self.keypoints_per_intersection)
        if self._shift_bounded:
            # Scan Context: the sector shifts of one description move bits within their rings,
            # so the set cells per ring bound every shift's distance from below (exact pruning).
            keys = segment_counts(q, self._ring_lengths)
            idx, dist, var = self._search.topk_bounded(flat, k, per, keys, self._ring_keys(), rows)
        elif rows is None:
            idx, dist, var = self._search.topk(flat, k)
        else:
            idx, dist, var = self._search.topk_rows(flat, k, rows)
        nodes = self.db.node_id[idx].tolist()
        if distinct:
            keep = first_per_intersection(nodes, top_n)
        else:
            keep = list(range(min(top_n, len(idx))))
            if fill:
                keep += first_per_intersection(nodes, fill, after=len(keep))
        idx, dist, var = idx[keep], dist[keep], var[keep]
        return self._ranked_candidates(idx, dist, var % per), var // per

    @cached_property
    def keypoints_per_intersection(self) -> int:
        """The most database keypoints of one intersection (at least 1)."""
        if len(self.db.node_id) == 0:
            return 1
        return int(np.unique(np.asarray(self.db.node_id), return_counts=True)[1].max())

    def query_batch(
        self,
        bits: np.ndarray,
        *,
        top_n: int = 10,
        prior_xy: np.ndarray | None = None,
        prior_radius_m: float | None = None,
        threads: int | None = None,
    ) -> list[list[Candidate]]:
        """:meth:`query` for each row of ``bits`` (Q, nbytes) uint8; ``prior_xy`` is (2,) for all
        queries or (Q, 2) for one prior each; on ``threads`` threads when more than one."""
        q = np.asarray(bits, dtype=np.uint8).reshape(-1, self.db.nbytes)
        priors = None if prior_xy is None else np.broadcast_to(np.asarray(prior_xy, dtype=float), (len(q), 2))

        def one(k: int) -> list[Candidate]:
            prior = None if priors is None else priors[k]
            return self.query(q[k], top_n=top_n, prior_xy=prior, prior_radius_m=prior_radius_m)

        return map_threads(one, len(q), threads)  # type: ignore[return-value]

    def site_matcher(
        self, cfg: MatchConfig, *, prior_xy: np.ndarray | None = None, pool: int | None = None
    ) -> Callable[[Site], SiteMatch]:
        """Match one LiDAR site with the options of ``cfg``: described in every branch
        orientation or in the characteristic one only (``cfg.query_orientations``), each also
        turned by the orientation refinement's small turns (:func:`yaw_turns`) and with its
        buildings shifted by the offset search (:func:`building_shifts`), the top
        ``cfg.top_n`` over all of them, and the decision of :func:`decide`.

        ``prior_xy`` (2,) metres in G: a rough position (GNSS, cellular); it needs
        ``cfg.prior_radius_m``, and then only map keypoints within that radius are candidates.

        ``pool``: retrieve that many keypoints instead (a verification pool, every keypoint of an
        intersection kept), decided on them alone; with ``cfg.distinct_candidates`` they are
        followed by the best keypoint of further intersections until ``cfg.top_n`` distinct ones
        are listed, so that the verified top-N is full."""
        if prior_xy is not None and cfg.prior_radius_m is None:
            raise InterkeyError("a prior position needs match.prior_radius_m in the configuration")
        policy: SymmetricPolicy = (
            "every-branch" if cfg.query_orientations == "every-branch" else "smallest-angle"
        )
        radius = cfg.prior_radius_m if prior_xy is not None else None
        return partial(
            self._match_site,
            policy=policy,
            turns=yaw_turns(cfg),
            shifts=building_shifts(cfg),
            cfg=cfg,
            prior_xy=prior_xy,
            prior_radius_m=radius,
            pool=pool,
        )

    def _match_site(
        self,
        site: Site,
        *,
        policy: SymmetricPolicy,
        turns: tuple[float, ...],
        shifts: tuple[tuple[float, float], ...],
        cfg: MatchConfig,
        prior_xy: np.ndarray | None,
        prior_radius_m: float | None,
        pool: int | None = None,
    ) -> SiteMatch:
        desc = self.method.describe(site, symmetric_policy=policy, turns=turns, shifts=shifts)
        if not desc.ok:
            return SiteMatch(reason=desc.reason)
        bits = np.stack([kp.bits for kp in desc.keypoints])
        cands, which = self.query_keypoints(
            bits,
            top_n=cfg.top_n if pool is None else pool,
            prior_xy=prior_xy,
            prior_radius_m=prior_radius_m,
            distinct=cfg.distinct_candidates and pool is None,
            fill=cfg.top_n if pool is not None and cfg.distinct_candidates else 0,
        )
        if not cands:
            return SiteMatch(
                keypoint=desc.keypoints[0], keypoints=desc.keypoints, reason="no map keypoint in range"
            )
        best = tuple(cands)
        threshold = decision_threshold(self.method, cfg)
        accepted = decide(best if pool is None else best[:pool], cfg, threshold=threshold)
        kp = desc.keypoints[int(which[0])]
        return SiteMatch(
            keypoint=kp,
            keypoints=desc.keypoints,
            candidates=best,
            accepted=accepted,
            sources=tuple(int(w) for w in which),
        )

    def _rows_near(self, prior_xy: np.ndarray | None, radius: float | None) -> np.ndarray | None:
        """Physical positions of the keypoints within ``radius`` of ``prior_xy`` (None: all)."""
        if prior_xy is None and radius is None:
            return None
        if prior_xy is None or radius is None:
            raise InterkeyError("prior_xy and prior_radius_m must be given together")
        return self._search.rows_near(np.asarray(prior_xy, dtype=float).reshape(2), float(radius))

    def _preselect(self, queries: np.ndarray, rows: np.ndarray | None) -> np.ndarray:
        """Scan Context's first stage: the physical positions of the ``ring_key_candidates``
        keypoints whose ring keys (set cells per ring, rotation invariant) are nearest to a query's
        (squared L2), for each query keypoint, among ``rows`` when given."""
        keys = segment_counts(queries, self._ring_lengths)
        features = self._ring_keys()
        chosen = [
            nearest_features(features, key, self._candidates, self._search.perm, positions=rows)
            for key in keys
        ]
        return np.unique(np.concatenate(chosen))

    def _ring_keys(self) -> np.ndarray:
        """(N, rings) uint16 Scan Context ring keys of the database (set cells per ring), in the
        search index's physical order; made on first use."""
        if self._ring_features is None:
            features = segment_counts(self.db.bits, self._ring_lengths)
            self._ring_features = np.ascontiguousarray(features[self._search.perm])
        return self._ring_features

    def _ranked_candidates(self, idx: np.ndarray, dist: np.ndarray, variant: np.ndarray) -> list[Candidate]:
        """The candidates of database rows ``idx`` (n,) int64 at distances ``dist`` (n,), best
        first, each found by the variant ``variant`` (n,) of its query keypoint. The rows' arrays
        are gathered once (from a memory-mapped database, an element at a time costs more than
        the search itself)."""
        rows = np.asarray(idx, dtype=np.int64)
        yaws = np.asarray(self.db.yaw[rows], dtype=np.float64).tolist()
        xys = np.array(self.db.xy[rows], dtype=np.float64).reshape(-1, 2)
        nodes = np.asarray(self.db.node_id[rows]).tolist()
        out = []
        for rank, (i, d, v, yaw0, node, xy) in enumerate(
            zip(
                rows.tolist(),
                np.asarray(dist).tolist(),
                np.asarray(variant).tolist(),
                yaws,
                nodes,
                xys,
                strict=True,
            ),
            start=1,
        ):
            yaw = (yaw0 + self.method.variant_yaw(v) + math.pi) % (2.0 * math.pi) - math.pi
            out.append(
                Candidate(
                    rank=rank,
                    index=i,
                    node_id=node,
                    distance=d,
                    xy=xy,
                    pose=SE2(xy[0].item(), xy[1].item(), yaw),
                )
            )
        return out
