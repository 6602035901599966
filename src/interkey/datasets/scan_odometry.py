"""A sequence's odometry computed from its own scans by KISS-ICP (:mod:`interkey.odometry.kiss`),
as the TUM text ``interkey odometry`` writes, and a reader opened with it: what
``--odometry kiss-icp`` means for every reader that takes an odometry file.

The sequence is opened first without odometry (:data:`~interkey.datasets.odometry.FROM_SCANS`),
its scans are read without labels (:mod:`.points`) and registered, and the reader is opened again
with the TUM file that gives, so that the odometry passes the readers' own checks (the matching
by time, the step check) like any file a user brings.
"""

from __future__ import annotations

import tempfile
from collections.abc import Callable
from pathlib import Path

import numpy as np

from ..errors import InterkeyError
from ..formats.tum import format_tum
from ..odometry.kiss import ON_FAILURE, KissOptions, KissResult, flagged_frames_comment, kiss_icp_odometry
from ..progress import ProgressFn
from ..types import ScanSequence
from .odometry import FROM_SCANS
from .points import frame_stamps, has_scan, scan_points

HEADER = "# interkey odometry: KISS-ICP"
"""First line of the TUM text of :func:`kiss_odometry` (a CLI replaces only a file starting with
it, or one interkey's TUM writer wrote)."""

ODOMETRY_FILE = "odometry.txt"
"""The name of the KISS-ICP odometry a run folder keeps (``--odometry kiss-icp``)."""


def kiss_odometry(
    seq: ScanSequence,
    *,
    options: KissOptions | None = None,
    on_failure: str = "coast",
    progress: ProgressFn | None = None,
) -> tuple[str, KissResult]:
    """KISS-ICP on ``seq``'s scans (read without labels; frames without a scan interpolated):
    the TUM text (LiDAR axes, frame 0 the identity, the stamps of :func:`.points.frame_stamps`,
    failed frames listed in a comment) and the result."""
    if on_failure not in ON_FAILURE:
        raise InterkeyError(f"--on-failure: expected {' or '.join(ON_FAILURE)}, got {on_failure!r}")

    def points(k: int) -> np.ndarray | None:
        return scan_points(seq, k) if has_scan(seq, k) else None

    stamps = frame_stamps(seq)
    source = getattr(seq, "path", seq.name)
    result = kiss_icp_odometry(
        points,
        stamps,
        options=options,
        on_failure=on_failure,
        source=source,
        progress=progress,  # type: ignore[arg-type]
    )
    head = f"{HEADER} on {source}; LiDAR axes, frame 0 = identity; stamps of the sequence\n"
    return head + flagged_frames_comment(result) + format_tum(stamps, result.T), result


def with_kiss_icp(
    open_with: Callable[[str], ScanSequence],
    *,
    options: KissOptions | None = None,
    on_failure: str = "coast",
    progress: ProgressFn | None = None,
) -> ScanSequence:
    """The sequence ``open_with(odometry)`` opens, with KISS-ICP odometry (the module docstring).
    The TUM text is kept as the returned sequence's ``kiss_odometry`` attribute (a run folder
    writes it as :data:`ODOMETRY_FILE`); its ``odometry_path`` is ``None``, the file having been
    temporary."""
    text, _ = kiss_odometry(open_with(FROM_SCANS), options=options, on_failure=on_failure, progress=progress)
    with tempfile.TemporaryDirectory(prefix="interkey-kiss-") as tmp:
        path = Path(tmp) / ODOMETRY_FILE
        path.write_text(text, encoding="utf-8")
        seq = open_with(str(path))
    seq.odometry_path = None  # type: ignore[attr-defined]
    seq.kiss_odometry = text  # type: ignore[attr-defined]
    return seq
