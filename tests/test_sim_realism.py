"""Realism on real data: the KITTI 00 trajectory on its OSM map gives scans whose class shares are
within a factor 1.5 of SemanticKITTI's and KITTI-like point counts."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from interkey.config import SimConfig
from interkey.datasets.sim import SimulatedSequence
from interkey.osm.read import read_map

CLASSES = {"road": 40, "sidewalk": 48, "building": 50, "vegetation": 70, "terrain": 72}


@pytest.fixture(scope="module")
def kitti00(shared_data):
    data = read_map(shared_data / "osm" / "osm_context_geojson" / "kitti00_roads.geojson")
    return SimulatedSequence.kitti(data, shared_data, "00", SimConfig()), shared_data


def test_class_shares_match_semantickitti(kitti00):
    seq, shared = kitti00
    content = yaml.safe_load((shared / "semantickitti" / "semantic-kitti.yaml").read_text())["content"]
    frames = np.linspace(0, len(seq) - 1, 20).astype(int)
    scans = [seq.true_scan(int(k)) for k in frames]
    assert all(100_000 <= len(s.points) <= 130_000 for s in scans)
    labels = np.concatenate([s.semantic for s in scans])
    for name, label in CLASSES.items():
        # Shares over all points, as SemanticKITTI's `content` table counts them.
        share = float(np.mean(labels == label))
        ratio = share / content[label]
        assert 1 / 1.5 <= ratio <= 1.5, f"{name}: {share:.3f} vs SemanticKITTI {content[label]:.3f}"
