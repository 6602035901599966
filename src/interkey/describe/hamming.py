"""Exact Hamming distances of one packed binary descriptor to every row of a fixed database: the
matcher's hot loop (Sec. III-D1).

Public API: :class:`BinaryIndex` (the protocol every descriptor method's index follows: one
query in, the distances to all rows out) and :class:`HammingIndex` (the plain Hamming index,
built once per database). Descriptors are packed bits, (nbytes,) uint8 per descriptor, as
:func:`numpy.packbits` writes them; distances are counts of differing bits. How the index is
laid out inside is its own business (``benchmarks/bench_match.py`` measures it against faiss).
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from ..errors import InterkeyError


class BinaryIndex(Protocol):
    """Distances of one query to every row of a fixed database of packed descriptors."""

    def distances(self, query: np.ndarray) -> np.ndarray:
        """(nbytes,) uint8 query -> (N,) int64 distances to the database rows."""
        ...


class HammingIndex:
    """Exact Hamming distances by XOR and popcount over ``db`` (N, nbytes) uint8.

    The rows are padded to whole 64-bit words and stored word-major, (W, N) uint64, so each step
    is one contiguous pass over N words (about 5 passes for 36-byte descriptors). A query of
    another byte count is an :class:`~interkey.errors.InterkeyError`."""

    def __init__(self, db: np.ndarray) -> None:
        db = np.asarray(db, dtype=np.uint8)
        if db.ndim != 2:
            raise ValueError(f"database bits must be (N, nbytes), got shape {db.shape}")
        self.n, self.nbytes = db.shape
        self._padded = -(-self.nbytes // 8) * 8
        full = np.zeros((self.n, self._padded), dtype=np.uint8)
        full[:, : self.nbytes] = db
        self._words = np.ascontiguousarray(full.view(np.uint64).T)

    def _query_words(self, query: np.ndarray) -> np.ndarray:
        q = np.asarray(query, dtype=np.uint8).reshape(-1)
        if q.size != self.nbytes:
            raise InterkeyError(
                f"query has {q.size} bytes, the database descriptors have {self.nbytes} bytes"
            )
        full = np.zeros(self._padded, dtype=np.uint8)
        full[: self.nbytes] = q
        return full.view(np.uint64)

    def distances(self, query: np.ndarray) -> np.ndarray:
        """(nbytes,) uint8 query -> (N,) int64 Hamming distances to the database rows."""
        return self.distances_u16(query).astype(np.int64)

    def distances_u16(self, query: np.ndarray) -> np.ndarray:
        """:meth:`distances` as (N,) uint16 (every descriptor has fewer than 65536 bits)."""
        q = self._query_words(query)
        total = np.zeros(self.n, dtype=np.uint16)
        buf = np.empty(self.n, dtype=np.uint64)
        count = np.empty(self.n, dtype=np.uint8)
        for w in range(len(q)):
            np.bitwise_xor(self._words[w], q[w], out=buf)
            np.bitwise_count(buf, out=count)
            total += count
        return total
