"""The per-point classifier, stored as plain arrays: boosted trees (shipped) or a small network.

Two kinds of model share one file layout (``.npz`` of arrays beside a ``.json`` manifest: format
version, kind, feature names, class ids, the file's SHA-256, provenance) and one interface
(:class:`Segmenter`); inference needs neither scikit-learn nor pickles:

* :class:`TreeModel` (kind ``"trees"``, shipped) -- scikit-learn's
  :class:`~sklearn.ensemble.HistGradientBoostingClassifier` exported (:func:`export_sklearn`) to
  flat node arrays, evaluated by one numba loop over points and trees, exactly the library's
  decision (a node sends ``x <= threshold`` left; the thresholds are stored as the largest float32
  not above the library's float64 threshold, so float32 features split exactly as they do there).
* :class:`NetModel` (kind ``"mlp"``) -- a ReLU network over the features mapped to their
  quantiles (a table per feature), float32 matrix products in numpy, distilled from the trees
  (:mod:`interkey.segment.train`): a scan in about 65 ms instead of about 425 ms, as accurate
  held out on average but 1.2 points lower on vegetation (``docs/studies/segmenter.md``).

The model shipped in the package (:func:`shipped_model`) lives in ``interkey/segment/data/``
with its own licence notice: it is derived from KITTI scans and SemanticKITTI labels (CC BY-NC-SA
4.0), unlike the MIT code. A file that is missing, truncated, of another format version or kind,
or whose checksum does not match is refused with one :class:`~interkey.errors.InputFileError`
naming it.
"""

from __future__ import annotations

import hashlib
import json
import logging
import zipfile
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cache
from importlib import resources
from pathlib import Path
from typing import Any

import numba as nb
import numpy as np

from ..errors import InputFileError
from .features import FEATURE_NAMES, context_ids, representative_features

log = logging.getLogger(__name__)

FORMAT_VERSION = 2
"""Version of the model files' layout (2: the manifest names the kind); another is refused."""

KINDS = ("mlp", "trees")
"""The kinds of model a file may hold (the manifest's ``kind``)."""

MODEL_NAME = "segmenter"
"""Stem of the shipped model's files (``segmenter.npz``, ``segmenter.json``)."""

CONTEXT_M = 1.5
"""Edge of the context voxels, metres. A fine voxel's class probabilities are mixed with the
point-weighted mean of those of every fine voxel in its context voxel before the best class is
taken: a vote of the neighbourhood, as RangeNet++'s k-nearest-neighbour post-processing is one
(leave-one-sequence-out, mean of road, sidewalk, building and vegetation IoU: 49.7 without,
50.6 / 51.4 / 51.7 with 0.5 / 1 / 1.5 m; ``docs/studies/segmenter.md``)."""

CONTEXT_MIX = 0.5
"""Share of the context voxel's mean in the mixed probabilities (the rest is the voxel's own)."""

_ARRAYS = ("feature", "threshold", "left", "right", "value", "missing_left", "tree_offset",
           "tree_class", "baseline")  # fmt: skip


class Segmenter:
    """What both kinds of model do: (N, F) float32 features (:data:`FEATURE_NAMES`) to (N, C)
    raw class scores, and from there labels of a scan. ``class_ids`` -- (C,) uint32 SemanticKITTI
    raw id of each class; ``meta`` -- the manifest (provenance, feature names, ...)."""

    kind: str = ""
    class_ids: np.ndarray
    meta: dict[str, Any]

    def scores(self, X: np.ndarray) -> np.ndarray:
        """(N, C) float32 raw scores (log-odds before the softmax) of (N, F) features."""
        raise NotImplementedError

    def arrays(self) -> dict[str, np.ndarray]:
        """The arrays of the model file, by name."""
        raise NotImplementedError

    def summary(self) -> dict[str, Any]:
        """Size figures for the manifest."""
        raise NotImplementedError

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
        """(N,) int16 class index of each point of a scan: one prediction per 0.25 m voxel
        (:func:`~interkey.segment.features.representative_features`), voted with its context
        voxel (:func:`context_index`), spread to its points."""
        X, first, inverse = representative_features(points)
        return self.voxel_class_index(points, X, first, inverse)[inverse]

    def voxel_class_index(
        self, points: np.ndarray, X: np.ndarray, first: np.ndarray, inverse: np.ndarray
    ) -> np.ndarray:
        """(V,) int16 class of each fine voxel of a scan's (N, 3+) points, from the
        ``(X, first, inverse)`` of :func:`~interkey.segment.features.representative_features`:
        the model's scores voted with the context voxels (:func:`context_index`)."""
        if len(X) == 0:
            return np.zeros(0, dtype=np.int16)
        weight = np.bincount(inverse, minlength=len(first))
        return context_index(self.scores(X), np.asarray(points)[first, :3], weight)


def context_index(
    scores: np.ndarray, xyz: np.ndarray, weight: np.ndarray, edge: float = CONTEXT_M,
    mix: float = CONTEXT_MIX,
) -> np.ndarray:  # fmt: skip
    """(V,) int16 best class of V fine voxels after the vote of their context: (V, C) raw scores
    to probabilities (softmax), each mixed (``mix``) with the ``weight``-weighted ((V,) points per
    fine voxel) mean probability over the fine voxels whose representative point ((V, 3) metres,
    frame L) lies in the same ``edge`` voxel."""
    z = scores - scores.max(axis=1, keepdims=True)
    prob = np.exp(z)
    prob /= prob.sum(axis=1, keepdims=True)
    ids, n = context_ids(xyz, edge)
    w = weight.astype(np.float64)
    mass = np.maximum(np.bincount(ids, weights=w, minlength=n), 1e-12)
    mixed = (1.0 - mix) * prob
    for c in range(prob.shape[1]):
        mixed[:, c] += mix * (np.bincount(ids, weights=w * prob[:, c], minlength=n) / mass)[ids]
    return np.argmax(mixed, axis=1).astype(np.int16)


@dataclass(frozen=True)
class NetModel(Segmenter):
    """A ReLU network of C outputs over F features. Each feature first goes through its own
    increasing map, a table of L values on a regular grid (about its quantile in the training
    data, spread over [-1.7, 1.7], linearly interpolated, constant beyond the ends: heavy tails
    and outliers do not reach the network); then ``h = relu(h @ W + b)`` for every layer but the
    last, which gives the raw scores.

    * ``lo`` -- (F,) float32 feature value at the first grid point; ``inv_step`` -- (F,) float32
      grid points per unit of the feature (0: a constant feature).
    * ``table`` -- (F, L) float32 mapped value at each grid point.
    * ``weights`` -- L' (D_in, D_out) float32 matrices, ``biases`` -- L' (D_out,) float32 (the
      training's standardisation of the mapped features is folded into the first layer).
    """

    lo: np.ndarray
    inv_step: np.ndarray
    table: np.ndarray
    weights: tuple[np.ndarray, ...]
    biases: tuple[np.ndarray, ...]
    class_ids: np.ndarray
    meta: dict[str, Any]
    kind: str = "mlp"

    def inputs(self, X: np.ndarray) -> np.ndarray:
        """(N, F) float32 mapped features of (N, F) features."""
        return map_features(np.ascontiguousarray(X, dtype=np.float32), self.lo, self.inv_step, self.table)

    def scores(self, X: np.ndarray) -> np.ndarray:
        h = self.inputs(X)
        last = len(self.weights) - 1
        for i, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            h = h @ w
            h += b
            if i < last:
                np.maximum(h, 0.0, out=h)
        return h

    def arrays(self) -> dict[str, np.ndarray]:
        out = {"lo": self.lo, "inv_step": self.inv_step, "table": self.table, "class_ids": self.class_ids}
        for i, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            out |= {f"w{i}": w, f"b{i}": b}
        return out

    def summary(self) -> dict[str, Any]:
        n = sum(w.size + b.size for w, b in zip(self.weights, self.biases, strict=True))
        return {"layers": [int(w.shape[1]) for w in self.weights], "parameters": int(n + self.table.size)}


@nb.njit(cache=True)
def map_features(X, lo, inv_step, table):  # pragma: no cover - numba
    """(N, F) float32 features X mapped through the tables of :class:`NetModel`."""
    n, f = X.shape
    size = table.shape[1]
    out = np.empty((n, f), dtype=np.float32)
    for i in range(n):
        for j in range(f):
            t = (X[i, j] - lo[j]) * inv_step[j]
            if not t > 0.0:  # below the grid, or NaN
                out[i, j] = table[j, 0]
            elif t >= size - 1:
                out[i, j] = table[j, size - 1]
            else:
                k = int(t)
                out[i, j] = table[j, k] + (t - k) * (table[j, k + 1] - table[j, k])
    return out


@dataclass(frozen=True)
class TreeModel(Segmenter):
    """Boosted trees of a C-class model over F features, as flat arrays (T trees, K nodes).

    * ``feature`` -- (K,) int16 feature index of each node, -1 at a leaf.
    * ``threshold`` -- (K,) float32: ``x <= threshold`` goes ``left``, else ``right``.
    * ``left``, ``right`` -- (K,) int32 absolute node indices of the children.
    * ``value`` -- (K,) float32 raw score a leaf adds to its tree's class.
    * ``missing_left`` -- (K,) bool: a NaN feature goes left.
    * ``tree_offset`` -- (T,) int32 root node of each tree; ``tree_class`` -- (T,) int16 its class.
    * ``baseline`` -- (C,) float32 initial raw score of each class.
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
    kind: str = "trees"

    @property
    def n_trees(self) -> int:
        return len(self.tree_offset)

    def _nodes(self) -> tuple[np.ndarray, ...]:
        return tuple(getattr(self, k) for k in _ARRAYS)

    def scores(self, X: np.ndarray) -> np.ndarray:
        return _scores(np.ascontiguousarray(X, dtype=np.float32), *self._nodes())

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: getattr(self, k) for k in _ARRAYS} | {"class_ids": self.class_ids}

    def summary(self) -> dict[str, Any]:
        return {"trees": self.n_trees, "nodes": len(self.feature)}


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


def save_model(model: Segmenter, npz: Path) -> None:
    """Write ``npz`` and its manifest (with the kind and the SHA-256 of ``npz``), each atomically."""
    import io

    from ..fileio import atomic_write_bytes, atomic_write_text

    buf = io.BytesIO()
    np.savez_compressed(buf, **model.arrays())
    atomic_write_bytes(npz, buf.getvalue())
    meta = dict(model.meta)
    meta |= {
        "format_version": FORMAT_VERSION,
        "kind": model.kind,
        "features": list(FEATURE_NAMES),
        "class_ids": [int(c) for c in model.class_ids],
        **model.summary(),
        "sha256": sha256(npz),
    }
    atomic_write_text(manifest_path(npz), json.dumps(meta, indent=1) + "\n")


def load_model(npz: str | Path) -> Segmenter:
    """The model of ``npz`` and its manifest; :class:`InputFileError` naming the file when either
    is missing, unreadable, of another format version, kind or feature set, or fails its checksum."""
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
    kind = meta.get("kind")
    if kind not in KINDS:
        raise InputFileError(
            man, f"segmentation model of kind {kind!r}; this interkey reads {', '.join(KINDS)}"
        )
    if meta.get("features") != list(FEATURE_NAMES):
        raise InputFileError(man, "segmentation model made for other features than this interkey computes")
    digest = sha256(npz)
    if meta.get("sha256") != digest:
        raise InputFileError(npz, "segmentation model does not match its checksum (truncated or altered)")
    try:
        with np.load(npz, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except (OSError, ValueError, zipfile.BadZipFile) as exc:
        raise InputFileError(npz, f"not a readable segmentation model ({exc})") from exc
    if kind == "trees":
        _check_arrays(npz, arrays)
        return TreeModel(**{k: arrays[k] for k in (*_ARRAYS, "class_ids")}, meta=meta)
    return _net_from_arrays(npz, arrays, meta)


def _net_from_arrays(npz: Path, a: dict[str, np.ndarray], meta: dict[str, Any]) -> NetModel:
    """A :class:`NetModel` of the arrays of a file, refusing shapes that do not chain."""
    n_layers = sum(1 for k in a if k.startswith("w"))
    try:
        weights = tuple(np.ascontiguousarray(a[f"w{i}"], dtype=np.float32) for i in range(n_layers))
        biases = tuple(np.ascontiguousarray(a[f"b{i}"], dtype=np.float32) for i in range(n_layers))
        lo, inv_step, table, ids = a["lo"], a["inv_step"], a["table"], a["class_ids"]
    except KeyError as exc:
        raise InputFileError(npz, f"segmentation model lacks the array {exc}") from exc
    f = len(FEATURE_NAMES)
    dims = [f] + [w.shape[1] if w.ndim == 2 else -1 for w in weights]
    ok = (
        n_layers >= 1
        and lo.shape == (f,) and inv_step.shape == (f,)
        and table.ndim == 2 and table.shape[0] == f and table.shape[1] >= 2
        and all(w.ndim == 2 and w.shape[0] == dims[i] for i, w in enumerate(weights))
        and all(b.shape == (w.shape[1],) for w, b in zip(weights, biases, strict=True))
        and ids.shape == (dims[-1],)
    )  # fmt: skip
    if not ok:
        raise InputFileError(npz, "segmentation model arrays are inconsistent (corrupt file)")
    return NetModel(
        lo=np.ascontiguousarray(lo, dtype=np.float32),
        inv_step=np.ascontiguousarray(inv_step, dtype=np.float32),
        table=np.ascontiguousarray(table, dtype=np.float32),
        weights=weights,
        biases=biases,
        class_ids=np.ascontiguousarray(ids, dtype=np.uint32),
        meta=meta,
    )


def feature_tables(
    X: np.ndarray, *, knots: int = 64, size: int = 1024, span: float = 1.7
) -> tuple[np.ndarray, ...]:
    """``(lo, inv_step, table)`` of :class:`NetModel` for (M, F) training features: each feature's
    ``knots`` quantiles mapped to ``knots`` evenly spaced values in [-span, span] (tied quantiles,
    a point mass such as the -1 of a voxel under 3 points, take their mean), sampled at ``size``
    grid points from its lowest to its highest value."""
    q = np.quantile(np.asarray(X, dtype=np.float64), np.linspace(0.0, 1.0, knots), axis=0)  # (knots, F)
    ranks = np.linspace(-span, span, knots)
    f = q.shape[1]
    table = np.zeros((f, size), dtype=np.float64)
    inv_step = np.zeros(f, dtype=np.float64)
    for j in range(f):
        xp, which = np.unique(q[:, j], return_inverse=True)
        if len(xp) < 2:
            continue  # a constant feature: mapped to 0
        fp = np.bincount(which, weights=ranks) / np.bincount(which)
        table[j] = np.interp(np.linspace(xp[0], xp[-1], size), xp, fp)
        inv_step[j] = (size - 1) / (xp[-1] - xp[0])
    return q[0].astype(np.float32), inv_step.astype(np.float32), table.astype(np.float32)


def net_model(
    weights: Sequence[np.ndarray],
    biases: Sequence[np.ndarray],
    *,
    tables: tuple[np.ndarray, ...],
    mean: np.ndarray,
    scale: np.ndarray,
    class_ids: np.ndarray,
    meta: dict[str, Any],
) -> NetModel:
    """A :class:`NetModel` of a network trained on ``(mapped(x) - mean) / scale`` ((F,) each;
    ``tables`` of :func:`feature_tables`): the standardisation is folded into the first layer."""
    w0 = np.asarray(weights[0], dtype=np.float64) / np.asarray(scale, dtype=np.float64)[:, None]
    b0 = np.asarray(biases[0], dtype=np.float64) - np.asarray(mean, dtype=np.float64) @ w0
    ws = [w0, *(np.asarray(w, dtype=np.float64) for w in weights[1:])]
    bs = [b0, *(np.asarray(b, dtype=np.float64) for b in biases[1:])]
    lo, inv_step, table = tables
    return NetModel(
        lo=lo,
        inv_step=inv_step,
        table=table,
        weights=tuple(np.ascontiguousarray(w, dtype=np.float32) for w in ws),
        biases=tuple(np.ascontiguousarray(b, dtype=np.float32) for b in bs),
        class_ids=np.asarray(class_ids, dtype=np.uint32),
        meta=dict(meta),
    )


def _check_arrays(npz: Path, a: dict[str, np.ndarray]) -> None:
    """Refuse node arrays that would make the evaluator read out of bounds."""
    lacking = [n for n in (*_ARRAYS, "class_ids") if n not in a]
    if lacking:
        raise InputFileError(npz, f"segmentation model lacks the arrays {', '.join(lacking)}")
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
def cached_model(path: str) -> Segmenter:
    """:func:`load_model`, once per path and process."""
    return load_model(path)


def shipped_model() -> Segmenter:
    """The shipped model (loaded once); see :func:`shipped_model_path`."""
    return cached_model(str(shipped_model_path()))
