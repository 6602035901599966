"""Sequential verification of the fixes over the intersections seen along the drive (beyond the
paper, ``localize.verification: sequence``).

A window sees an intersection for many windows in a row (the windows overlap by all but one
keyframe), so the pairwise check of :func:`interkey.pose.consistent_fixes` is often passed by
one intersection seen twice: a repeated block pattern, matched to the wrong block, then agrees
with itself. Here the detections are grouped into *landmarks*, one per physical intersection
(detections within ``localize.landmark_m`` of each other in the odometry frame O, in nearby
windows), and an accepted match is judged by what its alignment ``A = T_G_O`` says about the
*other* landmarks of the last ``localize.memory_m`` metres of travel:

* ``hit`` -- an accepted match of that landmark implies the same alignment (it places the
  vehicle within the gate and ``localize.agree_deg``);
* ``junction`` -- no match agrees, but a junction of the road graph lies within the gate where
  ``A`` puts the landmark;
* ``miss`` -- the map has no junction there: the alignment says the car saw an intersection in
  the middle of a block.

The gate is ``localize.agree_m`` plus ``localize.gate_per_m`` per metre of odometry between the
two windows (drift). A match becomes a fix when at least ``localize.min_hits`` other landmarks
are hits and at most ``localize.max_miss_share`` of the landmarks judged are misses. It is
causal: only what was available at the match's own ``available`` frame is used.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from ..config import LocalizeConfig
from ..geo import SE2
from ..pose import Fix

HIT, JUNCTION, MISS = "hit", "junction", "miss"


@dataclass(frozen=True)
class Detection:
    """One window's detected intersection: its ``query`` index, window ``centre`` frame, the
    frame it is ``available`` from and its position ``xy_O`` (2,) metres in the odometry frame O."""

    query: int
    centre: int
    available: int
    xy_O: np.ndarray


def landmarks_of(detections: Sequence[Detection], landmark_m: float, gap: int) -> np.ndarray:
    """(D,) int64 landmark label of each detection (in the order given, which must be the
    windows' order): a detection joins the nearest landmark within ``landmark_m`` metres (frame O)
    last seen at most ``gap`` queries before, or starts a new one."""
    labels = np.zeros(len(detections), dtype=np.int64)
    centres: list[np.ndarray] = []
    counts: list[int] = []
    last: list[int] = []
    for d, det in enumerate(detections):
        best, best_dist = -1, landmark_m
        for j in range(len(centres) - 1, -1, -1):
            if det.query - last[j] > gap:
                continue
            dist = float(np.hypot(*(centres[j] - det.xy_O)))
            if dist <= best_dist:
                best, best_dist = j, dist
        if best < 0:
            centres.append(np.asarray(det.xy_O, dtype=float).copy())
            counts.append(1)
            last.append(det.query)
            best = len(centres) - 1
        else:
            counts[best] += 1
            centres[best] = centres[best] + (det.xy_O - centres[best]) / counts[best]
            last[best] = det.query
        labels[d] = best
    return labels


def _alignment(fix: Fix, T_O_L: np.ndarray) -> SE2:
    """``A = T_G_O`` that the fix implies."""
    return fix.T_G_Lc @ SE2.from_matrix(T_O_L[fix.centre]).inverse()


def verified_fixes(
    matches: Sequence[Fix],
    detections: Sequence[Detection],
    T_O_L: np.ndarray,
    junctions_xy: np.ndarray,
    travelled: np.ndarray,
    cfg: LocalizeConfig,
) -> list[Fix]:
    """The accepted ``matches`` that the sequence of landmarks confirms (module docstring).

    ``detections`` are every window's detected intersection (the matches' among them, by
    ``query``), ``T_O_L`` (N, 4, 4) the odometry, ``junctions_xy`` (K, 2) metres in G the road
    graph's junctions, ``travelled`` (N,) the odometry distance of each frame (metres)."""
    T_O_L = np.asarray(T_O_L, dtype=float)
    dets = sorted(detections, key=lambda d: d.query)
    labels = landmarks_of(dets, cfg.landmark_m, cfg.landmark_gap)
    label_of = {d.query: int(lab) for d, lab in zip(dets, labels, strict=True)}
    tree = cKDTree(np.asarray(junctions_xy, dtype=float).reshape(-1, 2)) if len(junctions_xy) else None
    ordered = sorted(matches, key=lambda f: (f.available, f.centre))
    by_landmark: dict[int, list[Fix]] = {}
    for f in ordered:
        by_landmark.setdefault(label_of.get(f.query, -1), []).append(f)
    out = []
    for fi in ordered:
        own = label_of.get(fi.query, -1)
        A = _alignment(fi, T_O_L)
        s_i = travelled[fi.centre]
        # The landmarks of the recent past, each with its position in O and its matches.
        seen: dict[int, list[Detection]] = {}
        for d in dets:
            lab = label_of[d.query]
            if d.available <= fi.available and lab != own and s_i - travelled[d.centre] <= cfg.memory_m:
                seen.setdefault(lab, []).append(d)
        kinds = [
            _kind(A, views, by_landmark.get(lab, []), fi, T_O_L, travelled, tree, cfg)
            for lab, views in seen.items()
        ]
        hits = sum(k == HIT for k in kinds)
        misses = sum(k == MISS for k in kinds)
        if hits >= cfg.min_hits and misses <= cfg.max_miss_share * len(kinds):
            out.append(fi)
    return out


def _kind(
    A: SE2,
    views: list[Detection],
    matches: Sequence[Fix],
    fi: Fix,
    T_O_L: np.ndarray,
    travelled: np.ndarray,
    tree: cKDTree | None,
    cfg: LocalizeConfig,
) -> str:
    """What alignment ``A`` (of match ``fi``) says about one landmark seen in ``views`` and
    matched by ``matches``."""
    for fj in matches:
        if fj.available > fi.available:
            continue
        gate = cfg.agree_m + cfg.gate_per_m * abs(travelled[fi.centre] - travelled[fj.centre])
        p_i = A @ SE2.from_matrix(T_O_L[fj.centre])  # where fi's alignment puts the car at fj
        dyaw = abs((p_i.yaw - fj.T_G_Lc.yaw + math.pi) % (2 * math.pi) - math.pi)
        if (
            math.hypot(p_i.x - fj.T_G_Lc.x, p_i.y - fj.T_G_Lc.y) <= gate
            and math.degrees(dyaw) <= cfg.agree_deg
        ):
            return HIT
    if tree is None:  # no map junctions at hand: no evidence against the alignment
        return JUNCTION
    latest = views[-1]
    xy_G = A.apply(np.mean([v.xy_O for v in views], axis=0).reshape(1, 2))[0]
    gate = cfg.agree_m + cfg.gate_per_m * abs(travelled[fi.centre] - travelled[latest.centre])
    return JUNCTION if tree.query(xy_G, distance_upper_bound=gate)[0] <= gate else MISS
