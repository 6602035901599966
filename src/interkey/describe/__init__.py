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

from ..config import DescribeConfig
from ..errors import InterkeyError
from ..geo import SE2
from ..types import Description, Keypoint, Site
from .mitigate import REASON_EMPTY, REASON_FEW_BRANCHES, Mitigation, mitigate_site
from .orient import POLICIES, Orientation, SymmetricPolicy, determine_orientation
from .pattern import encode_turned, set_pixel_offsets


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
    (the orientation refinement of a query, :func:`interkey.match.yaw_turns`), keypoints ordered
    orientation-major in the order of ``turns``; ``(0.0,)`` is the paper's."""
    if not mit.ok or mit.refined is None:
        return Description((), reason=mit.reason, refined=None, branches=len(mit.branches))
    ori = determine_orientation(mit.refined, mit.centroids, cfg.symmetry_threshold, policy)
    offsets = set_pixel_offsets(mit.combined, mit.refined, mit.resolution, cfg.outer_radius_m)
    x, y = float(mit.refined[0]), float(mit.refined[1])
    yaws = tuple(yaw + turn for yaw in ori.angles for turn in turns)
    bits = encode_turned(offsets, yaws, cfg)
    keypoints = tuple(
        Keypoint(bits=b, pose=SE2(x, y, yaw), symmetric=ori.symmetric)
        for b, yaw in zip(bits, yaws, strict=True)
    )
    return Description(keypoints, reason=None, refined=mit.refined.copy(), branches=len(mit.branches))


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
    "determine_orientation",
    "mitigate_site",
]
