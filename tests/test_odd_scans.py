"""Scan entries that are no scan files (issue 37): a FIFO, a folder, a symlink loop, a dangling
link are said, once, not skipped as "no scan" without a word (interkey.fileio.not_a_file,
interkey.lidar.keyframes.sequence_keyframes)."""

from __future__ import annotations

import logging
import os
from pathlib import Path

import pytest

from catalogue import write_sequence
from interkey.config import KeyframeConfig
from interkey.datasets.kitti import KittiSequence
from interkey.errors import SequenceError
from interkey.fileio import not_a_file
from interkey.lidar.keyframes import sequence_keyframes


def test_what_an_entry_is(tmp_path: Path) -> None:
    (tmp_path / "file").write_bytes(b"x")
    os.mkfifo(tmp_path / "fifo")
    (tmp_path / "dir").mkdir()
    os.symlink("loop", tmp_path / "loop")
    os.symlink("nowhere", tmp_path / "dangling")
    os.symlink("file", tmp_path / "link")
    assert not_a_file(tmp_path / "file") is None and not_a_file(tmp_path / "link") is None
    assert not_a_file(tmp_path / "absent") is None
    assert not_a_file(tmp_path / "fifo") == "a FIFO"
    assert not_a_file(tmp_path / "dir") == "a folder"
    assert not_a_file(tmp_path / "loop") == "a symlink loop"
    assert not_a_file(tmp_path / "dangling") == "a dangling link"
    assert not_a_file("/dev/null") == "a device"


def test_odd_scan_entries_are_said_once(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    seq_dir = write_sequence(tmp_path / "seq")
    velodyne = seq_dir / "velodyne"
    (velodyne / "000002.bin").unlink()
    os.mkfifo(velodyne / "000002.bin")
    (velodyne / "000005.bin").unlink()
    os.symlink("000005.bin", velodyne / "000005.bin")
    seq = KittiSequence(seq_dir)
    assert seq.unreadable_scans() == {2: "a FIFO", 5: "a symlink loop"}
    with caplog.at_level(logging.WARNING, logger="interkey"):
        keys = sequence_keyframes(seq, KeyframeConfig(window=3, distance_m=0.0))
    assert 2 not in keys and 5 not in keys
    said = [r.getMessage() for r in caplog.records if "no scan files" in r.getMessage()]
    assert said == [
        f"{seq_dir}: 2 scan entries are no scan files ({velodyne / '000002.bin'} is a FIFO and 1 more); "
        "those frames are read as frames without a scan"
    ]


def test_a_sequence_of_odd_entries_only_is_one_error(tmp_path: Path) -> None:
    seq_dir = write_sequence(tmp_path / "seq")
    for scan in sorted((seq_dir / "velodyne").iterdir()):
        scan.unlink()
        scan.mkdir()
    with pytest.raises(SequenceError, match=r"none of the 8 frames has a scan \(8 scan entries are no scan"):
        sequence_keyframes(KittiSequence(seq_dir), KeyframeConfig(window=3, distance_m=0.0))
