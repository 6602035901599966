"""Running the command line in-process, as `interkey.cli.main` (which owns the exit codes)."""

from __future__ import annotations

import pytest
import typer

from interkey.cli import main


def run_cli(args: list[object]) -> int:
    """Exit code of ``interkey ARGS`` (0 when the command returns normally)."""
    try:
        main([str(a) for a in args])
    except SystemExit as exc:
        return int(exc.code or 0)
    return 0


def run_cli_capture(args: list[object], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    """Exit code, stdout and stderr of ``interkey ARGS``."""
    code = run_cli(args)
    out, err = capsys.readouterr()
    return code, out, err


def command_paths() -> list[list[str]]:
    """Every command and command group of ``interkey`` as its words (``["db", "info"]``), the
    root (``[]``) first."""
    from interkey.cli import app

    def walk(group: typer.Typer, words: list[str]) -> list[list[str]]:
        out = [words]
        for info in group.registered_commands:
            assert info.callback is not None
            out.append([*words, info.name or info.callback.__name__.replace("_", "-")])
        for sub in group.registered_groups:
            assert sub.typer_instance is not None and isinstance(sub.name, str)
            out.extend(walk(sub.typer_instance, [*words, sub.name]))
        return out

    return walk(app, [])
