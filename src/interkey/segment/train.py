"""Training and scoring the segmenter on labelled KITTI-layout scans (needs scikit-learn: the
``segment`` extra).

``python -m interkey.segment.train`` (``make segmenter``) trains on the real labelled scans of
``../shared/data/real_kitti`` and writes the model shipped in the package; the leave-one-sequence-out
evaluation (``benchmarks/segmenter_loso.py``) uses the same functions. Points are subsampled per
scan with a probability that grows as the square root of the rarity of their class (poles and
trunks are a few hundred points of a scan of 120 k), so that training takes minutes on 2 cores.
"""

from __future__ import annotations

import argparse
import logging
import subprocess
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InterkeyError
from ..formats import kitti as kf
from .classes import CLASS_IDS, CLASS_NAMES, class_index
from .features import scan_features
from .model import TreeModel, export_sklearn, save_model, shipped_model_path

log = logging.getLogger(__name__)

SEQUENCES = ("00", "02", "05", "06", "08")
"""The sequences of ``real_kitti`` with labelled scans (frames 0-9 each)."""

POINTS_PER_SCAN = 4000
"""Training points drawn from each scan."""

PARAMS: dict[str, Any] = {
    "max_iter": 30,
    "learning_rate": 0.15,
    "max_leaf_nodes": 31,
    "min_samples_leaf": 40,
    "l2_regularization": 1.0,
    "early_stopping": False,
    "random_state": 0,
}
"""Hyper-parameters of the HistGradientBoostingClassifier (chosen on the LOSO folds' mean IoU of
road, building, sidewalk and vegetation, and the inference time per scan)."""


@dataclass(frozen=True)
class LabelledScan:
    """One scan with its labels: ``folder`` (a KITTI-layout sequence) and frame ``k``."""

    folder: Path
    k: int

    @property
    def sequence(self) -> str:
        return self.folder.name

    def read(self) -> tuple[np.ndarray, np.ndarray]:
        """(N, 4) float32 points and (N,) int16 class indices (-1: ignored)."""
        points = kf.read_points(self.folder / kf.VELODYNE_DIR / kf.scan_file(self.k))
        labels = kf.read_labels(self.folder / kf.LABELS_DIR / kf.label_file(self.k))
        if len(labels) != len(points):
            raise InterkeyError(
                f"{self.folder}: frame {self.k} has {len(points)} points, {len(labels)} labels"
            )
        return points, class_index(labels)


def labelled_scans(root: Path, sequences: Sequence[str]) -> list[LabelledScan]:
    """Every frame of ``root/SEQ`` (for each of ``sequences``) with both a scan and labels."""
    out = []
    for s in sequences:
        folder = root / s
        scans = {int(p.stem) for p in (folder / kf.VELODYNE_DIR).glob("*.bin") if p.stem.isdigit()}
        labels = {int(p.stem) for p in (folder / kf.LABELS_DIR).glob("*.label") if p.stem.isdigit()}
        frames = sorted(scans & labels)
        if not frames:
            raise InterkeyError(f"{folder}: no frame with both velodyne/*.bin and labels/*.label")
        out += [LabelledScan(folder, k) for k in frames]
    return out


def sample(labels: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """Indices of ``n`` points (fewer where there are fewer) of the labelled ones (>= 0) of (N,)
    class indices, each drawn with probability proportional to 1 / sqrt(its class's count)."""
    ok = np.flatnonzero(labels >= 0)
    if len(ok) <= n:
        return ok
    counts = np.bincount(labels[ok], minlength=len(CLASS_IDS)).astype(np.float64)
    w = (1.0 / np.sqrt(np.maximum(counts, 1.0)))[labels[ok]]
    return np.sort(rng.choice(ok, size=n, replace=False, p=w / w.sum()))


def training_set(
    scans: Sequence[LabelledScan], *, points_per_scan: int = POINTS_PER_SCAN, seed: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    """(M, F) float32 features and (M,) int16 class indices drawn from ``scans``."""
    rng = np.random.default_rng(seed)
    X, y = [], []
    for s in scans:
        points, labels = s.read()
        idx = sample(labels, points_per_scan, rng)
        X.append(scan_features(points)[idx])
        y.append(labels[idx])
    return np.concatenate(X), np.concatenate(y)


def fit(X: np.ndarray, y: np.ndarray, params: dict[str, Any] | None = None) -> Any:
    """A fitted HistGradientBoostingClassifier of features ``X`` and class indices ``y``."""
    try:
        from sklearn.ensemble import HistGradientBoostingClassifier
    except ImportError as exc:
        raise InterkeyError(
            "training the segmenter needs scikit-learn: pip install 'interkey[segment]'"
        ) from exc
    clf = HistGradientBoostingClassifier(**(params or PARAMS))
    return clf.fit(X, y)


def train(
    scans: Sequence[LabelledScan],
    *,
    points_per_scan: int = POINTS_PER_SCAN,
    params: dict[str, Any] | None = None,
    meta: dict[str, Any] | None = None,
) -> tuple[TreeModel, Any]:
    """The exported model and the fitted library classifier, trained on ``scans``."""
    X, y = training_set(scans, points_per_scan=points_per_scan)
    t0 = time.perf_counter()
    clf = fit(X, y, params)
    info = {
        "training_points": len(y),
        "training_scans": len(scans),
        "sequences": sorted({s.sequence for s in scans}),
        "params": params or PARAMS,
        "fit_s": round(time.perf_counter() - t0, 1),
    }
    return export_sklearn(clf, CLASS_IDS, (meta or {}) | info), clf


@dataclass
class Confusion:
    """(C, C) int64 counts: row = true class index, column = predicted."""

    counts: np.ndarray

    @classmethod
    def empty(cls) -> Confusion:
        return cls(np.zeros((len(CLASS_IDS), len(CLASS_IDS)), dtype=np.int64))

    def add(self, true: np.ndarray, predicted: np.ndarray) -> None:
        """Count the labelled points (true >= 0) of (N,) class indices."""
        ok = true >= 0
        c = len(CLASS_IDS)
        self.counts += np.bincount(true[ok] * c + predicted[ok], minlength=c * c).reshape(c, c)

    def iou(self) -> dict[str, float | None]:
        """Per class name: intersection over union, percent (None: the class is absent from both
        the truth and the prediction)."""
        tp = np.diag(self.counts).astype(np.float64)
        union = self.counts.sum(0) + self.counts.sum(1) - tp
        return {
            n: (round(100.0 * t / u, 1) if u else None)
            for n, t, u in zip(CLASS_NAMES, tp, union, strict=True)
        }


def score(model: TreeModel, scans: Sequence[LabelledScan]) -> Confusion:
    """The confusion of ``model`` over every labelled point of ``scans``."""
    conf = Confusion.empty()
    for s in scans:
        points, labels = s.read()
        conf.add(labels, model.scan_class_index(points))
    return conf


def git_commit(repo: Path) -> str | None:
    """The commit of the working tree at ``repo`` (None outside git), ``+dirty`` when changed."""

    def git(*args: str) -> str:
        run = subprocess.run(
            ["git", "-C", str(repo), *args], capture_output=True, text=True, check=True, timeout=10
        )
        return run.stdout.strip()

    try:
        head, dirty = git("rev-parse", "HEAD"), git("status", "--porcelain", "--untracked-files=no")
    except (OSError, subprocess.SubprocessError):
        return None
    return head + ("+dirty" if dirty else "")


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m interkey.segment.train``: train on every labelled scan and write the model."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", type=Path, default=Path("../shared/data/real_kitti/sequences"))
    parser.add_argument("--sequences", default=",".join(SEQUENCES))
    parser.add_argument("-o", "--out", type=Path, default=shipped_model_path())
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    scans = labelled_scans(args.data, args.sequences.split(","))
    meta = {
        "model": "interkey segmenter (gradient-boosted trees over geometric features)",
        "training_data": "KITTI odometry scans (velodyne) with SemanticKITTI labels, "
        f"real_kitti sequences {args.sequences} frames with labels",
        "script": "src/interkey/segment/train.py (make segmenter)",
        "commit": git_commit(Path(__file__).resolve().parents[3]),
        "licence": "CC BY-NC-SA 4.0 (derived from KITTI and SemanticKITTI); see LICENSE-segmenter.txt",
    }
    model, _ = train(scans, meta=meta)
    save_model(model, args.out)
    log.info("wrote %s: %d trees, %d nodes, %.1f MB", args.out, model.n_trees, len(model.feature),
             args.out.stat().st_size / 1e6)  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
