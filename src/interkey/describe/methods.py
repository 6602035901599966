"""The descriptor methods compared in Sec. IV-B behind one interface.

``get_method(name, cfg)`` returns a :class:`DescriptorMethod`: InterKey (``"interkey"``), binary
Scan Context (``"scan-context"``) or BRISK (``"brisk"``). All three describe a site from the same
input, the refined point and refined combined imprint of :func:`~interkey.describe.mitigate_site`
(the paper gives every method the same positions and imprints).

A method also defines its distance. InterKey and BRISK are orientation-normalised: the distance is
the plain Hamming distance and the relative yaw is 0. Scan Context takes the minimum over sector
shifts and the best shift is the relative yaw. Distances go through a :class:`BinaryIndex` built
once per database (the matcher's hot loop).
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from ..baselines import brisk, scan_context
from ..config import Config
from ..errors import InterkeyError
from ..types import Description, Site
from . import default_policy, describe_mitigated
from .mitigate import mitigate_site
from .orient import SymmetricPolicy
from .pattern import interkey_cells_per_ring, n_bytes

METHODS = ("interkey", "scan-context", "brisk")


class BinaryIndex(Protocol):
    """Distances of one query to every row of a fixed database of packed descriptors."""

    def distances(self, query: np.ndarray) -> np.ndarray:
        """(nbytes,) uint8 query -> (N,) int64 distances to the database rows."""
        ...


class DescriptorMethod(Protocol):
    """One descriptor method: how to describe a site and how to compare descriptors."""

    name: str
    nbytes: int

    def describe(self, site: Site, *, symmetric_policy: SymmetricPolicy | None = None) -> Description:
        """Keypoints of a site (the policy matters to InterKey only)."""
        ...

    def index(self, db: np.ndarray) -> BinaryIndex:
        """A distance index over ``db`` (N, nbytes) uint8."""
        ...

    def distances(self, query: np.ndarray, db: np.ndarray) -> np.ndarray:
        """(nbytes,) uint8 query, (N, nbytes) uint8 database -> (N,) int64 distances."""
        ...

    def relative_yaw(self, query: np.ndarray, db_row: np.ndarray) -> float:
        """Radians to add to the database keypoint's yaw so that its pose is the query's."""
        ...


class HammingIndex:
    """Exact Hamming distances by XOR and popcount.

    The rows are padded to whole 64-bit words and stored word-major, (W, N) uint64, so each step
    is one contiguous pass over N words (about 5 passes for 36-byte descriptors)."""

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


class ShiftedHammingIndex:
    """Scan Context distances: the minimum Hamming distance over all sector shifts."""

    def __init__(self, db: np.ndarray, cfg: Config) -> None:
        self._cfg = cfg.baselines
        self._plain = HammingIndex(db)

    def all_shifts(self, query: np.ndarray) -> np.ndarray:
        """(N_s, N) int64: distance at every shift s (see :mod:`interkey.baselines.scan_context`)."""
        return np.stack([self._plain.distances(v) for v in scan_context.shifted(query, self._cfg)])

    def distances(self, query: np.ndarray) -> np.ndarray:
        variants = scan_context.shifted(query, self._cfg)
        best = self._plain.distances_u16(variants[0])
        for v in variants[1:]:
            np.minimum(best, self._plain.distances_u16(v), out=best)
        return best.astype(np.int64)


class _Base:
    name: str
    nbytes: int

    def __init__(self, cfg: Config) -> None:
        self.cfg = cfg

    def index(self, db: np.ndarray) -> BinaryIndex:
        return HammingIndex(db)

    def distances(self, query: np.ndarray, db: np.ndarray) -> np.ndarray:
        return self.index(np.asarray(db).reshape(-1, self.nbytes)).distances(query)

    def relative_yaw(self, query: np.ndarray, db_row: np.ndarray) -> float:
        return 0.0

    def _mitigate(self, site: Site, reach_m: float):
        return mitigate_site(site, self.cfg.describe, reach_m=max(reach_m, self.cfg.describe.outer_radius_m))


class InterKeyMethod(_Base):
    """InterKey (Sec. III-C): 288 bits, orientation-normalised."""

    name = "interkey"

    def __init__(self, cfg: Config) -> None:
        super().__init__(cfg)
        self.nbytes = n_bytes(interkey_cells_per_ring(cfg.describe.rings, cfg.describe.base_cells))

    def describe(self, site: Site, *, symmetric_policy: SymmetricPolicy | None = None) -> Description:
        policy = default_policy(site) if symmetric_policy is None else symmetric_policy
        return describe_mitigated(
            self._mitigate(site, self.cfg.describe.outer_radius_m), self.cfg.describe, policy
        )


class ScanContextMethod(_Base):
    """Binary Scan Context (Sec. IV-B): 480 bits, column-shift search."""

    name = "scan-context"

    def __init__(self, cfg: Config) -> None:
        super().__init__(cfg)
        self.nbytes = scan_context.descriptor_bytes(cfg.baselines)

    def describe(self, site: Site, *, symmetric_policy: SymmetricPolicy | None = None) -> Description:
        mit = self._mitigate(site, self.cfg.baselines.scan_context_radius_m)
        return scan_context.describe_mitigated(mit, self.cfg.baselines)

    def index(self, db: np.ndarray) -> BinaryIndex:
        return ShiftedHammingIndex(db, self.cfg)

    def relative_yaw(self, query: np.ndarray, db_row: np.ndarray) -> float:
        d = ShiftedHammingIndex(np.asarray(db_row).reshape(1, -1), self.cfg).all_shifts(query)[:, 0]
        return scan_context.shift_to_yaw(int(np.argmin(d)), self.cfg.baselines)


class BriskMethod(_Base):
    """BRISK (Sec. IV-B): 512 bits, its own gradient orientation."""

    name = "brisk"
    nbytes = brisk.NBYTES

    def describe(self, site: Site, *, symmetric_policy: SymmetricPolicy | None = None) -> Description:
        mit = self._mitigate(site, brisk.pattern_extent_m(self.cfg.baselines.brisk_radius_m))
        return brisk.describe_mitigated(mit, self.cfg.baselines)


_REGISTRY: dict[str, type[_Base]] = {
    "interkey": InterKeyMethod,
    "scan-context": ScanContextMethod,
    "brisk": BriskMethod,
}


def get_method(name: str, cfg: Config) -> DescriptorMethod:
    """The method called ``name`` (one of :data:`METHODS`) configured by ``cfg``."""
    try:
        cls = _REGISTRY[name]
    except KeyError:
        raise InterkeyError(f"unknown descriptor method {name!r} (known: {', '.join(METHODS)})") from None
    return cls(cfg)
