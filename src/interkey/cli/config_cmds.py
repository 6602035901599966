"""`interkey config ...`: inspect the configuration."""

from __future__ import annotations

from pathlib import Path

import typer

from .. import config as cfgmod
from .app import ConfigOption, app, load_config

config_app = typer.Typer(help="Inspect the configuration.", no_args_is_help=True)
app.add_typer(config_app, name="config")


@config_app.command("dump")
def dump(config: Path | None = ConfigOption) -> None:
    """Print the resolved configuration (defaults = the paper's Table II) as YAML."""
    typer.echo(cfgmod.dump_yaml(load_config(config)), nl=False)
