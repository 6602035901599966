"""`interkey build-db`, `interkey db info` and `interkey describe`: the descriptor database on the
command line (Sec. III-C, III-D1)."""

from __future__ import annotations

import math
from pathlib import Path

import typer

from ..bounds import check_scheduler_address, check_workers
from ..errors import InterkeyError
from ..fileio import check_output_file, file_starts_with
from .app import BuildingsOption, ConfigOption, MapArgument, app, load_config, out_option, progress_bar
from .map_cmds import RoadsOption, load_map, with_road_preset

db_app = typer.Typer(help="Inspect and export descriptor databases.", no_args_is_help=True)
app.add_typer(db_app, name="db")

# The names are written out so that the help needs no import of the methods (tests/test_cli_app.py
# checks them against interkey.methods.METHODS and interkey.describe.orient.POLICIES).
MethodOption = typer.Option(
    "interkey", "--method", help="Descriptor method: interkey, scan-context, brisk, brisk-cv."
)
POLICY_HELP = "Symmetric policy: all, smallest-angle, every-branch."


@app.command("build-db")
def build_db(
    map_path: Path = MapArgument,
    out: Path = out_option("Database file to write (.ikdb)."),
    method: str = MethodOption,
    buildings: Path | None = BuildingsOption,
    roads: str | None = RoadsOption,
    workers: int = typer.Option(
        1, "--workers", min=1, help="Worker processes (a local Dask cluster when more than one)."
    ),
    scheduler: str | None = typer.Option(
        None,
        "--scheduler",
        help="Address of an existing Dask scheduler (e.g. tcp://head:8786); its workers must see --work-dir.",
        show_default=False,
    ),
    work_dir: Path | None = typer.Option(
        None,
        "--work-dir",
        help="Folder for the map's tiles while building (default: beside --out).",
        show_default=False,
    ),
    require_buildings: bool = typer.Option(
        False,
        "--require-buildings",
        help="Refuse a map without buildings (exit 2, nothing written) instead of warning.",
    ),
    config: Path | None = ConfigOption,
) -> None:
    """Describe every intersection of a map, tile by tile, and write the descriptor database (one
    file, memory-mapped when opened). The same map gives the same bytes with any --workers.

    A map without buildings is built with a warning (its building imprints are empty), or refused
    with --require-buildings."""
    from ..database.build import build_tiled
    from ..methods import get_method

    cfg = with_road_preset(load_config(config), roads)
    get_method(method, cfg)  # an unknown method fails before the map is read
    # Bounds of the machine, before the map is read (docs/reliability.md, "Bounds").
    if scheduler is not None:
        scheduler = check_scheduler_address(scheduler)
    check_workers(workers)
    db_kind = "an interkey database"
    check_output_file(out, map_path, buildings, config, kind=db_kind, accept=_is_database)
    with progress_bar("splitting the map (records)") as split, progress_bar("describing tiles") as tiles:
        db, report = build_tiled(
            map_path, cfg, method=method, buildings=buildings, workers=workers, scheduler=scheduler,
            work_dir=work_dir or out.resolve().parent, progress=tiles, split_progress=split,
            require_buildings=require_buildings,
        )  # fmt: skip
    db.save(out)
    typer.echo(f"wrote {out}")
    _echo_info(db.info())
    peak = max(report.peak_rss_mb.values(), default=0.0)
    typer.echo(f"workers: {report.workers} (peak memory per worker {peak:.0f} MB)")


@db_app.command("info")
def db_info(db_path: Path = typer.Argument(..., help="Database file.", show_default=False)) -> None:
    """Print a database's summary as `key: value` lines."""
    from ..database.ikdb import load_database

    _echo_info(load_database(db_path).info())


@db_app.command("export")
def db_export(
    db_path: Path = typer.Argument(..., help="Database file.", show_default=False),
    geojson: Path = typer.Option(
        ...,
        "--geojson",
        "-o",
        "--out",
        help="GeoJSON file to write (RFC 7946, WGS84): one point per keypoint with its node id, "
        "heading and symmetry, one per intersection without a keypoint with the reason.",
        show_default=False,
    ),
) -> None:
    """Export a database's keypoints as GeoJSON, for QGIS or a web map."""
    from ..database.ikdb import load_database
    from ..exports import keypoints_collection
    from ..formats.geojson import write_geojson

    check_output_file(geojson, db_path, kind="a GeoJSON file", accept=is_geojson_file)
    db = load_database(db_path)
    write_geojson(geojson, keypoints_collection(db, name=f"{db_path.name} ({db.method})"))
    missing = int((db.site_keypoints == 0).sum())
    typer.echo(f"wrote {geojson}: {len(db)} keypoints, {missing} intersections without one")


PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _is_database(path: Path) -> bool:
    """Whether ``path`` is an interkey database (schema 2's magic, or schema 1's ``.npz``: a zip
    holding the database's members), the only file ``build-db -o`` replaces."""
    import zipfile

    from ..formats.arrays import is_array_file

    if is_array_file(path):
        return True
    try:
        with zipfile.ZipFile(path) as zf:
            names = set(zf.namelist())
    except (OSError, zipfile.BadZipFile, ValueError):
        return False
    return "meta.npy" in names or "descriptors.npy" in names


def is_geojson_file(path: Path) -> bool:
    """Whether ``path`` starts like a GeoJSON FeatureCollection (a file ``--geojson`` replaces)."""
    with open(path, "rb") as fh:
        head = fh.read(4096).decode("utf-8", "replace")
    return head.lstrip().startswith("{") and '"FeatureCollection"' in head


def _echo_info(info: dict[str, str]) -> None:
    for key, value in info.items():
        typer.echo(f"{key}: {value}")


@app.command("describe")
def describe_cmd(
    map_path: Path = MapArgument,
    node: int = typer.Option(
        ...,
        "--node",
        help="OSM id of the intersection (write negative ids as --node=-123).",
        show_default=False,
    ),
    out: Path = out_option("PNG to write."),
    keypoint: int = typer.Option(1, "--keypoint", min=1, help="Which keypoint of a symmetric intersection."),
    policy: str = typer.Option("all", "--policy", help=POLICY_HELP),
    buildings: Path | None = BuildingsOption,
    roads: str | None = RoadsOption,
    config: Path | None = ConfigOption,
) -> None:
    """Draw how InterKey describes one map intersection, like the paper's Fig. 2.

    The refined combined imprint, sampling pattern, branch lines, original and refined points, the
    characteristic orientation, and the unrolled descriptor."""
    from ..describe import describe_mitigated, mitigate_site
    from ..describe.orient import POLICIES
    from ..fileio import atomic_write_bytes
    from ..osm.imprint import map_sites
    from ..viz.descriptor import render_description

    cfg = with_road_preset(load_config(config), roads)
    if policy not in POLICIES:
        raise InterkeyError(f"--policy: unknown symmetric policy {policy!r} (known: {', '.join(POLICIES)})")
    png = file_starts_with(PNG_MAGIC)
    check_output_file(out, map_path, buildings, config, kind="a PNG image", accept=png)
    data = load_map(map_path, buildings)
    (site,) = map_sites(data, cfg, node_ids=[node])
    mit = mitigate_site(site, cfg.describe)
    desc = describe_mitigated(mit, cfg.describe, policy)  # type: ignore[arg-type]
    if not desc.ok:
        raise InterkeyError(f"{map_path}: node {node} gives no keypoint ({desc.reason})")
    if keypoint > len(desc.keypoints):
        raise InterkeyError(f"--keypoint {keypoint}: node {node} has {len(desc.keypoints)} keypoint(s)")
    png = render_description(
        site,
        mit,
        desc.keypoints[keypoint - 1],
        cfg.describe,
        title=f"node {node}",
        n_keypoints=len(desc.keypoints),
        which=keypoint,
    )
    atomic_write_bytes(out, png)
    kp = desc.keypoints[keypoint - 1]
    typer.echo(
        f"node {node}: {desc.branches} branches, {len(desc.keypoints)} keypoint(s), "
        f"symmetric: {kp.symmetric}, refined offset: {math.hypot(kp.pose.x, kp.pose.y):.2f} m, "
        f"orientation: {math.degrees(kp.pose.yaw):.1f} deg"
    )
    typer.echo(f"wrote {out}")
