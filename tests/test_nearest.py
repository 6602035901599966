"""The registration's nearest map sample within a gate (interkey.track.nearest) against scipy's
k-d tree, and its compiled sums against the same sums in numpy."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import cKDTree

from interkey.track.nearest import CellIndex, _nearest, near_counts, normal_equations, residuals


def _samples(rng: np.random.Generator, n: int, spread: float) -> np.ndarray:
    """``n`` samples: half scattered, half along a few lines (as a map's centrelines are)."""
    scattered = rng.uniform(-spread, spread, (n // 2, 2))
    t = rng.uniform(-spread, spread, n - n // 2)
    angle = rng.uniform(0, np.pi, 4)[rng.integers(0, 4, len(t))]
    offset = rng.uniform(-spread / 2, spread / 2, (len(t), 1))
    lines = np.column_stack((t * np.cos(angle), t * np.sin(angle))) + offset
    return np.concatenate([scattered, lines])


@settings(max_examples=80, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    n=st.integers(1, 400),
    spread=st.floats(1.0, 300.0),
    gate=st.floats(0.1, 10.0),
    cell=st.sampled_from([0.5, 3.0, 7.0]),
)
def test_nearest_within_the_gate_is_the_trees(
    seed: int, n: int, spread: float, gate: float, cell: float
) -> None:
    rng = np.random.default_rng(seed)
    xy = _samples(rng, n, spread)
    pts = np.concatenate(
        [xy[rng.integers(0, n, 50)] + rng.normal(0, gate, (50, 2)), rng.uniform(-spread, spread, (50, 2))]
    )
    got = CellIndex.build(xy, cell).nearest(pts, gate)
    dist, _ = cKDTree(xy).query(pts, distance_upper_bound=gate)
    assert np.array_equal(got >= 0, np.isfinite(dist))
    hit = got >= 0
    ours = np.hypot(*(xy[got[hit]] - pts[hit]).T)
    np.testing.assert_allclose(ours, dist[hit], rtol=1e-12, atol=1e-12)


def test_ties_go_to_the_lowest_index_and_the_gate_is_strict() -> None:
    # A polyline vertex is the end sample of both its segments: two samples at one place.
    xy = np.array([[5.0, 5.0], [0.0, 0.0], [0.0, 0.0], [3.0, 0.0]])
    idx = CellIndex.build(xy, 3.0)
    assert idx.nearest(np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [1.5, 0.0]]), 3.0).tolist() == [
        1,
        1,
        3,
        1,
    ]
    # Exactly at the gate is outside it, as with the tree's distance_upper_bound.
    assert idx.nearest(np.array([[-2.0, 0.0]]), 2.0).tolist() == [-1]
    assert idx.nearest(np.array([[-2.0, 0.0]]), 2.0 + 1e-9).tolist() == [1]


def test_points_far_away_or_not_finite_pair_with_nothing() -> None:
    idx = CellIndex.build(np.array([[0.0, 0.0], [10.0, 10.0]]))
    far = np.array([[1e6, 0.0], [-1e300, 1e300], [np.nan, 0.0], [np.inf, 0.0], [0.0, -np.inf]])
    assert (idx.nearest(far, 3.0) == -1).all()
    assert (CellIndex.build(np.zeros((0, 2))).nearest(np.array([[0.0, 0.0]]), 3.0) == -1).all()


def test_a_gate_wider_than_a_cell_reaches_every_cell_it_covers() -> None:
    idx = CellIndex.build(np.array([[0.0, 0.0], [20.0, 0.0]]), cell=1.0)
    assert idx.nearest(np.array([[7.2, 0.2]]), 7.5).tolist() == [0]
    assert idx.nearest(np.array([[7.2, 0.2]]), 7.0).tolist() == [-1]


def test_samples_on_cell_edges_just_inside_the_gate_are_found() -> None:
    """The searched cells are those the gate's square meets: a sample on a cell's edge, a hair
    inside the gate on either side and either axis, is still the one found (as brute force)."""
    rng = np.random.default_rng(11)
    for cell in (3.0, 1.0, 0.7):
        xy = np.floor(rng.uniform(-20, 20, (400, 2)) / cell) * cell  # on the cell corners
        idx = CellIndex.build(xy, cell=cell)
        for _ in range(200):
            s = xy[rng.integers(0, len(xy))]
            gate = float(rng.choice([0.5, 1.0, 2.5, 3.0]))
            for axis in (0, 1):
                for sign in (-1.0, 1.0):
                    p = s.copy()
                    p[axis] += sign * np.nextafter(gate, 0.0)
                    d2 = ((xy - p) ** 2).sum(axis=1)
                    inside = np.flatnonzero(d2 < gate * gate)
                    want = int(inside[d2[inside] == d2[inside].min()].min()) if len(inside) else -1
                    assert idx.nearest(p[None], gate).tolist() == [want]


def _motion(delta: np.ndarray, centre: np.ndarray) -> tuple[float, ...]:
    return (math.cos(delta[2]), math.sin(delta[2]), delta[0], delta[1], centre[0], centre[1])


def test_normal_equations_and_residuals_are_the_numpy_sums() -> None:
    rng = np.random.default_rng(3)
    xy = _samples(rng, 300, 50.0)
    normal = rng.normal(size=xy.shape)
    normal /= np.hypot(*normal.T)[:, None]
    idx = CellIndex.build(xy)
    pts0 = xy[rng.integers(0, 300, 120)] + rng.normal(0, 1.5, (120, 2))
    delta, centre, gate, robust, weight = np.array([0.4, -0.3, 0.02]), np.array([3.0, -2.0]), 2.5, 0.5, 0.7
    H, g, k = normal_equations(pts0, _motion(delta, centre), normal, gate**2, robust, weight, idx.arrays)
    # The same terms in numpy, from the same pairs.
    c, s = math.cos(delta[2]), math.sin(delta[2])
    d = pts0 - centre
    p = np.column_stack((c * d[:, 0] - s * d[:, 1], s * d[:, 0] + c * d[:, 1])) + centre + delta[:2]
    q = idx.nearest(p, gate)
    hit = q >= 0
    p, n = p[hit], normal[q[hit]]
    r = np.einsum("ij,ij->i", n, p - xy[q[hit]])
    lever = p - centre
    J = np.column_stack((n[:, 0], n[:, 1], n[:, 1] * lever[:, 0] - n[:, 0] * lever[:, 1]))
    w = weight / (1.0 + (r / robust) ** 2)
    assert k == hit.sum() > 20
    np.testing.assert_allclose(H, (J * w[:, None]).T @ J, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(g, (J * w[:, None]).T @ r, rtol=1e-12, atol=1e-12)
    k2, ss = residuals(pts0, _motion(delta, centre), normal, gate**2, idx.arrays)
    assert k2 == k
    np.testing.assert_allclose(ss, np.sum(r**2), rtol=1e-12)


def test_near_counts_are_the_trees() -> None:
    rng = np.random.default_rng(5)
    xy = _samples(rng, 500, 80.0)
    idx = CellIndex.build(xy)
    pts = rng.uniform(-30, 30, (60, 2))
    poses = np.column_stack((rng.uniform(-40, 40, (7, 2)), rng.uniform(-np.pi, np.pi, 7)))
    got = near_counts(pts, poses, 3.0**2, idx.arrays)
    tree = cKDTree(xy)
    for (x, y, yaw), count in zip(poses, got, strict=True):
        c, s = math.cos(yaw), math.sin(yaw)
        moved = pts @ np.array([[c, s], [-s, c]]) + (x, y)
        dist, _ = tree.query(moved, distance_upper_bound=3.0)
        assert count == np.isfinite(dist).sum()
    assert got.sum() > 0


def test_the_first_sample_within_the_gate_is_within_it_exactly_when_the_nearest_is() -> None:
    """``first`` (what :func:`near_counts` asks) returns a sample within the gate wherever the
    nearest search finds one, and -1 wherever it finds none."""
    rng = np.random.default_rng(13)
    xy = _samples(rng, 400, 60.0)
    idx = CellIndex.build(xy)
    for p in rng.uniform(-70.0, 70.0, (500, 2)):
        for gate in (0.5, 1.0, 3.0):
            nearest = _nearest(p[0], p[1], gate * gate, idx.arrays)
            any_one = _nearest(p[0], p[1], gate * gate, idx.arrays, True)
            assert (any_one >= 0) == (nearest >= 0)
            if any_one >= 0:
                assert ((xy[any_one] - p) ** 2).sum() < gate * gate
