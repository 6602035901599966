"""Map-ready and evo-ready files of a run, an evaluation and a database: what goes into them.

The formats themselves are :mod:`interkey.formats.geojson` and :mod:`interkey.formats.gpx`; this
module decides the content, from arrays in WGS84 degrees:

* a trajectory: the estimate as a LineString (``kind: "estimate"``), the ground truth as another
  where known (``kind: "ground truth"``), and one Point per frame with an estimate (``kind:
  "frame"``: frame, time, heading, the query whose match produced it, the matched OSM node and,
  where the ground truth is known, the position error and its class as in the paper's Fig. 4);
* matches: per query with a Top-1 candidate, the query's position (``kind: "query"``), the matched
  map intersection (``kind: "map intersection"``) and the line between them (``kind: "match"``),
  with ``true`` where the ground truth judges it;
* a database: one Point per keypoint (node id, heading, symmetric) and one per intersection that
  has none, with the reason.

:func:`write_run_files` writes a run folder's ``poses_tum.txt``, ``trajectory.geojson``,
``trajectory.gpx`` and ``matches.geojson``; :func:`write_evo_files` an evaluation's
``evo/ground_truth.tum`` and ``evo/estimate.tum`` (one frame, G with LiDAR axes, so that evo
needs no alignment); :func:`write_evaluation_files` the report's GeoJSON and GPX with the error
classes and the true / false verdicts.

Headings are given twice: ``yaw_deg`` counter-clockwise from east in the map frame G (interkey's
convention), ``bearing_deg`` clockwise from north (what QGIS's symbol rotation takes).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from .config import RECALL_RADII_M
from .database.ikdb import Database
from .formats import geojson
from .formats.gpx import Track, write_gpx
from .formats.tum import planar_poses, write_tum
from .geo import SE2, Projection

if TYPE_CHECKING:
    from .pipeline import RunResult
    from .query import QueryRecord


class Judged(Protocol):
    """What the report's files need of an evaluation (an
    :class:`interkey.evaluation.evaluate.SequenceEvaluation`, which sits above this module):
    (N, 2) ``gt_xy``, ``est_xy`` metres in G, (N,) ``errors`` metres, (Q, 2) ``query_xy`` and
    ``top1_xy`` metres in G, (Q,) ``top1_true``."""

    sequence: str
    method: str
    gt_xy: np.ndarray
    est_xy: np.ndarray
    errors: np.ndarray
    query_xy: np.ndarray
    top1_xy: np.ndarray
    top1_true: np.ndarray


NO_ESTIMATE = "no estimate"


def error_class(error_m: float, radii: Sequence[float]) -> str:
    """The class of a position error as in Fig. 4 (``"< 2 m"``, ``"2-5 m"``, ``"5-10 m"``,
    ``">= 10 m"`` for radii 2, 5, 10; strict bounds, as Recall@K m); NaN: ``"no estimate"``."""
    if not math.isfinite(error_m):
        return NO_ESTIMATE
    bounds = list(radii)
    i = int(np.searchsorted(np.asarray(bounds), error_m, side="right"))
    if i == 0:
        return f"< {bounds[0]:g} m"
    if i == len(bounds):
        return f">= {bounds[-1]:g} m"
    return f"{bounds[i - 1]:g}-{bounds[i]:g} m"


def bearing_deg(yaw_rad: float) -> float:
    """Yaw (radians, counter-clockwise from east) -> bearing (degrees, clockwise from north, [0, 360))."""
    return (90.0 - math.degrees(yaw_rad)) % 360.0


def trajectory_collection(
    est_latlon: np.ndarray,
    *,
    times: np.ndarray | None,
    yaw: np.ndarray,
    query: np.ndarray,
    node_id: np.ndarray,
    errors: np.ndarray | None = None,
    radii: Sequence[float] = RECALL_RADII_M,
    gt_latlon: np.ndarray | None = None,
    name: str = "trajectory",
) -> dict[str, Any]:
    """The trajectory GeoJSON (see the module docstring).

    ``est_latlon`` (N, 2) degrees (NaN: no estimate); ``times`` (N,) seconds (``None``: no time
    property); ``yaw`` (N,) radians in G; ``query`` (N,) the producing query (-1: none);
    ``node_id`` (N,) its matched OSM node (ignored where ``query`` is -1); ``errors`` (N,) metres
    (NaN: no estimate) and ``gt_latlon`` (N, 2) where the ground truth is known."""
    est = np.asarray(est_latlon, dtype=float).reshape(-1, 2)
    feats: list[geojson.Feature | None] = [geojson.line(est[:, 0], est[:, 1], {"kind": "estimate"})]
    if gt_latlon is not None:
        gt = np.asarray(gt_latlon, dtype=float).reshape(-1, 2)
        feats.append(geojson.line(gt[:, 0], gt[:, 1], {"kind": "ground truth"}))
    for k in np.flatnonzero(np.isfinite(est).all(axis=1)):
        props: dict[str, Any] = {
            "kind": "frame",
            "frame": int(k),
            "time_s": None if times is None else round(float(times[k]), 3),
            "yaw_deg": round(math.degrees(float(yaw[k])), 2),
            "bearing_deg": round(bearing_deg(float(yaw[k])), 2),
            "query": int(query[k]) if query[k] >= 0 else None,
            "node_id": int(node_id[k]) if query[k] >= 0 else None,
        }
        if errors is not None:
            props["error_m"] = round(float(errors[k]), 3)
            props["error_class"] = error_class(float(errors[k]), radii)
        feats.append(geojson.point(est[k, 0], est[k, 1], props))
    return geojson.feature_collection(feats, name=name)


def matches_collection(
    query_latlon: np.ndarray,
    match_latlon: np.ndarray,
    properties: Sequence[dict[str, Any]],
    *,
    name: str = "matches",
) -> dict[str, Any]:
    """The matches GeoJSON: per query ``i``, its position ``query_latlon[i]`` (NaN: unknown) and
    its Top-1 map intersection ``match_latlon[i]``, each feature carrying ``properties[i]`` (the
    query's index, node id, Hamming distance, accepted, true)."""
    q = np.asarray(query_latlon, dtype=float).reshape(-1, 2)
    m = np.asarray(match_latlon, dtype=float).reshape(-1, 2)
    feats: list[geojson.Feature | None] = []
    for i, props in enumerate(properties):
        if np.isfinite(q[i]).all():
            feats.append(geojson.point(q[i, 0], q[i, 1], {"kind": "query", **props}))
        if np.isfinite(m[i]).all():
            feats.append(geojson.point(m[i, 0], m[i, 1], {"kind": "map intersection", **props}))
        if np.isfinite(q[i]).all() and np.isfinite(m[i]).all():
            feats.append(geojson.line([q[i, 0], m[i, 0]], [q[i, 1], m[i, 1]], {"kind": "match", **props}))
    return geojson.feature_collection(feats, name=name)


def keypoints_collection(db: Database, *, name: str | None = None) -> dict[str, Any]:
    """The database GeoJSON: its keypoints and its intersections without one."""
    feats: list[geojson.Feature | None] = []
    for i in range(len(db)):
        feats.append(
            geojson.point(
                db.latlon[i, 0],
                db.latlon[i, 1],
                {
                    "kind": "keypoint",
                    "index": i,
                    "node_id": int(db.node_id[i]),
                    "method": db.method,
                    "yaw_deg": round(math.degrees(float(db.yaw[i])), 2),
                    "bearing_deg": round(bearing_deg(float(db.yaw[i])), 2),
                    "symmetric": bool(db.symmetric[i]),
                },
            )
        )
    missing = np.flatnonzero(np.asarray(db.site_keypoints) == 0)
    if missing.size:
        lat, lon = db.projection.inverse(np.asarray(db.site_xy, dtype=float)[missing])
        for j, k in enumerate(missing):
            props = {
                "kind": "no keypoint",
                "node_id": int(db.site_node_id[k]),
                "reason": str(db.site_reason[k]),
            }
            feats.append(geojson.point(lat[j], lon[j], props))
    return geojson.feature_collection(feats, name=name or f"{db.method} keypoints")


def trajectory_tracks(est_latlon: np.ndarray, *, gt_latlon: np.ndarray | None = None) -> list[Track]:
    """GPX tracks of the estimate and, where known, the ground truth ((N, 2) degrees, NaN: none)."""
    est = np.asarray(est_latlon, dtype=float).reshape(-1, 2)
    frames = np.arange(len(est))
    tracks = [Track("estimate", est[:, 0], est[:, 1], frames)]
    if gt_latlon is not None:
        gt = np.asarray(gt_latlon, dtype=float).reshape(-1, 2)
        tracks.append(Track("ground truth", gt[:, 0], gt[:, 1], frames))
    return tracks


# ---------------------------------------------------------------------------------------------
# Files of a run folder and of an evaluation
# ---------------------------------------------------------------------------------------------

RUN_MAP_FILES = ("poses_tum.txt", "trajectory.geojson", "trajectory.gpx", "matches.geojson")


def _latlon(projection: Projection, xy: np.ndarray) -> np.ndarray:
    """(N, 2) metres in G (NaN rows kept) -> (N, 2) latitude, longitude degrees (NaN rows kept)."""
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    out = np.full_like(xy, np.nan)
    ok = np.isfinite(xy).all(axis=1)
    if ok.any():
        lat, lon = projection.inverse(xy[ok])
        out[ok] = np.column_stack((lat, lon))
    return out


def _frame_nodes(result: RunResult) -> np.ndarray:
    """(N,) int64 OSM node of the match that produced each frame's pose (-1: none)."""
    node_of = {r.index: r.candidates[0].node_id for r in result.queries if r.candidates}
    return np.array([node_of.get(int(q), -1) for q in result.source], dtype=np.int64)


def _match_properties(r: QueryRecord) -> dict[str, Any]:
    c = r.candidates[0]
    return {
        "query": r.index,
        "keyframe": r.centre,
        "node_id": int(c.node_id),
        "distance": int(c.distance),
        "accepted": bool(r.accepted),
    }


def write_run_files(
    folder: Path, result: RunResult, projection: Projection, times: np.ndarray, *, name: str
) -> None:
    """A run folder's evo- and map-ready files (:data:`RUN_MAP_FILES`) into ``folder``.

    The query positions of ``matches.geojson`` are the run's own estimate at the query's keyframe
    (where it has one): where the vehicle believed the intersection it saw to be."""
    poses = np.asarray(result.poses, dtype=float)
    ok = np.isfinite(poses[:, 0])
    write_tum(folder / "poses_tum.txt", np.asarray(times)[ok], planar_poses(poses[ok]))
    est = _latlon(projection, poses[:, :2])
    fc = trajectory_collection(
        est,
        times=times,
        yaw=poses[:, 2],
        query=result.source,
        node_id=_frame_nodes(result),
        name=f"{name} trajectory",
    )
    geojson.write_geojson(folder / "trajectory.geojson", fc)
    write_gpx(folder / "trajectory.gpx", trajectory_tracks(est), name=name)
    matched = [r for r in result.queries if r.matched]
    q_xy = np.full((len(matched), 2), np.nan)
    for i, r in enumerate(matched):
        if ok[r.centre]:
            x, y, yaw = poses[r.centre]
            q_xy[i] = SE2(x, y, yaw).apply(r.T_Lc_I.xy)[0]  # type: ignore[union-attr]
    m_xy = np.array([r.candidates[0].xy for r in matched]).reshape(-1, 2)
    props = [{**_match_properties(r), "true": None} for r in matched]
    fc = matches_collection(
        _latlon(projection, q_xy), _latlon(projection, m_xy), props, name=f"{name} matches"
    )
    geojson.write_geojson(folder / "matches.geojson", fc)


def write_evo_files(
    folder: Path, times: np.ndarray, estimate: np.ndarray, ground_truth: np.ndarray
) -> tuple[Path, Path]:
    """``ground_truth.tum`` (every frame) and ``estimate.tum`` (frames with an estimate) in
    ``folder``: (N, 3) x, y, yaw in G of both, planar poses with LiDAR axes, identical stamps.
    ``evo_ape tum ground_truth.tum estimate.tum`` then gives, without alignment, the position
    RMSE over the frames with an estimate (``position_rmse_m``)."""
    est = np.asarray(estimate, dtype=float)
    ok = np.isfinite(est[:, 0])
    gt = write_tum(folder / "ground_truth.tum", np.asarray(times), planar_poses(ground_truth))
    return gt, write_tum(folder / "estimate.tum", np.asarray(times)[ok], planar_poses(est[ok]))


def write_evaluation_files(
    folder: Path,
    stem: str,
    ev: Judged,
    result: RunResult,
    projection: Projection,
    *,
    times: np.ndarray | None,
    radii: Sequence[float],
) -> None:
    """``trajectory_{stem}.geojson`` / ``.gpx`` (with the ground truth and every frame's error
    class) and ``matches_{stem}.geojson`` (query positions by the ground truth, true / false) of
    one method's run on one sequence, judged by ``ev``."""
    est = _latlon(projection, ev.est_xy)
    gt = _latlon(projection, ev.gt_xy)
    fc = trajectory_collection(
        est,
        times=times,
        yaw=np.asarray(result.poses, dtype=float)[:, 2],
        query=result.source,
        node_id=_frame_nodes(result),
        errors=ev.errors,
        radii=radii,
        gt_latlon=gt,
        name=f"{ev.sequence} {ev.method} trajectory",
    )
    geojson.write_geojson(folder / f"trajectory_{stem}.geojson", fc)
    write_gpx(
        folder / f"trajectory_{stem}.gpx",
        trajectory_tracks(est, gt_latlon=gt),
        name=f"{ev.sequence} {ev.method}",
    )
    # The evaluation's queries are the run's queries that were matched, in order.
    matched = [r for r in result.queries if r.matched]
    props = [{**_match_properties(r), "true": bool(t)} for r, t in zip(matched, ev.top1_true, strict=True)]
    fc = matches_collection(
        _latlon(projection, ev.query_xy),
        _latlon(projection, ev.top1_xy),
        props,
        name=f"{ev.sequence} {ev.method} matches",
    )
    geojson.write_geojson(folder / f"matches_{stem}.geojson", fc)
