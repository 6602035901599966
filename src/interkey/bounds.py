"""Bounds on the work and memory a request asks for, checked before anything is allocated.

Every key and option is checked against its own range where it is read (``config.py``'s
``min``/``max``, typer's ``min``; the pixels per imprint, which two keys ask for together, in
``config.py`` too); the bounds here are those of the command line's options, some of which depend
on the machine. Each refusal is one
:class:`~interkey.errors.InterkeyError` line naming the key or option and the bound
(``docs/reliability.md``, "Bounds").
"""

from __future__ import annotations

import math
import os
import re

from .errors import InterkeyError, brief

MAX_ROUTE_M = 20_000.0
"""The longest simulated drive, metres (20 km: about 2000 s and 20 000 scans at 10 Hz, some
45 GB written by ``sim``; KITTI's longest sequence is 5 km)."""

MAX_REGION_TOWNS = 10_000
"""The most towns of ``town --tiles ROWSxCOLS`` (100 x 100, about 5 million intersections and
150 km across; 45 x 45 is about 110 000 intersections)."""

WORKERS_PER_CORE = 4
"""``--workers`` may be at most this many times the CPU cores (each worker is a process with a
dozen file descriptors and its own copy of the stages' memory; ten thousand of them exhaust the
open-file limit long before they do any work)."""


def check_route_length(length_m: float, *, key: str = "--length") -> float:
    """``length_m`` if it is a finite drive length of at most :data:`MAX_ROUTE_M`, else an
    :class:`InterkeyError` naming ``key``."""
    if not (isinstance(length_m, (int, float)) and math.isfinite(length_m) and 0 < length_m <= MAX_ROUTE_M):
        raise InterkeyError(
            f"{key}: {brief(length_m)} m is not a drive length within (0, {MAX_ROUTE_M:.0f}] metres"
        )
    return float(length_m)


def check_region(rows: int, cols: int, *, key: str = "--tiles") -> None:
    """Refuse a region of more than :data:`MAX_REGION_TOWNS` towns."""
    if rows * cols > MAX_REGION_TOWNS:
        raise InterkeyError(
            f"{key}: {rows}x{cols} = {rows * cols} towns, above the bound of {MAX_REGION_TOWNS} "
            "(100x100, about 5 million intersections)"
        )


def cpu_cores() -> int:
    """The CPU cores this process may run on (its affinity where the system says, else all)."""
    try:
        return len(os.sched_getaffinity(0)) or 1
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def check_workers(workers: int, *, key: str = "--workers") -> int:
    """``workers`` if at most :data:`WORKERS_PER_CORE` x :func:`cpu_cores`, else an
    :class:`InterkeyError` naming ``key`` and the bound."""
    cores = cpu_cores()
    bound = WORKERS_PER_CORE * cores
    if workers > bound:
        raise InterkeyError(
            f"{key}: {workers} worker processes is more than {WORKERS_PER_CORE} x the {cores} CPU "
            f"core(s) of this machine ({bound}); a larger cluster is given with --scheduler"
        )
    return workers


_ADDRESS = re.compile(
    r"(?P<scheme>[a-z]+)://(?P<host>\[[0-9a-fA-F:.]+\]|[^\s/:\[\]]+):(?P<port>[0-9]{1,5})/?"
)
SCHEDULER_SCHEMES = ("tcp", "tls", "ws", "wss", "ucx", "inproc")


def check_scheduler_address(address: str, *, key: str = "--scheduler") -> str:
    """``address`` if it reads as a Dask scheduler's address (``tcp://host:port``, or another of
    :data:`SCHEDULER_SCHEMES`, port 1-65535), else an :class:`InterkeyError` naming ``key``;
    checked before the map is read, so that a typo does not fail after the split."""
    m = _ADDRESS.fullmatch(address.strip())
    if m is None or m.group("scheme") not in SCHEDULER_SCHEMES or not 0 < int(m.group("port")) < 65536:
        raise InterkeyError(
            f"{key}: {brief(address)} is not a scheduler address such as tcp://head:8786 "
            f"(schemes: {', '.join(SCHEDULER_SCHEMES)})"
        )
    return address.strip()


__all__ = [
    "MAX_REGION_TOWNS",
    "MAX_ROUTE_M",
    "WORKERS_PER_CORE",
    "check_region",
    "check_route_length",
    "check_scheduler_address",
    "check_workers",
    "cpu_cores",
]
