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
