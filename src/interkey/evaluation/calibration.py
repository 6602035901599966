"""One rule for every method's decision threshold (``interkey calibrate-thresholds``).

InterKey's tau^h = 50 (of 288 bits) is the paper's. Scan Context's descriptor has 480 bits and
BRISK's 512, and their distances spread differently, so the same 50 bits would be a far stricter
test for them. The rule: on calibration drives that are not part of the benchmark (random routes
through procedural towns, each with its own seed, ``--seed`` onwards), every method describes
the same detected sites; InterKey's Top-1 precision at tau^h is the target, and each other
method's threshold is the largest distance at which its own Top-1 precision is not
significantly below that target (:func:`threshold_at_precision`: the one-sided 95 % Wilson upper
bound of the precision over the matches accepted reaches the target): every method then accepts
matches that are right as often as InterKey's are, to within what the drives can tell. The
tolerance matters where a precision curve is flat: Scan Context's lies between 0.62 and 0.69 from
49 to 74 bits, so the point rule (``z = 0``) moved its threshold from 59 to 49 bits, a third of
the acceptances, for a 0.6-point change of the target -- less than one standard error. The
thresholds found are stored as the defaults of ``match.scan_context_threshold`` and
``match.brisk_threshold``; ``docs/evaluation.md`` gives the run that set them.
"""

from __future__ import annotations

import math
import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..config import Config
from ..datasets.sim import SimulatedSequence
from ..errors import InterkeyError
from ..methods import METHODS, decision_threshold, descriptor_bits
from ..osm.read import read_map
from ..progress import ProgressFn
from ..sim.town import write_town
from . import metrics
from .accuracy import MethodRun, benchmark_sequence, prepare_map, with_seed

ANCHOR = "interkey"
"""The method whose threshold (the paper's tau^h) sets the target precision."""

CONFIDENCE_Z = 1.645
"""The standard normal quantile of the one-sided 95 % bound of :func:`threshold_at_precision`."""


@dataclass(frozen=True)
class Top1:
    """The Top-1 candidates of one method's queries: ``distance`` (Q,) float64 (NaN: none) and
    ``true`` (Q,) bool (eq. 9)."""

    distance: np.ndarray
    true: np.ndarray

    @staticmethod
    def concat(parts: Sequence[Top1]) -> Top1:
        return Top1(
            distance=np.concatenate([p.distance for p in parts]) if parts else np.zeros(0),
            true=np.concatenate([p.true for p in parts]) if parts else np.zeros(0, bool),
        )


def calibration_drive(
    seed: int,
    *,
    length_m: float,
    cfg: Config,
    methods: Sequence[str] = METHODS,
    progress: ProgressFn | None = None,
) -> dict[str, MethodRun]:
    """One calibration drive: the procedural town of ``seed``, a random route of ``length_m``
    metres through it, the simulator seeded by ``seed``; every method on the same sites. A
    module-level function, so that workers can run it."""
    seeded = with_seed(cfg, seed)
    with tempfile.TemporaryDirectory(prefix="interkey-calibration-") as tmp:
        data = read_map(write_town(Path(tmp) / f"town{seed}.osm", seed=seed))
    bundle = prepare_map(data, seeded, methods)
    seq = SimulatedSequence.random(data, length_m, seeded.sim, name=f"town{seed}")
    return benchmark_sequence(seq, bundle, seeded, progress=progress)


def top1_of(run: MethodRun) -> Top1:
    """The Top-1 distances and truth of one method's run."""
    ev = run.evaluation
    return Top1(distance=np.asarray(ev.top1_distance, float), true=np.asarray(ev.top1_true, bool))


def precision_at(top1: Top1, threshold: float) -> float:
    """Top-1 precision when matches at or below ``threshold`` are accepted (NaN: none is)."""
    accepted = np.isfinite(top1.distance) & (top1.distance <= threshold)
    return float(top1.true[accepted].mean()) if accepted.any() else math.nan


def wilson_upper(precision: np.ndarray, n: np.ndarray, z: float) -> np.ndarray:
    """The upper end of the Wilson score interval of a proportion ``precision`` (fraction in
    [0, 1]) observed over ``n`` >= 1 trials, at standard normal quantile ``z`` (one-sided: 1.645
    for 95 %); ``z = 0`` returns ``precision``. Arrays broadcast; the result is in [0, 1]."""
    p = np.asarray(precision, dtype=float)
    n = np.asarray(n, dtype=float)
    z2 = z * z
    centre = p + z2 / (2.0 * n)
    half = z * np.sqrt(p * (1.0 - p) / n + z2 / (4.0 * n * n))
    return np.minimum((centre + half) / (1.0 + z2 / n), 1.0)


def threshold_at_precision(top1: Top1, precision: float, *, z: float = CONFIDENCE_Z) -> int | None:
    """The largest Top-1 distance t at which the precision of accepting ``d <= t`` is not
    significantly below ``precision``: its :func:`wilson_upper` bound at ``z`` over the matches
    accepted is at least ``precision`` (``z = 0``: the precision itself is). The operating point
    with the most accepted matches at that precision (recall grows with t). ``None`` when the
    precision itself reaches ``precision`` at no threshold: the tolerance is for the sampling
    error of a curve that does reach the target, not a licence for one that never does (a
    method wrong on its closest match would otherwise qualify on that one match)."""
    curve = metrics.precision_recall(top1.distance, top1.true)
    if not np.any(curve.precision >= precision - 1e-12):
        return None
    d = np.asarray(top1.distance, dtype=float)
    accepted = np.searchsorted(np.sort(d[np.isfinite(d)]), curve.thresholds, side="right")
    upper = wilson_upper(curve.precision, accepted, z)
    ok = np.flatnonzero(upper >= precision - 1e-12)
    return int(curve.thresholds[ok[-1]]) if len(ok) else None


@dataclass(frozen=True)
class MethodCalibration:
    """What the rule gave one method: ``threshold`` (None: no threshold reaches the target) of
    ``bits``, the Top-1 ``precision`` there, ``accepted`` (share of queries accepted),
    ``recall`` (share of the true Top-1 matches accepted), ``queries`` and ``top1`` (Recall@Top1)."""

    method: str
    threshold: int | None
    bits: int
    precision: float
    accepted: float
    recall: float
    queries: int
    top1: float


def calibrate(
    top1_by_method: Mapping[str, Top1],
    cfg: Config,
    *,
    target: float | None = None,
    z: float = CONFIDENCE_Z,
) -> tuple[float, dict[str, MethodCalibration]]:
    """The target precision (``target``, default InterKey's at its ``match.threshold``) and each
    method's calibration at tolerance ``z`` (:func:`threshold_at_precision`); InterKey keeps the
    paper's tau^h."""
    if target is None:
        if ANCHOR not in top1_by_method:
            raise InterkeyError(
                "the target precision is InterKey's: calibrate with interkey among the methods"
            )
        target = precision_at(top1_by_method[ANCHOR], cfg.match.threshold)
    if not math.isfinite(target):
        raise InterkeyError("the calibration drives gave no accepted InterKey match: drive longer")
    out = {}
    for m, t1 in top1_by_method.items():
        tau = decision_threshold(m, cfg.match) if m == ANCHOR else threshold_at_precision(t1, target, z=z)
        accepted = np.isfinite(t1.distance) & (t1.distance <= (tau if tau is not None else -1))
        n_true = int(t1.true.sum())
        out[m] = MethodCalibration(
            method=m,
            threshold=tau,
            bits=descriptor_bits(m, cfg),
            precision=precision_at(t1, tau) if tau is not None else math.nan,
            accepted=float(accepted.mean()) if len(accepted) else math.nan,
            recall=float((accepted & t1.true).sum() / n_true) if n_true else math.nan,
            queries=len(t1.distance),
            top1=float(t1.true.mean()) if len(t1.true) else math.nan,
        )
    return float(target), out


__all__ = [
    "ANCHOR",
    "CONFIDENCE_Z",
    "MethodCalibration",
    "Top1",
    "calibrate",
    "calibration_drive",
    "precision_at",
    "threshold_at_precision",
    "top1_of",
    "wilson_upper",
]
