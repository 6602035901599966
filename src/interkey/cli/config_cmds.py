"""`interkey config ...`: inspect the configuration."""

from __future__ import annotations

from pathlib import Path

import typer

from .. import config as cfgmod
from .app import ConfigOption, app, load_config

config_app = typer.Typer(help="Inspect the configuration.", no_args_is_help=True)
app.add_typer(config_app, name="config")


@config_app.command("dump")
def dump(
    config: Path | None = ConfigOption,
    paper: bool = typer.Option(
        False, "--paper", help="Every addition beyond the paper set back to the paper's (after --config)."
    ),
) -> None:
    """Print the resolved configuration as YAML (save it to edit it, pass it back with --config).

    With --paper, the paper mode: the keys of ``config.PAPER_MODE`` override the defaults and
    --config alike (``interkey config dump --paper > paper.yaml``)."""
    cfg = load_config(config)
    typer.echo(cfgmod.dump_yaml(cfgmod.paper_mode(cfg) if paper else cfg), nl=False)
