"""Command-line interface. ``main`` turns every :class:`~interkey.errors.InterkeyError` into one
line on stderr and exit code 2; the commands live in one module per group."""

from __future__ import annotations

import importlib
import logging
import sys

from rich.text import Text

from ..errors import InterkeyError
from .app import app, err_console

# Command groups register themselves on `app` when imported. A group whose stage is not
# installed yet is simply absent from the CLI.
_COMMAND_MODULES = ("config_cmds", "map_cmds", "db_cmds", "sim_cmds", "run_cmds", "eval_cmds")
for _name in _COMMAND_MODULES:
    try:
        importlib.import_module(f"{__name__}.{_name}")
    except ModuleNotFoundError as _exc:
        if _exc.name != f"{__name__}.{_name}":
            raise


def _error(message: str) -> None:
    """One line on stderr: a red ``error:`` and the message exactly as the library wrote it."""
    err_console.print(Text.assemble(("error:", "red"), " ", message), soft_wrap=True)


def main(argv: list[str] | None = None) -> None:
    """Entry point of the ``interkey`` script."""
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    try:
        app(args=argv, standalone_mode=True)
    except InterkeyError as exc:
        _error(str(exc))
        sys.exit(2)
    except OSError as exc:
        # A file-system failure the library did not foresee is still the user's input or machine.
        where = f"{exc.filename}: " if exc.filename else ""
        _error(where + (exc.strerror or str(exc)))
        sys.exit(2)
    except KeyboardInterrupt:
        err_console.print("interrupted", style="red")
        sys.exit(130)


__all__ = ["app", "main"]
