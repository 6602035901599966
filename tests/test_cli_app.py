"""The command line as a whole: version, `python -m interkey`, a light import, help text, the
options every command shares."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

from clihelp import command_paths, run_cli_capture
from interkey import __version__
from interkey.cli import app, summary

HEAVY = ("matplotlib", "numba", "cv2", "scipy", "shapely", "pyproj", "osmium")


def test_import_of_the_cli_loads_no_stage() -> None:
    """`interkey --help` stays fast: importing the CLI loads neither matplotlib nor any other
    heavy library of the stages (they are imported inside the commands)."""
    code = f"import sys, interkey.cli; print(sorted(m for m in {HEAVY!r} if m in sys.modules))"
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert res.stdout.strip() == "[]"


def test_version_and_python_dash_m(capsys: pytest.CaptureFixture[str]) -> None:
    assert run_cli_capture(["--version"], capsys)[:2] == (0, f"interkey {__version__}\n")
    res = subprocess.run([sys.executable, "-m", "interkey", "--version"], capture_output=True, text=True)
    assert res.returncode == 0 and res.stdout == f"interkey {__version__}\n"
    res = subprocess.run([sys.executable, "-m", "interkey", "config", "dump", "--config", "/nowhere.yaml"],
                         capture_output=True, text=True)  # fmt: skip
    assert res.returncode == 2 and res.stderr.startswith("error: /nowhere.yaml")


def test_help_has_one_line_per_command(capsys: pytest.CaptureFixture[str]) -> None:
    assert summary("Localize a sequence on DB: one query per window, eq. 8 for\n matches.") == (
        "Localize a sequence on DB."
    )
    assert summary("Uses eq. 8 and Fig. 2.\n\nMore.") == "Uses eq. 8 and Fig. 2."
    assert summary("Print it as `key: value` lines: more.") == "Print it as `key: value` lines."
    code, out, _ = run_cli_capture(["--help"], capsys)
    assert code == 0
    for info in app.registered_commands:
        assert info.short_help and "\n" not in info.short_help
        assert info.short_help[:30] in out


def test_every_command_takes_quiet_verbose_and_out(capsys: pytest.CaptureFixture[str]) -> None:
    from interkey.describe.orient import POLICIES
    from interkey.methods import METHODS

    writers = {
        "town", "imprints", "build-db", "describe", "sim", "localize", "evaluate", "benchmark", "demo",
        "query", "calibrate-thresholds",
    }  # fmt: skip
    for cmd in [["config", "dump"], ["db", "info"], ["db", "export"], *([c] for c in sorted(writers))]:
        code, out, _ = run_cli_capture([*cmd, "--help"], capsys)
        assert code == 0 and "--quiet" in out and "--verbose" in out, cmd
        if cmd[0] in writers or cmd == ["db", "export"]:
            assert "-o" in out and "--out" in out, cmd
    help_text = (
        run_cli_capture(["build-db", "--help"], capsys)[1]
        + run_cli_capture(["describe", "--help"], capsys)[1]
    )
    assert all(m in help_text for m in METHODS) and all(p in help_text for p in POLICIES)


def test_verbose_shows_info_logs(tmp_path, capsys: pytest.CaptureFixture[str]) -> None:
    from synthetic import write_tiny_map

    roads, _, _ = write_tiny_map(tmp_path)
    code, _, err = run_cli_capture(["build-db", str(roads), "-o", str(tmp_path / "db.npz"), "-v"], capsys)
    assert code == 0 and "info: interkey.database.build:" in err and "tiles of" in err
    code, _, err = run_cli_capture(["-q", "build-db", str(roads), "-o", str(tmp_path / "db.npz")], capsys)
    assert code == 0 and "info:" not in err


def test_interrupt_in_the_command_lines_set_up_is_one_line(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """Ctrl-C after the import but before the command line's handlers are in place (its set-up
    of the app, which under load can be where a start-up interrupt lands): "interrupted", exit
    130, no traceback."""
    import interkey.cli as cli
    from interkey import __main__ as entry

    def interrupted(_app: object) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(cli, "_prepare", interrupted)
    with pytest.raises(SystemExit) as exit_info:
        entry.main()
    assert exit_info.value.code == 130
    assert capsys.readouterr().err == "interrupted\n"


@pytest.mark.parametrize("columns", [80, 120])
def test_help_wraps_at_words_and_shows_no_type_beside_a_flag(
    columns: int, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """Every command's --help at two widths: the lines of its description are filled word by
    word (a docstring's own line breaks would end lines mid-sentence), and a flag (--help,
    --quiet, --verbose, --version) shows no type such as ``<bool>``: it takes no value."""
    monkeypatch.setenv("COLUMNS", str(columns))
    flag = re.compile(r"^│\s*(--help|--quiet|--verbose|--version)\b")
    for words in command_paths():
        code, out, _ = run_cli_capture([*words, "--help"], capsys)
        assert code == 0, words
        lines = out.splitlines()
        assert "<bool>" not in out and any(flag.match(line) for line in lines), words
        assert all("<" not in line for line in lines if flag.match(line)), words
        # The description: from the usage line to the first panel, one space of padding each side.
        start = next(i for i, line in enumerate(lines) if "Usage:" in line) + 1
        end = next((i for i, line in enumerate(lines) if line.startswith("╭")), len(lines))
        for line, following in zip(lines[start:end], lines[start + 1 : end], strict=False):
            if line.strip() and following.split():
                fits = len(line.strip()) + 1 + len(following.split()[0]) <= columns - 2
                assert not fits, f"interkey {' '.join(words)} --help breaks early: {line.strip()!r}"


def test_a_missing_odometry_file_is_named_as_the_command_lines_option(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The reader's messages name ``--odometry PATH`` and ``--odometry ground-truth``, the
    command line's words, not the keyword ``odometry=PATH`` of the Python function."""
    seq = tmp_path / "seq"
    (seq / "velodyne").mkdir(parents=True)
    (seq / "times.txt").write_text("0.0\n0.1\n")
    base = ["localize", "--method", "osm-context", "--sequence", seq, "-o", tmp_path / "run"]
    code, _, err = run_cli_capture(base, capsys)
    assert code == 2
    assert (
        "pass --odometry PATH (KITTI or TUM format), --odometry kiss-icp to compute it from the scans" in err
    )
    assert "or --odometry ground-truth to use" in err
    code, _, err2 = run_cli_capture([*base, "--odometry", "ground-truth"], capsys)
    assert code == 2 and "--odometry ground-truth asked for, but the sequence has no poses.txt" in err2
    assert not re.search(r"\b[a-z_]+=(PATH|')", err + err2)
