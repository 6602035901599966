"""Exact top-k Hamming search at the memory-bandwidth limit, with a spatial grid for priors.

A :class:`SearchIndex` is the physical layout of one database's descriptors, built for two kinds
of query:

* **the full scan** -- the query's orientations (or Scan Context's sector shifts) are compared
  with every row in one pass over memory: the descriptors are stored *blocked word-major*,
  ``blocks`` (n_blocks, W, B) uint64 with B = :data:`BLOCK` rows per block and W = ceil(nbytes / 8)
  words per row (zero-padded), so that the kernel's inner loop runs over B consecutive words of
  one word position -- contiguous loads that the compiler turns into vector XOR + popcount. A
  block (W * B * 8 bytes, 10 KiB for InterKey) stays in L1 while all orientations use it, so
  memory is read once however many orientations a query has.
* **the prior** -- rows are stored in the order of a square grid over frame G (cell side
  ``cell_m``; cells row-major, ``key = cy * n_cols + cx``; inside a cell by database row), so the
  keypoints near a position are a few contiguous runs: one per grid row that the prior's circle
  touches. Only those runs are read.

The database's own row order (its *logical* order, the order of :class:`~interkey.database.Database`'s
arrays) is untouched: ``perm`` maps a physical position to its logical row, and results are ranked
by (distance, logical row), the matcher's deterministic tie order. Distances of several query
variants are reduced to their minimum per row -- four variants at a time share every word loaded,
so four cost about as much as one -- and for the few rows that rank, the first variant reaching
that minimum is found again and reported.

With variants that come in groups sharing a lower bound of their distances (Scan Context: the
60 sector shifts of one description, bounded by the set cells per ring, which no shift changes),
:meth:`SearchIndex.topk_bounded` compares the rows of the smallest bounds first and then skips
every row whose bound exceeds the k-th distance found: the same top-k, without comparing the rows
that cannot rank.

All kernels are numba functions compiled once per word count W (and cached on disk); they release
the GIL, so a batch of queries runs on several threads.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic

BLOCK = 1024
"""Rows per block of the blocked layout (B): 256 rows x 5 words = 10 KiB for InterKey, inside L1."""

DEFAULT_CELL_M = 250.0
"""Grid cell side, metres: a 1 km prior reads 9 grid rows of 9 cells."""

_OBITS = np.uint64(16)
"""Where a row's variants are compared one row at a time, its running minimum is
``distance << 16 | variant``: one integer minimum gives the smallest distance and, among equal
distances, the first variant (a query has at most 65535 variants)."""
_OMASK = np.uint64((1 << 16) - 1)
_NONE = np.uint64(1 << 62)
_CHUNK = 256
"""Rows the bounded search gathers and compares at a time (:meth:`SearchIndex.topk_bounded`)."""


@intrinsic
def _popcount(typingctx, x):  # type: ignore[no-untyped-def]
    """Population count of a uint64 (LLVM ``ctpop``: one POPCNT, or VPOPCNTQ when vectorised)."""
    sig = types.uint64(types.uint64)

    def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
        fn = builder.module.declare_intrinsic("llvm.ctpop", [ir.IntType(64)])
        return builder.call(fn, args)

    return sig, codegen


@njit(nogil=True, cache=True, inline="always")
def _offer(d, idx, o, best_d, best_i, best_o, filled):  # type: ignore[no-untyped-def]
    """Insert (d, idx, o) into the sorted top-k arrays if it ranks; returns the new fill count.
    Order: distance, then logical row."""
    k = best_d.size
    if filled == k:
        last = k - 1
        if d > best_d[last] or (d == best_d[last] and idx > best_i[last]):
            return filled
        pos = last
    else:
        pos = filled
        filled += 1
    while pos > 0 and (best_d[pos - 1] > d or (best_d[pos - 1] == d and best_i[pos - 1] > idx)):
        best_d[pos] = best_d[pos - 1]
        best_i[pos] = best_i[pos - 1]
        best_o[pos] = best_o[pos - 1]
        pos -= 1
    best_d[pos] = d
    best_i[pos] = idx
    best_o[pos] = o
    return filled


@njit(nogil=True, cache=True, inline="always")
def _offer_packed(best, thr, idx, best_d, best_i, best_o, filled):  # type: ignore[no-untyped-def]
    """:func:`_offer` of a row's running minimum ``best`` (``distance << 16 | variant``) when its
    distance is within ``thr``, the current k-th; returns the new fill count."""
    d = np.int64(best >> _OBITS)
    if d > thr:
        return filled
    return _offer(d, idx, np.int64(best & _OMASK), best_d, best_i, best_o, filled)


@njit(nogil=True, cache=True, inline="always")
def _min4_into(buf, blk, q, g, m, n_words):  # type: ignore[no-untyped-def]
    """``buf[i] = min(buf[i], H(row i, q[g..g+3]))`` for the ``m`` rows of the word-major block
    ``blk`` (W, m) uint64: four query rows share each loaded word in registers, so four cost
    about one pass. Inlined into the kernels, where ``n_words`` is their compile-time W."""
    for i in range(m):
        s0 = np.uint64(0)
        s1 = np.uint64(0)
        s2 = np.uint64(0)
        s3 = np.uint64(0)
        for w in range(n_words):
            x = blk[w, i]
            s0 += _popcount(x ^ q[g, w])
            s1 += _popcount(x ^ q[g + 1, w])
            s2 += _popcount(x ^ q[g + 2, w])
            s3 += _popcount(x ^ q[g + 3, w])
        buf[i] = min(buf[i], min(min(s0, s1), min(s2, s3)))


@functools.cache
def _kernels(n_words: int) -> tuple[Callable[..., int], Callable[..., int], Callable[..., int]]:
    """The scan kernels specialised to W = ``n_words`` (a compile-time constant, so that the word
    loop is unrolled and the row loop vectorised).

    Each kernel is one function with no compiled helper in its closure: a kernel whose closure
    holds another compiled function gets a new on-disk cache key in every process (the callee
    pickles with an identity of its own), so it was compiled again by each process, seconds per
    benchmark job."""
    W = n_words

    @njit(nogil=True, cache=True, boundscheck=False)
    def scan_all(blocks, n, q, perm, best_d, best_i, best_o):  # type: ignore[no-untyped-def]
        """Top-k over all n rows; ``q`` has one row or a multiple of 4 (padded with copies of
        its last variant); returns the number of results."""
        bsize = blocks.shape[2]
        buf = np.empty(bsize, np.uint64)
        k = best_d.size
        filled = 0
        thr = np.int64(1 << 40)
        for b in range(blocks.shape[0]):
            start = b * bsize
            m = min(bsize, n - start)
            blk = blocks[b]
            low = _NONE
            if q.shape[0] == 1:
                # buf[i] = H(row i, q[0]) for the rows 0..m-1 of the block, and their minimum in
                # the same vectorised pass: most blocks hold no row that ranks.
                for i in range(m):
                    s = np.uint64(0)
                    for w in range(W):
                        s += _popcount(blk[w, i] ^ q[0, w])
                    buf[i] = s
                    low = min(low, s)
            else:
                # buf[i] = min over variants of H(row i, q[v]); q has a multiple of 4 rows.
                for i in range(m):
                    buf[i] = _NONE
                for g in range(0, q.shape[0], 4):
                    _min4_into(buf, blk, q, g, m, W)
                for j in range(m):  # vectorised: most blocks hold no row that ranks
                    low = min(low, buf[j])
            if np.int64(low) > thr:
                continue
            for j in range(m):
                d = np.int64(buf[j])
                if d <= thr:  # ties need the row comparison in _offer
                    # The first variant at distance d (only rows that rank get here).
                    v = 0
                    for u in range(q.shape[0]):
                        s = np.uint64(0)
                        for w in range(W):
                            s += _popcount(blk[w, j] ^ q[u, w])
                        if np.int64(s) == d:
                            v = u
                            break
                    filled = _offer(d, perm[start + j], np.int64(v), best_d, best_i, best_o, filled)
                    if filled == k:
                        thr = best_d[k - 1]
        return filled

    @njit(nogil=True, cache=True, boundscheck=False)
    def scan_rows(blocks, rows, q, perm, best_d, best_i, best_o):  # type: ignore[no-untyped-def]
        """Top-k over the physical positions ``rows`` (any order); returns the number of results."""
        bsize = blocks.shape[2]
        k = best_d.size
        filled = 0
        thr = np.int64(1 << 40)
        for j in range(rows.size):
            p = rows[j]
            blk, lane = p // bsize, p % bsize
            best = _NONE
            for v in range(q.shape[0]):
                s = np.uint64(0)
                for w in range(W):
                    s += _popcount(blocks[blk, w, lane] ^ q[v, w])
                best = min(best, (s << _OBITS) | np.uint64(v))
            filled = _offer_packed(best, thr, perm[p], best_d, best_i, best_o, filled)
            if filled == k:
                thr = best_d[k - 1]
        return filled

    @njit(nogil=True, cache=True, boundscheck=False)
    def scan_bounded(blocks, n, rows, q, per, group, gfeat, feats, perm, best_d, best_i, best_o):  # type: ignore[no-untyped-def]
        """Top-k over the physical positions ``rows`` (every one of the n when empty), pruned by
        a lower bound (:meth:`SearchIndex.topk_bounded`): variants ``v`` of ``q`` come in groups
        of ``per``, group ``v // per`` has the features ``gfeat[group[v // per]]``, and
        ``sum |feats[p] - gfeat[u]|`` bounds from below the distance of row p to every variant
        of a group of features u. The rows of the smallest bounds are compared first, then every
        other row whose bound does not exceed the k-th distance found so far; a chunk of rows
        skips a group whose bound exceeds it for all of them. Returns the number of results."""
        bsize = blocks.shape[2]
        k = best_d.size
        n_rows = rows.size if rows.size else n
        n_u, n_f = gfeat.shape
        bound = np.empty(n_rows, np.int64)
        top = np.int64(0)
        for j in range(n_rows):
            p = rows[j] if rows.size else j
            low = np.int64(1 << 40)
            for u in range(n_u):
                s = np.int64(0)
                for f in range(n_f):
                    s += abs(np.int64(feats[p, f]) - gfeat[u, f])
                low = min(low, s)
            bound[j] = low
            top = max(top, low)
        # Counting sort by bound (small integers): the order in which rows are scanned does not
        # change the top-k, which _offer keeps by (distance, row) whatever the order.
        start = np.zeros(top + 2, np.int64)
        for j in range(n_rows):
            start[bound[j] + 1] += 1
        for b in range(1, top + 2):
            start[b] += start[b - 1]
        order = np.empty(n_rows, np.int64)
        for j in range(n_rows):
            order[start[bound[j]]] = j
            start[bound[j]] += 1
        # First the chunk of rows of the smallest bounds (a k-th distance close to the final one
        # at once), then every other row in its own order, skipping those whose bound exceeds the
        # k-th distance found so far. Rows are gathered a chunk at a time into a block of the
        # blocked layout and compared as in scan_all (vectorised over the chunk's rows, four
        # variants sharing every word loaded); a group is skipped in a chunk where the bound of
        # every row of the chunk exceeds the k-th distance.
        filled = 0
        thr = np.int64(1 << 40)
        blk = np.empty((W, _CHUNK), np.uint64)
        buf = np.empty(_CHUNK, np.uint64)
        pos = np.empty(_CHUNK, np.int64)
        low_u = np.empty(n_u, np.int64)
        live = np.empty(group.size, np.bool_)
        seeded = np.zeros(n_rows, np.bool_)
        n_seed = min(n_rows, _CHUNK)
        t = 0  # next row of the seed (in bound order)
        j_next = 0  # next row of the rest (in the rows' order)
        while True:
            m = 0
            for u in range(n_u):
                low_u[u] = np.int64(1 << 40)
            while m < _CHUNK:
                if t < n_seed:
                    j = order[t]
                    t += 1
                    seeded[j] = True
                else:
                    if j_next >= n_rows:
                        break
                    j = j_next
                    j_next += 1
                    if seeded[j] or bound[j] > thr:
                        continue
                p = rows[j] if rows.size else j
                pos[m] = p
                for w in range(W):
                    blk[w, m] = blocks[p // bsize, w, p % bsize]
                for u in range(n_u):
                    s = np.int64(0)
                    for f in range(n_f):
                        s += abs(np.int64(feats[p, f]) - gfeat[u, f])
                    low_u[u] = min(low_u[u], s)
                m += 1
            if m == 0:
                break
            for i in range(m):
                buf[i] = _NONE
            for g in range(group.size):
                # A group whose bound exceeds the k-th distance for every row of the chunk holds no
                # variant that could rank or give a ranking row's smallest distance.
                live[g] = low_u[group[g]] <= thr
                if not live[g]:
                    continue
                v = g * per
                end = v + per
                while v + 4 <= end:
                    _min4_into(buf, blk, q, v, m, W)
                    v += 4
                while v < end:
                    for i in range(m):
                        s = np.uint64(0)
                        for w in range(W):
                            s += _popcount(blk[w, i] ^ q[v, w])
                        buf[i] = min(buf[i], s)
                    v += 1
            for i in range(m):
                d = np.int64(buf[i])
                if d > thr:  # ties need the row comparison in _offer
                    continue
                # The first variant at distance d, among the groups compared (the others are
                # farther than thr >= d from every row of the chunk).
                first = -1
                for u in range(q.shape[0]):
                    if not live[u // per]:
                        continue
                    s = np.uint64(0)
                    for w in range(W):
                        s += _popcount(blk[w, i] ^ q[u, w])
                    if np.int64(s) == d:
                        first = u
                        break
                filled = _offer(d, perm[pos[i]], np.int64(first), best_d, best_i, best_o, filled)
                if filled == k:
                    thr = best_d[k - 1]
        return filled

    return scan_all, scan_rows, scan_bounded


@njit(nogil=True, cache=True, boundscheck=False)
def _rows_in_circle(starts, stops, pxy, px, py, r2):  # type: ignore[no-untyped-def]
    """Physical positions in the runs [starts[r], stops[r]) whose position lies within the circle:
    ``dx * dx + dy * dy <= r2``, the expression (and float64 rounding) of the reference matcher."""
    total = 0
    for r in range(starts.size):
        total += stops[r] - starts[r]
    out = np.empty(total, np.int64)
    n = 0
    for r in range(starts.size):
        for p in range(starts[r], stops[r]):
            dx = pxy[p, 0] - px
            dy = pxy[p, 1] - py
            if dx * dx + dy * dy <= r2:
                out[n] = p
                n += 1
    return out[:n]


def words_of(bits: np.ndarray) -> np.ndarray:
    """(N, nbytes) uint8 packed descriptors -> (N, W) uint64, zero-padded to whole words (native
    byte order: only XOR and popcount are applied, which do not care)."""
    b = np.asarray(bits, dtype=np.uint8)
    if b.ndim == 1:
        b = b.reshape(1, -1)
    n, nbytes = b.shape
    w = -(-nbytes // 8)
    full = np.zeros((n, 8 * w), dtype=np.uint8)
    full[:, :nbytes] = b
    return full.view(np.uint64).reshape(n, w)


def grid_keys(xy: np.ndarray, origin: tuple[float, float], cell_m: float, n_cols: int) -> np.ndarray:
    """(N,) int64 grid keys ``cy * n_cols + cx`` of positions ``xy`` (N, 2) metres, frame G, with
    ``cx = floor((x - x0) / cell_m)`` (monotone in x, so a box's cells are a range per grid row)."""
    cx = np.floor((xy[:, 0] - origin[0]) / cell_m).astype(np.int64)
    cy = np.floor((xy[:, 1] - origin[1]) / cell_m).astype(np.int64)
    return cy * np.int64(n_cols) + cx


@dataclass(frozen=True, eq=False)
class SearchIndex:
    """The search layout of N descriptors of ``nbytes`` bytes (module docstring).

    * ``blocks`` (ceil(N / B), W, B) uint64 -- descriptors, blocked word-major, physical order.
    * ``perm`` (N,) int64 -- logical (database) row of every physical position.
    * ``pxy`` (N, 2) float64 -- keypoint positions in physical order, metres, frame G.
    * ``cell_key`` (C,) int64 ascending -- the non-empty grid cells; ``cell_start`` (C + 1,) int64
      -- cell c holds physical positions ``cell_start[c]:cell_start[c + 1]``.
    * ``origin`` (x0, y0) metres, ``cell_m`` metres, ``n_cols``: the grid.
    """

    nbytes: int
    blocks: np.ndarray
    perm: np.ndarray
    pxy: np.ndarray
    cell_key: np.ndarray
    cell_start: np.ndarray
    origin: tuple[float, float]
    cell_m: float
    n_cols: int

    def __len__(self) -> int:
        return len(self.perm)

    @property
    def n_words(self) -> int:
        return int(self.blocks.shape[1])

    @staticmethod
    def build(bits: np.ndarray, xy: np.ndarray, *, cell_m: float = DEFAULT_CELL_M) -> SearchIndex:
        """The index of ``bits`` (N, nbytes) uint8 at positions ``xy`` (N, 2) metres, frame G."""
        bits = np.asarray(bits, dtype=np.uint8)
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        if bits.ndim != 2 or len(bits) != len(xy):
            raise ValueError(f"bits {bits.shape} and positions {xy.shape} do not match")
        if not (cell_m > 0 and math.isfinite(cell_m)):
            raise ValueError(f"grid cell size must be positive, got {cell_m}")
        n, nbytes = bits.shape
        if n:
            x0 = math.floor(float(xy[:, 0].min()) / cell_m) * cell_m
            y0 = math.floor(float(xy[:, 1].min()) / cell_m) * cell_m
            n_cols = int(np.floor((xy[:, 0].max() - x0) / cell_m)) + 1
        else:
            x0 = y0 = 0.0
            n_cols = 1
        keys = grid_keys(xy, (x0, y0), cell_m, n_cols)
        perm = np.lexsort((np.arange(n), keys)).astype(np.int64)  # by cell, then by database row
        cell_key, first = np.unique(keys[perm], return_index=True)
        cell_start = np.append(first, n).astype(np.int64)
        words = words_of(bits)[perm]
        w = max(words.shape[1], 1)
        n_blocks = -(-n // BLOCK)
        padded = np.zeros((n_blocks * BLOCK, w), dtype=np.uint64)
        padded[:n] = words
        blocks = np.ascontiguousarray(padded.reshape(n_blocks, BLOCK, w).transpose(0, 2, 1))
        return SearchIndex(
            nbytes=nbytes,
            blocks=blocks,
            perm=perm,
            pxy=np.ascontiguousarray(xy[perm]),
            cell_key=cell_key.astype(np.int64),
            cell_start=cell_start,
            origin=(float(x0), float(y0)),
            cell_m=float(cell_m),
            n_cols=int(n_cols),
        )

    # -- queries ----------------------------------------------------------------------------

    def query_words(self, queries: np.ndarray) -> np.ndarray:
        """(Q, nbytes) or (nbytes,) uint8 query variants -> (Q, W) uint64."""
        q = np.asarray(queries, dtype=np.uint8)
        q = q.reshape(-1, q.shape[-1]) if q.ndim else q.reshape(1, 1)
        if q.shape[1] != self.nbytes:
            raise ValueError(f"query has {q.shape[1]} bytes, the database descriptors have {self.nbytes}")
        if not 1 <= len(q) <= int(_OMASK):
            raise ValueError(f"a query has 1 to {int(_OMASK)} variants, got {len(q)}")
        return np.ascontiguousarray(words_of(q))

    def topk(self, queries: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The ``k`` database rows nearest to any of the query variants ``queries`` (Q, nbytes)
        uint8, in one pass: (k',) int64 logical rows, (k',) int64 distances (the minimum over the
        variants), (k',) int64 the first variant reaching it; by distance, then row. k' = min(k, N)."""
        q = self.query_words(queries)
        if len(q) > 1 and len(q) % 4:  # the four-variant kernel: pad with copies of the last one
            q = np.concatenate((q, np.repeat(q[-1:], 4 - len(q) % 4, axis=0)))
        best = _empty(k)
        scan_all, _, _ = _kernels(self.n_words)
        filled = scan_all(self.blocks, len(self), q, self.perm, *best)
        return _ranked(best, filled)

    def rows_near(self, centre_xy: np.ndarray, radius_m: float) -> np.ndarray:
        """(M,) int64 physical positions of the keypoints within ``radius_m`` of ``centre_xy`` (2,)
        (metres, frame G): only the grid cells of the circle's bounding box are read."""
        px, py = (float(v) for v in np.asarray(centre_xy, dtype=np.float64).reshape(2))
        r = float(radius_m)
        if not len(self) or not (r >= 0 and math.isfinite(px) and math.isfinite(py)):
            return np.empty(0, dtype=np.int64)
        x0, y0 = self.origin
        cx0, cx1 = (int(np.floor((v - x0) / self.cell_m)) for v in (px - r, px + r))
        cy0, cy1 = (int(np.floor((v - y0) / self.cell_m)) for v in (py - r, py + r))
        n_rows = int(self.cell_key[-1] // self.n_cols) + 1
        cx0, cx1 = max(cx0, 0), min(cx1, self.n_cols - 1)
        cy0, cy1 = max(cy0, 0), min(cy1, n_rows - 1)
        if cx0 > cx1 or cy0 > cy1:
            return np.empty(0, dtype=np.int64)
        grid_rows = np.arange(cy0, cy1 + 1, dtype=np.int64) * self.n_cols
        lo = np.searchsorted(self.cell_key, grid_rows + cx0, side="left")
        hi = np.searchsorted(self.cell_key, grid_rows + cx1, side="right")
        return _rows_in_circle(self.cell_start[lo], self.cell_start[hi], self.pxy, px, py, r * r)

    def topk_near(
        self, queries: np.ndarray, k: int, centre_xy: np.ndarray, radius_m: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`topk` among the keypoints within ``radius_m`` of ``centre_xy`` only."""
        return self.topk_rows(queries, k, self.rows_near(centre_xy, radius_m))

    def topk_rows(
        self, queries: np.ndarray, k: int, positions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`topk` among the physical ``positions`` (M,) int64 only."""
        q = self.query_words(queries)
        best = _empty(k)
        _, scan_rows, _ = _kernels(self.n_words)
        filled = scan_rows(self.blocks, np.ascontiguousarray(positions, dtype=np.int64), q, self.perm, *best)
        return _ranked(best, filled)

    def topk_bounded(
        self,
        queries: np.ndarray,
        k: int,
        per: int,
        query_features: np.ndarray,
        features: np.ndarray,
        positions: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`topk` (among the physical ``positions`` (M,) int64 when given), exactly, with
        rows pruned by a lower bound of their distance to the variants.

        The variants ``queries`` (G * per, nbytes) come in G groups of ``per`` whose Hamming
        distances to a row are bounded from below by one set of small integer features:
        ``query_features`` (G, F) for the groups, ``features`` (N, F) for the rows in physical
        order, the bound being their L1 distance. Scan Context's sector shifts of one
        description are such a group with the set cells per ring as features: a shift moves
        bits within their ring, and the Hamming distance of two rings is at least the difference
        of their counts. A row whose bound exceeds the k-th distance found so far cannot rank
        and is not compared, nor is a group whose bound exceeds it for a whole chunk of rows;
        the results are :meth:`topk`'s (:meth:`topk_rows`') to the last tie."""
        q = self.query_words(queries)
        qf = np.asarray(query_features, dtype=np.int64)
        if qf.ndim != 2 or len(q) != len(qf) * per:
            raise ValueError(f"{len(q)} variants are not {len(qf)} groups of {per}")
        if features.shape != (len(self), qf.shape[1]):
            raise ValueError(f"features {features.shape} for {len(self)} rows of {qf.shape[1]} features")
        # Groups of equal features share one bound (the turns of a description often have them).
        gfeat, group = np.unique(qf, axis=0, return_inverse=True)
        best = _empty(k)
        if positions is not None and len(positions) == 0:
            return _ranked(best, 0)
        rows = np.empty(0, np.int64) if positions is None else np.ascontiguousarray(positions, dtype=np.int64)
        _, _, scan_bounded = _kernels(self.n_words)
        filled = scan_bounded(
            self.blocks,
            len(self),
            rows,
            q,
            int(per),
            np.ascontiguousarray(group.reshape(-1), dtype=np.int64),
            np.ascontiguousarray(gfeat),
            features,
            self.perm,
            *best,
        )
        return _ranked(best, filled)

    def physical(self, rows: np.ndarray) -> np.ndarray:
        """Physical positions of logical ``rows`` (M,) int64."""
        inverse = np.empty_like(self.perm)
        inverse[self.perm] = np.arange(len(self.perm))
        return inverse[np.asarray(rows, dtype=np.int64)]


def _ranked(best: tuple[np.ndarray, np.ndarray, np.ndarray], filled: int) -> tuple[np.ndarray, ...]:
    d, i, o = best
    return i[:filled], d[:filled], o[:filled]


def _empty(k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    if k < 1:
        raise ValueError(f"k must be at least 1, got {k}")
    return np.zeros(k, np.int64), np.zeros(k, np.int64), np.zeros(k, np.int64)


def map_threads(fn: Callable[[int], object], n: int, threads: int | None) -> list[object]:
    """``[fn(0), ..., fn(n - 1)]``, on ``threads`` threads when more than one (the kernels release
    the GIL)."""
    if threads is None or threads <= 1 or n <= 1:
        return [fn(i) for i in range(n)]
    with ThreadPoolExecutor(max_workers=threads) as pool:
        return list(pool.map(fn, range(n)))


# ---------------------------------------------------------------------------------------------
# Preselection by small integer features (Scan Context's ring key)
# ---------------------------------------------------------------------------------------------


@njit(nogil=True, cache=True, boundscheck=False)
def _nearest_features(features, query, rows, perm, best_d, best_i, best_o):  # type: ignore[no-untyped-def]
    """Top-k physical positions (those in ``rows``; every position when ``rows`` is empty) by
    squared L2 distance of their feature rows to ``query``, ties by logical row; ``best_o`` gets
    the positions."""
    k = best_d.size
    filled = 0
    thr = np.int64(1 << 40)
    n = rows.size if rows.size else features.shape[0]
    for j in range(n):
        p = rows[j] if rows.size else j
        s = np.int64(0)
        for f in range(features.shape[1]):
            t = np.int64(features[p, f]) - query[f]
            s += t * t
        if s <= thr:
            filled = _offer(s, perm[p], np.int64(p), best_d, best_i, best_o, filled)
            if filled == k:
                thr = best_d[k - 1]
    return filled


@njit(nogil=True, cache=True, boundscheck=False)
def _segment_counts(bits, first, last, out):  # type: ignore[no-untyped-def]
    """out[i, s] = number of set bits among bit positions first[s]..last[s]-1 of row i of the packed
    (big-endian) ``bits`` (N, nbytes) uint8."""
    for i in range(bits.shape[0]):
        for s in range(first.size):
            c = np.uint64(0)
            b = first[s]
            while b < last[s]:  # a byte, or the part of one inside the segment, at a time
                off = b & 7
                take = min(8 - off, last[s] - b)
                mask = ((1 << take) - 1) << (8 - off - take)
                c += _popcount(np.uint64(bits[i, b >> 3] & mask))
                b += take
            out[i, s] = c


def segment_counts(bits: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """(N, S) uint16 counts of set bits in consecutive bit segments of ``lengths`` (S,) bits of the
    packed descriptors ``bits`` (N, nbytes) uint8 (Scan Context's ring key: one segment per ring)."""
    bits = np.ascontiguousarray(bits, dtype=np.uint8)
    last = np.cumsum(np.asarray(lengths, dtype=np.int64))
    first = last - np.asarray(lengths, dtype=np.int64)
    if len(last) and last[-1] > 8 * bits.shape[1]:
        raise ValueError(f"segments of {last[-1]} bits in descriptors of {8 * bits.shape[1]}")
    out = np.zeros((len(bits), len(last)), dtype=np.uint16)
    _segment_counts(bits, first, last, out)
    return out


def nearest_features(
    features: np.ndarray, query: np.ndarray, k: int, perm: np.ndarray, positions: np.ndarray | None = None
) -> np.ndarray:
    """(k',) int64 physical positions of the ``k`` rows of ``features`` (N, F) (physical order) with
    the smallest squared L2 distance to ``query`` (F,), ties by logical row (``perm``); among
    ``positions`` only when given."""
    best = _empty(k)
    rows = np.empty(0, np.int64) if positions is None else np.ascontiguousarray(positions, dtype=np.int64)
    if positions is not None and rows.size == 0:
        return rows
    q = np.asarray(query, dtype=np.int64).reshape(-1)
    filled = _nearest_features(features, q, rows, perm, *best)
    return best[2][:filled]
