"""The descriptor methods compared in Sec. IV-B behind one interface, and the registry of their
names.

``get_method(name, cfg)`` returns a :class:`DescriptorMethod`: InterKey (``"interkey"``), binary
Scan Context (``"scan-context"``), BRISK turned to InterKey's orientations (``"brisk"``, the
fair-additions row) or OpenCV's BRISK with its own orientation (``"brisk-cv"``, the paper's
protocol, :mod:`interkey.baselines.brisk_cv`). All of them describe a site from the same
input, the refined point and refined combined imprint of :func:`~interkey.describe.mitigate_site`
(the paper gives every method the same positions and imprints).

A method also defines its distance. InterKey and BRISK are orientation-normalised: the distance is
the plain Hamming distance and the relative yaw is 0. BRISK takes InterKey's orientations by
default (``baselines.brisk_orientation``), so that a query is described in every branch
orientation for both; its own gradient orientation is the other choice. OpenCV's BRISK
(``brisk-cv``) is orientation-normalised by OpenCV's own estimate. Scan Context takes the
minimum over sector shifts and the best shift is the relative yaw. Distances go through a
:class:`~interkey.describe.hamming.BinaryIndex` built once per database (the matcher's hot loop).

A method's ``sections`` name the configuration sections that decide its descriptors: a query can
only be compared with a database described with the same values of them
(:func:`describe_settings_differences`).

This module sits above :mod:`interkey.describe` and :mod:`interkey.baselines`, which sit side
by side; a new method is one class here and its own module beside them.
"""

from __future__ import annotations

import dataclasses
import threading
from collections.abc import Callable
from typing import Protocol

import numpy as np

from .baselines import brisk, brisk_cv, scan_context
from .config import Config, DescribeConfig, MatchConfig
from .describe import default_policy, describe_shifted
from .describe.hamming import BinaryIndex, HammingIndex
from .describe.mitigate import NO_SHIFT, Mitigation, mitigate_site, shift_buildings
from .describe.orient import SymmetricPolicy, determine_orientation
from .describe.pattern import interkey_cells_per_ring, n_bytes
from .errors import InterkeyError
from .types import Description, Site

METHODS = ("interkey", "scan-context", "brisk", "brisk-cv")
"""Every descriptor method's name, as the CLI, the database file and the results spell it."""

LOCALIZERS = ("osm-context",)
"""The localization baselines of Table IV that are not descriptor methods: they localize scans
directly on the map (:mod:`interkey.baselines.osm_context`), without intersections, sites or a
database, so they have no :class:`DescriptorMethod`. The benchmark runs them beside
:data:`METHODS` on the same keyframes; ``interkey localize --method`` runs them on a user's data."""


def over_shifts(
    mit: Mitigation, shifts: tuple[tuple[float, float], ...], describe: Callable[[Mitigation], Description]
) -> Description:
    """``describe`` of ``mit`` with its buildings shifted by each of ``shifts`` ((dx, dy) metres,
    frame S; :func:`~interkey.describe.mitigate.shift_buildings`), the keypoints of all of them in
    the order of ``shifts``, every keypoint at its unshifted pose. A failed description, or the
    single shift (0, 0), is ``describe(mit)`` itself. (InterKey gets the same keypoints from
    :func:`~interkey.describe.describe_shifted`, which does the road's share once.)"""
    first = describe(shift_buildings(mit, shifts[0]))
    if len(shifts) == 1 or not first.ok:
        return first
    rest = [describe(shift_buildings(mit, s)).keypoints for s in shifts[1:]]
    return dataclasses.replace(first, keypoints=first.keypoints + tuple(k for kps in rest for k in kps))


_LAST_SITE = threading.local()
"""Per thread: the last site mitigated and its mitigations by (reach, describe settings)."""


def mitigated(site: Site, cfg: DescribeConfig, reach_m: float) -> Mitigation:
    """:func:`~interkey.describe.mitigate.mitigate_site` of ``site``, computed once per site, reach
    and settings while ``site`` is the last site asked for: methods that describe the same site
    one after the other (the benchmark's, which all describe each site in turn) share it -- InterKey
    and Scan Context reach 40 m, both BRISKs their pattern's extent. Only the last site is held,
    so nothing grows with the sequence. Mitigations are never modified after they are made."""
    held = getattr(_LAST_SITE, "entry", None)
    if held is None or held[0] is not site:
        held = (site, {})
        _LAST_SITE.entry = held
    key = (float(reach_m), cfg)
    mit = held[1].get(key)
    if mit is None:
        mit = held[1][key] = mitigate_site(site, cfg, reach_m=float(reach_m))
    return mit


class DescriptorMethod(Protocol):
    """One descriptor method: how to describe a site and how to compare descriptors."""

    name: str
    nbytes: int
    sections: tuple[str, ...]
    threshold_key: str

    def describe(
        self,
        site: Site,
        *,
        symmetric_policy: SymmetricPolicy | None = None,
        turns: tuple[float, ...] = (0.0,),
        shifts: tuple[tuple[float, float], ...] = NO_SHIFT,
    ) -> Description:
        """Keypoints of a site (the policy matters to InterKey and BRISK only); with ``turns``
        (radians) each keypoint also turned by each of them, orientation-major (a query's
        orientation refinement, :func:`interkey.matching.match.yaw_turns`; a map site is described with
        ``(0.0,)``); with ``shifts`` ((dx, dy) metres, frame S) all of them again with the
        building imprint shifted by each, shift-major (the query's offset search,
        :func:`interkey.matching.match.building_shifts`; :func:`over_shifts`)."""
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

    def variants(self, query: np.ndarray) -> np.ndarray:
        """(K, V, nbytes) uint8 for (K, nbytes) query rows: per row, the descriptors whose
        smallest plain Hamming distance to a database row is the method's distance (the row
        itself; Scan Context: its V sector shifts), so that the matcher compares all of them in
        one pass."""
        ...

    def variant_yaw(self, variant: int) -> float:
        """:meth:`relative_yaw` when variant ``variant`` of :meth:`variants` gives the distance."""
        ...


class _Base:
    name: str
    nbytes: int
    sections: tuple[str, ...] = ("describe", "baselines")
    threshold_key: str

    def __init__(self, cfg: Config) -> None:
        self.cfg = cfg

    def index(self, db: np.ndarray) -> BinaryIndex:
        return HammingIndex(db)

    def distances(self, query: np.ndarray, db: np.ndarray) -> np.ndarray:
        return self.index(np.asarray(db).reshape(-1, self.nbytes)).distances(query)

    def relative_yaw(self, query: np.ndarray, db_row: np.ndarray) -> float:
        return 0.0

    def variants(self, query: np.ndarray) -> np.ndarray:
        return np.asarray(query, dtype=np.uint8).reshape(-1, 1, self.nbytes)

    def variant_yaw(self, variant: int) -> float:
        return 0.0

    def _mitigate(self, site: Site, reach_m: float) -> Mitigation:
        return mitigated(site, self.cfg.describe, max(reach_m, self.cfg.describe.outer_radius_m))


class InterKeyMethod(_Base):
    """InterKey (Sec. III-C): 288 bits, orientation-normalised."""

    name = "interkey"
    sections = ("describe",)
    threshold_key = "threshold"

    def __init__(self, cfg: Config) -> None:
        super().__init__(cfg)
        self.nbytes = n_bytes(interkey_cells_per_ring(cfg.describe.rings, cfg.describe.base_cells))

    def describe(
        self,
        site: Site,
        *,
        symmetric_policy: SymmetricPolicy | None = None,
        turns: tuple[float, ...] = (0.0,),
        shifts: tuple[tuple[float, float], ...] = NO_SHIFT,
    ) -> Description:
        policy = default_policy(site, self.cfg.describe) if symmetric_policy is None else symmetric_policy
        mit = self._mitigate(site, self.cfg.describe.outer_radius_m)
        # over_shifts with describe_mitigated, bit for bit, the road's share done once.
        return describe_shifted(mit, self.cfg.describe, policy, turns=turns, shifts=shifts)


class ScanContextMethod(_Base):
    """Binary Scan Context (Sec. IV-B): 480 bits, column-shift search."""

    name = "scan-context"
    threshold_key = "scan_context_threshold"

    def __init__(self, cfg: Config) -> None:
        super().__init__(cfg)
        self.nbytes = scan_context.descriptor_bytes(cfg.baselines)

    def describe(
        self,
        site: Site,
        *,
        symmetric_policy: SymmetricPolicy | None = None,
        turns: tuple[float, ...] = (0.0,),
        shifts: tuple[tuple[float, float], ...] = NO_SHIFT,
    ) -> Description:
        mit = self._mitigate(site, self.cfg.baselines.scan_context_radius_m)
        # over_shifts with the single-shift description, bit for bit, the road's share done once.
        return scan_context.describe_mitigated(mit, self.cfg.baselines, turns=turns, shifts=shifts)

    def index(self, db: np.ndarray) -> BinaryIndex:
        return scan_context.ShiftedHammingIndex(db, self.cfg.baselines)

    def relative_yaw(self, query: np.ndarray, db_row: np.ndarray) -> float:
        row = np.asarray(db_row).reshape(1, -1)
        d = scan_context.ShiftedHammingIndex(row, self.cfg.baselines).all_shifts(query)[:, 0]
        return scan_context.shift_to_yaw(int(np.argmin(d)), self.cfg.baselines)

    def variants(self, query: np.ndarray) -> np.ndarray:
        rows = np.asarray(query, dtype=np.uint8).reshape(-1, self.nbytes)
        return scan_context.shifted(rows, self.cfg.baselines)

    def variant_yaw(self, variant: int) -> float:
        return scan_context.shift_to_yaw(variant, self.cfg.baselines)


class BriskMethod(_Base):
    """BRISK (Sec. IV-B): 512 bits; turned to InterKey's orientations (every branch on a query,
    ``baselines.brisk_orientation: branches``) or to its own gradient orientation (``gradient``)."""

    name = "brisk"
    nbytes = brisk.NBYTES
    threshold_key = "brisk_threshold"

    def describe(
        self,
        site: Site,
        *,
        symmetric_policy: SymmetricPolicy | None = None,
        turns: tuple[float, ...] = (0.0,),
        shifts: tuple[tuple[float, float], ...] = NO_SHIFT,
    ) -> Description:
        mit = self._mitigate(site, brisk.pattern_extent_m(self.cfg.baselines.brisk_radius_m))
        if not mit.ok or mit.refined is None:
            return brisk.describe_mitigated(mit, self.cfg.baselines)
        if self.cfg.baselines.brisk_orientation == "gradient":
            own = brisk.describe_mitigated(mit, self.cfg.baselines)
            if (turns == (0.0,) and shifts == NO_SHIFT) or not own.keypoints:
                return own
            angles, sym = (own.keypoints[0].pose.yaw,), False
        else:
            policy = default_policy(site, self.cfg.describe) if symmetric_policy is None else symmetric_policy
            ori = determine_orientation(
                mit.refined, mit.centroids, self.cfg.describe.symmetry_threshold, policy
            )
            angles, sym = ori.angles, ori.symmetric
        turned = tuple(a + t for a in angles for t in turns)
        cfg = self.cfg.baselines
        return over_shifts(
            mit, shifts, lambda m: brisk.describe_mitigated(m, cfg, orientations=turned, symmetric=sym)
        )


class BriskCvMethod(_Base):
    """OpenCV's BRISK (Sec. IV-B as published): 512 bits, one keypoint per site with OpenCV's own
    orientation (:mod:`interkey.baselines.brisk_cv`). A query's orientation-refinement ``turns``
    do not apply (OpenCV estimates the orientation itself and cannot be turned); the offset
    search's ``shifts`` do."""

    name = "brisk-cv"
    nbytes = brisk_cv.NBYTES
    threshold_key = "brisk_cv_threshold"

    def describe(
        self,
        site: Site,
        *,
        symmetric_policy: SymmetricPolicy | None = None,
        turns: tuple[float, ...] = (0.0,),
        shifts: tuple[tuple[float, float], ...] = NO_SHIFT,
    ) -> Description:
        cfg = self.cfg.baselines
        mit = self._mitigate(site, brisk.pattern_extent_m(cfg.brisk_radius_m))
        return over_shifts(mit, shifts, lambda m: brisk_cv.describe_mitigated(m, cfg))


_REGISTRY: dict[str, type[_Base]] = {
    "interkey": InterKeyMethod,
    "scan-context": ScanContextMethod,
    "brisk": BriskMethod,
    "brisk-cv": BriskCvMethod,
}


def get_method(name: str, cfg: Config) -> DescriptorMethod:
    """The method called ``name`` (one of :data:`METHODS`) configured by ``cfg``."""
    try:
        cls = _REGISTRY[name]
    except KeyError:
        raise InterkeyError(f"unknown descriptor method {name!r} (known: {', '.join(METHODS)})") from None
    return cls(cfg)


def decision_threshold(method: DescriptorMethod | str, cfg: MatchConfig) -> int:
    """The method's decision threshold in ``cfg`` (``match.threshold`` = tau^h for InterKey,
    ``match.scan_context_threshold``, ``match.brisk_threshold`` and ``match.brisk_cv_threshold``
    for the baselines)."""
    if isinstance(method, str):
        if method not in _REGISTRY:
            raise InterkeyError(f"unknown descriptor method {method!r} (known: {', '.join(METHODS)})")
        return int(getattr(cfg, _REGISTRY[method].threshold_key))
    return int(getattr(cfg, method.threshold_key))


def descriptor_bits(method: str, cfg: Config) -> int:
    """The number of bits a descriptor of ``method`` holds (288 for InterKey, 480 for Scan
    Context, 512 for either BRISK with the default settings)."""
    if method == "interkey":
        return int(interkey_cells_per_ring(cfg.describe.rings, cfg.describe.base_cells).sum())
    if method == "scan-context":
        return cfg.baselines.scan_context_rings * cfg.baselines.scan_context_sectors
    return 8 * get_method(method, cfg).nbytes


def describe_settings_differences(
    method: DescriptorMethod, a: Config, b: Config
) -> list[tuple[str, object, object]]:
    """``(section.key, value in a, value in b)`` for every key of ``method.sections`` whose value
    differs between ``a`` and ``b``: descriptors made under ``a`` and ``b`` are comparable only
    when the list is empty."""
    out = []
    for section in method.sections:
        sa, sb = getattr(a, section), getattr(b, section)
        for f in dataclasses.fields(sa):
            va, vb = getattr(sa, f.name), getattr(sb, f.name)
            if va != vb:
                out.append((f"{section}.{f.name}", va, vb))
    return out
