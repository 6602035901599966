"""Typed configuration: one frozen dataclass per stage, the paper's Table II values as defaults.

A YAML file may override any subset (``--config FILE``); unknown keys, wrong types and values out
of range are rejected with a :class:`~interkey.errors.ConfigError` naming the key. Angles are in
degrees here, at the user interface, and converted to radians by the properties that stages use.

Each field's ``metadata`` holds its documentation (``help``) and bounds (``min``, ``max``,
``choices``). Every section checks them when it is built, from a file or in code
(``MatchConfig(ratio=7.0)`` is refused like ``match: {ratio: 7.0}`` in YAML, with the same message
less the file name), so a stage may rely on them: there is one validation path for both.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import types
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from .errors import ConfigError, brief, clip


def _f(default: Any, help: str, **bounds: Any) -> Any:
    """A dataclass field with documentation and bounds in its metadata."""
    if isinstance(default, (list, tuple)):
        value = tuple(default)
        return field(default_factory=lambda: value, metadata={"help": help, **bounds})
    return field(default=default, metadata={"help": help, **bounds})


class _Section:
    """Base of every config section: its fields are coerced (an int where a float is expected, a
    list where a tuple is) and checked against their metadata when the section is built."""

    def __post_init__(self) -> None:
        name = _section_name(type(self))
        hints = _hints(type(self))
        for f in dataclasses.fields(self):  # type: ignore[arg-type]
            key = f"{name}.{f.name}"
            value = _coerce(getattr(self, f.name), hints[f.name], key=key)
            _check_bounds(value, f.metadata, key=key)
            object.__setattr__(self, f.name, value)


@dataclass(frozen=True)
class ImageConfig(_Section):
    """Top-view imprints (Table II, preprocessing)."""

    size_m: float = _f(120.0, "S: side of every imprint, metres", min=10.0, max=1000.0)
    resolution: float = _f(0.16, "r: imprint resolution, metres per pixel", min=0.01, max=5.0)

    @property
    def pixels(self) -> int:
        """M = round(S / r)."""
        return round(self.size_m / self.resolution)


ROAD_PRESETS = ("paper", "drive", "custom")


@dataclass(frozen=True)
class RoadsConfig(_Section):
    """Which OSM highways make the localizer's road graph (Sec. IV-A, DESIGN.md)."""

    preset: str = _f(
        "drive",
        "drive (beyond the paper): every road a car may use, named or not; paper: residential/service/"
        "tertiary with a name (Sec. IV-A); custom: the highway list below",
        choices=ROAD_PRESETS,
    )
    highways: tuple[str, ...] = _f(
        ("residential", "service", "tertiary"), "highway values kept by the custom preset"
    )
    require_name: bool = _f(True, "custom preset: keep only ways with a non-empty name")


@dataclass(frozen=True)
class KeyframeConfig(_Section):
    """Keyframe selection and accumulation (Table II, preprocessing)."""

    window: int = _f(21, "K: keyframes accumulated per query window (odd)", min=1, max=501)
    distance_m: float = _f(5.0, "D^p: new keyframe after this much travel, metres", min=0.0, max=1000.0)
    heading_deg: float = _f(10.0, "D^h: new keyframe after this much turning, degrees", min=0.0, max=360.0)
    stride: int = _f(1, "query every stride-th keyframe window", min=1, max=1000)

    @property
    def heading_rad(self) -> float:
        return math.radians(self.heading_deg)


@dataclass(frozen=True)
class LidarConfig(_Section):
    """Semantic masks and the point-cloud side of Sec. III-B."""

    road_labels: tuple[int, ...] = _f(
        (40, 60),
        "SemanticKITTI raw label ids that count as road (60: lane marking, on the road); parking "
        "(44) is not road: driveways, forecourts and lots are parking, and OSM draws no junction "
        "there (add 44 to count them)",
    )
    building_labels: tuple[int, ...] = _f((50,), "SemanticKITTI raw label ids that count as building")
    max_range_m: float = _f(
        60.0, "points farther than this from their scan's sensor are dropped", min=1.0, max=300.0
    )
    building_min_height_m: float | None = _f(
        0.5,
        "building points lower than this above the scan's road plane are dropped as mislabelled ground "
        "(null: keep all)",
        min=0.0,
        max=10.0,
    )
    building_min_keyframes: int = _f(
        3,
        "a building pixel needs points from this many keyframes of the window (1: every point, "
        "as in the paper); transient segmentation errors are seen by one keyframe only",
        min=1,
        max=501,
    )
    fill_footprint: bool = _f(
        True,
        "the vehicle's own footprint is road (beyond the paper): a band along the path driven within "
        "the window and, around each keyframe's sensor, the free space up to the first ground return "
        "where that return is road, are added to the road points before the imprint (false: road "
        "points only, as in the paper)",
    )
    vehicle_half_width_m: float = _f(
        1.0, "half width of the road band along the path driven within the window, metres", min=0.0, max=10.0
    )
    free_space_max_m: float = _f(
        6.0,
        "the free space around a keyframe's sensor counts as road up to at most this range: beyond the "
        "ring without ground returns (about 3.7 m for an HDL-64E at 1.73 m), metres",
        min=0.0,
        max=50.0,
    )
    closing_radius_m: float = _f(
        1.0, "radius of the disk closing the road surface, metres", min=0.0, max=20.0
    )
    veto_labels: tuple[int, ...] = _f(
        (44, 48, 49, 72),
        "ground seen as another class takes a pixel out of the closed road surface (beyond the paper): "
        "SemanticKITTI raw label ids whose points, where they outnumber the road points around a pixel, "
        "veto it, so that the closing does not pave a driveway or forecourt between the blobs of it "
        "the segmentation takes for road (44 parking, 48 sidewalk, 49 other ground, 72 terrain; empty: the "
        "closing and hole filling alone, as in the paper)",
    )
    hole_area_m2: float = _f(
        30.0, "enclosed holes of the closed road surface smaller than this are filled, m^2 (0: none)", min=0.0
    )
    opening_radius_m: float = _f(
        1.5,
        "radius of the disk opening the road surface, metres: strips narrower than its diameter "
        "(3 m at 1.5) go, such as a driveway whose paving the segmentation takes in part for road "
        "(1: the 1 m disk used before, which the paper mode keeps; the paper names no size)",
        min=0.0,
        max=20.0,
    )
    spur_length_m: float = _f(
        10.0, "centreline spurs shorter than this (end to branch point) are pruned, metres (0: none)", min=0.0
    )
    harris_k: float = _f(0.05, "Harris detector free parameter k", min=0.0, max=0.25)
    harris_block_m: float = _f(4.0, "Harris neighbourhood size, metres", min=0.1, max=50.0)
    harris_threshold: float = _f(
        0.05, "corner response kept, relative to the image maximum", min=0.0, max=1.0
    )
    junction_radius_m: float | None = _f(
        3.0,
        "keep only Harris corners this close to a centreline branch point, metres (null: every corner)",
        min=0.0,
        max=100.0,
    )
    detect_max_distance_m: float | None = _f(
        None, "ignore intersection candidates farther than this from the vehicle, metres (null: any)", min=0.0
    )
    recentre_beyond_m: float | None = _f(
        40.0,
        "a detection farther than this from the vehicle is described on imprints re-made around it, "
        "metres (null: the paper's imprints around the vehicle)",
        min=0.0,
        max=1000.0,
    )
    refine_inner_m: float = _f(
        8.0,
        "inner radius of the annulus whose centreline pieces refine a detection, metres",
        min=0.0,
        max=100.0,
    )
    refine_outer_m: float | None = _f(
        20.0,
        "outer radius of that annulus, metres (null: keep the Harris corner as the detection)",
        min=0.0,
        max=200.0,
    )


@dataclass(frozen=True)
class DescribeConfig(_Section):
    """Cross-modal intersection description (Table II, description)."""

    outer_radius_m: float = _f(40.0, "R^o: descriptor outer radius, metres", min=1.0, max=500.0)
    inner_radius_m: float = _f(10.0, "R^i: discrepant region radius, metres", min=0.5, max=500.0)
    symmetry_threshold: float = _f(
        0.1, "tau^s: |summary vector| at or below which a site is symmetric", min=0.0, max=10.0
    )
    rings: int = _f(8, "N^r: pattern rings", min=1, max=64)
    base_cells: int = _f(8, "N^b: cells of the innermost ring", min=1, max=64)
    min_branch_length_m: float = _f(
        3.0,
        "branches, skeleton spurs and junction arms shorter than this inside the annulus are ignored",
        min=0.0,
        max=100.0,
    )
    branch_max_angle_deg: float | None = _f(
        60.0,
        "a branch runs away from the intersection point: its direction (start to centroid) within "
        "this angle of the outward radial, so that a road passing by (the other carriageway of a dual "
        "road) is no branch (null: any direction, the paper)",
        min=0.0,
        max=180.0,
    )
    map_line_reach_m: float | None = _f(
        25.0,
        "a map site's eq. 3 line of a branch runs from its start through the mean of its pixels within "
        "this distance of rho_I (beyond the paper): the map draws every branch out to R^o, where the "
        "sensor saw it 20-40 m deep, and a side road that curves away beyond the first metres turns "
        "the line through the whole branch's centroid off the junction; LiDAR sites keep the paper's "
        "line (their branches end where the sensor's view does); null: the paper's line on the map too",
        min=0.0,
        max=500.0,
    )
    min_crossing_angle_deg: float = _f(
        20.0,
        "eq. 3 moves the refined point only along directions in which its branch lines cross at "
        "least at this angle: lines closer to parallel (a straight road whose side road is too short "
        "to be a branch) fix the point across the road, not along it, which keeps rho_I's place "
        "(0: only exactly parallel lines, as the paper's minimiser)",
        min=0.0,
        max=90.0,
    )
    map_orientations: str = _f(
        "every-branch",
        "every-branch (beyond the paper): a map intersection gets one keypoint per branch orientation, "
        "so that a query can match in whichever branch both modalities draw alike; characteristic: "
        "one keypoint in eq. 6's orientation (every branch when symmetric), as in the paper",
        choices=("characteristic", "every-branch"),
    )
    cell_alignment: str = _f(
        "centred",
        "centred: the first cell of every ring is centred on the characteristic orientation; "
        "edge: it starts there (the characteristic branch then lies on a cell boundary)",
        choices=("centred", "edge"),
    )
    road_reach_m: float | None = _f(
        20.0,
        "visibility by range (beyond the paper, issue 12's direction 1): the refined road imprint keeps "
        "only the road within this distance of the refined point, both modalities and every method alike, "
        "since the sensor sees side roads less deep than the map draws them; null: up to R^o, the paper",
        min=1.0,
        max=500.0,
    )


@dataclass(frozen=True)
class BaselinesConfig(_Section):
    """The two descriptor baselines of Sec. IV-B."""

    scan_context_radius_m: float = _f(40.0, "Scan Context range, metres", min=1.0, max=500.0)
    scan_context_rings: int = _f(8, "Scan Context rings", min=1, max=64)
    scan_context_sectors: int = _f(60, "Scan Context sectors", min=1, max=720)
    brisk_radius_m: float = _f(40.0, "BRISK pattern radius, metres", min=1.0, max=500.0)
    brisk_orientation: str = _f(
        "branches",
        "branches: BRISK's pattern turned to InterKey's orientations (eq. 6 on the map, every branch "
        "on a query with match.query_orientations: every-branch), as InterKey is queried; gradient: "
        "BRISK's own mean-gradient orientation, one keypoint per site (the BRISK paper)",
        choices=("branches", "gradient"),
    )


SCAN_CONTEXT_THRESHOLD = 57
BRISK_THRESHOLD = 125
BRISK_CV_THRESHOLD = 87
"""The baselines' decision thresholds, as ``interkey calibrate-thresholds`` computed them
(``docs/evaluation.md``, "Decision thresholds"): the largest distance at which each method's
Top-1 precision on the calibration drives is not significantly below InterKey's at tau^h = 50
(one-sided 95 % Wilson bound)."""


OSM_CONTEXT_GRID_ROADS = ("all", "drive", "paper")


@dataclass(frozen=True)
class OsmContextConfig(_Section):
    """OSM Context (Cho et al., RA-L 2022), the localization baseline of Table IV; the defaults are
    the published ones (its best configuration: 5 m histogram bins)."""

    bins: int = _f(360, "directions of the full descriptor (one degree each)", min=8, max=3600)
    max_range_m: float = _f(50.0, "buildings farther than this are not seen, metres", min=1.0, max=500.0)
    histogram_bin_m: float = _f(
        5.0, "range bin of the rotation-invariant descriptor, metres", min=0.1, max=500.0
    )
    candidates: int = _f(200, "poses kept by stage 1 for the full comparison", min=1, max=100000)
    grid_step_m: float = _f(1.0, "spacing of the OSM poses along the roads, metres", min=0.05, max=100.0)
    grid_roads: str = _f(
        "all",
        "roads the pose grid follows: all (every highway way, the authors' rule), drive, paper",
        choices=OSM_CONTEXT_GRID_ROADS,
    )

    @property
    def histogram_bins(self) -> int:
        """ceil(max_range / histogram_bin): 10 by default."""
        return math.ceil(self.max_range_m / self.histogram_bin_m - 1e-9)

    @property
    def step_rad(self) -> float:
        """Angle between neighbouring directions, radians."""
        return 2.0 * math.pi / self.bins


@dataclass(frozen=True)
class DatabaseConfig(_Section):
    """The database build on tiles and the layout of the file (docs/scale.md; beyond the paper)."""

    tile_m: float = _f(2000.0, "side of a tile of a tiled build, metres (about; tiles are in degrees)",
                       min=100.0, max=1e6)  # fmt: skip
    overlap_m: float | None = _f(
        None,
        "what a tile reads around itself, metres, at least 1.1 x half the imprint size "
        "(null: 1.25 x half the imprint size, 75 m)",
        min=0.0,
    )
    grid_cell_m: float = _f(250.0, "side of a cell of the grid that prior searches read, metres",
                            min=1.0, max=1e6)  # fmt: skip


@dataclass(frozen=True)
class MatchConfig(_Section):
    """Retrieval and the decision of Sec. III-D."""

    threshold: int = _f(
        50,
        "tau^h: InterKey's best match accepted at or below this Hamming distance (of 288 bits)",
        min=0,
        max=100000,
    )
    scan_context_threshold: int = _f(
        SCAN_CONTEXT_THRESHOLD,
        "Scan Context's tau (of 480 bits): the largest threshold whose Top-1 precision on the calibration "
        "drives is not significantly below InterKey's at tau^h (interkey calibrate-thresholds)",
        min=0,
        max=100000,
    )
    brisk_threshold: int = _f(
        BRISK_THRESHOLD,
        "BRISK's tau (of 512 bits), by the same rule as scan_context_threshold",
        min=0,
        max=100000,
    )
    brisk_cv_threshold: int = _f(
        BRISK_CV_THRESHOLD,
        "OpenCV BRISK's tau (brisk-cv, of 512 bits), by the same rule as scan_context_threshold",
        min=0,
        max=100000,
    )
    top_n: int = _f(10, "candidates returned per query", min=1, max=1000)
    distinct_candidates: bool = _f(
        True,
        "the top-N lists distinct intersections, each at its best-ranked keypoint (beyond the paper: the "
        "database holds a keypoint per branch orientation of an intersection, and without it one "
        "intersection can fill several of the N places; false: every keypoint counts, as retrieved)",
    )
    prior_radius_m: float | None = _f(
        None, "only map keypoints within this distance of a rough prior position (null: all)", min=0.0
    )
    query_orientations: str = _f(
        "every-branch",
        "characteristic: the query is described in eq. 6's orientation only (the paper); every-branch "
        "(beyond the paper): in every branch orientation, and the best match over all of them counts",
        choices=("characteristic", "every-branch"),
    )
    yaw_search_deg: float = _f(
        5.6,
        "orientation refinement (beyond the paper): the query is also described turned by up to this many "
        "degrees either way (one cell of InterKey's ring 8) and its best distance over the turns "
        "counts; every method alike (0: the paper, one orientation per branch)",
        min=0.0,
        max=45.0,
    )
    yaw_search_steps: int = _f(
        4, "orientation refinement: turns on each side, evenly spaced up to yaw_search_deg", min=1, max=20
    )
    building_shift_m: float = _f(
        3.0,
        "offset search (beyond the paper): the query is also described with its building imprint shifted "
        "by this distance against its road imprint, in building_shift_directions directions, and its best "
        "distance over the shifts counts (OSM traces roads and buildings apart: a junction's road can sit "
        "metres off its buildings); every method alike (0: the paper, one description)",
        min=0.0,
        max=20.0,
    )
    building_shift_directions: int = _f(
        8,
        "offset search: directions of the shift, evenly spaced from the site frame's +x axis",
        min=1,
        max=64,
    )
    ratio: float | None = _f(
        0.85,
        "distinctiveness test (beyond the paper): accept only when the best distance is at most this "
        "times the best distance to another intersection (null: the paper's threshold alone)",
        min=0.0,
        max=1.0,
    )
    verify_geometry: bool = _f(
        True,
        "geometric verification (beyond the paper): every candidate is tried by the registration from "
        "the vehicle pose it implies, the candidates are re-ranked by the share of the window's road and "
        "building points that then fit the map, and the best is accepted by verify_min_share and "
        "verify_margin in place of the ratio test (false: the descriptor's ranking and decision alone)",
    )
    verify_min_share: float = _f(
        0.5, "geometric verification: the best candidate's points that fit the map, at least this share",
        min=0.0, max=1.0,
    )  # fmt: skip
    verify_pool: int = _f(
        30, "geometric verification: candidates retrieved and tried (the best top_n of them are returned)",
        min=1, max=1000,
    )  # fmt: skip
    verify_registrations: int = _f(
        6,
        "geometric verification: intersections registered, one candidate each: those of the pool whose "
        "points lie nearest the map at their implied pose",
        min=1,
        max=1000,
    )
    verify_margin: float = _f(
        0.2,
        "geometric verification: the best candidate's fit exceeds every other intersection's by at least "
        "this share",
        min=0.0,
        max=1.0,
    )
    verify_fallback: bool = _f(
        True,
        "geometric verification: also accept the best when the descriptor's own decision (threshold and "
        "ratio test) accepted it and the re-ranking kept it first, so that a junction whose look-alikes "
        "fit as well (repeated blocks) is not refused a fix the descriptor alone would give",
    )
    landmark_memory: int = _f(
        6,
        "landmark memory (beyond the paper, needs verify_geometry): a query's candidates also hold the "
        "intersections that the last this many windows of the same intersection registered, each at its "
        "best fit over them, re-ranked and decided again (interkey.matching.landmark_memory; 0: each "
        "window alone)",
        min=0,
        max=1000,
    )
    landmark_memory_m: float = _f(
        10.0, "landmark memory: detections this close (odometry frame) are one intersection, metres", min=0.1
    )
    scan_context_search: str = _f(
        "exhaustive",
        "Scan Context's search: exhaustive (the paper: every shift of every keypoint) or ring-key "
        "(the original two-stage search: the ring key preselects candidates, the shift search ranks them)",
        choices=("exhaustive", "ring-key"),
    )
    ring_key_candidates: int = _f(
        50, "Scan Context ring-key search: keypoints preselected by ring key", min=1, max=100000
    )


@dataclass(frozen=True)
class LocalizeConfig(_Section):
    """Georeferencing and tracking of Sec. III-D2."""

    causal: bool = _f(
        True,
        "a match georeferences frames only from the frame at which its window is complete "
        "(online behaviour); false: also the frames between the window centre and that frame",
    )
    min_agreeing: int = _f(
        2,
        "consistency check (beyond the paper): an accepted match becomes a fix only when this many "
        "recent accepted matches (itself included) imply the same map-to-odometry alignment (1: every "
        "accepted match is a fix, as in the paper)",
        min=1,
        max=100,
    )
    agree_m: float = _f(5.0, "two alignments agree when they place the vehicle this close, metres", min=0.0)
    agree_deg: float = _f(5.0, "... and their headings differ by at most this, degrees", min=0.0, max=180.0)
    memory: int = _f(10, "how many recent accepted matches a new one is checked against", min=1, max=10000)
    verification: str = _f(
        "pairs",
        "which check makes an accepted match a fix: 'pairs' (min_agreeing recent matches agree) or "
        "'sequence' (the other intersections of the last memory_m metres confirm its alignment: "
        "interkey.track.verify)",
        choices=("pairs", "sequence"),
    )
    landmark_m: float = _f(
        10.0, "sequence: detections this close (odometry frame) are one intersection, metres", min=0.1
    )
    landmark_gap: int = _f(15, "sequence: ... when seen at most this many windows apart", min=1)
    memory_m: float = _f(
        500.0, "sequence: the intersections of this much recent travel are judged, metres", min=1.0
    )
    gate_per_m: float = _f(
        0.02, "sequence: the agreement gate (agree_m) grows by this per metre between two windows", min=0.0
    )
    min_hits: int = _f(1, "sequence: other intersections whose matches must agree", min=0, max=100)
    max_miss_share: float = _f(
        1.0,
        "sequence: most intersections (a share) that the alignment may put where the map has no junction "
        "(1: no such test; on town drives a quarter of the LiDAR detections lie where the map has none)",
        min=0.0,
        max=1.0,
    )


@dataclass(frozen=True)
class RegisterConfig(_Section):
    """Registration between intersections (beyond the paper): each window's road centreline and
    building imprint aligned with the map around the tracked pose."""

    enabled: bool = _f(
        True,
        "align every window's imprints with the map around the tracked pose and correct the pose "
        "(false: the pose rides on odometry between fixes, as in the paper)",
    )
    roads: str = _f(
        "drive",
        "the map roads the centreline is aligned with (a road preset: the sensor sees every road)",
        choices=("paper", "drive"),
    )
    map_step_m: float = _f(
        0.5, "map centrelines and outlines are sampled this densely, metres", min=0.05, max=10.0
    )
    scan_cell_m: float = _f(1.0, "one scan point per cell of this side, metres", min=0.1, max=20.0)
    scan_radius_m: float = _f(
        50.0, "scan points farther than this from L_c are not used, metres", min=5.0, max=500.0
    )
    max_distance_m: float = _f(3.0, "first correspondence gate, metres", min=0.1, max=50.0)
    inlier_m: float = _f(1.0, "last correspondence gate and the inlier distance, metres", min=0.05, max=50.0)
    iterations: int = _f(
        6,
        "Gauss-Newton iterations, each with new correspondences (the gate shrinks geometrically)",
        min=1,
        max=100,
    )
    robust_m: float = _f(0.5, "scale of the Cauchy kernel on the residuals, metres", min=0.01, max=10.0)
    building_weight: float = _f(1.0, "weight of a building point against a road point", min=0.0, max=100.0)
    damping: float = _f(1e-3, "Levenberg damping, relative to the mean curvature", min=0.0, max=10.0)
    min_points: int = _f(40, "fewest inlier points for a registration", min=1, max=100000)
    min_inlier_share: float = _f(0.3, "fewest inliers as a share of the points used", min=0.0, max=1.0)
    max_correction_m: float = _f(4.0, "a larger correction is refused as a wrong alignment, metres", min=0.0)
    point_sigma_m: float = _f(
        2.0,
        "standard deviation of one point's residual in the fit's information matrix, metres (above the "
        "pixel noise: neighbouring points share the map's error)",
        min=0.01,
        max=100.0,
    )
    gate_chi2: float = _f(
        16.0,
        "a registration farther than this squared Mahalanobis distance from the track is ignored",
        min=0.0,
    )
    fix_sigma_m: float = _f(
        2.0, "standard deviation of an intersection fix's position, metres", min=0.01, max=100.0
    )
    fix_sigma_deg: float = _f(2.0, "... and of its heading, degrees", min=0.01, max=90.0)
    drift_per_m: float = _f(
        0.02, "odometry position drift, standard deviation per metre travelled (a fraction)", min=0.0, max=1.0
    )
    restart_after_m: float = _f(
        20.0,
        "a fix that disagrees with a track the map confirms restarts it only when a held-back fix at least "
        "this far back (another intersection) agrees with it, metres (0: at once, as the paper)",
        min=0.0,
    )
    confirmed_m: float = _f(
        30.0, "the map confirms the track when a registration was applied within this travel, metres", min=0.0
    )
    lost_after: int = _f(
        3,
        "the track is dropped (no estimate until the next fix) after this many windows in a row whose "
        "points do not fit the map near it: too few inliers, no correspondences or too large a "
        "correction (0: never)",
        min=0,
    )
    drift_deg_per_100m: float = _f(
        1.0, "odometry heading drift, standard deviation per 100 m, degrees", min=0.0
    )


@dataclass(frozen=True)
class SimConfig(_Section):
    """The LiDAR simulator (see interkey.sim)."""

    seed: int = _f(0, "seed of everything random in the simulated world, sensor and odometry", min=0)
    azimuth_resolution_deg: float = _f(
        0.18,
        "horizontal angular step of the spinning LiDAR, degrees (KITTI's scans: 0.179)",
        min=0.01,
        max=10.0,
    )
    max_range_m: float = _f(
        80.0,
        "LiDAR range, metres (KITTI's scans stop at 80 m; the HDL-64E is rated to 120 m)",
        min=1.0,
        max=500.0,
    )
    range_noise_m: float = _f(0.02, "standard deviation of range noise, metres", min=0.0, max=1.0)
    ego_occlusion: bool = _f(
        True,
        "drop the returns the recording car's body hides (KITTI's car: the lowest beams within 30 deg "
        "of the rear and 15 deg of the front)",
    )
    offset_sigma_m: float = _f(
        0.5,
        "standard deviation of the smooth world-vs-map offset of everything (roads and buildings), metres",
        min=0.0,
        max=50.0,
    )
    offset_correlation_m: float = _f(
        300.0, "correlation length of that offset field, metres", min=1.0, max=100000.0
    )
    building_jitter_m: float = _f(0.5, "extra jitter of building outlines, metres", min=0.0, max=10.0)
    local_offset_sigma_m: float = _f(
        0.8,
        "standard deviation of the short-range offset of the world's roads (OSM tracing error), metres",
        min=0.0,
        max=20.0,
    )
    local_offset_correlation_m: float = _f(
        40.0, "correlation length of that short-range offset, metres", min=1.0, max=10000.0
    )
    junction_jitter_m: float = _f(
        1.2,
        "standard deviation per axis of where a junction really is against its OSM node, metres "
        "(fading out over 25 m along the branches)",
        min=0.0,
        max=20.0,
    )
    branch_angle_jitter_deg: float = _f(
        3.0,
        "standard deviation of each branch's direction at its junction against OSM, degrees",
        min=0.0,
        max=45.0,
    )
    junction_flare_m: float = _f(
        1.5,
        "extra half-width of the carriageway at a junction mouth, tapering over 12 m (OSM draws "
        "none), metres",
        min=0.0,
        max=20.0,
    )
    driveway_spacing_m: float = _f(
        25.0,
        "mean spacing of unmapped driveways (paved, label parking) along residential streets, "
        "metres (0: none)",
        min=0.0,
        max=10000.0,
    )
    forecourt_share: float = _f(
        0.5, "share of large buildings near the street with an unmapped paved forecourt", min=0.0, max=1.0
    )
    raster_areas: bool = _f(
        True,
        "KITTI routes on a map without areas: take parking, grass, park, forest and water areas from "
        "OrienterNet's OSM raster of the sequence (osm/opal_orienternet_rasters) where the data has it",
    )
    missing_building_share: float = _f(0.05, "share of OSM buildings absent from the world", min=0.0, max=1.0)
    extra_building_share: float = _f(
        0.05, "world buildings absent from OSM, as a share of OSM's", min=0.0, max=1.0
    )
    tree_spacing_m: float = _f(15.0, "mean spacing of street trees, metres (0: none)", min=0.0, max=1000.0)
    parked_car_share: float = _f(
        0.3, "share of the parking lanes' length occupied by parked cars", min=0.0, max=1.0
    )
    label_error_scale: float = _f(
        1.0,
        "segmentation errors: multiple of the per-class rates that reproduce RangeNet++'s IoU "
        "(0: true labels)",
        min=0.0,
        max=5.0,
    )
    label_error_persistence: float = _f(
        1.0,
        "share of segmentation errors fixed in the world (same object, same wrong label from nearby "
        "viewpoints); the rest flickers from scan to scan",
        min=0.0,
        max=1.0,
    )
    label_error_blob_m: float = _f(
        10.0, "size of the world regions a segmentation error covers, metres", min=0.1, max=100.0
    )
    odometry_drift: float = _f(
        0.01, "odometry translation drift, fraction of distance travelled", min=0.0, max=1.0
    )
    odometry_heading_walk_deg: float = _f(
        0.05, "heading random walk, degrees per sqrt(metre)", min=0.0, max=10.0
    )
    sensor_height_m: float = _f(1.73, "height of the LiDAR above the road surface, metres", min=0.1, max=10.0)
    min_range_m: float = _f(
        2.0, "returns closer than this (the ego vehicle) are dropped, metres", min=0.0, max=50.0
    )
    sidewalk_width_m: float = _f(
        2.5, "mean sidewalk width beside residential-class streets, metres (+-30 %)", min=0.0, max=20.0
    )
    parking_strip_share: float = _f(
        0.45, "share of residential/tertiary streets with 2 m kerbside parking lanes", min=0.0, max=1.0
    )
    street_tree_share: float = _f(0.6, "share of drivable streets lined with trees", min=0.0, max=1.0)
    garden_tree_density_per_ha: float = _f(
        100.0, "trees per hectare in gardens and blocks", min=0.0, max=2000.0
    )
    park_tree_density_per_ha: float = _f(
        40.0, "trees per hectare in parks (forests: ten times more)", min=0.0, max=2000.0
    )
    bush_density_per_ha: float = _f(
        120.0, "bushes per hectare in gardens and blocks (4.5x in front gardens)", min=0.0, max=5000.0
    )
    shrub_bed_density_per_m2: float = _f(
        0.4,
        "shrubs per square metre in the beds along the street side of buildings (within 12 m of the "
        "street; 0: no beds)",
        min=0.0,
        max=5.0,
    )
    hedge_share: float = _f(0.5, "share of the property line along sidewalks that is hedge", min=0.0, max=1.0)
    fence_share: float = _f(
        0.25, "share of the property line that is a (see-through) fence", min=0.0, max=1.0
    )
    wall_share: float = _f(0.1, "share of the property line that is a low wall", min=0.0, max=1.0)
    pole_spacing_m: float = _f(
        35.0, "mean spacing of street lamps along sidewalks, metres (0: none)", min=0.0, max=10000.0
    )
    crown_extinction_per_m: float = _f(
        1.0, "how opaque tree crowns are: beam extinction per metre of crown", min=0.0, max=100.0
    )
    lane_offset_m: float = _f(
        1.75,
        "random routes: drive this far right of the centreline (at most a quarter of the width), metres",
        min=0.0,
        max=10.0,
    )
    speed_min_mps: float = _f(
        8.0, "random routes: cruising speed on residential streets, m/s", min=0.5, max=60.0
    )
    speed_max_mps: float = _f(13.0, "random routes: cruising speed on main roads, m/s", min=0.5, max=60.0)


RECALL_RADII_M = (2.0, 5.0, 10.0)
"""The paper's K of Recall@K m (Sec. IV-C1, Table IV, Fig. 4): the default everywhere a radius
list is taken."""


@dataclass(frozen=True)
class EvaluationConfig(_Section):
    """How results are judged (Sec. IV-B, IV-C)."""

    true_match_m: float = _f(5.0, "a match is true within this distance, metres", min=0.0)
    recall_radii_m: tuple[float, ...] = _f(RECALL_RADII_M, "K of Recall@K m")


@dataclass(frozen=True)
class Config:
    """The whole configuration; ``interkey config dump`` prints it as YAML."""

    image: ImageConfig = field(default_factory=ImageConfig)
    roads: RoadsConfig = field(default_factory=RoadsConfig)
    keyframes: KeyframeConfig = field(default_factory=KeyframeConfig)
    lidar: LidarConfig = field(default_factory=LidarConfig)
    describe: DescribeConfig = field(default_factory=DescribeConfig)
    baselines: BaselinesConfig = field(default_factory=BaselinesConfig)
    osm_context: OsmContextConfig = field(default_factory=OsmContextConfig)
    database: DatabaseConfig = field(default_factory=DatabaseConfig)
    match: MatchConfig = field(default_factory=MatchConfig)
    localize: LocalizeConfig = field(default_factory=LocalizeConfig)
    register: RegisterConfig = field(default_factory=RegisterConfig)
    sim: SimConfig = field(default_factory=SimConfig)
    evaluation: EvaluationConfig = field(default_factory=EvaluationConfig)

    def __post_init__(self) -> None:
        hints = _hints(Config)
        for f in dataclasses.fields(self):
            if not isinstance(getattr(self, f.name), hints[f.name]):
                raise ConfigError(
                    f"'{f.name}' must be a {hints[f.name].__name__}, got {brief(getattr(self, f.name))}"
                )
        _cross_check(self)

    def replace(self, **sections: Any) -> Config:
        """A copy with whole sections replaced, e.g. ``cfg.replace(match=MatchConfig(...))``."""
        return dataclasses.replace(self, **sections)


# ---------------------------------------------------------------------------------------------
# Conversion and validation
# ---------------------------------------------------------------------------------------------


def to_dict(cfg: Any) -> dict[str, Any]:
    """A plain nested dict (tuples as lists) of a config dataclass, ready for YAML or JSON."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(cfg):
        v = getattr(cfg, f.name)
        if dataclasses.is_dataclass(v):
            out[f.name] = to_dict(v)
        elif isinstance(v, tuple):
            out[f.name] = list(v)
        else:
            out[f.name] = v
    return out


def dump_yaml(cfg: Config) -> str:
    """The configuration as YAML, one commented section per stage."""
    parts = []
    for f in dataclasses.fields(cfg):
        section = getattr(cfg, f.name)
        doc = (type(section).__doc__ or "").strip().splitlines()[0]
        parts.append(f"# {doc}\n" + yaml.safe_dump({f.name: to_dict(section)}, sort_keys=False))
    return "\n".join(parts)


PAPER_MODE: dict[str, dict[str, Any]] = {
    "roads": {"preset": "paper"},
    "lidar": {
        "junction_radius_m": None,
        "refine_outer_m": None,
        "spur_length_m": 0.0,
        "opening_radius_m": 1.0,
        "veto_labels": (),
        "hole_area_m2": 0.0,
        "building_min_height_m": None,
        "building_min_keyframes": 1,
        "fill_footprint": False,
        "recentre_beyond_m": None,
    },
    "describe": {
        "map_orientations": "characteristic",
        "road_reach_m": None,
        "branch_max_angle_deg": None,
        "map_line_reach_m": None,
        "min_crossing_angle_deg": 0.0,
    },
    "match": {
        "query_orientations": "characteristic",
        "yaw_search_deg": 0.0,
        "building_shift_m": 0.0,
        "ratio": None,
        "verify_geometry": False,
        "distinct_candidates": False,
        "landmark_memory": 0,
    },
    "localize": {"min_agreeing": 1},
    "register": {"enabled": False},
}
"""Section -> key -> value that sets every addition beyond the paper back to the paper's behaviour
(README, "Departures from the paper"). The baselines' thresholds are not in it: the paper states
tau^h = 50 for InterKey only."""


def with_overrides(cfg: Config, overrides: Mapping[str, Mapping[str, Any]]) -> Config:
    """``cfg`` with ``overrides`` (section -> key -> value) set, every other key kept; each
    section's own checks run on the result."""
    changed = {name: dataclasses.replace(getattr(cfg, name), **kv) for name, kv in overrides.items()}
    return cfg.replace(**changed)


def paper_mode(cfg: Config | None = None) -> Config:
    """``cfg`` (default: the defaults) with every key of :data:`PAPER_MODE` set, the rest kept."""
    return with_overrides(Config() if cfg is None else cfg, PAPER_MODE)


def from_dict(data: Any, *, source: str = "config") -> Config:
    """Build a :class:`Config` from a (partial) nested dict, defaults filling the rest.

    Refusals are :class:`ConfigError` ``"{source}: '{key}' ..."``."""
    if data is None:
        data = {}
    try:
        return _build(Config, data, prefix="")
    except ConfigError as exc:  # a section's own check: add where the value came from
        raise ConfigError(f"{source}: {exc}") from None


def load(path: str | Path | None) -> Config:
    """Read a YAML override file; ``None`` gives the defaults.

    The file must be UTF-8 and plain YAML (:func:`safe_yaml`); every refusal is one
    :class:`ConfigError` line naming the file."""
    if path is None:
        return Config()
    p = Path(path)
    try:
        with open(p, "rb") as fh:
            # Read one byte beyond the bound: a larger file is refused before it is parsed.
            raw = fh.read(YAML_MAX_FILE_BYTES + 1)
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read config file ({exc.strerror or exc})") from exc
    if len(raw) > YAML_MAX_FILE_BYTES:
        raise ConfigError(
            f"{p}: refused: a config file of more than {YAML_MAX_FILE_BYTES} bytes (the whole "
            "configuration, `interkey config dump`, is about 5 kB)"
        )
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(
            f"{p}: not UTF-8 text (byte 0x{raw[exc.start]:02x} at offset {exc.start}); save it as UTF-8"
        ) from None
    data = safe_yaml(text, source=str(p))
    return from_dict(data, source=str(p))


YAML_MAX_NODES = 10_000
"""The most values (scalars, lists, mappings, each alias counted as what it repeats) a config file
may expand to. The whole configuration has about 100; a YAML "billion laughs" file of a few
hundred bytes expands to billions, which would exhaust memory wherever it is walked."""

YAML_MAX_DEPTH = 50
"""The deepest nesting of lists and mappings a config file may have (the configuration has 2)."""

YAML_MAX_FILE_BYTES = 1_000_000
"""The largest config file read, bytes, checked before parsing (the whole configuration written out
by ``interkey config dump`` is about 5 kB; PyYAML's pure-Python parser takes seconds per megabyte
and holds many times the text in memory)."""

YAML_MAX_EXPANDED_CHARS = 1_000_000
"""The most text the scalars of a config file may expand to, characters, each alias counted as the
text it repeats: a file of 127 kB whose aliases repeat one long string 7000 times stays under
:data:`YAML_MAX_NODES` and would still build 900 MB of strings."""


class _BoundedLoader(yaml.SafeLoader):
    """PyYAML's safe loader, refusing documents that expand beyond :data:`YAML_MAX_NODES` values
    or nest deeper than :data:`YAML_MAX_DEPTH` before anything is constructed from them."""

    def construct_document(self, node: yaml.Node) -> Any:
        _check_expansion(node)
        return super().construct_document(node)


def _check_expansion(root: yaml.Node) -> None:
    """Count the values ``root`` expands to, each node once per reference (aliases repeat the
    node they name, so shared nodes are counted with a memo instead of walked again)."""
    sizes: dict[int, int] = {}
    text_chars: dict[int, int] = {}
    open_nodes: set[int] = set()
    expanded = 0  # characters of scalar text, every reference counted

    def size(node: yaml.Node, depth: int) -> int:
        nonlocal expanded
        key = id(node)
        if key in sizes:
            expanded += text_chars[key]
            if expanded > YAML_MAX_EXPANDED_CHARS:
                raise _YamlRefusal(
                    f"expands to more than {YAML_MAX_EXPANDED_CHARS} characters of text (aliases)"
                )
            return sizes[key]
        start = expanded
        if depth > YAML_MAX_DEPTH:
            raise _YamlRefusal(f"nested deeper than {YAML_MAX_DEPTH} levels")
        if key in open_nodes:
            raise _YamlRefusal("refers to itself through an alias (a recursive structure)")
        open_nodes.add(key)
        total = 1
        if isinstance(node, yaml.SequenceNode):
            children = node.value
        elif isinstance(node, yaml.MappingNode):
            _check_unique_keys(node)
            children = [c for pair in node.value for c in pair]
        else:
            children = []
            expanded += len(str(node.value))
            if expanded > YAML_MAX_EXPANDED_CHARS:
                raise _YamlRefusal(f"expands to more than {YAML_MAX_EXPANDED_CHARS} characters of text")
        for child in children:
            total += size(child, depth + 1)
            if total > YAML_MAX_NODES:
                raise _YamlRefusal(
                    f"expands to more than {YAML_MAX_NODES} values (aliases repeating aliases?)"
                )
        open_nodes.discard(key)
        sizes[key] = total
        text_chars[key] = expanded - start
        return total

    size(root, 0)


def _check_unique_keys(node: yaml.MappingNode) -> None:
    """Refuse a mapping that gives one key twice (PyYAML would keep the last silently, so a
    setting written twice in a long file would lose the first without a word)."""
    seen: dict[tuple[str, str], int] = {}
    for key, _ in node.value:
        if not isinstance(key, yaml.ScalarNode) or key.tag == "tag:yaml.org,2002:merge":
            continue
        line = key.start_mark.line + 1
        if (key.tag, key.value) in seen:
            first = seen[(key.tag, key.value)]
            raise _YamlRefusal(f"gives the key {brief(key.value)} twice (lines {first} and {line}); keep one")
        seen[(key.tag, key.value)] = line


class _YamlRefusal(Exception):
    """A YAML document refused by :func:`_check_expansion` (turned into a ConfigError)."""


def safe_yaml(text: str, *, source: str) -> Any:
    """The data of one YAML document, read with the safe loader within the expansion budget.

    Errors are one-line :class:`ConfigError` ``"{source}: not valid YAML (line L, column C:
    problem)"``."""
    try:
        return yaml.load(text, Loader=_BoundedLoader)
    except _YamlRefusal as exc:
        raise ConfigError(f"{source}: refused: the YAML {exc}") from None
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark is not None else ""
        problem = str(exc.problem or exc.context or "syntax error")
        raise ConfigError(f"{source}: not valid YAML ({where}{clip(problem)})") from None
    except yaml.YAMLError as exc:
        raise ConfigError(f"{source}: not valid YAML ({clip(str(exc))})") from None
    except RecursionError:
        raise ConfigError(f"{source}: refused: the YAML is nested too deeply") from None


@functools.cache
def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


@functools.cache
def _section_name(cls: type) -> str:
    """The key of a section class in :class:`Config` (``MatchConfig`` -> ``"match"``)."""
    for name, hint in _hints(Config).items():
        if hint is cls:
            return name
    return cls.__name__


def _build(cls: type, data: Any, *, prefix: str) -> Any:
    if not isinstance(data, dict):
        where = prefix.rstrip(".") or "top level"
        raise ConfigError(f"{where} must be a mapping, got {type(data).__name__}")
    hints = _hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    # Keys of a user's file may be of any type (YAML allows numbers, null, dates as keys).
    unknown = sorted((k for k in data if k not in fields), key=str)
    if unknown:
        key = unknown[0] if isinstance(unknown[0], str) else brief(unknown[0])
        raise ConfigError(f"unknown key '{prefix}{clip(key, 80)}' (known: {', '.join(sorted(fields))})")
    kwargs = {
        name: _build(hints[name], value, prefix=f"{prefix}{name}.")
        if dataclasses.is_dataclass(hints[name])
        else value
        for name, value in data.items()
    }
    return cls(**kwargs)


def _coerce(value: Any, hint: Any, *, key: str) -> Any:
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        (inner,) = [a for a in args if a is not type(None)]
        return _coerce(value, inner, key=key)
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"'{key}' must be a list, got {brief(value)}")
        return tuple(_coerce(v, args[0], key=key) for v in value)
    if hint is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"'{key}' must be true or false, got {brief(value)}")
        return value
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"'{key}' must be an integer, got {brief(value)}")
        return value
    if hint is float:
        # float() of a huge integer overflows: such a number is as useless as an infinite one.
        number = _finite_float(value) if not isinstance(value, bool) else None
        if number is None:
            raise ConfigError(f"'{key}' must be a number, got {brief(value)}")
        return number
    if hint is str:
        if not isinstance(value, str):
            raise ConfigError(f"'{key}' must be a string, got {brief(value)}")
        return value
    raise TypeError(f"unsupported config type {hint!r} for {key}")


def _finite_float(value: Any) -> float | None:
    """``float(value)`` for a finite int or float, else ``None``."""
    if not isinstance(value, (int, float)):
        return None
    try:
        number = float(value)
    except OverflowError:
        return None
    return number if math.isfinite(number) else None


def _check_bounds(value: Any, meta: Any, *, key: str) -> None:
    values = value if isinstance(value, tuple) else (value,)
    for v in values:
        if v is None:
            continue
        if "choices" in meta and v not in meta["choices"]:
            raise ConfigError(f"'{key}' must be one of {', '.join(meta['choices'])}, got {brief(v)}")
        if "min" in meta and v < meta["min"]:
            raise ConfigError(f"'{key}' = {v} is below its minimum {meta['min']}")
        if "max" in meta and v > meta["max"]:
            raise ConfigError(f"'{key}' = {v} is above its maximum {meta['max']}")


MAX_IMPRINT_PIXELS = 40_000_000
"""The most pixels one imprint may have (M x M, M = round(image.size_m / image.resolution)): about
6300 x 6300. The default is 750 x 750 (562 500); the stages hold a few float arrays of the
imprint's size at once (Harris, distance transforms), so 4e7 pixels already take gigabytes, and
``image.size_m: 1000`` at ``resolution: 0.01`` (1e10 pixels) would ask for terabytes."""


def _check_imprint_pixels(pixels: int, *, size_m: float, resolution: float) -> None:
    """Refuse an imprint of more than :data:`MAX_IMPRINT_PIXELS` pixels (``pixels`` a side)."""
    total = pixels * pixels
    if total > MAX_IMPRINT_PIXELS:
        side = math.isqrt(MAX_IMPRINT_PIXELS)
        raise ConfigError(
            f"'image.size_m' / 'image.resolution' = {size_m:g} m / {resolution:g} m asks for "
            f"{pixels} x {pixels} = {total:.3g} pixels per imprint, above the bound of "
            f"{MAX_IMPRINT_PIXELS:.0e} (about {side} x {side}); use a coarser resolution or a smaller size"
        )


def _cross_check(cfg: Config) -> None:
    """Rules that join keys of several sections."""
    if cfg.keyframes.window % 2 == 0:
        raise ConfigError("'keyframes.window' must be odd so that a middle keyframe exists")
    if cfg.describe.inner_radius_m >= cfg.describe.outer_radius_m:
        raise ConfigError("'describe.inner_radius_m' must be smaller than 'describe.outer_radius_m'")
    reach = cfg.describe.map_line_reach_m
    if reach is not None and reach < cfg.describe.inner_radius_m + 1.0:
        raise ConfigError(
            "'describe.map_line_reach_m' must be at least 1 m beyond 'describe.inner_radius_m' "
            "(the branch lines of eq. 3 need pixels beyond the inner circle), or null"
        )
    _check_imprint_pixels(cfg.image.pixels, size_m=cfg.image.size_m, resolution=cfg.image.resolution)
    if 2 * cfg.describe.outer_radius_m > cfg.image.size_m:
        raise ConfigError("'describe.outer_radius_m' must fit in the imprint (2 R^o <= image.size_m)")
    if cfg.database.overlap_m is not None and cfg.database.overlap_m < 1.1 * cfg.image.size_m / 2:
        # An owned intersection must see everything its imprint holds (docs/scale.md).
        raise ConfigError("'database.overlap_m' must be at least 1.1 x half of 'image.size_m'")
