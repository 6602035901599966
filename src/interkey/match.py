"""Intersection matching (Sec. III-D1): exact top-N retrieval of map keypoints by descriptor distance.

The paper organises the database "into a hash table"; what matters is exact Hamming retrieval, so
the matcher scans the whole database with XOR + popcount over 64-bit words
(:class:`~interkey.describe.methods.HammingIndex`): a top-10 query of a 100 000-keypoint InterKey
database takes about a millisecond on one core (``benchmarks/bench_match.py``, which also times
faiss ``IndexBinaryFlat``). Ties are broken by database index, so a ranking is deterministic.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .database import Database
from .describe.methods import DescriptorMethod, get_method
from .errors import DatabaseError, InterkeyError
from .geo import SE2


@dataclass(frozen=True, eq=False)
class Candidate:
    """One retrieved map keypoint.

    * ``rank`` -- 1 for the best candidate of a query.
    * ``index`` -- row of the keypoint in the database.
    * ``node_id`` -- OSM id of its intersection.
    * ``distance`` -- descriptor distance to the query (Hamming bits; the minimum over shifts for
      Scan Context).
    * ``xy`` -- (2,) float64 refined map intersection position, metres, frame G.
    * ``pose`` -- ``T_G_Y``: that position and the keypoint's orientation in G, turned by the
      method's relative yaw, so that it is the map pose of the query's keypoint frame (eq. 8 uses
      it with the query's ``T_Lc_I``).
    """

    rank: int
    index: int
    node_id: int
    distance: int
    xy: np.ndarray
    pose: SE2


def accept(candidate: Candidate, threshold: int) -> bool:
    """The decision of Sec. III-D2: accept when the distance is at most tau^h (``threshold``)."""
    return candidate.distance <= threshold


class Matcher:
    """Exact top-N retrieval from one database; build once, query many times."""

    def __init__(self, db: Database, method: DescriptorMethod | None = None) -> None:
        self.db = db
        self.method = method if method is not None else get_method(db.method, db.resolved_config())
        if self.method.name != db.method:
            raise DatabaseError(
                f"{db.source}: database holds {db.method} descriptors, the query method is {self.method.name}"
            )
        if self.method.nbytes != db.nbytes:
            raise DatabaseError(
                f"{db.source}: database descriptors have {db.nbytes} bytes, "
                f"the method makes {self.method.nbytes}"
            )
        self._index = self.method.index(db.bits)
        self._x = np.ascontiguousarray(db.xy[:, 0])
        self._y = np.ascontiguousarray(db.xy[:, 1])

    def distances(self, bits: np.ndarray) -> np.ndarray:
        """(N,) int64 distance of ``bits`` (nbytes,) uint8 to every database keypoint."""
        return self._index.distances(bits)

    def query(
        self,
        bits: np.ndarray,
        *,
        top_n: int = 10,
        prior_xy: np.ndarray | None = None,
        prior_radius_m: float | None = None,
    ) -> list[Candidate]:
        """The ``top_n`` nearest keypoints to the query ``bits`` (nbytes,) uint8, best first.

        With ``prior_xy`` (2,) metres in G and ``prior_radius_m``, only keypoints within that
        distance of the prior are candidates (a rough GNSS or cellular fix); both or neither must
        be given. Fewer than ``top_n`` candidates come back when fewer exist."""
        if top_n < 1:
            raise InterkeyError(f"top_n must be at least 1, got {top_n}")
        d = self._index.distances(bits)
        rows = self._rows_near(prior_xy, prior_radius_m)
        order = _top_n(d, top_n) if rows is None else rows[_top_n(d[rows], top_n)]
        return [self._candidate(rank, int(i), int(d[i]), bits) for rank, i in enumerate(order, start=1)]

    def query_batch(
        self,
        bits: np.ndarray,
        *,
        top_n: int = 10,
        prior_xy: np.ndarray | None = None,
        prior_radius_m: float | None = None,
    ) -> list[list[Candidate]]:
        """:meth:`query` for each row of ``bits`` (Q, nbytes) uint8; ``prior_xy`` is (2,) for all
        queries or (Q, 2) for one prior each."""
        q = np.asarray(bits, dtype=np.uint8).reshape(-1, self.db.nbytes)
        priors = None if prior_xy is None else np.broadcast_to(np.asarray(prior_xy, dtype=float), (len(q), 2))
        return [
            self.query(
                row,
                top_n=top_n,
                prior_xy=None if priors is None else priors[k],
                prior_radius_m=prior_radius_m,
            )
            for k, row in enumerate(q)
        ]

    def _rows_near(self, prior_xy: np.ndarray | None, radius: float | None) -> np.ndarray | None:
        if prior_xy is None and radius is None:
            return None
        if prior_xy is None or radius is None:
            raise InterkeyError("prior_xy and prior_radius_m must be given together")
        px, py = (float(v) for v in np.asarray(prior_xy, dtype=float).reshape(2))
        dx = self._x - px
        dy = self._y - py
        return np.flatnonzero(dx * dx + dy * dy <= float(radius) ** 2)

    def _candidate(self, rank: int, i: int, distance: int, query: np.ndarray) -> Candidate:
        yaw = float(self.db.yaw[i]) + self.method.relative_yaw(query, self.db.bits[i])
        x, y = (float(v) for v in self.db.xy[i])
        yaw = (yaw + math.pi) % (2.0 * math.pi) - math.pi
        return Candidate(rank, i, int(self.db.node_id[i]), distance, self.db.xy[i].copy(), SE2(x, y, yaw))


def _top_n(d: np.ndarray, n: int) -> np.ndarray:
    """Indices of the ``n`` smallest of ``d`` (N,) non-negative ints, by distance then index."""
    if len(d) <= n:
        return np.argsort(d, kind="stable")
    # Small integer distances: a histogram finds the n-th smallest value without sorting.
    counts = np.bincount(d)
    kth = int(np.searchsorted(np.cumsum(counts), n))
    rows = np.flatnonzero(d <= kth)
    return rows[np.argsort(d[rows], kind="stable")][:n]
