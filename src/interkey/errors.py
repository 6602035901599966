"""Exceptions raised by the library.

The library never prints or exits. Every error a user can cause by giving bad input is an
:class:`InterkeyError` (or a subclass) whose message names the file or option and the problem; the
command-line interface turns it into one line on stderr and exit code 2.
"""

from __future__ import annotations


class InterkeyError(Exception):
    """Base class of every error caused by bad input or an impossible request."""


class ConfigError(InterkeyError):
    """A configuration key is unknown, of the wrong type or out of range."""


class InputFileError(InterkeyError):
    """An input file is missing, unreadable, truncated or not of the expected format."""

    def __init__(self, path: object, problem: str) -> None:
        self.path = str(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}")


class MapError(InterkeyError):
    """A map is valid OSM but unusable (no drivable roads, no intersections, ...)."""


class DatabaseError(InterkeyError):
    """A descriptor database is corrupt, of another schema version, or inconsistent with a query."""


class SequenceError(InterkeyError):
    """A LiDAR sequence on disk is inconsistent (missing frames, mismatched labels, bad poses)."""


MESSAGE_VALUE_CHARS = 60
"""The longest rendering of a user's value that a message may hold (:func:`brief`)."""


def brief(value: object, limit: int = MESSAGE_VALUE_CHARS) -> str:
    """``repr(value)`` cut to ``limit`` characters (with ``...``), for messages.

    A value from a user's file may be huge (a YAML alias bomb expands to gigabytes, a mutated file
    holds megabytes on one line), so no message prints one whole. Containers are not rendered in
    full before cutting: their repr is built from their first items only."""
    text = _bounded_repr(value, limit + 1, depth=0)
    text = " ".join(text.split())  # one line, whatever the value holds
    return text if len(text) <= limit else text[: max(0, limit - 3)] + "..."


def _bounded_repr(value: object, budget: int, *, depth: int) -> str:
    """A repr of at most about ``budget`` characters that never walks a whole container."""
    if isinstance(value, (list, tuple, set, frozenset, dict)):
        if depth > 3:
            return "[...]" if isinstance(value, list) else "{...}" if isinstance(value, dict) else "(...)"
        items = value.items() if isinstance(value, dict) else value
        opener, closer = {list: "[]", tuple: "()", dict: "{}"}.get(type(value), "{}")
        parts: list[str] = []
        used = 0
        for i, item in enumerate(items):
            if used > budget or i >= 20:
                parts.append("...")
                break
            if isinstance(value, dict):
                k, v = item
                key = _bounded_repr(k, budget, depth=depth + 1)
                s = f"{key}: {_bounded_repr(v, budget, depth=depth + 1)}"
            else:
                s = _bounded_repr(item, budget, depth=depth + 1)
            parts.append(s)
            used += len(s) + 2
        one = "," if isinstance(value, tuple) and len(parts) == 1 else ""
        return opener + ", ".join(parts) + one + closer
    if isinstance(value, (str, bytes)) and len(value) > budget:
        return repr(value[:budget]) + "..."
    try:
        text = repr(value)
    except Exception:  # a hostile object's repr; messages never fail
        text = f"<{type(value).__name__}>"
    return text[: budget + 3]


def clip(text: str, limit: int = 120) -> str:
    """``text`` on one line and cut to ``limit`` characters (with ``...``), for messages that
    quote a library's own words or a line of a user's file."""
    one = " ".join(str(text).split())
    return one if len(one) <= limit else one[: max(0, limit - 3)] + "..."


class Terminated(BaseException):
    """SIGTERM or SIGHUP, raised by the command line's signal handler so that a terminated command
    unwinds like one interrupted with Ctrl-C (``KeyboardInterrupt``): temporary output folders are
    removed, locks freed. A ``BaseException``, like ``KeyboardInterrupt``, so that no ``except
    Exception`` swallows it; not an :class:`InterkeyError`: nothing was wrong with the input.
    ``signum`` is the signal (15 SIGTERM, 1 SIGHUP); the command exits ``128 + signum``."""

    def __init__(self, signum: int = 15) -> None:
        super().__init__(signum)
        self.signum = signum

    @property
    def message(self) -> str:
        """What the command line prints: ``terminated`` (SIGTERM), ``terminated (hang-up)``."""
        names = {15: "", 1: " (hang-up)"}
        return "terminated" + names.get(self.signum, f" (signal {self.signum})")

    @property
    def exit_code(self) -> int:
        return 128 + self.signum
