"""`interkey localize`: run the localizer on a LiDAR sequence against a database, or a
localization baseline (OSM Context) against a map.

The sequence options (``--sequence``, ``--format`` and what a reader takes) are defined here once
and shared with ``interkey evaluate``."""

from __future__ import annotations

import logging
import math
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import typer

from ..datasets.readers import FORMATS, SequenceOptions, open_sequence
from ..errors import InterkeyError
from .app import ConfigOption, ForceOption, app, console, load_config, out_option, progress_bar
from .odometry_cmds import OnFailureOption

if TYPE_CHECKING:
    from ..config import Config
    from ..database.ikdb import Database
    from ..types import ScanSequence

log = logging.getLogger("interkey.cli")

DEFAULT_PRIOR_RADIUS_M = 1000.0
"""Radius of ``--prior`` without ``--prior-radius`` or ``match.prior_radius_m``: a cellular fix's
error, and room for a drive of a few kilometres around it."""

SequenceOption = typer.Option(
    ...,
    "--sequence",
    help="The LiDAR sequence: a KITTI / SemanticKITTI folder, a KITTI-360 drive (data_3d_raw/DRIVE), "
    "a folder of .pcd or .ply scans, or a ROS bag (folder, .mcap, .bag).",
    show_default=False,
)
FormatOption = typer.Option(
    None, "--format", help=f"Input format: {', '.join(FORMATS)} (default: detected from --sequence)."
)
LabelsOption = typer.Option(
    None,
    "--labels",
    help="kitti, kitti360: folder of .label files (e.g. RangeNet++ output) instead of DIR/labels; "
    "'auto' (every format): segment each scan with the shipped model, no labels needed.",
)
LabelMapOption = typer.Option(
    None,
    "--label-map",
    help="Translate the labels' ids to SemanticKITTI raw ids: a YAML file or a preset (semantickitti, "
    "semantickitti-learning, nuscenes-lidarseg, semanticposs, waymo).",
)
OdometryOption = typer.Option(
    None,
    "--odometry",
    help="Odometry pose file, KITTI (12 columns, in --odometry-frame) or TUM (8 columns, LiDAR frame, "
    "matched by time); default DIR/odometry.txt; 'ground-truth' uses the ground truth; 'kiss-icp' "
    "computes it from the scans (pip install 'interkey\\[odometry]').",
)
OdometryFrameOption = typer.Option(
    None,
    "--odometry-frame",
    help="Convention of 12-column odometry: camera (KITTI's, x right, y down, z forward; the default "
    "for kitti) or lidar (x forward, y left, z up, as KISS-ICP writes it; the default otherwise).",
)
LabelFieldOption = typer.Option(
    None, "--label-field", help="pcd, ply, rosbag: the per-point label field (default label)."
)
CloudTopicOption = typer.Option(
    None, "--cloud-topic", help="rosbag: the PointCloud2 topic (default: the only one)."
)
OdometryTopicOption = typer.Option(
    None, "--odometry-topic", help="rosbag: the odometry topic (default: the only one)."
)
GroundTruthTopicOption = typer.Option(
    None, "--ground-truth-topic", help="rosbag: a pose topic of ground truth."
)
GeorefOption = typer.Option(
    None, "--georef", help="kitti, rosbag: georef.json tying the ground truth to WGS84."
)


def read_sequence(
    sequence: Path,
    *,
    fmt: str | None,
    labels: Path | None = None,
    odometry: str | None = None,
    odometry_frame: str | None = None,
    label_field: str | None = None,
    cloud_topic: str | None = None,
    odometry_topic: str | None = None,
    ground_truth_topic: str | None = None,
    georef: Path | None = None,
    on_failure: str = "coast",
    label_map: str | None = None,
) -> ScanSequence:
    """The sequence of the command's options (checked here, since typer passes them as text).
    ``--odometry kiss-icp`` computes the odometry from the scans first
    (:func:`~interkey.cli.odometry_cmds.with_kiss_icp`, ``on_failure`` as there)."""
    if fmt is not None and fmt not in FORMATS:
        raise InterkeyError(f"--format: unknown format {fmt!r} (choose from {', '.join(FORMATS)})")
    if odometry_frame is not None and odometry_frame not in ("camera", "lidar"):
        raise InterkeyError(f"--odometry-frame: expected camera or lidar, got {odometry_frame!r}")
    options = SequenceOptions(
        labels=labels, odometry=odometry, odometry_frame=odometry_frame, label_field=label_field,  # type: ignore[arg-type]
        cloud_topic=cloud_topic, odometry_topic=odometry_topic, ground_truth_topic=ground_truth_topic,
        georef=georef, label_map=label_map,
    )  # fmt: skip
    if odometry in ("kiss-icp", "from-scans"):
        from .odometry_cmds import with_kiss_icp

        if odometry == "from-scans":  # datasets.odometry.FROM_SCANS: no odometry, not for a run
            raise InterkeyError("--odometry from-scans is internal; pass --odometry kiss-icp")

        def open_with(odo: str) -> ScanSequence:
            return open_sequence(sequence, format=fmt, options=replace(options, odometry=odo))  # type: ignore[arg-type]

        return with_kiss_icp(open_with, on_failure=on_failure)
    return open_sequence(sequence, format=fmt, options=options)  # type: ignore[arg-type]


@app.command("localize")
def localize(
    db: Path | None = typer.Option(
        None, "--db", help="Database written by `interkey build-db` (descriptor methods)."
    ),
    sequence: Path = SequenceOption,
    out: Path = out_option("Run folder to write."),
    fmt: str | None = FormatOption,
    labels: Path | None = LabelsOption,
    odometry: str | None = OdometryOption,
    odometry_frame: str | None = OdometryFrameOption,
    label_field: str | None = LabelFieldOption,
    label_map: str | None = LabelMapOption,
    cloud_topic: str | None = CloudTopicOption,
    odometry_topic: str | None = OdometryTopicOption,
    prior: str | None = typer.Option(
        None,
        "--prior",
        help="Rough position LAT,LON (degrees; GNSS, cellular): only map intersections within "
        "--prior-radius of it are candidates.",
    ),
    prior_radius: float | None = typer.Option(
        None,
        "--prior-radius",
        min=0.0,
        help=f"Radius of --prior, metres (default: match.prior_radius_m, else {DEFAULT_PRIOR_RADIUS_M:g}).",
    ),
    method: str | None = typer.Option(
        None,
        "--method",
        help="Default: the database's method. osm-context: the localization baseline OSM Context, "
        "which needs no database, only --map.",
    ),
    map_file: Path | None = typer.Option(
        None, "--map", help="OSM or GeoJSON map for --method osm-context (its buildings and roads)."
    ),
    on_failure: str = OnFailureOption,
    config: Path | None = ConfigOption,
    force: bool = ForceOption,
) -> None:
    """Localize a LiDAR sequence on the map of DB.

    One query per keyframe window, eq. 8 for accepted matches, odometry in between. With
    --method osm-context --map MAP: OSM Context, every keyframe by its own scan's building points,
    odometry in between. Writes into OUT: config.yaml, poses.txt (KITTI, frame G, a nan row per
    frame without an estimate), poses_tum.txt (TUM, frames with an estimate, for evo),
    trajectory.csv, trajectory.geojson, trajectory.gpx, matches.geojson, queries.jsonl and run.json."""
    from ..database.ikdb import load_database
    from ..fileio import claim_output
    from ..methods import LOCALIZERS, METHODS
    from ..pipeline import run
    from ..query import WindowCounts
    from ..run_folder import RUN_MARKER, write_run

    # The run folder is claimed first: a second run to the same OUT fails now, not after its work.
    inputs = (db, sequence, labels, map_file, config)
    with claim_output(out, marker=RUN_MARKER, inputs=inputs, force=force):
        cfg = load_config(config)
        if method is not None and method not in (*METHODS, *LOCALIZERS):
            raise InterkeyError(
                f"--method: unknown method {method!r} (choose from {', '.join((*METHODS, *LOCALIZERS))})"
            )
        if method in LOCALIZERS:
            if db is not None or prior is not None or prior_radius is not None:
                raise InterkeyError(f"--method {method} takes --map, not --db or --prior")
            seq = read_sequence(
                sequence, fmt=fmt, labels=labels, odometry=odometry, odometry_frame=odometry_frame,
                label_field=label_field, cloud_topic=cloud_topic, odometry_topic=odometry_topic,
                on_failure=on_failure, label_map=label_map,
            )  # fmt: skip
            _localize_osm_context(map_file, seq, out, cfg)
            return
        if db is None:
            raise InterkeyError("--db is required (or --method osm-context --map MAP)")
        if map_file is not None:
            raise InterkeyError("--map is for --method osm-context; a database holds its own map")
        database = load_database(db)
        if method is not None and method != database.method:
            raise InterkeyError(f"--method {method}: the database {db} holds {database.method} descriptors")
        seq = read_sequence(
            sequence, fmt=fmt, labels=labels, odometry=odometry, odometry_frame=odometry_frame,
            label_field=label_field, cloud_topic=cloud_topic, odometry_topic=odometry_topic,
            on_failure=on_failure, label_map=label_map,
        )  # fmt: skip
        prior_xy = None
        if prior is not None:
            radius = (
                prior_radius
                if prior_radius is not None
                else cfg.match.prior_radius_m or DEFAULT_PRIOR_RADIUS_M
            )
            prior_xy = prior_position(prior, database, radius)
            cfg = cfg.replace(match=replace(cfg.match, prior_radius_m=radius))
        elif prior_radius is not None:
            raise InterkeyError("--prior-radius: needs --prior LAT,LON")
        with progress_bar("localizing") as progress:
            result = run(seq, database, cfg, prior_xy=prior_xy, progress=progress)
        write_run(out, result, cfg, database, seq, db_path=db, extra_files=_kiss_file(seq))
    accepted = sum(r.accepted for r in result.queries)
    localized = int((result.source >= 0).sum())
    counts = WindowCounts.of(result.queries)
    console.print(f"run written to {out}")
    if _kiss_file(seq):
        console.print(f"odometry: KISS-ICP, kept as {out / 'odometry.txt'}")
    typer.echo(f"{counts}, accepted: {accepted}, localized_frames: {localized}/{len(seq)}")
    if localized == 0:
        frame = None if _kiss_file(seq) else getattr(seq, "odometry_frame", None)  # KISS-ICP: TUM, LiDAR
        log.warning(
            "no frame was localized (%s, accepted: %d): check that the map covers the drive, the "
            "labels, and the odometry's convention (--odometry-frame%s)",
            counts,
            accepted,
            f"; it was read in the {frame} frame" if frame else "",
        )


def _localize_osm_context(map_file: Path | None, seq: ScanSequence, out: Path, cfg: Config) -> None:
    """``interkey localize --method osm-context --map MAP``."""
    from ..baselines import osm_context
    from ..methods import LOCALIZERS
    from ..osm.read import read_map
    from ..pipeline import RunResult
    from ..run_folder import write_run

    if map_file is None:
        raise InterkeyError("--method osm-context needs --map (an OSM or GeoJSON file with buildings)")
    data = read_map(map_file, require_buildings=True)  # OSM Context sees nothing but buildings
    osm_map = osm_context.build_map(data, cfg.osm_context)
    with progress_bar("OSM Context: keyframes") as progress:
        res = osm_context.localize_sequence(seq, osm_map, cfg, progress=progress)
    result = RunResult(queries=(), poses=res.poses, source=res.source, method=LOCALIZERS[0])
    extra = _kiss_file(seq)
    write_run(out, result, cfg, None, seq, projection=data.projection, map_path=map_file, extra_files=extra)
    localized = int((result.source >= 0).sum())
    console.print(f"run written to {out}")
    kf = len(res.keyframes)
    typer.echo(f"OSM poses: {len(osm_map)}  keyframes: {kf}  localized_frames: {localized}/{len(seq)}")


def _kiss_file(seq: ScanSequence) -> dict[str, str]:
    """The run folder's ``odometry.txt`` where ``--odometry kiss-icp`` computed the odometry."""
    text = getattr(seq, "kiss_odometry", None)
    return {"odometry.txt": text} if text is not None else {}


def _parse_latlon(text: str) -> tuple[float, float]:
    try:
        lat, lon = (float(v) for v in text.split(","))
    except ValueError as exc:
        raise InterkeyError(f"--prior: expected LAT,LON in degrees, got {text!r}") from exc
    if not (math.isfinite(lat) and math.isfinite(lon)):
        raise InterkeyError(f"--prior: expected LAT,LON in degrees, got {text!r}")
    return lat, lon


def prior_position(text: str, database: Database, radius_m: float) -> np.ndarray:
    """``"LAT,LON"`` -> (2,) metres in the database's frame G, after checking it against the map.

    A prior whose swapped reading lies on the map while it does not is refused (latitude and
    longitude swapped); a prior farther than ``radius_m`` from every map keypoint is warned about
    (no intersection could then be matched)."""
    lat, lon = _parse_latlon(text)

    def nearest_m(a: float, b: float) -> float:
        if not (-90.0 <= a <= 90.0 and -180.0 <= b <= 180.0) or len(database) == 0:
            return math.inf
        xy = database.projection.forward(np.array([a]), np.array([b]))[0]
        return float(np.min(np.linalg.norm(np.asarray(database.xy) - xy, axis=1)))

    here, swapped = nearest_m(lat, lon), nearest_m(lon, lat)
    if here > radius_m and swapped <= radius_m:
        raise InterkeyError(
            f"--prior {text}: no map intersection within {radius_m:g} m, but {lon:g},{lat:g} lies on the "
            f"map; latitude and longitude look swapped (--prior takes LAT,LON)"
        )
    if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
        raise InterkeyError(f"--prior: {text!r} is not a latitude,longitude pair")
    if here > radius_m:
        log.warning(
            "--prior %s is %.1f km from the nearest map intersection, farther than --prior-radius %g m: "
            "no intersection can be matched",
            text,
            here / 1000.0,
            radius_m,
        )
    return database.projection.forward(np.array([lat]), np.array([lon]))[0]
