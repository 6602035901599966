"""Keep the memory of freed temporary arrays in the process's heap (glibc), so that the next window's
arrays of the same sizes reuse pages that are already mapped.

Every keyframe window allocates and frees the same large temporary arrays: per-pixel counts of an
imprint (750 x 750 int32, 2.2 MB), the thinning's and pruning's work arrays, a keyframe's
thinning grid (several MB). glibc maps every block above its mmap threshold (128 KiB at start,
raised as such blocks are freed) straight from the kernel and unmaps it when freed, and it
returns the top of its heap to the kernel beyond its trim threshold; either way, the next window
faults every page of its arrays in again and the kernel zeroes each one. Measured on the
benchmark drive (``python -m benchmarks.bench_pipeline``): the imprints of a window took 11-18 ms
depending on which arrays happened to have raised the dynamic threshold, 9 ms with the fixed
thresholds below.

:func:`keep_freed_memory` fixes both thresholds with ``mallopt``: blocks up to
:data:`MMAP_THRESHOLD_BYTES` come from the heap, and up to :data:`TRIM_THRESHOLD_BYTES` of free
heap stay mapped. The command line calls it at start (``interkey/__main__.py``, so also in every
process it spawns) and so do the workers of the project's Dask cluster (``interkey.cluster``);
a program that uses interkey as a library may call it once itself. It changes nothing but speed
and the process's resident memory (at most :data:`TRIM_THRESHOLD_BYTES` more), and does nothing
where the C library is not glibc.
"""

from __future__ import annotations

import ctypes
import sys

MMAP_THRESHOLD_BYTES = 16 << 20
"""Blocks below this size (16 MiB) come from the heap, not from their own mapping."""

TRIM_THRESHOLD_BYTES = 32 << 20
"""Free memory at the top of the heap kept mapped (32 MiB)."""

_M_TRIM_THRESHOLD = -1
_M_MMAP_THRESHOLD = -3
"""glibc's ``mallopt`` parameters (``malloc.h``)."""


def keep_freed_memory() -> bool:
    """Fix glibc's mmap and trim thresholds (module docstring); returns whether both were set
    (False on another C library or platform, where nothing changes)."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None)
    except OSError:
        return False
    if not hasattr(libc, "gnu_get_libc_version"):  # glibc only: musl's mallopt does nothing
        return False
    mallopt = libc.mallopt
    mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    mallopt.restype = ctypes.c_int
    # Trim first: with only the mmap threshold fixed, glibc keeps its 128 KiB trim threshold and
    # hands the heap's top back after every window (slower than leaving both alone).
    trim = mallopt(_M_TRIM_THRESHOLD, TRIM_THRESHOLD_BYTES) == 1
    return trim and mallopt(_M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES) == 1
