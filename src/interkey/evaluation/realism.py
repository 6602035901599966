"""How real is the simulator? Simulated scans compared with real ones at the same poses.

Three comparisons, each a set of pure functions over point arrays plus one small orchestrator:

* **Scans** (:func:`compare_scans`): for every real KITTI scan of a folder, the simulator is cast
  at the same ground-truth pose on the same map, once in the world with its discrepancies and
  once in a world equal to the map (:func:`exact_map_config`); both are compared with the real
  scan: point count, horizontal range (median, 95th percentile, maximum), the share of each
  class group (:data:`GROUPS`, where the real scan has labels), the radius of the ring without
  ground returns around the sensor, and how well road and building points agree (share within
  1 m of the other scan's points of that class, and the horizontal shift that aligns them best).
  The simulated scans carry their TRUE labels here: real labels are SemanticKITTI's ground truth.
* **Building profiles** (:func:`compare_profiles`): OSM Context's full LiDAR descriptors (row k =
  frame k, 360 one-degree bins, the horizontal range of the nearest building point within 50 m,
  0 where none; SOURCES.md section 12) against the same profile of simulated scans with their
  PREDICTED labels (after the segmentation-error model, as the release used RangeNet++'s).
* **Class shares** (:func:`keyframe_shares`): the label shares along a sequence's keyframes
  against SemanticKITTI's class distribution (``content`` of ``semantic-kitti.yaml``).

Every point array is in the sensor frame L_k of its scan (x forward, y left, z up, metres).
Shares are fractions of ALL points of a scan (SemanticKITTI's ``content`` counts that way).
"""

from __future__ import annotations

import dataclasses
import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from scipy.ndimage import distance_transform_edt, map_coordinates
from scipy.spatial import cKDTree

from ..config import KeyframeConfig, SimConfig
from ..datasets.sim import SimulatedSequence
from ..errors import InputFileError, InterkeyError
from ..formats.kitti import read_labels, read_points
from ..lidar.keyframes import select_keyframes
from ..progress import ProgressFn
from ..sim.segmentation import RANGENET_IOU
from ..sim.world.discrepancy import exact_map_config
from ..types import MapData, Scan
from .report import Format, render_table

GROUPS: dict[str, tuple[int, ...]] = {
    "road": (40, 60),
    "parking": (44,),
    "sidewalk": (48,),
    "building": (50,),
    "vegetation": (70, 71),
    "terrain": (72,),
    "car": (10, 252),
}
"""Class groups (SemanticKITTI raw ids) whose shares are compared: road includes lane marking
(60), vegetation includes trunks (71), car includes moving cars (252); every other label, the
unlabelled 0 included, counts as ``other``."""
GROUP_NAMES = (*GROUPS, "other")

GROUND_LABELS = (40, 44, 48, 49, 60, 72)
"""Labels of ground surfaces (road, parking, sidewalk, other-ground, lane marking, terrain)."""

SEMANTICKITTI_CLASSES = {"road": 40, "sidewalk": 48, "building": 50, "vegetation": 70, "terrain": 72}
"""The classes whose shares are held against SemanticKITTI's ``content`` (one raw id each, as
the table lists them)."""

AGREEMENT_RADIUS_M = 1.0
AGREEMENT_RANGE_M = 40.0
"""Road and building agreement counts points within this horizontal range of the sensor (the
descriptor's outer radius R^o): beyond it rings are metres apart and the comparison measures the
ring spacing, not the world."""
PROFILE_RANGE_M = 50.0
PROFILE_BINS = 360


# ---------------------------------------------------------------------------------------------
# One scan
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ScanStats:
    """What is measured on one scan alone.

    ``points`` count; ``range_*_m`` horizontal range sqrt(x^2 + y^2), metres; ``shares`` the
    fraction of all points in each group of :data:`GROUP_NAMES` (``None`` without labels);
    ``ground_hole_m`` the radius of the ring around the sensor without ground returns (the 0.5th
    percentile of the horizontal range of ground points), metres."""

    points: int
    range_median_m: float
    range_p95_m: float
    range_max_m: float
    shares: dict[str, float] | None
    ground_hole_m: float

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def horizontal_range(points: np.ndarray) -> np.ndarray:
    """(P, >=2) points in L_k -> (P,) float64 horizontal range, metres."""
    p = np.asarray(points, dtype=np.float64)
    return np.hypot(p[:, 0], p[:, 1])


def group_shares(semantic: np.ndarray) -> dict[str, float]:
    """(P,) raw semantic ids -> the share of the points in each group (:data:`GROUP_NAMES`);
    the shares sum to 1 (``other`` takes the rest). All zeros for an empty scan."""
    semantic = np.asarray(semantic)
    n = len(semantic)
    if n == 0:
        return dict.fromkeys(GROUP_NAMES, 0.0)
    out = {name: float(np.isin(semantic, ids).sum()) / n for name, ids in GROUPS.items()}
    out["other"] = max(0.0, 1.0 - sum(out.values()))
    return out


def ground_mask(points: np.ndarray, semantic: np.ndarray | None, *, sensor_height_m: float) -> np.ndarray:
    """(P,) bool: ground points -- by label where labels exist, else by height (within 0.25 m of
    the road plane z = -``sensor_height_m``; the sensor is level enough for the near field)."""
    if semantic is not None:
        return np.isin(semantic, GROUND_LABELS)
    return np.abs(np.asarray(points)[:, 2] + sensor_height_m) < 0.25


def scan_stats(points: np.ndarray, semantic: np.ndarray | None, *, sensor_height_m: float) -> ScanStats:
    """The :class:`ScanStats` of one scan: ``points`` (P, >=3) in L_k, ``semantic`` (P,) raw
    ids or ``None``."""
    r = horizontal_range(points)
    if len(r) == 0:
        nan = math.nan
        return ScanStats(0, nan, nan, nan, None if semantic is None else group_shares(semantic), nan)
    ground = ground_mask(points, semantic, sensor_height_m=sensor_height_m)
    hole = float(np.percentile(r[ground], 0.5)) if ground.any() else math.nan
    return ScanStats(
        points=len(r),
        range_median_m=float(np.median(r)),
        range_p95_m=float(np.percentile(r, 95)),
        range_max_m=float(r.max()),
        shares=None if semantic is None else group_shares(semantic),
        ground_hole_m=hole,
    )


def class_xy(points: np.ndarray, semantic: np.ndarray, group: str, *, max_range_m: float) -> np.ndarray:
    """(n, 2) float64 x, y of the points of ``group`` within ``max_range_m`` horizontally."""
    p = np.asarray(points, dtype=np.float64)
    keep = np.isin(semantic, GROUPS[group]) & (np.hypot(p[:, 0], p[:, 1]) <= max_range_m)
    return p[keep, :2]


def share_within(a_xy: np.ndarray, b_xy: np.ndarray, radius_m: float = AGREEMENT_RADIUS_M) -> float:
    """The share of the points ``a_xy`` (n, 2) that lie within ``radius_m`` of some point of
    ``b_xy`` (m, 2); NaN when ``a_xy`` is empty, 0 when only ``b_xy`` is."""
    if len(a_xy) == 0:
        return math.nan
    if len(b_xy) == 0:
        return 0.0
    d, _ = cKDTree(b_xy).query(a_xy, k=1, distance_upper_bound=radius_m)
    return float(np.mean(np.isfinite(d)))


def best_shift(
    moving: Sequence[np.ndarray],
    fixed: Sequence[np.ndarray],
    *,
    search_m: float = 3.0,
    step_m: float = 0.25,
    radius_m: float = AGREEMENT_RADIUS_M,
    cell_m: float = 0.1,
    sample: int = 4000,
    seed: int = 0,
) -> tuple[np.ndarray, float]:
    """The horizontal translation that best lays the ``moving`` point sets onto the ``fixed`` ones.

    ``moving[i]`` and ``fixed[i]`` are (n_i, 2) / (m_i, 2) metres of one class (e.g. road, then
    building). Every shift on a grid of ``step_m`` within ``search_m`` per axis is scored by the
    mean distance of the moving points (at most ``sample`` per class, drawn with ``seed``) to the
    nearest fixed point of their class, truncated at ``2 radius_m`` (so that outliers do not
    decide), read from a distance transform of the fixed points rasterised at ``cell_m``. The
    lowest score wins; ties go to the smallest shift. Returns ((2,) float64 shift, metres; the
    share of moving points within ``radius_m`` after it); ((0, 0), NaN) when there is nothing to
    align."""
    rng = np.random.default_rng(seed)
    pairs = [(np.asarray(m, float), np.asarray(f, float)) for m, f in zip(moving, fixed, strict=True)]
    pairs = [(m, f) for m, f in pairs if len(m) and len(f)]
    if not pairs:
        return np.zeros(2), math.nan
    offsets = np.arange(-search_m, search_m + 1e-9, step_m)
    gx, gy = np.meshgrid(offsets, offsets)
    shifts = np.column_stack((gx.ravel(), gy.ravel()))
    cost = np.zeros(len(shifts))
    within = np.zeros(len(shifts))
    total = 0
    for m, f in pairs:
        if len(m) > sample:
            m = m[rng.choice(len(m), sample, replace=False)]
        lo = np.minimum(m.min(axis=0) - search_m, f.min(axis=0)) - 2 * radius_m
        hi = np.maximum(m.max(axis=0) + search_m, f.max(axis=0)) + 2 * radius_m
        shape = tuple(np.ceil((hi - lo) / cell_m).astype(int) + 1)[::-1]  # (rows = y, cols = x)
        empty = np.ones(shape, dtype=bool)
        idx = np.floor((f - lo) / cell_m).astype(int)
        empty[idx[:, 1], idx[:, 0]] = False
        dist = distance_transform_edt(empty) * cell_m
        for i, s in enumerate(shifts):
            q = (m + s - lo) / cell_m - 0.5  # cell i is [i, i + 1) cells from lo; its centre i + 0.5
            d = map_coordinates(dist, [q[:, 1], q[:, 0]], order=0, mode="nearest")
            cost[i] += np.minimum(d, 2 * radius_m).sum()
            within[i] += np.count_nonzero(d <= radius_m)
        total += len(m)
    best = np.flatnonzero(cost <= cost.min() + 1e-9)
    pick = best[np.argmin(np.hypot(shifts[best, 0], shifts[best, 1]))]
    return shifts[pick].copy(), float(within[pick] / total)


def agreement(sim: Scan, real: Scan) -> dict[str, Any]:
    """How well a simulated scan's road and building points lie on the real scan's (both with
    labels, same pose). Returns ``road_within_1m`` / ``building_within_1m`` (share of the
    simulated points within 1 m of a real one of the class), ``real_road_within_1m`` /
    ``real_building_within_1m`` (the other direction), ``best_shift_m`` ((2,) metres in L_k that
    moves the simulated points onto the real ones best) and ``best_shift_score``."""
    out: dict[str, Any] = {}
    sets = {}
    for group in ("road", "building"):
        s = class_xy(sim.points, sim.semantic, group, max_range_m=AGREEMENT_RANGE_M)
        r = class_xy(real.points, real.semantic, group, max_range_m=AGREEMENT_RANGE_M)
        sets[group] = (s, r)
        out[f"{group}_within_1m"] = share_within(s, r)
        out[f"real_{group}_within_1m"] = share_within(r, s)
    shift, score = best_shift([s for s, _ in sets.values()], [r for _, r in sets.values()])
    out["best_shift_m"] = shift.tolist()
    out["best_shift_score"] = score
    return out


# ---------------------------------------------------------------------------------------------
# Real scans on disk
# ---------------------------------------------------------------------------------------------

_FRAME_NAME = re.compile(r"^\d+$")


def scan_files(scans_dir: Path) -> dict[int, Path]:
    """The scans of a KITTI-layout folder (``velodyne/NNNNNN.bin``; the name is the frame index)
    by frame index, increasing. Raises :class:`InputFileError` when there is no ``velodyne``
    folder, no scan, or a scan whose name is not a frame index."""
    vdir = Path(scans_dir) / "velodyne"
    if not vdir.is_dir():
        raise InputFileError(vdir, "no velodyne/ folder of scans (expected a KITTI sequence folder)")
    files = {}
    for p in sorted(vdir.glob("*.bin")):
        if not _FRAME_NAME.match(p.stem):
            raise InputFileError(p, "scan file name is not a frame index (expected e.g. 000042.bin)")
        files[int(p.stem)] = p
    if not files:
        raise InputFileError(vdir, "no scans (*.bin)")
    return dict(sorted(files.items()))


def read_real_scan(path: Path) -> tuple[np.ndarray, np.ndarray | None]:
    """(P, 4) float32 points of the scan ``velodyne/NAME.bin`` and the (P,) uint16 raw semantic
    ids of ``labels/NAME.label`` beside it, or ``None`` where that file is absent. A label file of
    another length is an :class:`InputFileError`."""
    path = Path(path)
    points = read_points(path)
    lpath = path.parent.parent / "labels" / f"{path.stem}.label"
    if not lpath.is_file():
        return points, None
    labels = read_labels(lpath)
    if len(labels) != len(points):
        raise InputFileError(lpath, f"{len(labels)} labels for the {len(points)} points of {path.name}")
    return points, (labels & 0xFFFF).astype(np.uint16)


# ---------------------------------------------------------------------------------------------
# The simulator's side
# ---------------------------------------------------------------------------------------------


def compare_scans(
    data: MapData,
    data_dir: Path,
    sequence: str,
    scans_dir: Path,
    cfg: SimConfig,
    *,
    progress: ProgressFn | None = None,
) -> list[dict[str, Any]]:
    """Every scan of ``scans_dir`` against the simulator at its ground-truth pose.

    Returns one dict per frame: ``{frame, real, sim, sim_exact_map}``, each side a
    :meth:`ScanStats.to_dict` with ``road_within_1m`` and ``building_within_1m`` added (for the
    simulated sides: the share of their points within 1 m of the real scan's, plus the reverse
    direction ``real_*_within_1m`` and ``best_shift_m``; for the real side: the share of its
    points within 1 m of the simulated scan's, world with discrepancies). The agreement keys are
    ``None`` where the real scan has no labels."""
    files = scan_files(scans_dir)
    sims = {"sim": SimulatedSequence.kitti(data, data_dir, sequence, cfg)}
    n_poses = len(sims["sim"])
    beyond = [f for f in files if f >= n_poses]
    if beyond:
        raise InputFileError(
            Path(scans_dir) / "velodyne",
            f"frame {beyond[0]} is beyond the {n_poses} poses of KITTI sequence {sequence}",
        )
    sims["sim_exact_map"] = SimulatedSequence.kitti(data, data_dir, sequence, exact_map_config(cfg))
    out = []
    for i, (k, path) in enumerate(files.items()):
        points, semantic = read_real_scan(path)
        real = scan_stats(points, semantic, sensor_height_m=cfg.sensor_height_m).to_dict()
        entry: dict[str, Any] = {"frame": k, "real": real}
        for key, seq in sims.items():
            scan = seq.true_scan(k)
            side = scan_stats(scan.points, scan.semantic, sensor_height_m=cfg.sensor_height_m).to_dict()
            if semantic is not None:
                side.update(agreement(scan, Scan(points, semantic.astype(np.uint32))))
            else:
                side.update(dict.fromkeys(("road_within_1m", "building_within_1m"), None))
            entry[key] = side
        sim = entry["sim"]
        real["road_within_1m"] = sim.get("real_road_within_1m")
        real["building_within_1m"] = sim.get("real_building_within_1m")
        out.append(entry)
        if progress is not None:
            progress(i + 1, len(files))
    return out


# ---------------------------------------------------------------------------------------------
# Building-range profiles (OSM Context's full LiDAR descriptor)
# ---------------------------------------------------------------------------------------------


def read_profiles(path: Path, *, frames: int | None = None) -> np.ndarray:
    """An OSM Context full LiDAR descriptor file -> (F, 360) float64 metres (0 = no building).

    Comma-separated, row k = frame k, 360 values each. ``frames``, when given, is the number of
    frames of the sequence; another row count is an :class:`InputFileError`."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise InputFileError(path, f"cannot read ({exc.strerror or exc})") from exc
    rows = []
    for lineno, line in enumerate(text.splitlines(), start=1):
        if not line.strip():
            continue
        try:
            values = [float(v) for v in line.split(",")]
        except ValueError:
            raise InputFileError(path, f"line {lineno}: a value is not a number") from None
        if len(values) != PROFILE_BINS:
            raise InputFileError(path, f"line {lineno}: {len(values)} values, expected {PROFILE_BINS}")
        rows.append(values)
    if not rows:
        raise InputFileError(path, "no profiles")
    a = np.asarray(rows, dtype=float)
    if not np.isfinite(a).all() or (a < 0).any():
        raise InputFileError(path, "ranges must be finite and non-negative")
    if frames is not None and len(a) != frames:
        raise InputFileError(path, f"{len(a)} rows, but the sequence has {frames} frames (row k = frame k)")
    return a


def building_profile(
    points: np.ndarray,
    semantic: np.ndarray,
    *,
    building_labels: Sequence[int] = GROUPS["building"],
    max_range_m: float = PROFILE_RANGE_M,
) -> np.ndarray:
    """(360,) float64: for every one-degree bin j (centred on j degrees of ``atan2(y, x)`` in
    L_k) the horizontal range (metres) of the nearest building point, 0 where none lies within
    ``max_range_m`` -- the layout of OSM Context's full LiDAR descriptor."""
    p = np.asarray(points, dtype=np.float64)
    keep = np.isin(semantic, building_labels)
    r = np.hypot(p[keep, 0], p[keep, 1])
    ang = np.degrees(np.arctan2(p[keep, 1], p[keep, 0]))
    near = r <= max_range_m
    r, ang = r[near], ang[near]
    bins = np.rint(ang).astype(np.int64) % PROFILE_BINS
    out = np.full(PROFILE_BINS, np.inf)
    np.minimum.at(out, bins, r)
    out[~np.isfinite(out)] = 0.0
    return out


def profile_agreement(real: np.ndarray, sim: np.ndarray) -> dict[str, Any]:
    """Real (K, 360) vs simulated (K, 360) profiles of the same frames (0 = no building).

    Returns ``frames`` (K), ``bins_with_building_real`` / ``_sim`` (share of bins that see a
    building), ``bin_agreement`` (share of bins where both see one or neither does) and
    ``range_diff_median_m`` (median |real - sim| over the bins where both see one; NaN if none)."""
    real = np.asarray(real, dtype=float)
    sim = np.asarray(sim, dtype=float)
    if real.shape != sim.shape:
        raise ValueError(f"profiles of different shapes {real.shape} and {sim.shape}")
    a, b = real > 0, sim > 0
    both = a & b
    return {
        "frames": int(real.shape[0]),
        "bins_with_building_real": float(a.mean()),
        "bins_with_building_sim": float(b.mean()),
        "bin_agreement": float((a == b).mean()),
        "range_diff_median_m": float(np.median(np.abs(real[both] - sim[both]))) if both.any() else math.nan,
    }


def transient_share(profiles: np.ndarray) -> float:
    """The share of a building's sightings that last one sweep: over the (K, 360) profiles of K
    consecutive frames (0 = no building), the bins that see a building in frame k while the same
    bin sees none in frames k - 1 and k + 1, as a share of all bins that see one in frames 1 to
    K - 2. NaN when K < 3 or nothing is seen.

    At 10 Hz the car moves about a metre between sweeps, so a real wall stays in its bin; a
    sighting that lasts one sweep is a label that flickers (or an occlusion edge, which both the
    real scans and the simulator have)."""
    lit = np.asarray(profiles) > 0
    if lit.shape[0] < 3:
        return math.nan
    mid = lit[1:-1]
    seen = int(mid.sum())
    if seen == 0:
        return math.nan
    once = mid & ~lit[:-2] & ~lit[2:]
    return float(once.sum()) / seen


def compare_profiles(
    seq: SimulatedSequence,
    profiles: np.ndarray,
    *,
    step: int = 10,
    progress: ProgressFn | None = None,
) -> dict[str, Any]:
    """Simulate every ``step``-th frame of ``seq`` (predicted labels) and compare its building
    profile with row k of ``profiles`` (F, 360); see :func:`profile_agreement`. The dict also
    holds ``step`` and, with ``step`` 1 (consecutive sweeps), ``transient_real`` / ``_sim``
    (:func:`transient_share`; ``None`` for larger steps)."""
    if step < 1:
        raise InterkeyError(f"--step must be at least 1, got {step}")
    frames = np.arange(0, len(seq), step)
    sim = np.empty((len(frames), PROFILE_BINS))
    for i, k in enumerate(frames):
        scan = seq.scan(int(k))
        sim[i] = building_profile(scan.points, scan.semantic)
        if progress is not None:
            progress(i + 1, len(frames))
    out = profile_agreement(profiles[frames], sim)
    out["step"] = int(step)
    consecutive = step == 1
    out["transient_real"] = transient_share(profiles[frames]) if consecutive else None
    out["transient_sim"] = transient_share(sim) if consecutive else None
    return out


# ---------------------------------------------------------------------------------------------
# Class shares along the keyframes vs SemanticKITTI
# ---------------------------------------------------------------------------------------------


def read_semantickitti_content(path: Path) -> dict[int, float]:
    """``content`` of ``semantic-kitti.yaml``: raw label id -> share of all points."""
    try:
        content = yaml.safe_load(Path(path).read_text(encoding="utf-8"))["content"]
        return {int(k): float(v) for k, v in content.items()}
    except (OSError, yaml.YAMLError, KeyError, TypeError, ValueError) as exc:
        raise InputFileError(path, f"not a SemanticKITTI yaml with a content table ({exc})") from exc


def label_iou(truth: np.ndarray, predicted: np.ndarray, labels: Sequence[int]) -> dict[int, float]:
    """Per-label intersection over union of ``predicted`` against ``truth`` ((P,) raw ids of the
    same points): TP / (TP + FP + FN); NaN for a label absent from both."""
    truth = np.asarray(truth)
    predicted = np.asarray(predicted)
    out = {}
    for label in labels:
        t, p = truth == label, predicted == label
        union = np.count_nonzero(t | p)
        out[int(label)] = np.count_nonzero(t & p) / union if union else math.nan
    return out


def keyframe_shares(
    seq: SimulatedSequence, keyframes: KeyframeConfig, *, progress: ProgressFn | None = None
) -> dict[str, Any]:
    """Shares of :data:`SEMANTICKITTI_CLASSES` over all points of the keyframes of ``seq``
    (keyframes chosen on its odometry, as a pipeline does), with the true labels and with the
    segmentation-error model's, and the per-class IoU of the predictions against the truth
    (:data:`~interkey.sim.segmentation.RANGENET_IOU`'s classes). Returns ``{"keyframes": n,
    "true": {name: share}, "predicted": {name: share}, "iou": {label: IoU}}``."""
    keys = select_keyframes(np.asarray(seq.odometry), keyframes)
    ids = np.array(list(SEMANTICKITTI_CLASSES.values()))
    iou_labels = np.array(list(RANGENET_IOU))
    counts = {"true": np.zeros(len(ids)), "predicted": np.zeros(len(ids))}
    inter, union = np.zeros(len(iou_labels)), np.zeros(len(iou_labels))
    total = 0
    for i, k in enumerate(keys):
        t, p = seq.true_scan(int(k)).semantic, seq.scan(int(k)).semantic
        counts["true"] += (t[:, None] == ids[None, :]).sum(axis=0)
        counts["predicted"] += (p[:, None] == ids[None, :]).sum(axis=0)
        tm, pm = t[:, None] == iou_labels[None, :], p[:, None] == iou_labels[None, :]
        inter += (tm & pm).sum(axis=0)
        union += (tm | pm).sum(axis=0)
        total += len(t)
        if progress is not None:
            progress(i + 1, len(keys))
    out: dict[str, Any] = {"keyframes": len(keys)}
    for kind, c in counts.items():
        out[kind] = {name: float(c[j]) / max(total, 1) for j, name in enumerate(SEMANTICKITTI_CLASSES)}
    out["iou"] = {
        int(lab): float(inter[j] / union[j]) if union[j] else math.nan for j, lab in enumerate(iou_labels)
    }
    return out


# ---------------------------------------------------------------------------------------------
# Tables
# ---------------------------------------------------------------------------------------------


def _num(v: Any, digits: int = 1) -> str:
    return "-" if v is None or (isinstance(v, float) and not math.isfinite(v)) else f"{v:.{digits}f}"


def _share(shares: Mapping[str, float] | None, name: str) -> str:
    return "-" if shares is None else f"{100 * shares[name]:.1f}"


def table_scans(frames: Sequence[Mapping[str, Any]], *, fmt: Format = "text") -> str:
    """One row per frame and side (real, sim, sim on the exact map): points, ranges, ground hole,
    class shares (%), road / building agreement within 1 m (%) and the best-fit shift."""
    header = [
        "frame", "scan", "points", "r med", "r p95", "r max", "hole",
        *[g[:5] if len(g) > 5 else g for g in GROUP_NAMES], "road 1m", "bldg 1m", "shift m",
    ]  # fmt: skip
    rows = []
    for f in frames:
        for side in ("real", "sim", "sim_exact_map"):
            s = f[side]
            shift = s.get("best_shift_m")
            rows.append(
                [
                    str(f["frame"]), {"sim_exact_map": "exact map"}.get(side, side), str(s["points"]),
                    _num(s["range_median_m"]), _num(s["range_p95_m"]), _num(s["range_max_m"]),
                    _num(s["ground_hole_m"]),
                    *[_share(s["shares"], g) for g in GROUP_NAMES],
                    _pct(s.get("road_within_1m")), _pct(s.get("building_within_1m")),
                    "-" if shift is None else f"{shift[0]:+.2f},{shift[1]:+.2f}",
                ]
            )  # fmt: skip
    title = "Real scans vs the simulator at the same pose (shares in %, true labels)"
    return render_table(header, rows, fmt=fmt, align="ll" + "r" * (len(header) - 2), title=title)


def _pct(v: Any, digits: int = 1) -> str:
    return "-" if v is None or (isinstance(v, float) and not math.isfinite(v)) else f"{100 * v:.{digits}f}"


def _every(step: int) -> str:
    """'every frame', 'every 2nd frame', 'every 10th frame', 'every 21st frame'."""
    if step == 1:
        return "every frame"
    suffix = "th" if 10 <= step % 100 <= 20 else {1: "st", 2: "nd", 3: "rd"}.get(step % 10, "th")
    return f"every {step}{suffix} frame"


def table_profiles(p: Mapping[str, Any], *, fmt: Format = "text") -> str:
    """The building-profile comparison as one small table."""
    rows = [
        ["frames compared", str(p["frames"])],
        ["bins seeing a building, real (%)", _pct(p["bins_with_building_real"])],
        ["bins seeing a building, simulated (%)", _pct(p["bins_with_building_sim"])],
        ["bins agreeing (%)", _pct(p["bin_agreement"])],
        ["median range difference where both see one (m)", _num(p["range_diff_median_m"], 2)],
    ]
    if p.get("transient_real") is not None:
        rows += [
            ["sightings lasting one sweep, real (%)", _pct(p["transient_real"], 2)],
            ["sightings lasting one sweep, simulated (%)", _pct(p["transient_sim"], 2)],
        ]
    title = f"Building-range profiles, {_every(int(p['step']))} (predicted labels)"
    return render_table(["building profile", "value"], rows, fmt=fmt, title=title)


def table_classes(shares: Mapping[str, Any], content: Mapping[int, float], *, fmt: Format = "text") -> str:
    """Keyframe class shares (true and predicted labels) beside SemanticKITTI's, with the ratio."""
    rows = []
    for name, label in SEMANTICKITTI_CLASSES.items():
        t, p, ref = shares["true"][name], shares["predicted"][name], content[label]
        rows.append([name, _pct(t), _pct(p), _pct(ref), f"{t / ref:.2f}", f"{p / ref:.2f}"])
    return render_table(
        ["class", "sim true %", "sim predicted %", "SemanticKITTI %", "ratio true", "ratio predicted"],
        rows,
        fmt=fmt,
        title=f"Class shares over the {shares['keyframes']} keyframes vs SemanticKITTI's content",
    )


IOU_NAMES = {40: "road", 48: "sidewalk", 44: "parking", 72: "terrain", 50: "building",
             70: "vegetation", 51: "fence", 71: "trunk", 80: "pole", 10: "car"}  # fmt: skip


def table_iou(iou: Mapping[int, float], *, fmt: Format = "text") -> str:
    """Simulated per-class IoU beside RangeNet++'s published one (percent)."""
    rows = [
        [IOU_NAMES.get(lab, str(lab)), _pct(iou.get(lab)), f"{100 * ref:.1f}"]
        for lab, ref in RANGENET_IOU.items()
    ]
    title = "Segmentation errors: IoU of the simulated predictions against the simulated truth"
    return render_table(["class", "simulated IoU %", "RangeNet++ IoU %"], rows, fmt=fmt, title=title)
