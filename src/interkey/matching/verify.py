"""Geometric verification of a query's candidates (beyond the paper, ``match.verify_geometry``).

The descriptor compares 288 coarse cells, so map intersections of the same shape (two straight
streets crossing, buildings at the corners) can be as near to a query as its own intersection:
the true one is then second or fifth among the top-N. Each candidate implies a vehicle pose
(eq. 8), and at that pose the window's road centreline and building points (the registration's
:class:`~interkey.track.register.ScanPoints`, frame L_c) either lie on the map's centrelines and
building outlines or they do not; a look-alike 200 m away fits the 288 cells but not the metres.

So the matcher retrieves a pool of ``match.verify_pool`` candidates; a rough fit at each implied
pose as it is (:func:`rough_fits`, one compiled pass) picks the
``match.verify_registrations`` intersections worth trying, one candidate each
(:func:`registration_picks`), and each of those is tried by the registration
(:func:`~interkey.track.register.register`, a point-to-line ICP from the implied pose, which
absorbs the metre and the few degrees a fix is off): its *fit* is the share of the window's
points within ``register.inlier_m`` of the map after it (whatever the registration's own verdict
on the correction). The candidates are re-ranked, the tried ones by fit, the untried after them
in the descriptor's order, and the decision on the new best replaces the descriptor's ratio test
by a geometric one (:func:`geometric_decision`): its descriptor distance within the method's
threshold, its fit at least ``match.verify_min_share`` and at least ``match.verify_margin`` above
the fit of every other intersection tried; with ``match.verify_fallback`` the descriptor's own
decision also stands where the re-ranking kept its best first (:func:`kept_descriptor_fix`: on
repeated blocks the margin would refuse it). Every descriptor method gets the same verification.

Frames: candidate poses and the map geometry are in G (metres); the scan points in L_c.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..config import Config, MatchConfig, RegisterConfig
from ..geo import SE2
from ..methods import DescriptorMethod, decision_threshold
from ..pose import georeference
from ..track.nearest import near_counts
from ..track.register import MapGeometry, ScanPoints, register
from ..types import Site
from .match import Candidate, SiteMatch, first_per_intersection


def implied_poses(site: Site, match: SiteMatch) -> list[SE2]:
    """``T_G_Lc`` (eq. 8) that each candidate of ``match`` implies: ``pose_k @ T_Lc_I_k^-1`` with
    the query keypoint that retrieved it (``match.sources[k]``: each branch orientation and turn
    is its own keypoint)."""
    return [
        georeference(cand.pose, site.T_ref_S @ match.keypoints[source].pose)
        for cand, source in zip(match.candidates, match.sources, strict=True)
    ]


ROUGH_STRIDE = 4
"""The rough fit reads every 4th point of each class (one per ≈ 4 m of centreline or wall): it only
chooses which candidates to register."""

FIT_STRIDE = 2
"""A candidate's registration reads every 2nd point of each class (one per ≈ 2 m): the fit is a
share, which half the points estimate about as well, at half the time of the tracking's
registration."""


def _every(scan: ScanPoints, stride: int) -> ScanPoints:
    """Every ``stride``-th point of each class of ``scan``."""
    return ScanPoints(road=scan.road[::stride], building=scan.building[::stride])


def rough_fits(scan: ScanPoints, geometry: MapGeometry, poses: list[SE2], gate_m: float) -> np.ndarray:
    """(P,) float64: for each pose ``T_G_Lc`` of ``poses``, the share of ``scan``'s points (every
    :data:`ROUGH_STRIDE`-th of each class) within ``gate_m`` of the map's lines of their class at
    that pose as it is (no alignment); it chooses the candidates worth registering. One compiled
    call per class over the points of every pose."""
    few = _every(scan, ROUGH_STRIDE)
    total = len(few.road) + len(few.building)
    near = np.zeros(len(poses))
    if total == 0 or not poses:
        return near
    xyyaw = np.array([(T.x, T.y, T.yaw) for T in poses], dtype=np.float64)
    for pts, lines in ((few.road, geometry.roads), (few.building, geometry.buildings)):
        if len(pts) and len(lines):
            idx = lines.index
            near += near_counts(np.asarray(pts, np.float64), xyyaw, gate_m**2, idx.arrays)
    return near / total


def registration_picks(rough: np.ndarray, node_ids: list[int | None], registrations: int) -> list[int]:
    """Candidate positions to register: in order of best ``rough`` fit (the descriptor's order on
    ties), the first candidate of each intersection (``node_ids``), until ``registrations``
    intersections are picked. One intersection's keypoints (its branch orientations, each turned
    by the orientation refinement) often fill the whole top of the pool: registering only them
    would leave no rival fit, and :func:`geometric_decision`'s margin over "every other
    intersection tried" would pass on a look-alike that nothing was compared with."""
    picked: list[int] = []
    seen: set[int | None] = set()
    for i in sorted(range(len(rough)), key=lambda i: (-rough[i], i)):
        if len(picked) == registrations:
            break
        if node_ids[i] is not None and node_ids[i] in seen:
            continue
        seen.add(node_ids[i])
        picked.append(i)
    return picked


def candidate_fits(
    site: Site,
    match: SiteMatch,
    scan: ScanPoints,
    geometry: MapGeometry,
    cfg: RegisterConfig,
    registrations: int,
    pool: int | None = None,
) -> list[float | None]:
    """The fit of each candidate of ``match``, in its order: for the candidates of
    :func:`registration_picks` (``registrations`` intersections of best :func:`rough_fits`, gate
    ``cfg.max_distance_m``), the share of ``scan``'s points within ``cfg.inlier_m`` of the map
    after a registration from the implied pose (every :data:`FIT_STRIDE`-th point), in [0, 1];
    ``None`` for the others (not tried). Only the first ``pool`` candidates are tried (every one
    when ``None``): those after them fill the distinct top-N
    (:meth:`~interkey.matching.match.Matcher.site_matcher`)."""
    poses = implied_poses(site, match)
    rough = rough_fits(scan, geometry, poses[:pool], cfg.max_distance_m)
    tried = registration_picks(rough, [c.node_id for c in match.candidates[:pool]], registrations)
    fits: list[float | None] = [None] * len(poses)
    half = _every(scan, FIT_STRIDE)
    for i in tried:
        fits[i] = register(half, geometry, poses[i], cfg).inlier_share
    return fits


def fit_order(fits: list[float | None]) -> list[int]:
    """Candidate positions, best fit first, the untried ones (``None``) after every tried one;
    the descriptor's order (position) breaks ties and orders the untried."""
    return sorted(range(len(fits)), key=lambda i: (fits[i] is None, -(fits[i] or 0.0), i))


def geometric_decision(cands: tuple[Candidate, ...], threshold: int, cfg: MatchConfig) -> bool:
    """Whether the best of ``cands`` (re-ranked, best fit first) is accepted: distance at most
    ``threshold`` (the method's tau), fit at least ``cfg.verify_min_share``, and at least
    ``cfg.verify_margin`` above the best fit of another intersection among the candidates (0 when
    none was tried). False without candidates or when the best was not tried."""
    if not cands or cands[0].fit is None:
        return False
    best = cands[0]
    rival = max((c.fit for c in cands[1:] if c.node_id != best.node_id and c.fit is not None), default=0.0)
    return (
        best.distance <= threshold
        and best.fit >= cfg.verify_min_share
        and best.fit - rival >= cfg.verify_margin
    )


def kept_descriptor_fix(match: SiteMatch, order: list[int]) -> bool:
    """Whether the descriptor's own decision accepted ``match`` (its threshold and ratio test) and
    the re-ranking ``order`` (candidate positions, best fit first) kept its best first; the best
    was then tried and fits the map best of those tried. On repeated blocks a look-alike fits as
    well as the true junction and :func:`geometric_decision`'s margin refuses a fix the ranking
    did not change (``match.verify_fallback``)."""
    return bool(match.accepted and match.candidates and order and order[0] == 0)


@dataclass(frozen=True)
class GeometricVerifier:
    """Re-ranks and decides one query's candidates against the map (module docstring).

    ``threshold``: the descriptor method's decision threshold
    (:func:`~interkey.methods.decision_threshold`)."""

    geometry: MapGeometry
    register_cfg: RegisterConfig
    match_cfg: MatchConfig
    threshold: int

    @property
    def pool(self) -> int:
        """Candidates the query retrieves for the verifier: ``verify_pool``, at least ``top_n``."""
        return max(self.match_cfg.top_n, self.match_cfg.verify_pool)

    def __call__(self, site: Site, match: SiteMatch, scan: ScanPoints | None) -> SiteMatch:
        """``match`` re-ranked by fit (each candidate with its :attr:`~interkey.matching.match.Candidate.fit`)
        and cut to ``match.top_n`` (distinct intersections with ``match.distinct_candidates``: the
        pool keeps every keypoint), ranks renumbered, the keypoint that retrieved the new best its
        keypoint, and the geometric decision; without points or candidates only cut so."""
        if scan is None or not match.candidates:
            return _cut(match, self.match_cfg)
        registrations = self.match_cfg.verify_registrations
        fits = candidate_fits(site, match, scan, self.geometry, self.register_cfg, registrations, self.pool)
        order = top_positions(fit_order(fits), match.candidates, self.match_cfg)
        cands = tuple(
            dataclasses.replace(match.candidates[i], rank=rank, fit=fits[i])
            for rank, i in enumerate(order, start=1)
        )
        sources = tuple(match.sources[i] for i in order)
        return dataclasses.replace(
            match,
            keypoint=match.keypoints[sources[0]],
            candidates=cands,
            sources=sources,
            accepted=geometric_decision(cands, self.threshold, self.match_cfg)
            or (self.match_cfg.verify_fallback and kept_descriptor_fix(match, order)),
        )


def top_positions(order: list[int], cands: Sequence[Candidate], cfg: MatchConfig) -> list[int]:
    """The first ``cfg.top_n`` of the candidate positions ``order`` (best first) into ``cands``;
    with ``cfg.distinct_candidates`` the first of each intersection only (the verifier's cut and
    the landmark memory's)."""
    if not cfg.distinct_candidates:
        return order[: cfg.top_n]
    keep = first_per_intersection([cands[i].node_id for i in order], cfg.top_n)
    return [order[k] for k in keep]


def _cut(match: SiteMatch, cfg: MatchConfig) -> SiteMatch:
    """``match`` with its first ``cfg.top_n`` candidates (distinct intersections with
    ``cfg.distinct_candidates``); itself when nothing is cut."""
    keep = top_positions(list(range(len(match.candidates))), match.candidates, cfg)
    if len(keep) == len(match.candidates):
        return match
    return dataclasses.replace(
        match,
        candidates=tuple(
            dataclasses.replace(match.candidates[i], rank=rank) for rank, i in enumerate(keep, start=1)
        ),
        sources=tuple(match.sources[i] for i in keep),
    )


def verifier_for(
    method: DescriptorMethod | str, geometry: MapGeometry | None, cfg: Config
) -> GeometricVerifier | None:
    """The verifier of ``method``'s candidates (its own decision threshold), or ``None`` when
    ``match.verify_geometry`` is off or no map geometry is at hand."""
    if not cfg.match.verify_geometry or geometry is None:
        return None
    return GeometricVerifier(
        geometry=geometry,
        register_cfg=cfg.register,
        match_cfg=cfg.match,
        threshold=decision_threshold(method, cfg.match),
    )
