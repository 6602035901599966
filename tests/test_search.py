"""The one-pass search kernels against a slow reference with the matcher's semantics: for every
database row the smallest distance over the query's variants (the first variant reaching it),
ranked by distance then database row; a prior keeps the rows with dx*dx + dy*dy <= r*r."""

from __future__ import annotations

import numpy as np
import pytest

from interkey.database.search import BLOCK, SearchIndex


def reference(bits: np.ndarray, queries: np.ndarray, k: int, rows: np.ndarray | None = None):
    """Slow and plain: every distance with numpy, then a stable sort."""
    d = np.stack([np.bitwise_count(bits ^ q).sum(axis=1, dtype=np.int64) for q in queries])  # (Q, N)
    best, variant = d.min(axis=0), d.argmin(axis=0)  # argmin: the first variant on ties
    idx = np.arange(len(bits)) if rows is None else rows
    order = idx[np.argsort(best[idx], kind="stable")][:k]
    return order, best[order], variant[order]


def near(xy: np.ndarray, centre: np.ndarray, radius: float) -> np.ndarray:
    dx = xy[:, 0] - centre[0]
    dy = xy[:, 1] - centre[1]
    return np.flatnonzero(dx * dx + dy * dy <= radius**2)


def _random_case(rng: np.random.Generator):
    n = int(rng.integers(1, 3 * BLOCK + 7))
    nbytes = int(rng.choice([1, 7, 36, 60, 64]))
    bits = rng.integers(0, 256, (n, nbytes), dtype=np.uint8)
    if rng.random() < 0.5:  # few distinct distances: ties everywhere
        bits &= np.uint8(0x81)
    if rng.random() < 0.3:
        bits[rng.integers(0, n, n // 3)] = bits[0]  # duplicate rows
    xy = rng.uniform(-2000, 2000, (n, 2))
    return bits, xy


@pytest.mark.parametrize("seed", range(12))
def test_topk_equals_reference_on_random_databases(seed: int) -> None:
    rng = np.random.default_rng(seed)
    bits, xy = _random_case(rng)
    index = SearchIndex.build(bits, xy, cell_m=float(rng.choice([40.0, 250.0, 5000.0])))
    for _ in range(5):
        q = rng.integers(0, 256, (int(rng.integers(1, 9)), bits.shape[1]), dtype=np.uint8)
        q &= bits[0] | np.uint8(rng.integers(0, 256))
        k = int(rng.integers(1, 40))
        for got, want in zip(index.topk(q, k), reference(bits, q, k), strict=True):
            np.testing.assert_array_equal(got, want)
        centre = rng.uniform(-2500, 2500, 2)
        radius = float(rng.uniform(0, 1500))
        want = reference(bits, q, k, near(xy, centre, radius))
        for got, w in zip(index.topk_near(q, k, centre, radius), want, strict=True):
            np.testing.assert_array_equal(got, w)


def test_sixty_variants_and_exact_ties() -> None:
    """Scan Context's 60 shifted variants in one pass; equal rows rank by database row."""
    rng = np.random.default_rng(5)
    bits = np.repeat(rng.integers(0, 256, (3, 60), dtype=np.uint8), 400, axis=0)
    xy = rng.uniform(0, 100, (len(bits), 2))
    index = SearchIndex.build(bits, xy)
    q = rng.integers(0, 256, (60, 60), dtype=np.uint8)
    rows, dist, variant = index.topk(q, 25)
    want = reference(bits, q, 25)
    np.testing.assert_array_equal(rows, want[0])
    np.testing.assert_array_equal(dist, want[1])
    np.testing.assert_array_equal(variant, want[2])
    assert (np.diff(rows[dist == dist[0]]) > 0).all()


@pytest.mark.parametrize("seed", range(6))
def test_ring_bounded_scan_context_search_is_the_full_one(seed: int) -> None:
    """The pruned search (rows by increasing ring-count bound, groups above the k-th distance
    skipped) gives the full search's rows, distances and variants, ties included, over every
    row and over a subset; the database holds shifted copies of the queries, so that some rows
    rank near 0 and the pruning has something to prune."""
    from interkey.baselines import scan_context
    from interkey.config import BaselinesConfig
    from interkey.database.search import segment_counts

    rng = np.random.default_rng(seed)
    sc = BaselinesConfig()
    n, groups = int(rng.integers(1, 2 * BLOCK + 9)), int(rng.integers(1, 6))
    bits = rng.integers(0, 256, (n, 60), dtype=np.uint8)
    bits &= rng.integers(0, 256, (n, 60), dtype=np.uint8) & np.uint8(rng.choice([0xFF, 0x11]))  # sparse
    descs = bits[rng.integers(0, n, groups)] ^ (rng.random((groups, 60)) < 0.02).astype(np.uint8)
    copies = rng.integers(0, n, min(n, 50))
    bits[copies] = [
        scan_context.shifted(descs[i % groups], sc)[int(rng.integers(0, 60))] for i in range(len(copies))
    ]
    if seed % 2:
        bits[rng.integers(0, n, n // 4)] = bits[0]  # equal rows: ties by row
    lengths = np.full(sc.scan_context_rings, sc.scan_context_sectors)
    index = SearchIndex.build(bits, rng.uniform(0, 3000, (n, 2)))
    features = np.ascontiguousarray(segment_counts(bits, lengths)[index.perm])
    variants = np.concatenate([scan_context.shifted(d, sc) for d in descs])
    keys = segment_counts(descs, lengths)
    for k in (1, 7, 40):
        for got, want in zip(
            index.topk_bounded(variants, k, 60, keys, features), index.topk(variants, k), strict=True
        ):
            np.testing.assert_array_equal(got, want)
        for got, want in zip(
            index.topk_bounded(variants, k, 60, keys, features), reference(bits, variants, k), strict=True
        ):
            np.testing.assert_array_equal(got, want)
        subset = np.sort(rng.choice(n, max(1, n // 3), replace=False))
        positions = index.physical(subset)
        got = index.topk_bounded(variants, k, 60, keys, features, positions)
        for g, w in zip(got, index.topk_rows(variants, k, positions), strict=True):
            np.testing.assert_array_equal(g, w)
    empty = index.topk_bounded(variants, 5, 60, keys, features, np.empty(0, np.int64))
    assert all(len(a) == 0 for a in empty)


def test_prior_reads_only_the_cells_of_its_circle() -> None:
    xy = np.array([[0.0, 0.0], [90.0, 0.0], [0.0, 101.0], [5000.0, 5000.0], [-70.0, -70.0]])
    bits = np.zeros((5, 4), dtype=np.uint8)
    index = SearchIndex.build(bits, xy, cell_m=100.0)
    got = sorted(index.perm[index.rows_near(np.zeros(2), 100.0)].tolist())
    assert got == [0, 1, 4]  # (0, 101) is outside, (-70, -70) is 99 m away
    assert index.rows_near(np.array([1e7, 1e7]), 50.0).size == 0
    assert index.topk_near(bits[:1], 3, np.array([5000.0, 4990.0]), 10.0)[0].tolist() == [3]


def test_small_and_empty_databases() -> None:
    empty = SearchIndex.build(np.zeros((0, 36), np.uint8), np.zeros((0, 2)))
    assert all(len(a) == 0 for a in empty.topk(np.zeros(36, np.uint8), 10))
    assert empty.rows_near(np.zeros(2), 1e3).size == 0
    one = SearchIndex.build(np.full((1, 36), 255, np.uint8), np.zeros((1, 2)))
    rows, dist, variant = one.topk(np.zeros(36, np.uint8), 10)
    assert rows.tolist() == [0] and dist.tolist() == [288] and variant.tolist() == [0]
    with pytest.raises(ValueError, match="35 bytes"):
        one.topk(np.zeros(35, np.uint8), 1)


def test_ring_key_preselection() -> None:
    from interkey.database.search import nearest_features, segment_counts

    rng = np.random.default_rng(9)
    bits = rng.integers(0, 256, (700, 60), dtype=np.uint8)
    lengths = np.full(8, 60)
    counts = segment_counts(bits, lengths)
    want = np.unpackbits(bits, axis=1)[:, :480].reshape(700, 8, 60).sum(axis=2)
    np.testing.assert_array_equal(counts, want)
    index = SearchIndex.build(bits, rng.uniform(0, 1000, (700, 2)))
    features = counts[index.perm]
    q = counts[17].astype(np.int64) + rng.integers(-2, 3, 8)
    pos = nearest_features(features, q, 30, index.perm)
    d = ((counts.astype(np.int64) - q) ** 2).sum(axis=1)
    np.testing.assert_array_equal(index.perm[pos], np.argsort(d, kind="stable")[:30])
    subset = np.arange(0, 700, 3)
    pos = nearest_features(features, q, 5, index.perm, positions=subset)
    rows = index.perm[subset]
    np.testing.assert_array_equal(index.perm[pos], rows[np.lexsort((rows, d[rows]))][:5])


def test_bounded_search_with_groups_of_any_size_and_a_null_bound() -> None:
    """Groups of a size that is no multiple of four (the kernel's remainder), a bound of 0 for
    every row (nothing pruned) and more rows than one gathered chunk: the full search's results."""
    rng = np.random.default_rng(11)
    bits = rng.integers(0, 256, (1500, 9), dtype=np.uint8) & np.uint8(0x93)
    index = SearchIndex.build(bits, rng.uniform(0, 100, (1500, 2)))
    variants = rng.integers(0, 256, (3 * 7, 9), dtype=np.uint8)
    zeros = np.zeros((len(bits), 2), np.uint16)
    for k in (1, 13, 300):
        got = index.topk_bounded(variants, k, 7, np.zeros((3, 2), np.int64), zeros)
        for g, w in zip(got, reference(bits, variants, k), strict=True):
            np.testing.assert_array_equal(g, w)
