"""The per-point classifier: gradient-boosted trees stored as plain arrays, evaluated by numba.

The model is trained with scikit-learn's :class:`~sklearn.ensemble.HistGradientBoostingClassifier`
(:mod:`interkey.segment.train`), and its trees are exported (:func:`export_sklearn`) to one
``.npz`` file of flat node arrays beside a ``.json`` manifest (format version, feature names,
class ids, the file's SHA-256, provenance). Inference (:meth:`TreeModel.predict`) needs neither
scikit-learn nor pickles: one numba loop over points and trees, exactly the library's decision
(a node sends ``x <= threshold`` left; the thresholds are stored as the largest float32 not above
the library's float64 threshold, so float32 features split exactly as they do there).

The model shipped in the package (:func:`shipped_model`) lives in ``interkey/segment/data/``
with its own licence notice: it is derived from KITTI scans and SemanticKITTI labels (CC BY-NC-SA
4.0), unlike the MIT code. A file that is missing, truncated, of another format version or whose
checksum does not match is refused with one :class:`~interkey.errors.InputFileError` naming it.
"""

from __future__ import annotations

import hashlib
import json
import logging
import zipfile
from dataclasses import dataclass
from functools import cache
from importlib import resources
from pathlib import Path
from typing import Any

import numba as nb
import numpy as np

from ..errors import InputFileError
from .features import FEATURE_NAMES, representatives, scan_features

log = logging.getLogger(__name__)

FORMAT_VERSION = 1
"""Version of the model files' layout; a file of another version is refused."""

MODEL_NAME = "segmenter"
"""Stem of the shipped model's files (``segmenter.npz``, ``segmenter.json``)."""

_ARRAYS = ("feature", "threshold", "left", "right", "value", "missing_left", "tree_offset",
           "tree_class", "baseline")  # fmt: skip


@dataclass(frozen=True)
class TreeModel:
    """Boosted trees of a C-class model over F features, as flat arrays (T trees, K nodes).

    * ``feature`` -- (K,) int16 feature index of each node, -1 at a leaf.
    * ``threshold`` -- (K,) float32: ``x <= threshold`` goes ``left``, else ``right``.
    * ``left``, ``right`` -- (K,) int32 absolute node indices of the children.
    * ``value`` -- (K,) float32 raw score a leaf adds to its tree's class.
    * ``missing_left`` -- (K,) bool: a NaN feature goes left.
    * ``tree_offset`` -- (T,) int32 root node of each tree; ``tree_class`` -- (T,) int16 its class.
    * ``baseline`` -- (C,) float32 initial raw score of each class.
    * ``class_ids`` -- (C,) uint32 SemanticKITTI raw id of each class.
    * ``meta`` -- the manifest (provenance, feature names, ...).
    """

    feature: np.ndarray
    threshold: np.ndarray
    left: np.ndarray
    right: np.ndarray
    value: np.ndarray
    missing_left: np.ndarray
    tree_offset: np.ndarray
    tree_class: np.ndarray
    baseline: np.ndarray
    class_ids: np.ndarray
    meta: dict[str, Any]

    @property
    def n_trees(self) -> int:
        return len(self.tree_offset)

    def _nodes(self) -> tuple[np.ndarray, ...]:
        return (self.feature, self.threshold, self.left, self.right, self.value, self.missing_left,
                self.tree_offset, self.tree_class, self.baseline)  # fmt: skip

    def scores(self, X: np.ndarray) -> np.ndarray:
        """(N, C) float32 raw scores (log-odds before the softmax) of (N, F) features."""
        return _scores(np.ascontiguousarray(X, dtype=np.float32), *self._nodes())

    def predict_index(self, X: np.ndarray) -> np.ndarray:
        """(N,) int16 class index (best raw score) of (N, F) features."""
        return np.argmax(self.scores(X), axis=1).astype(np.int16)

    def predict(self, X: np.ndarray) -> np.ndarray:
        """(N,) uint32 SemanticKITTI raw ids of (N, F) features."""
        return self.class_ids[self.predict_index(X)]

    def label_scan(self, points: np.ndarray) -> np.ndarray:
        """(N,) uint32 SemanticKITTI labels (raw semantic id, instance 0) of one scan's (N, 4)
        float32 points (frame L, metres; remission)."""
        if len(points) == 0:
            return np.zeros(0, dtype=np.uint32)
        return self.class_ids[self.scan_class_index(points)]

    def scan_class_index(self, points: np.ndarray) -> np.ndarray:
        """(N,) int16 class index of each point of a scan: one prediction per 0.2 m voxel
        (:func:`~interkey.segment.features.representatives`), spread to the voxel's points."""
        X = scan_features(points)
        first, inverse = representatives(points)
        return self.predict_index(X[first])[inverse]


@nb.njit(cache=True, inline="always")
def _leaf(x, node, feature, threshold, left, right, missing_left):  # pragma: no cover - numba
    while feature[node] >= 0:
        v = x[feature[node]]
        go_left = v <= threshold[node] or (np.isnan(v) and missing_left[node])
        node = left[node] if go_left else right[node]
    return node


@nb.njit(cache=True)
def _scores(
    X, feature, threshold, left, right, value, missing_left, offset, tclass, base
):  # pragma: no cover
    n = X.shape[0]
    out = np.empty((n, len(base)), dtype=np.float32)
    for i in range(n):
        s = base.copy()
        for t in range(len(offset)):
            s[tclass[t]] += value[_leaf(X[i], offset[t], feature, threshold, left, right, missing_left)]
        out[i] = s
    return out


# ---------------------------------------------------------------------------------------------
# Export from scikit-learn
# ---------------------------------------------------------------------------------------------


def float32_at_most(t: np.ndarray) -> np.ndarray:
    """(K,) float32: the largest float32 not above each float64 threshold, so that for a float32
    ``x``, ``x <= result`` exactly when ``x <= t``."""
    t = np.asarray(t, dtype=np.float64)
    f = t.astype(np.float32)
    above = f.astype(np.float64) > t
    f[above] = np.nextafter(f[above], np.float32(-np.inf))
    return f


def export_sklearn(clf: Any, class_ids: np.ndarray, meta: dict[str, Any]) -> TreeModel:
    """A :class:`TreeModel` of a fitted :class:`~sklearn.ensemble.HistGradientBoostingClassifier`
    (numeric features, no categorical ones) whose ``classes_`` are class indices into
    ``class_ids``."""
    feature, threshold, left, right, value, missing = [], [], [], [], [], []
    offset, tclass = [], []
    n_nodes = 0
    classes = np.asarray(clf.classes_)
    per_iter = clf._predictors  # list over iterations of one predictor per class
    for trees in per_iter:
        for c, tree in enumerate(trees):
            nodes = tree.nodes
            if np.any(nodes["is_categorical"]):
                raise ValueError("categorical splits are not supported by the exported evaluator")
            leaf = nodes["is_leaf"].astype(bool)
            feature.append(np.where(leaf, -1, nodes["feature_idx"]).astype(np.int16))
            threshold.append(float32_at_most(nodes["num_threshold"]))
            left.append((nodes["left"] + n_nodes).astype(np.int32))
            right.append((nodes["right"] + n_nodes).astype(np.int32))
            value.append(np.where(leaf, nodes["value"], 0.0).astype(np.float32))
            missing.append(nodes["missing_go_to_left"].astype(bool))
            offset.append(n_nodes)
            tclass.append(c if len(trees) > 1 else 1)
            n_nodes += len(nodes)
    base = np.asarray(clf._baseline_prediction, dtype=np.float64).ravel()
    if len(per_iter[0]) == 1:  # binary: one tree per iteration scores class 1 against 0
        base = np.array([0.0, base[0]])
    return TreeModel(
        feature=np.concatenate(feature),
        threshold=np.concatenate(threshold),
        left=np.concatenate(left),
        right=np.concatenate(right),
        value=np.concatenate(value),
        missing_left=np.concatenate(missing),
        tree_offset=np.array(offset, dtype=np.int32),
        tree_class=np.array(tclass, dtype=np.int16),
        baseline=base.astype(np.float32),
        class_ids=np.asarray(class_ids, dtype=np.uint32)[classes],
        meta=dict(meta),
    )


# ---------------------------------------------------------------------------------------------
# Files
# ---------------------------------------------------------------------------------------------


def manifest_path(npz: Path) -> Path:
    """The manifest beside a model file: ``NAME.json`` for ``NAME.npz``."""
    return npz.with_suffix(".json")


def sha256(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def save_model(model: TreeModel, npz: Path) -> None:
    """Write ``npz`` and its manifest (with the SHA-256 of ``npz``), each atomically."""
    import io

    from ..fileio import atomic_write_bytes, atomic_write_text

    buf = io.BytesIO()
    np.savez_compressed(buf, **{k: getattr(model, k) for k in _ARRAYS}, class_ids=model.class_ids)
    atomic_write_bytes(npz, buf.getvalue())
    meta = dict(model.meta)
    meta |= {
        "format_version": FORMAT_VERSION,
        "features": list(FEATURE_NAMES),
        "class_ids": [int(c) for c in model.class_ids],
        "trees": model.n_trees,
        "nodes": len(model.feature),
        "sha256": sha256(npz),
    }
    atomic_write_text(manifest_path(npz), json.dumps(meta, indent=1) + "\n")


def load_model(npz: str | Path) -> TreeModel:
    """The model of ``npz`` and its manifest; :class:`InputFileError` naming the file when either
    is missing, unreadable, of another format version or feature set, or fails its checksum."""
    npz = Path(npz)
    man = manifest_path(npz)
    if not npz.is_file():
        raise InputFileError(npz, "segmentation model file not found")
    if not man.is_file():
        raise InputFileError(man, f"manifest of the segmentation model {npz.name} not found")
    try:
        meta = json.loads(man.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputFileError(man, f"not a readable model manifest ({exc})") from exc
    if not isinstance(meta, dict):
        raise InputFileError(man, "not a model manifest (a JSON object)")
    version = meta.get("format_version")
    if version != FORMAT_VERSION:
        raise InputFileError(
            man,
            f"segmentation model of format version {version!r}; this interkey reads version {FORMAT_VERSION}",
        )
    if meta.get("features") != list(FEATURE_NAMES):
        raise InputFileError(man, "segmentation model made for other features than this interkey computes")
    digest = sha256(npz)
    if meta.get("sha256") != digest:
        raise InputFileError(npz, "segmentation model does not match its checksum (truncated or altered)")
    try:
        with np.load(npz, allow_pickle=False) as z:
            arrays = {k: z[k] for k in (*_ARRAYS, "class_ids")}
    except (OSError, ValueError, KeyError, zipfile.BadZipFile) as exc:
        raise InputFileError(npz, f"not a readable segmentation model ({exc})") from exc
    _check_arrays(npz, arrays)
    return TreeModel(**arrays, meta=meta)


def _check_arrays(npz: Path, a: dict[str, np.ndarray]) -> None:
    """Refuse node arrays that would make the evaluator read out of bounds."""
    k = len(a["feature"])
    same = all(len(a[n]) == k for n in ("threshold", "left", "right", "value", "missing_left"))
    c = len(a["baseline"])
    ok = (
        same
        and len(a["tree_offset"]) == len(a["tree_class"])
        and len(a["class_ids"]) == c
        and (k == 0 or (a["feature"].max() < len(FEATURE_NAMES)))
        and np.all((a["left"] >= 0) & (a["left"] < k) & (a["right"] >= 0) & (a["right"] < k))
        and np.all((a["tree_offset"] >= 0) & (a["tree_offset"] < max(k, 1)))
        and np.all((a["tree_class"] >= 0) & (a["tree_class"] < c))
    )
    # A child index not above its parent's would loop forever.
    inner = np.flatnonzero(a["feature"] >= 0)
    if not ok or np.any(a["left"][inner] <= inner) or np.any(a["right"][inner] <= inner):
        raise InputFileError(npz, "segmentation model arrays are inconsistent (corrupt file)")
    casts = {"feature": np.int16, "threshold": np.float32, "left": np.int32, "right": np.int32,
             "value": np.float32, "missing_left": np.bool_, "tree_offset": np.int32,
             "tree_class": np.int16, "baseline": np.float32, "class_ids": np.uint32}  # fmt: skip
    for name, dtype in casts.items():
        a[name] = np.ascontiguousarray(a[name], dtype=dtype)


def shipped_model_path() -> Path:
    """The model file shipped in the package (``interkey/segment/data/segmenter.npz``)."""
    return Path(str(resources.files("interkey.segment") / "data" / f"{MODEL_NAME}.npz"))


@cache
def cached_model(path: str) -> TreeModel:
    """:func:`load_model`, once per path and process."""
    return load_model(path)


def shipped_model() -> TreeModel:
    """The shipped model (loaded once); see :func:`shipped_model_path`."""
    return cached_model(str(shipped_model_path()))
