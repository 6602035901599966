"""Landmark memory: the verified candidates of one intersection's earlier windows carried to its
next window (beyond the paper, ``match.landmark_memory``).

The keyframe windows overlap by all but one keyframe, so the vehicle sees one intersection in
several windows in a row, each a query of its own. The geometric verification
(:mod:`interkey.matching.verify`) judges each of them alone, and its fit of the true intersection
varies from window to window: a branch is seen in part, or buildings come into view as the car
drives through. One window may then rank a look-alike first, or not retrieve the true intersection
at all, where the window before had registered it with a clear fit.

So the queries are taken in their order, and each one's detection is grouped with those of earlier
windows into *landmarks*, as the sequential verification does
(:func:`~interkey.track.verify.landmarks_of`: detections within ``match.landmark_memory_m`` of each
other in the odometry frame O). A query's candidates are then the intersections it retrieved and
those its landmark's last ``match.landmark_memory`` windows registered, each at its best fit over
them (its own or an earlier window's), and re-ranked by it:

* an intersection that an earlier window registered is listed with that window's candidate (the
  map keypoint) and query keypoint, moved into this window's frame by the odometry between the
  two windows (a few metres of travel, whose drift is negligible), so that eq. 8 implies the pose
  that the fit was measured at;
* only what each window measured itself is remembered, so that a fit never outlives the window
  that measured it by more than ``match.landmark_memory`` queries;
* the decision is the geometric one (:func:`~interkey.matching.verify.geometric_decision`) on the
  merged candidates, and the window's own decision stands where the merged best is its own best.

It is causal: a query reads only windows made before it. The sequential verification of the fixes
(:mod:`interkey.track.verify`) still judges a fix by the *other* landmarks only, so that the
windows of one intersection never confirm each other.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..config import MatchConfig
from ..geo import SE2
from ..track.verify import Detection, landmarks_of
from ..types import Keypoint, Site
from .match import Candidate, SiteMatch
from .verify import geometric_decision, top_positions


@dataclass(frozen=True)
class Measured:
    """One intersection as one window registered it: the ``candidate`` (its ``fit`` set), the
    window's ``query`` number and the query keypoint that retrieved it, its pose ``T_O_K`` in the
    odometry frame O (the keypoint's pose in its site frame moved by the window's odometry)."""

    candidate: Candidate
    query: int
    keypoint: Keypoint
    T_O_K: SE2


def measured(match: SiteMatch, site: Site, T_O_Lc: SE2, query: int) -> list[Measured]:
    """The candidates of ``match`` that the verification tried (``fit`` set), with their query
    keypoints in the odometry frame O (``T_O_Lc``: the window's middle keyframe in O)."""
    out = []
    for cand, source in zip(match.candidates, match.sources, strict=True):
        if cand.fit is None:
            continue
        kp = match.keypoints[source]
        out.append(Measured(cand, query, kp, T_O_Lc @ site.T_ref_S @ kp.pose))
    return out


def best_per_intersection(entries: Sequence[Measured]) -> dict[int, Measured]:
    """Each intersection (``node_id``) of ``entries`` at its best fit; the latest window on ties."""
    best: dict[int, Measured] = {}
    for e in entries:
        held = best.get(e.candidate.node_id)
        fit = e.candidate.fit or 0.0
        if held is None or fit >= (held.candidate.fit or 0.0):
            best[e.candidate.node_id] = e
    return best


def merged(
    match: SiteMatch,
    site: Site,
    T_O_Lc: SE2,
    own: Sequence[Measured],
    earlier: Sequence[Measured],
    cfg: MatchConfig,
    threshold: int,
) -> SiteMatch:
    """``match`` (one query's verified candidates; ``own``: what it registered, :func:`measured`
    with ``T_O_Lc``) merged with ``earlier`` (what its landmark's earlier windows registered):
    every registered intersection at its best fit, best first, then the window's own untried
    candidates in their order; cut to ``cfg.top_n`` distinct intersections when
    ``cfg.distinct_candidates``. Carried candidates keep their map keypoint and bring their query
    keypoint, moved into this window's site frame and appended to ``keypoints`` (once per earlier
    keypoint). Decided again (module docstring); ``match`` itself when ``earlier`` is empty."""
    if not earlier or not match.candidates:
        return match
    best = best_per_intersection([*earlier, *own])
    own_source = {id(c): s for c, s in zip(match.candidates, match.sources, strict=True)}
    T_S_O = (T_O_Lc @ site.T_ref_S).inverse()
    keypoints = list(match.keypoints)
    carried: dict[tuple[int, int], int] = {}  # (window, keypoint) -> its position in keypoints
    entries: list[tuple[Candidate, int]] = []
    for e in sorted(best.values(), key=lambda e: -(e.candidate.fit or 0.0)):
        if id(e.candidate) in own_source:
            entries.append((e.candidate, own_source[id(e.candidate)]))
            continue
        key = (e.query, id(e.keypoint))
        if key not in carried:
            carried[key] = len(keypoints)
            keypoints.append(dataclasses.replace(e.keypoint, pose=T_S_O @ e.T_O_K))
        entries.append((e.candidate, carried[key]))
    entries += [
        (c, s)
        for c, s in zip(match.candidates, match.sources, strict=True)
        if c.fit is None and c.node_id not in best
    ]
    keep = top_positions(list(range(len(entries))), [c for c, _ in entries], cfg)
    entries = [entries[k] for k in keep]
    cands = tuple(dataclasses.replace(c, rank=rank) for rank, (c, _) in enumerate(entries, start=1))
    sources = tuple(s for _, s in entries)
    same_best = cands[0].node_id == match.candidates[0].node_id
    return dataclasses.replace(
        match,
        keypoint=keypoints[sources[0]],
        keypoints=tuple(keypoints),
        candidates=cands,
        sources=sources,
        accepted=geometric_decision(cands, threshold, cfg) or (match.accepted and same_best),
    )


def remember(
    sites: Sequence[Site | None],
    matches: Sequence[SiteMatch | None],
    queries: Sequence[int],
    centres: Sequence[int],
    T_O_L: np.ndarray,
    cfg: MatchConfig,
    threshold: int,
) -> list[SiteMatch | None]:
    """Every query's match merged with its landmark's earlier windows (:func:`merged`, module
    docstring), in the order given (the windows' order).

    ``sites`` and ``matches`` per query (``None``: nothing detected or matched), ``queries`` their
    numbers, ``centres`` their windows' middle keyframes, ``T_O_L`` (N, 4, 4) the odometry of every
    frame, ``threshold`` the method's decision threshold."""
    T_O_L = np.asarray(T_O_L, dtype=float)
    pose_O = [SE2.from_matrix(T_O_L[c]) for c in centres]
    dets = [
        Detection(query=q, centre=c, available=c, xy_O=T.apply(s.T_ref_S.apply(s.position))[0])
        for q, c, T, s in zip(queries, centres, pose_O, sites, strict=True)
        if s is not None
    ]
    labels = landmarks_of(dets, cfg.landmark_memory_m, cfg.landmark_memory)
    label_of = {d.query: int(lab) for d, lab in zip(dets, labels, strict=True)}
    held: dict[int, list[Measured]] = {}
    out: list[SiteMatch | None] = []
    for q, T, site, match in zip(queries, pose_O, sites, matches, strict=True):
        if site is None or match is None or not match.candidates:
            out.append(match)
            continue
        lab = label_of[q]
        earlier = [e for e in held.get(lab, []) if q - e.query <= cfg.landmark_memory]
        own = measured(match, site, T, q)
        out.append(merged(match, site, T, own, earlier, cfg, threshold))
        held[lab] = [*earlier, *own]
    return out
