"""`interkey town` and `interkey imprints`: the map side on the command line (Sec. III-A).

:func:`load_map` and :func:`summary_line` are shared with the other command modules."""

from __future__ import annotations

import dataclasses
import logging
from pathlib import Path
from typing import TYPE_CHECKING

import typer
from rich.text import Text

from ..config import ROAD_PRESETS, Config, RoadsConfig
from ..errors import ConfigError
from .app import (
    BuildingsOption,
    ConfigOption,
    ForceOption,
    MapArgument,
    app,
    err_console,
    load_config,
    out_option,
    progress_bar,
)

if TYPE_CHECKING:
    from ..types import MapData

log = logging.getLogger(__name__)


def load_map(map_path: Path, buildings: Path | None) -> MapData:
    """Read the MAP argument (and ``--buildings``) of a command, with a spinner on stderr.

    Errors are :class:`~interkey.errors.InterkeyError` naming the file (exit code 2 through
    ``main``)."""
    from ..osm.read import read_map

    with err_console.status(Text(f"reading {map_path}"), spinner="dots"):
        data = read_map(map_path, buildings=buildings)
    log.info(
        "%s: %d road nodes, %d road edges, %d buildings, %d areas",
        map_path, data.roads.n_nodes, data.roads.n_edges, len(data.buildings), len(data.areas),
    )  # fmt: skip
    return data


def summary_line(data: MapData, cfg: RoadsConfig) -> str:
    """``intersections: N  buildings: B  road_edges: E`` -- N intersection nodes and E edges of
    the drivable graph of ``cfg``, B buildings of the map. Scripts parse this line."""
    from ..osm.graph import drivable_graph, intersection_nodes

    graph = drivable_graph(data.roads, cfg, source=data.source)
    n = len(intersection_nodes(graph, source=data.source, preset=cfg.preset))
    return f"intersections: {n}  buildings: {len(data.buildings)}  road_edges: {graph.n_edges}"


def with_road_preset(cfg: Config, preset: str | None) -> Config:
    """``cfg`` with ``roads.preset`` replaced by a ``--roads`` option (checked here, since the
    option bypasses the config file's validation)."""
    if preset is None:
        return cfg
    if preset not in ROAD_PRESETS:
        raise ConfigError(f"--roads: unknown road preset {preset!r} (choose from {', '.join(ROAD_PRESETS)})")
    return cfg.replace(roads=dataclasses.replace(cfg.roads, preset=preset))


RoadsOption = typer.Option(
    None,
    "--roads",
    help=f"Road preset, overriding roads.preset: {', '.join(ROAD_PRESETS)}.",
    show_default=False,
)


@app.command("town")
def town(
    seed: int = typer.Option(0, "--seed", min=0, help="Seed of the procedural town."),
    out: Path = out_option("Output file: .osm, .osm.bz2 (a region also .osm.pbf)."),
    tiles: str | None = typer.Option(
        None,
        "--tiles",
        help="A region of ROWSxCOLS towns of varied layouts joined by roads (45x45: ~110 000 intersections).",
        show_default=False,
    ),
    config: Path | None = ConfigOption,
) -> None:
    """Write a procedural ~1.5 km x 1.5 km town near Karlsruhe as an OSM file, or with --tiles a
    region of many towns (same seed, same bytes)."""
    from ..osm.read import read_map
    from ..sim.region import parse_tiles, write_region
    from ..sim.town import write_town

    cfg = load_config(config)
    if tiles is not None:
        shape = parse_tiles(tiles)
        with progress_bar("generating towns") as progress:
            path = write_region(out, shape, seed, progress=progress)
        typer.echo(str(path))
        if shape[0] * shape[1] <= 16:  # reading a large region back only to count would take long
            typer.echo(summary_line(read_map(path), cfg.roads))
        else:
            typer.echo(f"towns: {shape[0] * shape[1]} (`interkey build-db` counts the intersections)")
        return
    path = write_town(out, seed)
    typer.echo(str(path))
    typer.echo(summary_line(read_map(path), cfg.roads))


IMPRINTS_MARKER = "interkey_imprints.json"
"""The marker of a folder of imprint PNGs: only a folder holding it is replaced by `interkey imprints`."""


@app.command("imprints")
def imprints(
    map_path: Path = MapArgument,
    out: Path = out_option("Folder for the PNGs (an earlier imprints folder there is replaced)."),
    node: list[int] | None = typer.Option(
        None,
        "--node",
        help="OSM id of an intersection to imprint (repeatable; default: all). "
        "Write negative ids as --node=-123.",
        show_default=False,
    ),
    raw: bool = typer.Option(
        False, "--raw", help="Write the imprints themselves (M x M, one pixel per cell), not pictures."
    ),
    buildings: Path | None = BuildingsOption,
    roads: str | None = RoadsOption,
    config: Path | None = ConfigOption,
    limit: int | None = typer.Option(None, "--limit", min=1, help="Imprint at most this many intersections."),
    force: bool = ForceOption,
) -> None:
    """Write the road, building and combined imprints of a map's intersections as PNGs.

    node_<id>_road.png, node_<id>_building.png and node_<id>_combined.png: pictures with a title,
    a scale bar and the node ringed (--raw: the M x M imprints pixel for pixel)."""
    import numpy as np

    from ..fileio import atomic_dir, claim_output
    from ..osm.imprint import MapImprinter
    from ..viz.imprint import combined_image, imprint_picture, write_png

    inputs = (map_path, buildings, config)
    with claim_output(out, marker=IMPRINTS_MARKER, inputs=inputs, force=force):  # before the map is read
        cfg = with_road_preset(load_config(config), roads)
        data = load_map(map_path, buildings)
        imprinter = MapImprinter(data, cfg)
        ids = list(dict.fromkeys(int(i) for i in (node if node else imprinter.node_ids.tolist())))
        if limit is not None:
            ids = ids[:limit]
        size = f"{cfg.image.size_m:g} m square, {cfg.image.resolution:g} m/px"
        with (
            atomic_dir(out, marker=IMPRINTS_MARKER) as tmp,
            progress_bar("imprinting intersections") as progress,
        ):
            for site in imprinter.sites(ids, progress=progress):
                stem = tmp / f"node_{site.node_id}"
                for layer in ("road", "building", "combined"):
                    path = stem.with_name(f"{stem.name}_{layer}.png")
                    if raw:
                        mask = getattr(site, layer, None)
                        write_png(path, combined_image(site) if mask is None else mask.astype(np.uint8) * 255)
                    else:
                        title = f"node {site.node_id}: {layer} imprint ({size})"
                        write_png(path, imprint_picture(site, layer, title=title))  # type: ignore[arg-type]
    typer.echo(f"wrote {3 * len(ids)} images of {len(ids)} intersections to {out}")
    typer.echo(summary_line(data, cfg.roads))
