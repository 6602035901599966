"""The typer application object and the helpers every command module shares."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from .. import config as cfgmod
from ..config import Config
from ..progress import ProgressFn

app = typer.Typer(
    name="interkey",
    help="Global localization on OpenStreetMap by cross-modal intersection keypoints (InterKey).",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
)

# Markup is off: messages hold user paths, which may contain brackets rich would interpret.
console = Console(markup=False, highlight=False)
err_console = Console(stderr=True, markup=False, highlight=False)

ConfigOption = typer.Option(
    None, "--config", help="YAML file overriding any subset of the defaults (see `interkey config dump`)."
)


def load_config(path: Path | None) -> Config:
    """The defaults, overridden by ``path`` when given (errors name the key)."""
    return cfgmod.load(path)


@contextmanager
def progress_bar(description: str, *, enabled: bool = True) -> Iterator[ProgressFn]:
    """A rich progress bar on stderr, handed to the library as a ``progress(done, total)``."""
    if not enabled:
        yield lambda done, total: None
        return
    with Progress(
        TextColumn("{task.description}", style="bold", markup=False),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        console=err_console,
        transient=True,
    ) as bar:
        task = bar.add_task(description, total=None)

        def update(done: int, total: int) -> None:
            bar.update(task, completed=done, total=total)

        yield update


MapArgument = typer.Argument(
    ...,
    help="OSM map: .osm, .osm.bz2, .osm.pbf, or a GeoJSON roads file (buildings: --buildings).",
    show_default=False,
)
BuildingsOption = typer.Option(
    None,
    "--buildings",
    help="GeoJSON buildings for a GeoJSON roads MAP (default: the sibling *_buildings.geojson).",
)
