"""`interkey query`: one window of chosen frames against a database, every step printed."""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import typer

from ..errors import InterkeyError
from .app import ConfigOption, app, load_config
from .run_cmds import (
    CloudTopicOption,
    FormatOption,
    GeorefOption,
    GroundTruthTopicOption,
    LabelFieldOption,
    LabelMapOption,
    LabelsOption,
    OdometryFrameOption,
    OdometryTopicOption,
    SequenceOption,
    read_sequence,
)

if TYPE_CHECKING:
    from ..config import MatchConfig
    from ..database.ikdb import Database
    from ..matching.match import Candidate
    from ..query import WindowQuery
    from ..types import Keypoint, Site


def parse_frames(text: str) -> list[int]:
    """``"0,1,2"`` -> [0, 1, 2] (distinct, sorted); a clear error otherwise."""
    try:
        frames = [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise InterkeyError(f"--frames: expected comma-separated frame indices, got {text!r}") from None
    if not frames:
        raise InterkeyError("--frames: give at least one frame index")
    if len(set(frames)) != len(frames) or min(frames) < 0:
        raise InterkeyError(f"--frames: frame indices must be distinct and non-negative, got {text!r}")
    return sorted(frames)


@app.command("query")
def query(
    db: Path = typer.Option(..., "--db", help="Database written by `interkey build-db`.", show_default=False),
    sequence: Path = SequenceOption,
    frames: str = typer.Option(
        ..., "--frames", help="Comma-separated frame indices that make the one window.", show_default=False
    ),
    fmt: str | None = FormatOption,
    labels: Path | None = LabelsOption,
    odometry: str | None = typer.Option(
        None,
        "--odometry",
        help="Odometry pose file (KITTI or TUM); default DIR/odometry.txt, and for a KITTI folder "
        "without one the ground truth (said in a printed line).",
    ),
    odometry_frame: str | None = OdometryFrameOption,
    label_field: str | None = LabelFieldOption,
    label_map: str | None = LabelMapOption,
    cloud_topic: str | None = CloudTopicOption,
    odometry_topic: str | None = OdometryTopicOption,
    ground_truth_topic: str | None = GroundTruthTopicOption,
    georef: Path | None = GeorefOption,
    map_path: Path | None = typer.Option(
        None, "--map", help="The database's map, for the picture (default: the map the database names)."
    ),
    out: Path | None = typer.Option(
        None, "-o", "--out", help="PNG: the LiDAR site beside its best map match (as the paper's Fig. 2)."
    ),
    config: Path | None = ConfigOption,
) -> None:
    """Query one window made of the given frames and print every step.

    Accumulates the frames as one window (a setting capped for so few frames is printed),
    detects the intersection, describes and matches it, and prints the detected point, the top
    candidates and the pose they imply; where the sequence has ground truth and a georeference,
    also `true_rank: R` (rank of the first true candidate, `none` if absent) and
    `position_error_m: X`."""
    from ..database.ikdb import load_database
    from ..datasets.kitti import GROUND_TRUTH
    from ..datasets.readers import detect_format
    from ..fileio import check_output_file, file_starts_with
    from ..formats import kitti as kf
    from ..matching.match import Matcher
    from ..matching.verify import verifier_for
    from ..methods import decision_threshold
    from ..pipeline import map_geometry
    from ..query import few_frames_config, frames_window, query_window

    if out is not None:
        png = file_starts_with(b"\x89PNG\r\n\x1a\n")
        check_output_file(out, db, sequence, labels, georef, map_path, config, kind="a PNG image", accept=png)
    wanted = parse_frames(frames)
    database = load_database(db)
    if out is not None and database.method != "interkey":
        raise InterkeyError(f"{db}: --out draws InterKey's descriptor; this is a {database.method} database")
    kitti_folder = (fmt or detect_format(sequence)) == "kitti"
    if odometry is None and kitti_folder and not (sequence / kf.ODOMETRY).is_file():
        typer.echo(f"odometry: {sequence} has no {kf.ODOMETRY}; using the ground truth as odometry")
        odometry = GROUND_TRUTH
    seq = read_sequence(
        sequence, fmt=fmt, labels=labels, odometry=odometry, odometry_frame=odometry_frame,
        label_field=label_field, cloud_topic=cloud_topic, odometry_topic=odometry_topic,
        ground_truth_topic=ground_truth_topic, georef=georef, label_map=label_map,
    )  # fmt: skip
    if wanted[-1] >= len(seq):
        raise InterkeyError(f"--frames: frame {wanted[-1]} is beyond sequence {seq.name} ({len(seq)} frames)")
    has_scan = getattr(seq, "has_scan", None)
    missing = [k for k in wanted if has_scan is not None and not has_scan(k)]
    if missing:
        where = getattr(seq, "scan_path", None)
        prefix = f"{where(missing[0])}: " if where is not None else ""
        raise InterkeyError(f"{prefix}--frames: frame {missing[0]} has no scan")
    cfg, relaxed = few_frames_config(load_config(config), len(wanted))
    window = frames_window(wanted)
    typer.echo(
        f"window: frames {', '.join(map(str, wanted))} (centre {window.centre}; "
        f"instead of keyframes.window = {cfg.keyframes.window} keyframes)"
    )
    for key, old, new in relaxed:
        typer.echo(f"relaxed: {key} {old} -> {new} (for {len(wanted)} frames)")
    matcher = Matcher(database, cfg)
    verifier = verifier_for(matcher.method, map_geometry(None, database, cfg), cfg)
    result = query_window(seq, window, matcher, cfg, verifier=verifier)
    _print_result(result, database, decision_threshold(database.method, cfg.match), cfg.match)
    _print_truth(seq, database, result, cfg)
    if out is not None and result.match is not None and result.match.candidates:
        _draw(out, result, database, map_path)
        typer.echo(f"wrote {out}")


def _print_result(result: WindowQuery, database: Database, threshold: int, match_cfg: MatchConfig) -> None:
    from ..matching.verify import geometric_decision

    rec = result.record
    frame = f"L_{rec.centre}"
    if rec.detected is None:
        typer.echo(f"detected: none ({rec.reason})")
        return
    typer.echo(
        f"detected: x {rec.detected[0]:.2f} m, y {rec.detected[1]:.2f} m ({frame}, vehicle at the origin)"
    )
    if rec.T_Lc_I is None:
        typer.echo(f"described: none ({rec.reason})")
        return
    k = rec.T_Lc_I
    sym = ", symmetric" if rec.symmetric else ""
    typer.echo(
        f"refined: x {k.x:.2f} m, y {k.y:.2f} m, orientation {math.degrees(k.yaw):.1f} deg ({frame}{sym})"
    )
    if not rec.candidates:
        typer.echo(f"candidates: none ({rec.reason})")
        return
    fits = any(c.fit is not None for c in rec.candidates)
    typer.echo(f"candidates (top {len(rec.candidates)}{', re-ranked by fit' if fits else ''}):")
    header = f"  {'rank':>4}  {'node_id':>20}  {'bits':>4}  {'x_m':>9}  {'y_m':>9}  {'lat':>11}  {'lon':>11}"
    typer.echo(header + (f"  {'fit':>5}" if fits else ""))
    for c in rec.candidates:
        line = "  " + _candidate_line(c, database)
        if fits:
            line += "      -" if c.fit is None else f"  {c.fit:>5.2f}"
        typer.echo(line)
    best = rec.candidates[0]
    verdict = "yes" if rec.accepted else "no"
    within = best.distance <= threshold
    why = f"distance {best.distance} {'<=' if within else '>'} threshold {threshold}"
    if within and not rec.accepted:
        why += (
            f", but the fit is below match.verify_min_share {match_cfg.verify_min_share} or not "
            f"match.verify_margin {match_cfg.verify_margin} above another intersection's"
            + (
                ", and the descriptor's own decision refused it or the fit re-ranked it"
                if match_cfg.verify_fallback
                else ""
            )
            if fits
            else ", but not distinctive (match.ratio)"
        )
    elif within and fits:
        why += (
            f", fit {best.fit:.2f} of the points" if best.fit is not None else ", not tried against the map"
        )
        if not geometric_decision(rec.candidates, threshold, match_cfg):
            why += "; the descriptor's own decision, kept first by the fit (match.verify_fallback)"
    typer.echo(f"accepted: {verdict} ({why})")
    if rec.T_G_Lc is not None:
        T = rec.T_G_Lc
        lat, lon = database.projection.inverse(T.xy)
        typer.echo(
            f"pose: x {T.x:.2f} m, y {T.y:.2f} m, yaw {math.degrees(T.yaw):.1f} deg, "
            f"lat {float(lat[0]):.7f}, lon {float(lon[0]):.7f} (vehicle at frame {rec.centre}, eq. 8)"
        )


def _candidate_line(c: Candidate, database: Database) -> str:
    lat, lon = database.projection.inverse(c.xy.reshape(1, 2))
    return (
        f"{c.rank:>4}  {c.node_id:>20}  {c.distance:>4}  {c.xy[0]:>9.2f}  {c.xy[1]:>9.2f}  "
        f"{float(lat[0]):>11.7f}  {float(lon[0]):>11.7f}"
    )


def _print_truth(seq: object, database: Database, result: WindowQuery, cfg: object) -> None:
    """``true_rank`` and ``position_error_m`` where the sequence has ground truth and a georeference."""
    from ..evaluation.evaluate import judge_query

    gt = getattr(seq, "ground_truth", None)
    georef = getattr(seq, "georef", None)
    if gt is None or georef is None:
        typer.echo("true_rank: unknown (the sequence has no ground truth or no georeference)")
        return
    rec = result.record
    if rec.T_Lc_I is None:
        typer.echo("true_rank: none")
        typer.echo("position_error_m: none")
        return
    gt_G = georef.poses_in(database.projection, gt)
    judged = judge_query(rec, gt_G, cfg.evaluation)  # type: ignore[attr-defined]
    typer.echo(f"true_rank: {judged.true_rank if judged.true_rank is not None else 'none'}")
    err = judged.position_error_m
    typer.echo(f"position_error_m: {'none' if err is None else f'{err:.2f}'}")


def _draw(out: Path, result: WindowQuery, database: Database, map_path: Path | None) -> None:
    """The LiDAR site beside its best map match, in one frame and scale (the map site turned by the
    pose the match implies); without an implied pose, each in its own frame as the paper's Fig. 2."""
    from ..describe import mitigate_site
    from ..fileio import atomic_write_bytes
    from ..viz.descriptor import Panel, render_panels
    from ..viz.site_pair import render_site_pair

    rec, match, qs = result.record, result.match, result.site
    assert match is not None and match.keypoint is not None and qs.site is not None
    describe_cfg = database.resolved_config().describe
    best = rec.candidates[0]
    site, kp, which, n_kp = _map_keypoint(database, best.index, map_path)
    frames = ", ".join(map(str, qs.window.frames))
    span = f"{qs.window.frames[0]}-{qs.window.frames[-1]}"
    if rec.T_G_Lc is not None:
        # Both panels in the LiDAR site's frame and scale: the map site is turned into it by the
        # pose the best candidate implies (eq. 8), so a right match overlays by eye.
        png = render_site_pair(
            qs.site, site, rec.T_G_Lc,
            title=f"frames {frames}: best match map node {best.node_id} at {best.distance} bits, "
            "both panels in the LiDAR site's frame",
            lidar_title=f"LiDAR imprints, frames {span} (L_{rec.centre})",
            map_title=f"OSM imprints of node {best.node_id} (rank 1), at the pose it implies",
            query_xy=qs.site.position, radius_m=describe_cfg.outer_radius_m,
        )  # fmt: skip
    else:  # no pose implied: each site in its own frame, as the paper's Fig. 2
        # Which of the query's orientations (match.query_orientations) found the best candidate.
        mine = next((i for i, k in enumerate(match.keypoints, start=1) if k is match.keypoint), 1)
        lidar = Panel(
            qs.site, mitigate_site(qs.site, describe_cfg), match.keypoint,
            f"LiDAR, frames {span} (L_{rec.centre})", max(1, len(match.keypoints)), mine,
        )  # fmt: skip
        chosen = Panel(
            site, mitigate_site(site, describe_cfg), kp, f"map node {best.node_id} (rank 1)", n_kp, which
        )
        png = render_panels(
            [lidar, chosen], describe_cfg, suptitle=f"frames {frames}: best match at {best.distance} bits"
        )
    atomic_write_bytes(out, png)


def _map_keypoint(database: Database, index: int, map_path: Path | None) -> tuple[Site, Keypoint, int, int]:
    """The map site of database row ``index``, imprinted again from the database's map (or
    ``map_path``), the keypoint of that row, its number (1-based) and the site's keypoint count."""
    from ..geo import wrap_angle
    from ..methods import get_method
    from ..osm.imprint import map_sites
    from ..osm.read import read_map

    found = (Path(map_path), None) if map_path is not None else database.map_inputs()
    if found is None or not found[0].is_file():
        where = map_path if map_path is not None else database.source
        raise InterkeyError(f"{where}: the database's map is not there; pass --map for the picture")
    path, buildings = found
    database.check_map(path, buildings=buildings)
    cfg = database.resolved_config()
    data = read_map(path, buildings=buildings, projection=database.projection)
    node = int(database.node_id[index])
    (site,) = map_sites(data, cfg, node_ids=[node])
    desc = get_method(database.method, cfg).describe(site)
    if not desc.keypoints:
        raise InterkeyError(f"{path}: node {node} gives no keypoint now ({desc.reason})")
    # The row's keypoint is the one with the row's orientation in G.
    yaws = np.array([(site.T_ref_S @ kp.pose).yaw for kp in desc.keypoints])
    k = int(np.argmin(np.abs(wrap_angle(yaws - float(database.yaw[index])))))
    return site, desc.keypoints[k], k + 1, len(desc.keypoints)
