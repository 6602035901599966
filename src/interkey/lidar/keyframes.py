"""Keyframe selection and query windows (Sec. III-B).

A keyframe is selected when its position or heading differs from the previous keyframe by at
least D^p or D^h; a query window is K consecutive keyframes, centred on the middle keyframe L_c.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from ..config import KeyframeConfig
from ..errors import SequenceError
from ..geo import wrap_angle
from ..types import ScanSequence

log = logging.getLogger(__name__)

_EPS = 1e-9
"""Slack on the thresholds, so that 50 steps of 0.1 m count as the 5 m they are meant to be."""


def select_keyframes(
    T_O_L: np.ndarray, cfg: KeyframeConfig, *, available: np.ndarray | None = None
) -> np.ndarray:
    """Indices of the keyframes of a trajectory (Sec. III-B).

    Frame 0 (the first available frame) is a keyframe; a later frame becomes one when its
    position differs from the previous keyframe's by at least ``cfg.distance_m`` (D^p, 3-D
    Euclidean distance, metres) or its heading by at least ``cfg.heading_deg`` (D^h; the heading
    is the yaw of the vehicle's x axis in the odometry frame's x-y plane, wrapped to [-pi, pi)).

    Parameters
    ----------
    T_O_L
        (N, 4, 4) float64 odometry poses ``T_O_Lk``.
    available
        Optional (N,) bool: frames that may become keyframes (e.g. those with a scan on disk);
        the rule is applied to the available frames only.

    Returns
    -------
    (n,) int64 frame indices, increasing.
    """
    T = np.asarray(T_O_L, dtype=float)
    if T.ndim != 3 or T.shape[1:] != (4, 4):
        raise ValueError(f"expected (N, 4, 4) poses, got {T.shape}")
    candidates = np.arange(len(T)) if available is None else np.flatnonzero(np.asarray(available, bool))
    if len(candidates) == 0:
        return np.zeros(0, dtype=np.int64)
    pos = T[:, :3, 3]
    yaw = np.arctan2(T[:, 1, 0], T[:, 0, 0])
    d_min = cfg.distance_m - _EPS
    h_min = cfg.heading_rad - _EPS
    keys = [int(candidates[0])]
    last_p, last_h = pos[keys[0]], yaw[keys[0]]
    # The test depends on the previous keyframe, so this is a sequential scan; N is a few
    # thousand, and the arithmetic per frame is tiny.
    for k in candidates[1:]:
        if (
            float(np.linalg.norm(pos[k] - last_p)) >= d_min
            or abs(float(wrap_angle(yaw[k] - last_h))) >= h_min
        ):
            keys.append(int(k))
            last_p, last_h = pos[k], yaw[k]
    return np.asarray(keys, dtype=np.int64)


def sequence_keyframes(seq: ScanSequence, cfg: KeyframeConfig) -> np.ndarray:
    """The keyframes of a sequence by its odometry (:func:`select_keyframes`), among the frames
    that have a scan: a keyframes-only export (``has_scan``) holds scans only where its own
    keyframe rule took one. Every method that reads a sequence's scans takes these.

    A sequence without frames, or none of whose frames has a scan (an empty or missing scan
    folder), is a :class:`~interkey.errors.SequenceError`: a run of it would be empty."""
    where = getattr(seq, "path", None) or seq.name
    if len(seq) == 0:
        raise SequenceError(f"{where}: the sequence has no frames")
    has_scan = getattr(seq, "has_scan", None)
    available = None if has_scan is None else np.array([has_scan(k) for k in range(len(seq))], dtype=bool)
    odd = _unreadable_scans(seq)
    if available is not None and not available.any():
        raise SequenceError(
            f"{where}: none of the {len(seq)} frames has a scan ({odd or 'no scan files found'})"
        )
    if odd:  # said once the sequence proved usable: one line, not one per frame
        log.warning("%s: %s; those frames are read as frames without a scan", where, odd)
    return select_keyframes(seq.odometry, cfg, available=available)


def _unreadable_scans(seq: ScanSequence) -> str:
    """What the sequence's scan entries that are no scan files are (a folder, a FIFO, a symlink
    loop, ...: ``unreadable_scans()`` of a KITTI sequence), as a phrase, or ``""``."""
    probe = getattr(seq, "unreadable_scans", None)
    odd: dict[int, str] = probe() if probe is not None else {}
    if not odd:
        return ""
    k, what = next(iter(odd.items()))
    path = seq.scan_path(k) if hasattr(seq, "scan_path") else f"frame {k}"
    more = f" and {len(odd) - 1} more" if len(odd) > 1 else ""
    return f"{len(odd)} scan entries are no scan files ({path} is {what}{more})"


@dataclass(frozen=True)
class Window:
    """K consecutive keyframes centred on the middle keyframe L_c.

    * ``centre`` -- frame index c of L_c.
    * ``frames`` -- the K keyframe frame indices, increasing; ``frames[K // 2] == centre``.
    * ``index`` -- position of the centre in the keyframe list.
    """

    centre: int
    frames: tuple[int, ...]
    index: int


def windows(keyframes: np.ndarray, cfg: KeyframeConfig) -> list[Window]:
    """The query windows: one per keyframe with K // 2 keyframes on each side, every
    ``cfg.stride``-th such keyframe (starting with the first), K = ``cfg.window``.

    ``keyframes`` (n,) int frame indices from :func:`select_keyframes`. Returns
    ``max(0, (n - K) // stride + 1)`` windows."""
    keys = [int(k) for k in np.asarray(keyframes).ravel()]
    half = cfg.window // 2
    return [
        Window(centre=keys[i], frames=tuple(keys[i - half : i + half + 1]), index=i)
        for i in range(half, len(keys) - half, cfg.stride)
    ]
