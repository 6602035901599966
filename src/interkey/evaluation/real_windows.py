"""Real KITTI windows as a benchmark (``interkey benchmark --real``): every method, every mode,
every window of real labelled scans, and the simulator at the same poses beside them.

A *window* is a run of consecutive frames of one KITTI-layout folder (``00:0-9``), accumulated
as one query window (:func:`interkey.query.frames_window`, the few-frames settings of
:func:`interkey.query.few_frames_config`). For each window, method (InterKey, Scan Context,
BRISK; OSM Context per frame of the window) and mode (the defaults, the paper's), one
:class:`WindowRecord` says:

* what the LiDAR side found (``detected``) and how far the detected, refined junction lies from
  the nearest intersection the map can retrieve (``near_m``; *near* = within the true-match
  radius, 5 m: a window farther from every one has no true answer);
* what the method decides as a user gets it (``interkey query``: top-10, geometric verification
  where on): the rank of the true intersection, whether the best is accepted, and the position
  and heading error of the pose it implies;
* the descriptor alone (verification off, every intersection ranked): the distance of the true
  intersection and of the best other one, as shares of the descriptor's bits, and the margin
  between them (positive: the true one is nearest).

The same windows are simulated at the same ground-truth poses (``source: sim``, each seed its own
world), so that each window tells whether the simulator is kinder or harsher than the real scans
for each method (:func:`sim_real_ratios`).

Frames: every position is in the map frame G (metres), headings are the LiDAR's x axis in G.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..baselines import osm_context
from ..config import Config, paper_mode, with_overrides
from ..datasets.kitti import GROUND_TRUTH, KittiSequence
from ..datasets.sim import SimulatedSequence
from ..errors import InterkeyError
from ..geo import SE2, wrap_angle
from ..lidar.accumulate import accumulate
from ..lidar.detect import window_site
from ..matching.match import Candidate, Matcher
from ..matching.verify import verifier_for
from ..methods import LOCALIZERS, METHODS, descriptor_bits
from ..osm.read import read_map
from ..progress import ProgressFn
from ..query import QueryRecord, QuerySite, few_frames_config, frames_window, match_queries, window_points
from ..segment.sequence import RelabelledSequence
from ..track.register import MapGeometry
from ..types import ScanSequence, Site
from . import accuracy
from .evaluate import judge_query

if TYPE_CHECKING:
    from ..segment.model import Segmenter

MODES = ("defaults", "paper")
"""The two configurations every window is run in: the defaults, and the paper's method as
published (:func:`interkey.config.paper_mode`)."""

RECORD_KEYS = (
    "source",
    "seed",
    "sequence",
    "frames",
    "method",
    "mode",
    "detected",
    "near_m",
    "true_rank",
    "accepted",
    "position_error_m",
    "yaw_error_deg",
    "true_share",
    "rival_share",
    "margin_share",
)
"""The keys of one record of ``real_windows.json``, in order."""

OSM_CONTEXT = LOCALIZERS[0]


# ---------------------------------------------------------------------------------------------
# Windows
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class WindowSpec:
    """One window: ``frames`` (increasing, consecutive) of the sequence folder ``sequence``."""

    sequence: str
    frames: tuple[int, ...]

    @property
    def label(self) -> str:
        """``00 f0-9``: how tables name the window."""
        return f"{self.sequence} f{self.frames[0]}-{self.frames[-1]}"


_WINDOW = re.compile(r"^\s*([^:\s]+)\s*:\s*(\d+)\s*-\s*(\d+)\s*$")


def parse_windows(text: str) -> list[WindowSpec]:
    """``"00:0-2,00:0-9"`` -> one :class:`WindowSpec` per comma-separated ``SEQ:FIRST-LAST``
    (both frames included); anything else is an :class:`InterkeyError` naming the bad part."""
    out: list[WindowSpec] = []
    for part in text.split(","):
        if not part.strip():
            continue
        m = _WINDOW.match(part)
        if m is None:
            raise InterkeyError(f"--windows: expected SEQ:FIRST-LAST (e.g. 00:0-9), got {part.strip()!r}")
        first, last = int(m.group(2)), int(m.group(3))
        if last < first:
            raise InterkeyError(f"--windows: {part.strip()!r} ends before it starts")
        out.append(WindowSpec(m.group(1), tuple(range(first, last + 1))))
    if not out:
        raise InterkeyError("--windows: give at least one window, e.g. 00:0-9")
    return out


def labelled_frames(folder: Path) -> list[int]:
    """Frame indices of ``folder`` (a KITTI-layout sequence) that have both a scan
    (``velodyne/NNNNNN.bin``) and labels (``labels/NNNNNN.label``), ascending."""
    scans = {int(p.stem) for p in (folder / "velodyne").glob("*.bin") if p.stem.isdigit()}
    labels = {int(p.stem) for p in (folder / "labels").glob("*.label") if p.stem.isdigit()}
    return sorted(scans & labels)


def consecutive_runs(frames: Sequence[int]) -> list[tuple[int, ...]]:
    """The maximal runs of consecutive integers of ``frames`` (ascending): [0, 1, 2, 5] ->
    [(0, 1, 2), (5,)]."""
    runs: list[list[int]] = []
    for k in sorted(frames):
        if runs and k == runs[-1][-1] + 1:
            runs[-1].append(k)
        else:
            runs.append([k])
    return [tuple(r) for r in runs]


def sequence_folders(root: Path) -> list[Path]:
    """The KITTI-layout sequence folders of ``root`` (those holding ``velodyne/``), by name."""
    if not root.is_dir():
        raise InterkeyError(f"{root}: folder of real KITTI sequences not found (pass --real DIR)")
    out = sorted(p for p in root.iterdir() if (p / "velodyne").is_dir())
    if not out:
        raise InterkeyError(f"{root}: no KITTI-layout sequence folder (NN/velodyne/) in it")
    return out


def default_windows(root: Path) -> list[WindowSpec]:
    """Every folder's labelled frames as windows: one per maximal run of consecutive labelled
    frames (a lone frame without labels, as 00's frame 15, is no window)."""
    out = []
    for folder in sequence_folders(root):
        out += [WindowSpec(folder.name, run) for run in consecutive_runs(labelled_frames(folder))]
    if not out:
        raise InterkeyError(f"{root}: no sequence folder holds a labelled frame (velodyne/ and labels/)")
    return out


def check_windows(root: Path, windows: Sequence[WindowSpec], *, benchmark_maps: bool = True) -> None:
    """Refuse, naming the file, a window whose folder is missing or (with ``benchmark_maps``) is
    no benchmark sequence, or a frame beyond the sequence or without a scan or labels."""
    for w in windows:
        folder = root / w.sequence
        if not (folder / "velodyne").is_dir():
            raise InterkeyError(f"{folder}: no such KITTI-layout sequence folder (window {w.label})")
        if benchmark_maps and w.sequence not in accuracy.SEQUENCE_MAP:
            raise InterkeyError(
                f"{folder}: sequence {w.sequence!r} has no benchmark map "
                f"(the maps cover {', '.join(accuracy.PAPER_SEQUENCES)}; pass --map for your own)"
            )
        n = _frame_count(folder)
        if w.frames[-1] >= n:
            raise InterkeyError(
                f"{folder / 'times.txt'}: window {w.label} ends at frame {w.frames[-1]}, "
                f"but the sequence has {n} frames"
            )
        for k in w.frames:
            scan = folder / "velodyne" / f"{k:06d}.bin"
            label = folder / "labels" / f"{k:06d}.label"
            if not scan.is_file():
                raise InterkeyError(f"{scan}: no scan for frame {k} of window {w.label}")
            if not label.is_file():
                raise InterkeyError(f"{label}: no labels for frame {k} of window {w.label}")


def _frame_count(folder: Path) -> int:
    times = folder / "times.txt"
    if not times.is_file():
        raise InterkeyError(f"{times}: not found (a KITTI sequence folder needs its frame stamps)")
    with times.open() as f:
        return sum(1 for line in f if line.strip())


# ---------------------------------------------------------------------------------------------
# Records
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True)
class WindowRecord:
    """One window x method x mode x source (x seed for ``sim``), as ``real_windows.json`` holds it.

    * ``detected`` -- the LiDAR side found and described an intersection (OSM Context: always).
    * ``near_m`` -- metres (G) from the refined query point, moved to G with the ground truth, to
      the nearest position the map can retrieve (OSM Context: from the true position to its
      nearest OSM pose); None without a keypoint.
    * ``true_rank`` -- 1-based rank of the first true candidate (within the true-match radius)
      among the top-10 distinct intersections the method returns; None: not among them.
    * ``accepted`` -- the method's decision accepted its best candidate.
    * ``position_error_m``, ``yaw_error_deg`` -- of the pose the best candidate implies (eq. 8)
      against the ground truth at the window's middle frame, accepted or not.
    * ``true_share``, ``rival_share`` -- the descriptor distance of the nearest true intersection
      and of the best other one, as shares of the descriptor's bits (descriptor alone, every
      intersection ranked); ``margin_share`` = rival - true (positive: the true one is nearer).
      None where there is no true intersection or, for OSM Context, no bits.
    """

    source: str
    seed: int | None
    sequence: str
    frames: tuple[int, ...]
    method: str
    mode: str
    detected: bool
    near_m: float | None
    true_rank: int | None
    accepted: bool
    position_error_m: float | None
    yaw_error_deg: float | None
    true_share: float | None
    rival_share: float | None
    margin_share: float | None

    @property
    def near(self) -> bool:
        """The window has a true answer: its query lies within 5 m of a retrievable intersection."""
        return self.near_m is not None and self.near_m <= 5.0

    def to_dict(self) -> dict[str, object]:
        d = dataclasses.asdict(self)
        d["frames"] = list(self.frames)
        return {k: d[k] for k in RECORD_KEYS}


def _round(v: float | None, nd: int) -> float | None:
    return None if v is None or not math.isfinite(v) else round(float(v), nd)


def descriptor_config(cfg: Config) -> Config:
    """``cfg`` with every map intersection listed and the verification off: the descriptor's own
    ranking, whose distances the shares are made of."""
    return with_overrides(cfg, {"match": {"top_n": 1000, "verify_geometry": False, "landmark_memory": 0}})


def shares(candidates: Sequence[Candidate], true_rank: int | None, bits: int) -> tuple[float | None, ...]:
    """``(true_share, rival_share, margin_share)`` of a descriptor-alone ranking (best first,
    distinct intersections) whose first true candidate is at ``true_rank`` (None: none)."""
    if true_rank is None or not candidates:
        return None, None, None
    true = candidates[true_rank - 1].distance / bits
    others = [c.distance for k, c in enumerate(candidates) if k != true_rank - 1]
    if not others:
        return true, None, None
    rival = min(others) / bits
    return true, rival, rival - true


def pose_errors(T_G_Lc: SE2 | None, truth: np.ndarray) -> tuple[float | None, float | None]:
    """(metres, degrees) from an implied pose to the true ``truth`` (3,) x, y, yaw in G."""
    if T_G_Lc is None:
        return None, None
    err = float(np.hypot(T_G_Lc.x - truth[0], T_G_Lc.y - truth[1]))
    yaw = abs(math.degrees(float(wrap_angle(np.array([T_G_Lc.yaw - truth[2]]))[0])))
    return err, yaw


def nearest_m(xy: np.ndarray, points: np.ndarray) -> float | None:
    """Metres from (2,) ``xy`` to the nearest of (K, 2) ``points`` (None when either is absent)."""
    if len(points) == 0 or not np.all(np.isfinite(xy)):
        return None
    return float(np.min(np.hypot(*(points - xy).T)))


@dataclass(frozen=True)
class WindowSite:
    """One window's LiDAR side in one mode: the site detected (None: nothing), the query site the
    matcher takes, and the ground truth ``(N, 3)`` in G of the sequence it came from."""

    spec: WindowSpec
    query: QuerySite
    gt_G: np.ndarray

    @property
    def site(self) -> Site | None:
        return self.query.site


def window_query_site(seq: ScanSequence, spec: WindowSpec, cfg: Config, gt_G: np.ndarray) -> WindowSite:
    """Accumulate ``spec``'s frames of ``seq`` as one window and detect its site (``cfg`` already
    capped for the few frames: ``few_frames_config``); the window's points kept for the
    verification."""
    window = frames_window(spec.frames)
    imprints, site = window_site(accumulate(seq, window, cfg), cfg)
    qs = QuerySite(
        index=0,
        window=window,
        site=site,
        reason=None if site is not None else "no intersection detected",
        scan=window_points(imprints, cfg),
    )
    return WindowSite(spec=spec, query=qs, gt_G=gt_G)


def method_record(
    ws: WindowSite,
    method: str,
    bundle: accuracy.MapBundle,
    geometry: MapGeometry | None,
    cfg: Config,
    *,
    mode: str,
    source: str,
    seed: int | None,
) -> WindowRecord:
    """The :class:`WindowRecord` of one descriptor method on one window."""
    db = bundle.databases[method]
    head = {"source": source, "seed": seed, "sequence": ws.spec.sequence, "frames": ws.spec.frames}
    head |= {"method": method, "mode": mode}
    matcher = Matcher(db, cfg)
    verifier = verifier_for(matcher.method, geometry, cfg)
    (rec,) = match_queries([ws.query], matcher, cfg.match, verifier=verifier)
    if rec.T_Lc_I is None:
        return WindowRecord(
            **head, detected=False, near_m=None, true_rank=None, accepted=False,
            position_error_m=None, yaw_error_deg=None, true_share=None, rival_share=None,
            margin_share=None,
        )  # fmt: skip
    judged = judge_query(rec, ws.gt_G, cfg.evaluation)
    near = nearest_m(judged.query_xy, accuracy.matchable_xy(db))
    err, yaw = pose_errors(rec.T_G_Lc, ws.gt_G[rec.centre])
    alone = descriptor_config(cfg)
    (plain,) = match_queries([ws.query], Matcher(db, alone), alone.match)
    plain_rank = _true_rank(plain, ws.gt_G, cfg)
    true, rival, margin = shares(plain.candidates, plain_rank, descriptor_bits(method, cfg))
    return WindowRecord(
        **head,
        detected=True,
        near_m=_round(near, 2),
        true_rank=judged.true_rank,
        accepted=bool(rec.accepted),
        position_error_m=_round(err, 2),
        yaw_error_deg=_round(yaw, 2),
        true_share=_round(true, 4),
        rival_share=_round(rival, 4),
        margin_share=_round(margin, 4),
    )


def _true_rank(rec: QueryRecord, gt_G: np.ndarray, cfg: Config) -> int | None:
    return judge_query(rec, gt_G, cfg.evaluation).true_rank if rec.candidates else None


def osm_context_records(
    seq: ScanSequence,
    spec: WindowSpec,
    bundle: accuracy.MapBundle,
    gt_G: np.ndarray,
    cfg: Config,
    *,
    mode: str,
    source: str,
    seed: int | None,
) -> list[WindowRecord]:
    """OSM Context on every frame of ``spec``, each by its own scan (its paper's protocol): one
    record per frame (``frames`` = that frame). ``true_rank`` is the rank of the first stage-1
    candidate within the true-match radius of the true position; its decision has no threshold,
    so every estimate counts as accepted; its distances are metres, not bits (no shares)."""
    osm_map = bundle.osm_context
    if osm_map is None:
        raise InterkeyError("OSM Context needs its map: prepare_map(..., methods with 'osm-context')")
    radius = cfg.evaluation.true_match_m
    desc = np.stack(
        [
            osm_context.scan_descriptor(seq.scan(k), cfg.lidar.building_labels, cfg.osm_context)
            for k in spec.frames
        ]
    )
    res = osm_context.localize(osm_map, desc)
    out = []
    for i, k in enumerate(spec.frames):
        truth = gt_G[k]
        cand_xy = osm_map.xy[res.candidates[i]]
        hits = np.flatnonzero(np.hypot(*(cand_xy - truth[:2]).T) <= radius)
        err, yaw = pose_errors(SE2(float(res.xy[i, 0]), float(res.xy[i, 1]), float(res.yaw[i])), truth)
        out.append(
            WindowRecord(
                source=source,
                seed=seed,
                sequence=spec.sequence,
                frames=(int(k),),
                method=OSM_CONTEXT,
                mode=mode,
                detected=True,
                near_m=_round(nearest_m(truth[:2], osm_map.xy), 2),
                true_rank=int(hits[0]) + 1 if len(hits) else None,
                accepted=True,
                position_error_m=_round(err, 2),
                yaw_error_deg=_round(yaw, 2),
                true_share=None,
                rival_share=None,
                margin_share=None,
            )
        )
    return out


# ---------------------------------------------------------------------------------------------
# The whole benchmark
# ---------------------------------------------------------------------------------------------


def mode_config(base: Config, mode: str) -> Config:
    """The configuration of ``mode`` (:data:`MODES`) on top of ``base``."""
    if mode not in MODES:
        raise InterkeyError(f"unknown mode {mode!r}: the modes are {', '.join(MODES)}")
    return base if mode == "defaults" else paper_mode(base)


@dataclass
class RealWindows:
    """What :func:`run_windows` produced: every record, each window's LiDAR site in the defaults
    on the real scans with the ground truth (for the pictures), and the map bundles per (map,
    mode) with ``map_of`` naming each window's map."""

    records: list[WindowRecord]
    real_sites: dict[WindowSpec, WindowSite]
    bundles: dict[tuple[str, str], accuracy.MapBundle]
    map_of: Callable[[WindowSpec], str]

    def bundle(self, spec: WindowSpec, mode: str = MODES[0]) -> accuracy.MapBundle:
        """The map bundle ``spec`` was matched on in ``mode``."""
        return self.bundles[self.map_of(spec), mode]


def run_windows(
    root: Path,
    data_dir: Path,
    windows: Sequence[WindowSpec],
    base: Config,
    *,
    methods: Sequence[str] = (*METHODS, OSM_CONTEXT),
    modes: Sequence[str] = MODES,
    seeds: Sequence[int] = (),
    map_path: Path | None = None,
    progress: ProgressFn | None = None,
    segmenter: Callable[[WindowSpec], Segmenter] | None = None,
) -> RealWindows:
    """Every window of ``windows`` (folders under ``root``, checked by :func:`check_windows`) for
    every method and mode, from the real scans (ground truth as odometry) and, for each of
    ``seeds``, from the simulator at the same poses (calibrated world, :func:`accuracy.with_seed`).
    ``data_dir`` is the shared data folder whose maps and KITTI poses the benchmark reads; with
    ``map_path`` every window is matched on that map instead (a user's own drive), and there is
    no simulator beside it (``seeds`` must be empty: it needs the KITTI route of a benchmark
    sequence). With ``segmenter``, each window's real scans are labelled by the model it gives for
    that window (``--labels auto``; a leave-one-sequence-out study gives each window the model
    that did not train on its sequence) instead of their ground-truth labels."""
    check_windows(root, windows, benchmark_maps=map_path is None)
    if map_path is not None:
        if seeds:
            raise InterkeyError("the simulator at the same poses needs the benchmark's maps, not --map")
        map_data = {str(map_path): read_map(map_path)}
    else:
        accuracy.check_data_dir(data_dir, sorted({w.sequence for w in windows}))
        names = {accuracy.SEQUENCE_MAP[w.sequence] for w in windows}
        map_data = {m: accuracy.load_benchmark_map(data_dir, _sequence_of(m, windows)) for m in names}

    def map_of(w: WindowSpec) -> str:
        return str(map_path) if map_path is not None else accuracy.SEQUENCE_MAP[w.sequence]

    bundles: dict[tuple[str, str], accuracy.MapBundle] = {}
    geometries: dict[tuple[str, str], MapGeometry | None] = {}
    for mode in modes:
        cfg = mode_config(base, mode)
        for m, data in map_data.items():
            bundles[m, mode] = accuracy.prepare_map(data, cfg, methods)
            geometries[m, mode] = MapGeometry.build(data, cfg.register) if cfg.match.verify_geometry else None
    records: list[WindowRecord] = []
    real_sites: dict[WindowSpec, WindowSite] = {}
    jobs = [(w, mode, seed) for w in windows for mode in modes for seed in (None, *seeds)]
    sims: dict[tuple[str, int], SimulatedSequence] = {}
    for done, (w, mode, seed) in enumerate(jobs, start=1):
        m = map_of(w)
        cfg = mode_config(base, mode)
        if seed is None:
            seq: ScanSequence = KittiSequence(root / w.sequence, odometry=GROUND_TRUTH)
            if segmenter is not None:
                seq = RelabelledSequence(seq, model=functools.partial(segmenter, w))
        else:
            cfg = accuracy.with_seed(cfg, seed)
            if (w.sequence, seed) not in sims:
                sims[w.sequence, seed] = SimulatedSequence.kitti(
                    map_data[m], data_dir, w.sequence, cfg.sim, name=w.sequence
                )
            seq = sims[w.sequence, seed]
        records += window_records(
            seq, w, bundles[m, mode], geometries[m, mode], cfg, mode=mode,
            source="real" if seed is None else "sim", seed=seed, methods=methods,
            real_sites=real_sites if seed is None else None,
        )  # fmt: skip
        if progress is not None:
            progress(done, len(jobs))
    return RealWindows(records=records, real_sites=real_sites, bundles=bundles, map_of=map_of)


def window_records(
    seq: ScanSequence,
    spec: WindowSpec,
    bundle: accuracy.MapBundle,
    geometry: MapGeometry | None,
    cfg: Config,
    *,
    mode: str,
    source: str,
    seed: int | None,
    methods: Sequence[str] = (*METHODS, OSM_CONTEXT),
    real_sites: dict[WindowSpec, WindowSite] | None = None,
) -> list[WindowRecord]:
    """Every method's records of one window of ``seq`` in one mode (``cfg`` the mode's, not yet
    capped for the few frames). ``real_sites`` collects the defaults' site for the pictures."""
    gt_G = accuracy.ground_truth_in(seq, bundle.projection)
    few, _ = few_frames_config(cfg, len(spec.frames))
    ws = window_query_site(seq, spec, few, gt_G)
    if real_sites is not None and mode == MODES[0]:
        real_sites[spec] = ws
    out = [
        method_record(ws, m, bundle, geometry, few, mode=mode, source=source, seed=seed)
        for m in methods
        if m in bundle.databases
    ]
    if OSM_CONTEXT in methods and bundle.osm_context is not None:
        out += osm_context_records(seq, spec, bundle, gt_G, few, mode=mode, source=source, seed=seed)
    return out


def _sequence_of(map_name: str, windows: Sequence[WindowSpec]) -> str:
    return next(w.sequence for w in windows if accuracy.SEQUENCE_MAP[w.sequence] == map_name)


# ---------------------------------------------------------------------------------------------
# Summaries
# ---------------------------------------------------------------------------------------------


def sim_real_ratios(records: Sequence[WindowRecord], mode: str = MODES[0]) -> dict[str, dict[str, float]]:
    """Per descriptor method, over the real windows of ``mode`` that are near (a true answer
    exists) and have simulated records: the simulated ``true_share`` and ``margin_share`` (mean
    over the seeds, then summed over the windows) divided by the real ones (summed), and the
    margin's difference sim - real (mean over windows; the ratio of a margin whose sign differs
    between the two reads poorly). ``true_share_ratio`` > 1 and ``margin_diff`` < 0: the
    simulator is harsher than the real scans for that method."""
    real = [r for r in records if r.source == "real" and r.mode == mode and r.method in METHODS]
    out: dict[str, dict[str, float]] = {}
    for method in METHODS:
        pairs = []
        for r in real:
            if r.method != method or not r.near or r.true_share is None or r.margin_share is None:
                continue
            sims = [
                s for s in records
                if s.source == "sim" and s.mode == mode and s.method == method and s.sequence == r.sequence
                and s.frames == r.frames and s.true_share is not None and s.margin_share is not None
            ]  # fmt: skip
            if sims:
                sim_true = float(np.mean([s.true_share for s in sims]))
                sim_margin = float(np.mean([s.margin_share for s in sims]))
                pairs.append((r.true_share, r.margin_share, sim_true, sim_margin))
        if not pairs:
            continue
        rt, rm, st, sm = (np.array(v, dtype=float) for v in zip(*pairs, strict=True))
        out[method] = {
            "true_share_ratio": _round(st.sum() / rt.sum(), 3) if rt.sum() > 0 else None,
            "margin_ratio": _round(sm.sum() / rm.sum(), 3) if rm.sum() != 0 else None,
            "margin_diff": _round(float(np.mean(sm - rm)), 4),
            "windows": len(pairs),
        }
    return out


def counts(records: Sequence[WindowRecord], mode: str, source: str = "real") -> dict[str, dict[str, int]]:
    """Per method: near windows, near windows at Top-1, accepted within 2 m, and far windows
    (no true answer) accepted, for one mode and source (every seed counted)."""
    out: dict[str, dict[str, int]] = {}
    for r in records:
        if r.mode != mode or r.source != source:
            continue
        c = out.setdefault(r.method, {"near": 0, "top1": 0, "accepted_2m": 0, "far": 0, "far_accepted": 0})
        if r.near:
            c["near"] += 1
            c["top1"] += r.true_rank == 1
            c["accepted_2m"] += bool(
                r.accepted and r.position_error_m is not None and r.position_error_m <= 2.0
            )
        else:
            c["far"] += 1
            c["far_accepted"] += r.accepted
    return out


def _cell(r: WindowRecord) -> str:
    """``rank A err margin`` of one descriptor record: the true rank (``-``: not in the top 10),
    ``A`` accepted / ``.`` refused, the implied pose's error and the descriptor margin."""
    if not r.detected:
        return "no detection"
    rank = "-" if r.true_rank is None else str(r.true_rank)
    err = "" if r.position_error_m is None else f"{r.position_error_m:.1f} m"
    margin = "" if r.margin_share is None else f" {r.margin_share:+.3f}"
    return f"{rank:>2} {'A' if r.accepted else '.'} {err:>8}{margin}"


def render_table(records: Sequence[WindowRecord], *, source: str = "real") -> str:
    """The table of one source's records (``real``: one row per window and mode; ``sim``: every
    seed's row), plain text, one column per method, with a legend."""
    rows = [r for r in records if r.source == source]
    keys = list(dict.fromkeys((r.sequence, r.frames[0], r.frames[-1], r.mode, r.seed) for r in rows
                              if r.method != OSM_CONTEXT))  # fmt: skip
    methods = [m for m in METHODS if any(r.method == m for r in rows)]
    names = {
        "interkey": "InterKey",
        "scan-context": "Scan Context",
        "brisk": "BRISK",
        "brisk-cv": "BRISK (OpenCV)",
    }
    head = f"{'window':<10} {'mode':<8} {'near_m':>6}  " + "  ".join(f"{names[m]:<21}" for m in methods)
    if OSM_CONTEXT in {r.method for r in rows}:
        head += "  OSM Ctx"
    lines = [head, "-" * len(head)]
    for seq, a, b, mode, seed in keys:
        group = [r for r in rows if r.sequence == seq and r.mode == mode and r.seed == seed
                 and r.frames[0] >= a and r.frames[-1] <= b]  # fmt: skip
        by = {r.method: r for r in group if r.method != OSM_CONTEXT}
        near = next((r.near_m for r in by.values() if r.near_m is not None), None)
        label = f"{seq} f{a}-{b}" + ("" if seed is None else f" s{seed}")
        cells = "  ".join(f"{_cell(by[m]) if m in by else '':<21}" for m in methods)
        line = f"{label:<10} {mode:<8} {'-' if near is None else f'{near:.1f}':>6}  {cells}"
        osm = [r for r in group if r.method == OSM_CONTEXT]
        if osm:
            good = sum(r.position_error_m is not None and r.position_error_m <= 5.0 for r in osm)
            line += f"  {good}/{len(osm)} <5m"
        lines.append(line.rstrip())
    lines.append(
        "cell: true rank (- not in the top 10), A accepted / . refused, error of the implied pose, "
        "descriptor margin (share of bits, + = true nearest); near_m: detected junction to the "
        "nearest map intersection (no true answer beyond 5 m); OSM Ctx: frames localized within 5 m"
    )
    return "\n".join(lines)


@dataclass(frozen=True)
class WindowPair:
    """What a window's picture shows: its real LiDAR site, the true map site (the map
    intersection nearest the detected point, frame S_m in G) and the ground-truth pose
    ``T_G_Lc`` of the window's centre; ``distance_m`` from the detected point to that node."""

    spec: WindowSpec
    lidar: Site
    map_site: Site
    T_G_Lc: SE2
    distance_m: float


def window_pair(ws: WindowSite, bundle: accuracy.MapBundle, cfg: Config) -> WindowPair | None:
    """The :class:`WindowPair` of a window (drawn by :func:`interkey.viz.site_pair.render_site_pair`);
    None without a detection or map data."""
    from ..osm.imprint import MapImprinter

    site = ws.site
    if site is None or bundle.data is None:
        return None
    c = ws.gt_G[ws.query.window.centre]
    T_G_Lc = SE2(float(c[0]), float(c[1]), float(c[2]))
    detected_G = (T_G_Lc @ site.T_ref_S).apply(site.position)[0]
    imprinter = MapImprinter(bundle.data, cfg)
    xy = imprinter.graph.xy[imprinter.nodes]
    k = int(np.argmin(np.hypot(*(xy - detected_G).T)))
    map_site = imprinter.site(int(imprinter.nodes[k]))
    dist = float(np.hypot(*(xy[k] - detected_G)))
    return WindowPair(spec=ws.spec, lidar=site, map_site=map_site, T_G_Lc=T_G_Lc, distance_m=dist)


def sim_spread(records: Sequence[WindowRecord], mode: str) -> dict[tuple[str, str, str], dict[str, object]]:
    """Per (window label, method, mode) of the simulated records: Top-1 count over the seeds, and
    the mean and sample std of ``true_share`` and ``margin_share`` over the seeds that have them."""
    from .spread import mean_std

    groups: dict[tuple[str, str, str], list[WindowRecord]] = {}
    for r in records:
        if r.source == "sim" and r.mode == mode and r.method in METHODS:
            label = WindowSpec(r.sequence, r.frames).label
            groups.setdefault((label, r.method, mode), []).append(r)
    out: dict[tuple[str, str, str], dict[str, object]] = {}
    for key, rs in groups.items():
        true = [r.true_share for r in rs if r.true_share is not None]
        margin = [r.margin_share for r in rs if r.margin_share is not None]
        out[key] = {
            "seeds": len(rs),
            "top1": sum(r.true_rank == 1 for r in rs),
            "accepted": sum(r.accepted for r in rs),
            "true_share": mean_std(true) if true else None,
            "margin_share": mean_std(margin) if margin else None,
        }
    return out


def summary(records: Sequence[WindowRecord], *, seeds: Sequence[int], wall_s: float) -> dict[str, object]:
    """``real_windows.json``: every record (:data:`RECORD_KEYS`), the counts per mode and source,
    and the sim/real ratios per mode."""
    from .. import __version__
    from .accuracy import _git_commit

    modes = list(dict.fromkeys(r.mode for r in records))
    return {
        "label": "real KITTI scans, SemanticKITTI ground-truth labels; simulator at the same poses "
        "(calibrated world)",
        "version": __version__,
        "commit": _git_commit(),
        "seeds": list(seeds),
        "wall_s": round(wall_s, 1),
        "counts": {m: {s: counts(records, m, s) for s in ("real", "sim")} for m in modes},
        "sim_over_real": {m: sim_real_ratios(records, m) for m in modes},
        "records": [r.to_dict() for r in records],
    }


def render_ratios(summary: Mapping[str, object]) -> str:
    """The sim/real lines and the counts of :func:`summary`, plain text."""
    lines = []
    ratios = summary["sim_over_real"]
    assert isinstance(ratios, dict)
    for mode, by in ratios.items():
        lines.append(f"sim/real, {mode} (near real windows; the simulator's mean over its seeds):")
        for m, v in by.items():
            lines.append(
                f"  {m:<13} true share x{v['true_share_ratio']}, margin x{v['margin_ratio']} "
                f"(sim - real {v['margin_diff']:+.3f}) over {v['windows']} windows"
            )
    all_counts = summary["counts"]
    assert isinstance(all_counts, dict)
    for mode, by_source in all_counts.items():
        c = by_source["real"]
        lines.append(f"real scans, {mode}:")
        for m, v in c.items():
            if m != OSM_CONTEXT:
                lines.append(
                    f"  {m:<13} {v['top1']}/{v['near']} near windows at Top-1, {v['accepted_2m']} "
                    f"accepted within 2 m; {v['far_accepted']}/{v['far']} far windows accepted"
                )
    return "\n".join(lines)


def render_markdown(records: Sequence[WindowRecord], summary: Mapping[str, object]) -> str:
    """``real_windows.md``: the real table, the simulator's figures per window and method (mean ±
    std over the seeds), the sim/real ratios and the counts."""
    out = [
        "# Real KITTI windows",
        "",
        "Real KITTI scans with their SemanticKITTI ground-truth labels, each window of consecutive "
        "frames accumulated as one query (ground truth as odometry), against the OSM maps of the "
        "benchmark. Written by `interkey benchmark --real`.",
        "",
        "```",
        render_table(records),
        "```",
        "",
        f"## The simulator at the same poses (seeds {', '.join(map(str, summary['seeds']))})",  # type: ignore[arg-type]
        "",
        "| window | mode | method | Top-1 (seeds) | accepted | true share | margin |",
        "|---|---|---|---|---|---|---|",
    ]
    for mode in MODES:
        for (label, method, _), v in sim_spread(records, mode).items():
            true, margin = _pm(v["true_share"]), _pm(v["margin_share"])
            out.append(
                f"| {label} | {mode} | {method} | {v['top1']}/{v['seeds']} | {v['accepted']}/{v['seeds']} "
                f"| {true} | {margin} |"
            )
    out += ["", "```", render_ratios(summary), "```", ""]
    return "\n".join(out)


def _pm(ms: object) -> str:
    """``mean ± std`` of a :func:`~interkey.evaluation.spread.mean_std` pair (``–``: none)."""
    if ms is None:
        return "–"
    mean, std = ms  # type: ignore[misc]
    return f"{mean:+.3f}" if std is None else f"{mean:+.3f} ± {std:.3f}"
