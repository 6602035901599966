"""The typer application object and what every command module shares: the consoles, the progress
bar, and the options defined once (``-o/--out``, ``--config``, the map arguments, ``-q``/``-v``,
which :func:`interkey.cli.main` adds to every command, and the root's ``--version``).

This module and the command modules import only light things at module level (typer, rich, the
configuration); the library's stages are imported inside the commands, so that ``interkey --help``
starts in a fraction of a second and never loads matplotlib.
"""

from __future__ import annotations

import logging
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import typer
from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)
from typer.core import TyperCommand, TyperGroup, TyperOption

from .. import __version__
from .. import config as cfgmod
from ..config import Config
from ..progress import ProgressFn


def _without_value_types(params: list[Any]) -> list[Any]:
    """``params`` with no type shown beside an option that takes no value: typer's rich help
    writes one beside every option (``<bool>`` beside ``--quiet`` and ``--help``, ``<int>``
    beside the count ``-v``), which reads as if the flag wanted an argument."""
    for param in params:
        if isinstance(param, TyperOption) and (param.is_flag or param.count) and param.metavar is None:
            param.metavar = ""
    return params


class Command(TyperCommand):
    """The class of every command (:func:`interkey.cli._prepare` sets it): flags without a type."""

    def get_params(self, ctx: typer.Context) -> list[Any]:
        return _without_value_types(super().get_params(ctx))


class Group(TyperGroup):
    """The class of every command group, the root included: flags without a type."""

    def get_params(self, ctx: typer.Context) -> list[Any]:
        return _without_value_types(super().get_params(ctx))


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

_verbosity = {"quiet": False, "verbose": 0}


def set_verbosity(*, quiet: bool | None = None, verbose: int | None = None) -> None:
    """``-q``: no progress bars and no messages on stdout's console (warnings and errors still
    show); ``-v``: info logs, ``-vv``: debug logs. Called as the options are parsed."""
    if quiet is not None:
        _verbosity["quiet"] = quiet
    if verbose is not None:
        _verbosity["verbose"] = verbose
    v = _verbosity["verbose"]
    logging.getLogger("interkey").setLevel(
        logging.DEBUG if v >= 2 else logging.INFO if v == 1 else logging.WARNING
    )
    console.quiet = bool(_verbosity["quiet"])


def _on_quiet(value: bool) -> None:
    if value:
        set_verbosity(quiet=True)


def _on_verbose(value: int) -> None:
    if value:
        set_verbosity(verbose=value)


QuietOption = typer.Option(
    False,
    "-q",
    "--quiet",
    callback=_on_quiet,
    help="No progress bars or messages; warnings and errors still show.",
)
VerboseOption = typer.Option(
    0, "-v", "--verbose", count=True, callback=_on_verbose, help="More log output: -v info, -vv debug."
)


def _on_version(value: bool) -> None:
    if value:
        typer.echo(f"interkey {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(
        False, "--version", is_eager=True, callback=_on_version, help="Print the version and exit."
    ),
    quiet: bool = QuietOption,
    verbose: int = VerboseOption,
) -> None:
    """Global localization on OpenStreetMap by cross-modal intersection keypoints (InterKey)."""


ConfigOption = typer.Option(
    None, "--config", help="YAML file overriding any subset of the defaults (see `interkey config dump`)."
)


ForceOption = typer.Option(
    False,
    "--force",
    help="Replace an earlier output folder of this command even when it holds files interkey did not "
    "write (they are deleted with it).",
)


def out_option(help: str, *, default: Path | None = None) -> Any:
    """The ``-o/--out`` option of a command that writes (required when ``default`` is None)."""
    if default is None:
        return typer.Option(..., "-o", "--out", help=help, show_default=False)
    return typer.Option(default, "-o", "--out", help=help)


def load_config(path: Path | None) -> Config:
    """The defaults, overridden by ``path`` when given (errors name the key)."""
    return cfgmod.load(path)


def progress_enabled() -> bool:
    """False under ``-q``: the quiet console shows no progress either."""
    return not console.quiet


@contextmanager
def progress_bar(description: str, *, enabled: bool = True) -> Iterator[ProgressFn]:
    """A rich progress bar on stderr (done/total, elapsed, remaining), handed to the library as a
    ``progress(done, total)``. Off under ``-q``."""
    if not (enabled and progress_enabled()):
        yield lambda done, total: None
        return
    with Progress(
        TextColumn("{task.description}", style="bold", markup=False),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TextColumn("eta"),
        TimeRemainingColumn(),
        console=err_console,
        transient=True,
    ) as bar:
        task = bar.add_task(description, total=None)

        def update(done: int, total: int) -> None:
            bar.update(task, completed=done, total=total or None)  # 0: not known (yet)

        yield update


MapArgument = typer.Argument(
    ...,
    help="OSM map: .osm, .osm.bz2, .osm.pbf, Overpass JSON (.json), or a GeoJSON roads file "
    "(buildings: --buildings).",
    show_default=False,
)
BuildingsOption = typer.Option(
    None,
    "--buildings",
    help="GeoJSON buildings for a GeoJSON roads MAP (default: the sibling *_buildings.geojson).",
)
