"""Running the command line in-process, as `interkey.cli.main` (which owns the exit codes)."""

from __future__ import annotations

import pytest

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
