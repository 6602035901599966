"""Cross-modal intersection description (Sec. III-C): Site -> keypoints with 288-bit descriptors.

:func:`describe` runs the three steps of the paper on one :class:`~interkey.types.Site`, of either
modality:

1. discrepancy mitigation (:mod:`.mitigate`, eqs. 3-5): branches, the refined point, the refined
   road and building imprints;
2. orientation determination (:mod:`.orient`, eq. 6), with the symmetric-intersection policy;
3. shape encoding (:mod:`.pattern`, eq. 7): the area-equalised pattern sampled on the combined
   imprint.

The baselines of Sec. IV-B live beside this package in :mod:`interkey.baselines` (which uses
its mitigation result and polar cells; this package never imports them); :mod:`interkey.methods`
puts all three behind one interface.
"""

from __future__ import annotations

import math

import numpy as np

from ..config import DescribeConfig
from ..errors import InterkeyError
from ..geo import SE2
from ..types import Description, Keypoint, Site
from .mitigate import (
    NO_SHIFT,
    REASON_EMPTY,
    REASON_FEW_BRANCHES,
    Mitigation,
    mitigate_site,
    pixel_shift,
    shift_buildings,
)
from .orient import POLICIES, Orientation, SymmetricPolicy, determine_orientation
from .pattern import encode_turned, pixel_offsets, set_pixel_offsets, set_pixels_near


def default_policy(site: Site, cfg: DescribeConfig | None = None) -> SymmetricPolicy:
    """The symmetric rule for a site: ``"all"`` for the map (the paper; ``"every-branch"`` with
    ``cfg.map_orientations: every-branch``), ``"smallest-angle"`` for LiDAR."""
    if site.modality != "map":
        return "smallest-angle"
    return "every-branch" if cfg is not None and cfg.map_orientations == "every-branch" else "all"


def describe(
    site: Site, cfg: DescribeConfig, *, symmetric_policy: SymmetricPolicy | None = None
) -> Description:
    """Describe one site with InterKey (Sec. III-C).

    Returns a :class:`~interkey.types.Description` whose keypoints carry (36,) uint8 descriptors
    (default config) and poses ``T_S_K = SE2(refined x, refined y, characteristic orientation)``
    in the site's frame S (metres, radians). A symmetric map site gives one keypoint per branch.
    A site with an empty road imprint or fewer than two branches gives no keypoint and a
    ``reason`` (:data:`REASON_EMPTY`, :data:`REASON_FEW_BRANCHES`)."""
    policy = default_policy(site, cfg) if symmetric_policy is None else symmetric_policy
    if policy not in POLICIES:
        raise InterkeyError(f"unknown symmetric policy {policy!r} (known: {', '.join(POLICIES)})")
    mit = mitigate_site(site, cfg)
    return describe_mitigated(mit, cfg, policy)


def describe_mitigated(
    mit: Mitigation, cfg: DescribeConfig, policy: SymmetricPolicy, *, turns: tuple[float, ...] = (0.0,)
) -> Description:
    """Steps 2 and 3 of :func:`describe` on an already mitigated site.

    ``turns`` (radians): each characteristic orientation is also encoded turned by each of them
    (the orientation refinement of a query, :func:`interkey.matching.match.yaw_turns`), keypoints ordered
    orientation-major in the order of ``turns``; ``(0.0,)`` is the paper's."""
    if not mit.ok or mit.refined is None:
        return Description((), reason=mit.reason, refined=None, branches=len(mit.branches))
    ori = determine_orientation(mit.refined, mit.centroids, cfg.symmetry_threshold, policy)
    offsets = set_pixel_offsets(mit.combined, mit.refined, mit.resolution, cfg.outer_radius_m)
    yaws = tuple(yaw + turn for yaw in ori.angles for turn in turns)
    keypoints = _keypoints(encode_turned(offsets, yaws, cfg), yaws, mit, ori.symmetric)
    return Description(keypoints, reason=None, refined=mit.refined.copy(), branches=len(mit.branches))


def _keypoints(
    bits: np.ndarray, yaws: tuple[float, ...], mit: Mitigation, symmetric: bool
) -> tuple[Keypoint, ...]:
    """One keypoint per row of ``bits`` (K, nbytes) uint8, each at ``mit``'s refined point
    turned to its yaw of ``yaws`` (K,) radians: ``T_S_K`` in the site's frame S."""
    return _keypoints_at(bits, _poses(yaws, mit), symmetric)


def _poses(yaws: tuple[float, ...], mit: Mitigation) -> tuple[SE2, ...]:
    """``mit``'s refined point turned to each of ``yaws`` (radians): the keypoints' ``T_S_K``."""
    assert mit.refined is not None
    x, y = float(mit.refined[0]), float(mit.refined[1])
    return tuple(SE2(x, y, yaw) for yaw in yaws)


def _keypoints_at(bits: np.ndarray, poses: tuple[SE2, ...], symmetric: bool) -> tuple[Keypoint, ...]:
    """One keypoint per row of ``bits`` (K, nbytes) uint8 and pose of ``poses`` (K,)."""
    return tuple(
        Keypoint(bits=b, pose=pose, symmetric=symmetric) for b, pose in zip(bits, poses, strict=True)
    )


def describe_shifted(
    mit: Mitigation,
    cfg: DescribeConfig,
    policy: SymmetricPolicy,
    *,
    turns: tuple[float, ...] = (0.0,),
    shifts: tuple[tuple[float, float], ...] = NO_SHIFT,
) -> Description:
    """:func:`describe_mitigated` of ``mit`` with its building imprint shifted by each of
    ``shifts`` ((dx, dy) metres, frame S; :func:`~.mitigate.shift_buildings`): the keypoints of
    all of them shift-major, in the order of ``shifts``, every keypoint at its unshifted pose (the
    query's offset search, :func:`interkey.matching.match.building_shifts`).

    Bit for bit what :func:`interkey.methods.over_shifts` gives with :func:`describe_mitigated`,
    with the work that no shift changes done once: the orientation, the road imprint's cells and
    the scan for building pixels. A pattern bit is set where any pixel of the combined imprint
    falls in its cell, and the combined imprint's set pixels are the road's and the buildings'
    together, so each shift's bits are the road's bits OR that shift's buildings' bits; the
    shifted buildings' pixels are the unshifted ones moved by whole pixels (those leaving the
    image dropped, as the image shift drops them), converted to offsets by the same arithmetic."""
    if len(shifts) == 1 or not mit.ok or mit.refined is None:
        return describe_mitigated(shift_buildings(mit, shifts[0]), cfg, policy, turns=turns)
    assert mit.road is not None and mit.building is not None  # an ok mitigation has both
    ori = determine_orientation(mit.refined, mit.centroids, cfg.symmetry_threshold, policy)
    yaws = tuple(yaw + turn for yaw in ori.angles for turn in turns)
    radius = cfg.outer_radius_m
    road_bits = encode_turned(set_pixel_offsets(mit.road, mit.refined, mit.resolution, radius), yaws, cfg)
    # Every shift's keypoints stand at the same poses (frozen, so shared).
    poses = _poses(yaws, mit)
    keypoints: list[Keypoint] = []
    for offsets in shifted_building_offsets(mit, shifts, radius):
        keypoints += _keypoints_at(road_bits | encode_turned(offsets, yaws, cfg), poses, ori.symmetric)
    return Description(tuple(keypoints), reason=None, refined=mit.refined.copy(), branches=len(mit.branches))


def shifted_building_offsets(
    mit: Mitigation, shifts: tuple[tuple[float, float], ...], radius_m: float
) -> list[np.ndarray]:
    """For each of ``shifts`` ((dx, dy) metres, frame S), the (N_s, 2) float64 offsets from the
    refined point of the set pixels of ``mit``'s building imprint shifted by it
    (:func:`~.mitigate.shift_buildings`), those within ``radius_m``: what
    :func:`~.pattern.set_pixel_offsets` gives on the shifted imprint, in the same order, with one
    scan of the imprint for all shifts. The shifted pixels are the unshifted ones moved by whole
    pixels (those leaving the image dropped, as the image shift drops them), converted to
    offsets by the same arithmetic. ``mit`` must be ok (it has a refined point and imprints)."""
    assert mit.refined is not None and mit.building is not None
    res, m = mit.resolution, mit.building.shape[0]
    # Every building pixel that any shift can bring within the radius (two pixels to spare).
    reach = radius_m + max(math.hypot(*s) for s in shifts) + 2.0 * res
    rows, cols = set_pixels_near(mit.building, mit.refined, res, reach)
    out = []
    for shift in shifts:
        dr, dc = pixel_shift(shift, res)
        r, c = rows + dr, cols + dc
        kept = (r >= 0) & (r < m) & (c >= 0) & (c < m)
        out.append(pixel_offsets(r[kept], c[kept], m, mit.refined, res, radius_m))
    return out


__all__ = [
    "POLICIES",
    "REASON_EMPTY",
    "REASON_FEW_BRANCHES",
    "Mitigation",
    "Orientation",
    "SymmetricPolicy",
    "default_policy",
    "describe",
    "describe_mitigated",
    "describe_shifted",
    "determine_orientation",
    "mitigate_site",
    "shifted_building_offsets",
]
