"""interkey.allocator: glibc's thresholds fixed, so that freed arrays stay mapped."""

from __future__ import annotations

import ctypes
import subprocess
import sys

import pytest

from interkey.allocator import keep_freed_memory

glibc = pytest.mark.skipif(
    not sys.platform.startswith("linux") or not hasattr(ctypes.CDLL(None), "gnu_get_libc_version"),
    reason="glibc's mallopt only",
)


@glibc
def test_thresholds_are_fixed_on_glibc() -> None:
    assert keep_freed_memory() is True
    assert keep_freed_memory() is True  # again: the same settings


_ROUNDS = """
import resource, sys
import numpy as np
from interkey.allocator import keep_freed_memory
if sys.argv[1] == "kept":
    keep_freed_memory()
def faults():
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for _ in range(3):  # rounds for glibc's dynamic thresholds to settle where they would
    blocks = [np.ones(1 << 19) for _ in range(3)]
    del blocks
before = faults()
for _ in range(20):
    blocks = [np.ones(1 << 19) for _ in range(3)]  # three 4 MiB arrays, then all freed
    del blocks
print(faults() - before)
"""


def _page_faults(mode: str) -> int:
    run = subprocess.run([sys.executable, "-c", _ROUNDS, mode], capture_output=True, text=True, check=True)
    return int(run.stdout)


@glibc
def test_arrays_freed_together_are_mapped_again_without_page_faults() -> None:
    """A window's temporary arrays, freed together, leave more free memory at the heap's top than
    glibc's dynamic trim threshold (twice the largest block seen): the heap is trimmed and the
    next window faults all their pages in again (20 rounds x 3 x 1024 pages). With the
    thresholds fixed they stay mapped."""
    assert _page_faults("default") > 10_000
    assert _page_faults("kept") < 500
