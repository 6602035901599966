"""Command-line interface. ``main`` turns every :class:`~interkey.errors.InterkeyError` into one
line on stderr and exit code 2; the commands live in one module per group.

What every command gets without declaring it (added here to the commands registered on ``app``,
so that a new command has it too): ``-q/--quiet`` and ``-v/--verbose`` (:mod:`.app`), a one-line
summary of its docstring in the command list, its docstring's paragraphs reflowed (typer keeps a
docstring's line breaks, which then break lines mid-sentence at any other width), and no type
shown beside its flags (:class:`.app.Command`). The root has ``--version``.
"""

from __future__ import annotations

import functools
import importlib
import inspect
import logging
import re
import signal
import sys
import threading
import typing
import warnings
from collections.abc import Callable
from typing import Any

import typer
from rich.text import Text
from typer.core import TyperCommand
from typer.models import DefaultPlaceholder

from ..errors import InterkeyError, Terminated, clip
from ..signals import ending_signals
from .app import Command, Group, QuietOption, VerboseOption, app, console, err_console, set_verbosity

# Command groups register themselves on `app` when imported.
_COMMAND_MODULES = (
    "config_cmds",
    "map_cmds",
    "db_cmds",
    "sim_cmds",
    "run_cmds",
    "query_cmds",
    "eval_cmds",
    "calib_cmds",
    "realism_cmds",
    "odometry_cmds",
    "segment_cmds",
)
for _name in _COMMAND_MODULES:
    importlib.import_module(f"{__name__}.{_name}")


MAX_MESSAGE_CHARS = 2000
"""An error message longer than this is cut (a safety net: the library's messages are short)."""


def _error(message: str) -> None:
    """One line on stderr: a red ``error:`` and the message as the library wrote it (newlines,
    should one slip through from a library's text, become spaces)."""
    err_console.print(Text.assemble(("error:", "red"), " ", clip(message, MAX_MESSAGE_CHARS)), soft_wrap=True)


def _show_warning(
    message: Warning | str, category: type[Warning], filename: str, lineno: int, *args: object, **kw: object
) -> None:
    """Python warnings (numpy's, a library's) as one ``warning:`` line, like the log records."""
    logging.getLogger("interkey").warning("%s: %s", category.__name__, clip(str(message), 300))


def _terminate(signum: int, frame: object) -> None:
    raise Terminated(signum)


def _caused_by(exc: BaseException, kind: type[BaseException]) -> bool:
    """Whether ``kind`` is in the chain of causes and contexts of ``exc``."""
    return _cause(exc, kind) is not None


def _cause(exc: BaseException, kind: type[BaseException]) -> BaseException | None:
    """The first exception of ``kind`` in the chain of causes and contexts of ``exc``, or None."""
    seen: set[int] = set()
    e: BaseException | None = exc
    while e is not None and id(e) not in seen:
        if isinstance(e, kind):
            return e
        seen.add(id(e))
        e = e.__cause__ or e.__context__
    return None


class _ConsoleHandler(logging.Handler):
    """Log records as ``warning: message`` lines on stderr (through the console that draws the
    progress bars, so that a warning never tears a bar)."""

    def emit(self, record: logging.LogRecord) -> None:
        style = (
            "yellow"
            if record.levelno == logging.WARNING
            else "red"
            if record.levelno > logging.WARNING
            else "dim"
        )
        text = record.getMessage()
        if record.levelno < logging.WARNING:
            text = f"{record.name}: {text}"
        err_console.print(Text.assemble((f"{record.levelname.lower()}:", style), " ", text), soft_wrap=True)


_SUMMARY_END = re.compile(r"(?<!\d)\.\s(?!\d)|:\s|;\s")


def summary(help_text: str) -> str:
    """The one-line summary of a command's docstring for the command list: its first paragraph
    on one line, up to its first sentence end, colon or semicolon outside a `code` span."""
    first = " ".join(inspect.cleandoc(help_text).split("\n\n")[0].split())
    ends = _SUMMARY_END.finditer(first)
    cut = next((m for m in ends if first.count("`", 0, m.start()) % 2 == 0), None)
    return first[: cut.start()].rstrip(".") + "." if cut else first


def reflowed(help_text: str) -> str:
    """A command's docstring with each paragraph on one line (paragraphs stay apart), for the
    help to wrap at the terminal's width."""
    return "\n\n".join(" ".join(p.split()) for p in inspect.cleandoc(help_text).split("\n\n"))


def _with_shared_options(callback: Callable[..., Any]) -> Callable[..., Any]:
    """``callback`` with the keyword-only options ``-q`` and ``-v`` added to its signature (they
    act when parsed and are not passed on)."""
    if getattr(callback, "_interkey_shared", False):
        return callback
    sig = inspect.signature(callback, eval_str=True)
    hints = typing.get_type_hints(callback, include_extras=True)
    extra = [
        inspect.Parameter("quiet", inspect.Parameter.KEYWORD_ONLY, default=QuietOption, annotation=bool),
        inspect.Parameter("verbose", inspect.Parameter.KEYWORD_ONLY, default=VerboseOption, annotation=int),
    ]

    @functools.wraps(callback)
    def wrapper(*args: Any, quiet: bool = False, verbose: int = 0, **kwargs: Any) -> Any:
        return callback(*args, **kwargs)

    wrapper.__signature__ = sig.replace(parameters=[*sig.parameters.values(), *extra])  # type: ignore[attr-defined]
    wrapper.__annotations__ = {**hints, "quiet": bool, "verbose": int}
    wrapper._interkey_shared = True  # type: ignore[attr-defined]
    return wrapper


def _prepare(group: typer.Typer) -> None:
    """Shared options, summaries, reflowed help and the command classes on every command of
    ``group``, recursively (a command or group that declares its own class keeps it)."""
    if isinstance(group.info.cls, DefaultPlaceholder):
        group.info.cls = Group
    for info in group.registered_commands:
        if info.callback is not None:
            if info.help or info.callback.__doc__:
                info.help = reflowed(info.help or info.callback.__doc__ or "")
                if info.short_help is None:
                    info.short_help = summary(info.help)
            info.callback = _with_shared_options(info.callback)
        if info.cls is TyperCommand:  # typer's default
            info.cls = Command
    for sub in group.registered_groups:
        if sub.typer_instance is not None:
            _prepare(sub.typer_instance)


def main(argv: list[str] | None = None) -> None:
    """Entry point of the ``interkey`` script (and of ``python -m interkey``)."""
    # The library logs under "interkey"; its records are shown by this handler (the root logger
    # has none outside of test runners, so nothing is printed twice).
    logging.getLogger("interkey").handlers = [_ConsoleHandler()]
    set_verbosity(quiet=False, verbose=0)
    _prepare(app)
    # SIGTERM and SIGHUP unwind like Ctrl-C: temporary output folders are removed and locks released.
    in_main = threading.current_thread() is threading.main_thread()
    previous = {s: signal.signal(s, _terminate) for s in ending_signals()} if in_main else {}
    shown = warnings.showwarning
    warnings.showwarning = _show_warning  # type: ignore[assignment]
    try:
        app(args=argv, prog_name="interkey", standalone_mode=True)
    except InterkeyError as exc:
        _error(str(exc))
        sys.exit(2)
    except OSError as exc:
        # A file-system failure the library did not foresee is still the user's input or machine.
        where = f"{exc.filename}: " if exc.filename else ""
        _error(where + (exc.strerror or str(exc)))
        sys.exit(2)
    except KeyboardInterrupt:  # outside the command (typer handles those within)
        err_console.print("interrupted", style="red")
        sys.exit(130)
    except Terminated as exc:
        err_console.print(exc.message, style="red")
        sys.exit(exc.exit_code)
    except SystemExit as exc:
        # typer turns a Ctrl-C inside a command into a silent exit 130; say what happened.
        if exc.code == 130 and _caused_by(exc, KeyboardInterrupt):
            err_console.print("interrupted", style="red")
        raise
    except RuntimeError as exc:
        # Python 3.11 wraps an interrupt that lands while a class is being defined (a stage
        # imported inside a command) in a RuntimeError.
        ended = _cause(exc, Terminated)
        if isinstance(ended, Terminated):
            err_console.print(ended.message, style="red")
            sys.exit(ended.exit_code)
        if _caused_by(exc, KeyboardInterrupt):
            err_console.print("interrupted", style="red")
            sys.exit(130)
        raise
    finally:
        console.quiet = False
        warnings.showwarning = shown
        for s, handler in previous.items():
            signal.signal(s, handler)


__all__ = ["app", "main", "summary"]
