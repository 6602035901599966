"""Sequences whose labels are made or translated as each scan is read: ``--labels auto`` (the
segmenter's labels) and ``--label-map`` (another network's ids -> SemanticKITTI raw ids).

:class:`RelabelledSequence` wraps any :class:`~interkey.types.ScanSequence` and changes only what
:meth:`scan` returns; poses, stamps, ground truth and the reader's own attributes are the inner
sequence's. With ``--labels auto`` the labels are not read at all, so scans that have none (a
KITTI folder without ``labels/``, PCD/PLY files or bag clouds without a label field) work too.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InterkeyError, SequenceError
from ..formats import kitti as kf
from ..types import Scan, ScanSequence
from .label_maps import LabelMap, load_label_map
from .model import Segmenter, cached_model, shipped_model_path

log = logging.getLogger(__name__)

AUTO = "auto"
"""The value of ``--labels`` that segments every scan with the shipped model."""

CACHED_SCANS = 64
"""Labels of this many scans are kept (about 0.5 MB each), oldest dropped first."""

MODEL_ENV = "INTERKEY_SEGMENTER_MODEL"
"""Environment variable naming another model file for ``--labels auto`` (benchmarks: the model of
a leave-one-sequence-out fold)."""


def default_model() -> Segmenter:
    """The model of ``--labels auto``: the file of :data:`MODEL_ENV` where set, else the shipped
    one; loaded once per process."""
    path = os.environ.get(MODEL_ENV) or str(shipped_model_path())
    return cached_model(path)


def unlabelled_scan(seq: ScanSequence, k: int) -> Scan:
    """Frame ``k``'s points with every label 0, without reading labels: the scan file of readers
    that name one (``scan_path``: KITTI, KITTI-360), else the reader's own scan with its label
    field switched off (``label_field``: PCD, PLY, bags), else its scan as it is."""
    scan_path: Callable[[int], Path] | None = getattr(seq, "scan_path", None)
    if scan_path is not None:
        path = Path(scan_path(k))
        if not path.is_file():
            raise SequenceError(f"{path}: no scan for frame {k} of sequence {seq.name}")
        points = kf.read_points(path)
        return Scan(points=points, labels=np.zeros(len(points), dtype=np.uint32))
    if hasattr(seq, "label_field"):
        seq.label_field = None  # type: ignore[attr-defined]  # the readers' scan_from_fields: no labels
    scan = seq.scan(k)
    return Scan(points=scan.points, labels=np.zeros(len(scan.points), dtype=np.uint32))


class RelabelledSequence:
    """``inner`` with each scan's labels made by ``model`` (``--labels auto``) or translated by
    ``label_map``; implements :class:`~interkey.types.ScanSequence`."""

    def __init__(
        self,
        inner: ScanSequence,
        *,
        model: Segmenter | Callable[[], Segmenter] | None = None,
        label_map: LabelMap | None = None,
    ) -> None:
        if (model is None) == (label_map is None):
            raise ValueError("give exactly one of model and label_map")
        self.inner = inner
        self._model = model
        self.label_map = label_map
        # Overlapping windows read a scan several times: its labels are kept, not recomputed.
        self._labels: dict[int, np.ndarray] = {}

    @property
    def model(self) -> Segmenter | None:
        """The segmentation model (loaded at first use), or None for a label map."""
        if callable(self._model):
            self._model = self._model()
        return self._model

    def __getattr__(self, name: str) -> Any:
        # Everything but scan() is the inner reader's (poses, stamps, paths, has_scan, ...).
        if name == "inner":
            raise AttributeError(name)
        return getattr(self.inner, name)

    def __len__(self) -> int:
        return len(self.inner)

    @property
    def odometry(self) -> np.ndarray:
        return self.inner.odometry

    @property
    def ground_truth(self) -> np.ndarray | None:
        return self.inner.ground_truth

    @property
    def georef(self) -> Any:
        return self.inner.georef

    @property
    def times(self) -> np.ndarray:
        return self.inner.times

    def scan(self, k: int) -> Scan:
        """Frame ``k`` with the new labels."""
        if self.label_map is not None:
            scan = self.inner.scan(k)
            return Scan(points=scan.points, labels=self.label_map.apply(scan.labels))
        scan = unlabelled_scan(self.inner, k)
        labels = self._labels.get(int(k))
        if labels is None or len(labels) != len(scan.points):
            model = self.model
            assert model is not None
            labels = model.label_scan(scan.points)
            if len(self._labels) >= CACHED_SCANS:
                self._labels.pop(next(iter(self._labels)))
            self._labels[int(k)] = labels
        return Scan(points=scan.points, labels=labels)

    def __repr__(self) -> str:
        how = f"label map {self.label_map.name}" if self.label_map is not None else "segmented"
        return f"RelabelledSequence({self.inner!r}, {how})"


def relabelled(open_with: Callable[[Any], ScanSequence], opts: Any) -> ScanSequence:
    """The sequence of ``opts`` (a :class:`~interkey.datasets.readers.SequenceOptions` with
    ``labels="auto"`` or a ``label_map``) opened by ``open_with``
    (the reader, given the options without them) and wrapped in a :class:`RelabelledSequence`.
    The model of ``auto`` is loaded at the first scan, so a run that never reads one never
    needs it."""
    auto = opts.labels is not None and str(opts.labels) == AUTO
    if auto and opts.label_map is not None:
        raise InterkeyError("--label-map translates the labels a network wrote; --labels auto makes its own")
    label_map = load_label_map(opts.label_map) if opts.label_map is not None else None
    inner_opts = replace(opts, labels=None, label_field=None) if auto else replace(opts, label_map=None)
    inner = open_with(inner_opts)
    if auto:
        return RelabelledSequence(inner, model=default_model)
    return RelabelledSequence(inner, label_map=label_map)
