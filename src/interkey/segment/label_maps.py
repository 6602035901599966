"""Label maps: another labelling scheme's ids -> the SemanticKITTI raw ids interkey uses.

A label map is a small YAML file (``--label-map FILE.yaml``) or the name of a preset shipped in
``interkey/segment/data/label_maps/`` (:data:`PRESETS`)::

    name: my-network
    source: where the class list comes from
    map:            # their id: SemanticKITTI raw id
      0: 0
      1: 40

or ``identity: true`` (the ids are SemanticKITTI's already). Their ids are read from the lower
16 bits of each label; a mapped label has instance 0. An id the map does not list is refused,
naming it and the map, when the scan is read (a map for another network's output is the likeliest
cause).
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np
import yaml

from ..errors import InputFileError, InterkeyError

PRESETS = ("semantickitti", "semantickitti-learning", "nuscenes-lidarseg", "semanticposs", "waymo")
"""The shipped label maps, by name."""


@dataclass(frozen=True)
class LabelMap:
    """A map of label ids: ``table`` (65536,) int64 raw id of each source id (-1: not mapped),
    or None for the identity; ``name`` and ``source`` for messages."""

    name: str
    source: str
    table: np.ndarray | None

    def apply(self, labels: np.ndarray) -> np.ndarray:
        """(N,) uint32 SemanticKITTI labels of (N,) integer labels of the map's scheme."""
        labels = np.asarray(labels)
        if self.table is None:
            return labels.astype(np.uint32)
        ids = labels.astype(np.int64) & 0xFFFF
        out = self.table[ids]
        bad = out < 0
        if bad.any():
            raise InterkeyError(f"label map {self.name}: label id {int(ids[bad][0])} is not in the map")
        return out.astype(np.uint32)


def preset_path(name: str) -> Path:
    """The YAML file of the preset ``name``."""
    return Path(str(resources.files("interkey.segment") / "data" / "label_maps" / f"{name}.yaml"))


def load_label_map(spec: str | Path) -> LabelMap:
    """The label map of a preset name (:data:`PRESETS`) or a YAML file; :class:`InputFileError`
    naming the file when it is missing or malformed."""
    text = str(spec)
    if text in PRESETS:
        path = preset_path(text)
    else:
        path = Path(spec)
        if not path.is_file():
            raise InputFileError(
                path, f"label map not found (a YAML file, or a preset: {', '.join(PRESETS)})"
            )
    try:
        doc = yaml.safe_load(path.read_text())
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        raise InputFileError(path, f"not a readable label map ({type(exc).__name__})") from exc
    if not isinstance(doc, dict):
        raise InputFileError(path, "not a label map: expected a mapping with 'map' (their id: raw id)")
    name = str(doc.get("name", path.stem))
    source = str(doc.get("source", path))
    if doc.get("identity") is True:
        return LabelMap(name=name, source=source, table=None)
    entries = doc.get("map")
    if not isinstance(entries, dict) or not entries:
        raise InputFileError(path, "label map has no 'map' (their id: SemanticKITTI raw id)")
    table = np.full(65536, -1, dtype=np.int64)
    for key, value in entries.items():
        if not _is_id(key) or not _is_id(value):
            raise InputFileError(path, f"label map entry {key!r}: {value!r}: ids must be integers 0-65535")
        table[int(key)] = int(value)
    return LabelMap(name=name, source=source, table=table)


def _is_id(v: object) -> bool:
    return isinstance(v, int) and not isinstance(v, bool) and 0 <= v <= 0xFFFF
