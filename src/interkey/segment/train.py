"""Training and scoring the segmenter on labelled KITTI-layout scans (needs scikit-learn: the
``segment`` extra).

``python -m interkey.segment.train`` (``make segmenter``) trains on the real labelled scans of
``../shared/data/real_kitti`` and writes the model shipped in the package; the leave-one-sequence-out
evaluation (``benchmarks/segmenter_loso.py``) uses the same functions. Two kinds (``--kind``):

* ``trees`` (shipped): scikit-learn's ``HistGradientBoostingClassifier`` (360 trees) on points
  subsampled per scan with a probability that grows as the square root of the rarity of their
  class (poles and trunks are a few hundred points of a scan of 120 k);
* ``mlp``: a small ReLU network (scikit-learn's ``MLPRegressor``) distilled from those trees: fitted
  to their raw class scores on their training points and on more points drawn at random from the
  scans' fine voxels (what inference classifies). About 20x faster to evaluate than the trees
  (10x per scan), and 2-3 points of leave-one-sequence-out IoU below them on road, sidewalk and
  vegetation (``docs/studies/segmenter.md``); trained on the labels alone, the same network was
  3-5 points worse still.

A few minutes on 2 cores.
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
from .features import FEATURE_NAMES, representative_features, scan_features
from .model import (
    NetModel,
    Segmenter,
    TreeModel,
    export_sklearn,
    feature_tables,
    map_features,
    net_model,
    save_model,
    shipped_model_path,
)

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

STUDENT: dict[str, Any] = {
    "hidden": (64, 64),
    "extra_per_scan": 5000,
    "knots": 64,
    "table_size": 1024,
    "max_iter": 20,
    "alpha": 1e-4,
    "batch_size": 512,
    "learning_rate_init": 1e-3,
    "random_state": 0,
}
"""The student network: hidden layer widths, random fine-voxel points per scan added to the
teacher's training points, the quantiles and grid points of the feature tables
(:func:`~interkey.segment.model.feature_tables`; plain standardised features were 2.6 points of
mean IoU worse), and ``MLPRegressor``'s settings (chosen like :data:`PARAMS`)."""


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


def student_points(
    scans: Sequence[LabelledScan], per_scan: int = STUDENT["extra_per_scan"], *, seed: int = 1
) -> np.ndarray:
    """(M, F) float32 features of ``per_scan`` fine-voxel representatives drawn uniformly from
    each of ``scans`` (labels unused: the teacher scores them)."""
    rng = np.random.default_rng(seed)
    out = []
    for s in scans:
        points, _ = s.read()
        X, _, _ = representative_features(points)
        out.append(X[rng.choice(len(X), size=min(per_scan, len(X)), replace=False)])
    return np.concatenate(out) if out else np.zeros((0, len(FEATURE_NAMES)), np.float32)


def distil(
    teacher: Segmenter,
    X: np.ndarray,
    student: dict[str, Any] | None = None,
    meta: dict[str, Any] | None = None,
) -> NetModel:
    """A :class:`~interkey.segment.model.NetModel` fitted to the raw scores of ``teacher`` on
    (M, F) features ``X`` (least squares on the scores, centred per point and scaled by their
    spread: the softmax does not see a shift)."""
    try:
        from sklearn.neural_network import MLPRegressor
    except ImportError as exc:
        raise InterkeyError(
            "training the segmenter needs scikit-learn: pip install 'interkey[segment]'"
        ) from exc
    p = STUDENT | (student or {})
    target = teacher.scores(X).astype(np.float64)
    target -= target.mean(axis=1, keepdims=True)
    spread = float(target.std()) or 1.0
    tables = feature_tables(X, knots=p["knots"], size=p["table_size"])
    Z = map_features(np.ascontiguousarray(X, dtype=np.float32), *tables).astype(np.float64)
    mean, scale = Z.mean(axis=0), Z.std(axis=0) + 1e-6
    reg = MLPRegressor(
        hidden_layer_sizes=tuple(p["hidden"]),
        alpha=p["alpha"],
        batch_size=p["batch_size"],
        learning_rate_init=p["learning_rate_init"],
        max_iter=p["max_iter"],
        random_state=p["random_state"],
    )
    import warnings

    with warnings.catch_warnings():  # a fixed number of epochs, not to convergence, by design
        warnings.simplefilter("ignore")
        reg.fit((Z - mean) / scale, target / spread)
    return net_model(
        reg.coefs_, reg.intercepts_, tables=tables, mean=mean, scale=scale,
        class_ids=teacher.class_ids, meta=(meta or {}) | {"student": _jsonable(p)},
    )  # fmt: skip


def _jsonable(p: dict[str, Any]) -> dict[str, Any]:
    return {k: list(v) if isinstance(v, tuple) else v for k, v in p.items()}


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
    student: dict[str, Any] | None = None,
    kind: str = "trees",
    meta: dict[str, Any] | None = None,
) -> tuple[Segmenter, TreeModel]:
    """The model of ``kind`` (``"trees"``: the boosted trees; ``"mlp"``: the network distilled
    from them) and the exported trees, trained on ``scans``."""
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
    teacher = export_sklearn(clf, CLASS_IDS, (meta or {}) | info)
    if kind == "trees":
        return teacher, teacher
    if kind != "mlp":
        raise ValueError(f"unknown model kind {kind!r}")
    p = STUDENT | (student or {})
    XS = np.concatenate([X, student_points(scans, p["extra_per_scan"])])
    t0 = time.perf_counter()
    model = distil(teacher, XS, p, meta=teacher.meta | {"student_points": len(XS)})
    model.meta["student_fit_s"] = round(time.perf_counter() - t0, 1)
    return model, teacher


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


def score(model: Segmenter, scans: Sequence[LabelledScan]) -> Confusion:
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
    parser.add_argument(
        "--kind", choices=("trees", "mlp"), default="trees", help="the trees (shipped) or the network"
    )
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    scans = labelled_scans(args.data, args.sequences.split(","))
    meta = {
        "model": "interkey segmenter ("
        + (
            "a small ReLU network over geometric features, distilled from gradient-boosted trees)"
            if args.kind == "mlp"
            else "gradient-boosted trees over geometric features)"
        ),
        "training_data": "KITTI odometry scans (velodyne) with SemanticKITTI labels, "
        f"real_kitti sequences {args.sequences} frames with labels",
        "script": "src/interkey/segment/train.py (make segmenter)",
        "commit": git_commit(Path(__file__).resolve().parents[3]),
        "licence": "CC BY-NC-SA 4.0 (derived from KITTI and SemanticKITTI); see LICENSE-segmenter.txt",
    }
    model, _ = train(scans, kind=args.kind, meta=meta)
    save_model(model, args.out)
    log.info("wrote %s: %s, %.2f MB", args.out, model.summary(), args.out.stat().st_size / 1e6)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
