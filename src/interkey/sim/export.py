"""Write a sequence to disk in the KITTI odometry / SemanticKITTI layout, and draw scans.

:func:`write_kitti` writes one sequence folder that :class:`interkey.datasets.kitti.KittiSequence`
reads back::

    velodyne/NNNNNN.bin    float32 x, y, z, remission per point (frame L_k)
    labels/NNNNNN.label    uint32 per point (lower 16 bits: SemanticKITTI raw label)
    poses.txt              ground truth, KITTI camera convention: P_k = Tr . T_W_Lk . Tr^-1,
                           12 numbers (3 x 4, row-major) per line, %.12e
    odometry.txt           the odometry estimate, same convention
    calib.txt              KITTI 00's P0..P3 and Tr lines
    times.txt              seconds, one per frame
    georef.json            :meth:`Georeference.to_dict` of the ground-truth frame W

With ``keyframes`` only those frames get scan files; poses, odometry and times are written for
every frame, so the frame count stays known. A reader must then treat a missing
``velodyne/NNNNNN.bin`` as "no scan for this frame" (``KittiSequence.has_scan``), not as an error.

The folder is written into a temporary sibling and renamed into place at the end
(:func:`interkey.fileio.atomic_dir`): an interrupted export leaves nothing half-written, and an
existing folder is replaced only by a complete new one.
"""

from __future__ import annotations

import json
from collections.abc import Sequence as Seq
from pathlib import Path

import numpy as np

from ..datasets.base import Scan, Sequence
from ..errors import InterkeyError
from ..fileio import atomic_dir
from ..progress import ProgressFn

KITTI00_P = (
    "7.188560000000e+02 0.000000000000e+00 6.071928000000e+02 0.000000000000e+00 0.000000000000e+00 "
    "7.188560000000e+02 1.852157000000e+02 0.000000000000e+00 0.000000000000e+00 0.000000000000e+00 "
    "1.000000000000e+00 0.000000000000e+00",
    "7.188560000000e+02 0.000000000000e+00 6.071928000000e+02 -3.861448000000e+02 0.000000000000e+00 "
    "7.188560000000e+02 1.852157000000e+02 0.000000000000e+00 0.000000000000e+00 0.000000000000e+00 "
    "1.000000000000e+00 0.000000000000e+00",
    "7.188560000000e+02 0.000000000000e+00 6.071928000000e+02 4.538225000000e+01 0.000000000000e+00 "
    "7.188560000000e+02 1.852157000000e+02 -1.130887000000e-01 0.000000000000e+00 0.000000000000e+00 "
    "1.000000000000e+00 3.779761000000e-03",
    "7.188560000000e+02 0.000000000000e+00 6.071928000000e+02 -3.372877000000e+02 0.000000000000e+00 "
    "7.188560000000e+02 1.852157000000e+02 2.369057000000e+00 0.000000000000e+00 0.000000000000e+00 "
    "1.000000000000e+00 4.915215000000e-03",
)
"""Camera projection matrices of KITTI odometry sequence 00 (``calib.txt``; unused by interkey)."""

KITTI00_TR = np.array(
    [
        [4.276802385584e-04, -9.999672484946e-01, -8.084491683471e-03, -1.198459927713e-02],
        [-7.210626507497e-03, 8.081198471645e-03, -9.999413164504e-01, -5.403984729748e-02],
        [9.999738645903e-01, 4.859485810390e-04, -7.206933692422e-03, -2.921968648686e-01],
        [0.0, 0.0, 0.0, 1.0],
    ]
)
"""``Tr = T_cam0_velo`` of KITTI sequences 00-02: the exported poses use it, as KITTI's do."""


def lidar_to_camera(T_W_L: np.ndarray, Tr: np.ndarray = KITTI00_TR) -> np.ndarray:
    """(N, 4, 4) LiDAR poses -> KITTI camera-convention poses ``Tr . T . Tr^-1``."""
    return Tr @ np.asarray(T_W_L, dtype=float) @ np.linalg.inv(Tr)


def format_poses(T: np.ndarray) -> str:
    """(N, 4, 4) poses -> KITTI pose-file text: the top 3 x 4, row-major, %.12e."""
    rows = np.asarray(T, dtype=float)[:, :3, :].reshape(-1, 12)
    return "".join(" ".join(f"{v:.12e}" for v in row) + "\n" for row in rows)


def calib_text(Tr: np.ndarray = KITTI00_TR) -> str:
    lines = [f"P{i}: {p}" for i, p in enumerate(KITTI00_P)]
    lines.append("Tr: " + " ".join(f"{v:.12e}" for v in np.asarray(Tr)[:3].ravel()))
    return "\n".join(lines) + "\n"


def write_scan(scan: Scan, velodyne: Path, labels: Path) -> None:
    """One frame's ``.bin`` (float32 x, y, z, remission) and ``.label`` (uint32) files."""
    np.ascontiguousarray(scan.points, dtype=np.float32).tofile(velodyne)
    np.ascontiguousarray(scan.labels, dtype=np.uint32).tofile(labels)


EXPORT_MARKER = "interkey_export.json"
"""Written into every exported folder; only a folder holding it is ever replaced by an export."""


def write_kitti(
    seq: Sequence,
    out_dir: str | Path,
    *,
    keyframes: Seq[int] | np.ndarray | None = None,
    progress: ProgressFn | None = None,
) -> Path:
    """Write ``seq`` as a KITTI / SemanticKITTI sequence folder (layout: module docstring).

    Parameters
    ----------
    seq
        Any :class:`~interkey.datasets.base.Sequence` (e.g. a
        :class:`~interkey.datasets.sim.SimulatedSequence`); ``poses.txt`` and ``georef.json`` are
        written only where it has ground truth and a georeference.
    out_dir
        The sequence folder to create; an earlier export there (it holds
        :data:`EXPORT_MARKER`) is replaced, any other non-empty folder is refused.
    keyframes
        Frame indices whose scans are written; ``None``: every frame.
    progress
        ``progress(done, total)`` after each scan written.

    Returns
    -------
    The folder written.
    """
    n = len(seq)
    frames = np.arange(n) if keyframes is None else np.unique(np.asarray(keyframes, dtype=np.int64))
    if len(frames) and (frames[0] < 0 or frames[-1] >= n):
        raise InterkeyError(
            f"keyframe {int(frames[0] if frames[0] < 0 else frames[-1])} out of range for {n} frames"
        )
    out_dir = Path(out_dir)
    with atomic_dir(out_dir, marker=EXPORT_MARKER) as tmp:
        (tmp / EXPORT_MARKER).write_text(
            json.dumps({"sequence": seq.name, "frames": n, "scans": len(frames)}, indent=2) + "\n",
            encoding="utf-8",
        )
        (tmp / "velodyne").mkdir()
        (tmp / "labels").mkdir()
        (tmp / "calib.txt").write_text(calib_text(), encoding="utf-8")
        (tmp / "times.txt").write_text("".join(f"{t:.6e}\n" for t in seq.times), encoding="utf-8")
        (tmp / "odometry.txt").write_text(format_poses(lidar_to_camera(seq.odometry)), encoding="utf-8")
        gt = seq.ground_truth
        if gt is not None:
            (tmp / "poses.txt").write_text(format_poses(lidar_to_camera(gt)), encoding="utf-8")
        if seq.georef is not None:
            (tmp / "georef.json").write_text(
                json.dumps(seq.georef.to_dict(), indent=2) + "\n", encoding="utf-8"
            )
        for i, k in enumerate(frames):
            write_scan(seq.scan(int(k)), tmp / "velodyne" / f"{k:06d}.bin", tmp / "labels" / f"{k:06d}.label")
            if progress is not None:
                progress(i + 1, len(frames))
    return out_dir


# ---------------------------------------------------------------------------------------------
# Pictures
# ---------------------------------------------------------------------------------------------

SEMANTIC_KITTI_RGB = {
    0: (0, 0, 0), 10: (100, 150, 245), 40: (255, 0, 255), 44: (255, 150, 255), 48: (75, 0, 75),
    49: (175, 0, 75), 50: (255, 200, 0), 51: (255, 120, 50), 52: (255, 150, 0), 60: (150, 255, 170),
    70: (0, 175, 0), 71: (135, 60, 0), 72: (150, 240, 80), 80: (255, 240, 150), 81: (255, 0, 0),
}  # fmt: skip
"""SemanticKITTI's colours (``semantic-kitti.yaml`` ``color_map``, turned from BGR to RGB)."""

_NAMES = {10: "car", 40: "road", 44: "parking", 48: "sidewalk", 50: "building", 51: "fence",
          70: "vegetation", 71: "trunk", 72: "terrain", 80: "pole"}  # fmt: skip


def render_top_view(
    scan: Scan, path: str | Path, *, half_size_m: float = 50.0, title: str | None = None
) -> Path:
    """A top view of one scan (frame L_k: x forward = up in the picture, y left = left), points
    coloured by SemanticKITTI label on white (so that dark classes such as sidewalk show), written
    as a PNG (atomically)."""
    import matplotlib

    matplotlib.use("Agg")
    import io

    import matplotlib.pyplot as plt

    from ..fileio import atomic_write_bytes

    pts = scan.points
    lab = scan.semantic
    lut = np.zeros((65536, 3))
    for k, rgb in SEMANTIC_KITTI_RGB.items():
        lut[k] = np.asarray(rgb) / 255.0
    order = np.argsort(pts[:, 2], kind="stable")  # high points drawn last
    fig = plt.figure(figsize=(8, 8.6), facecolor="white")
    ax = fig.add_axes((0.0, 0.07, 1.0, 0.93))
    ax.set_facecolor("white")
    ax.scatter(-pts[order, 1], pts[order, 0], s=0.8, c=lut[lab[order]], linewidths=0, marker=".")
    ax.set_xlim(-half_size_m, half_size_m)
    ax.set_ylim(-half_size_m, half_size_m)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    if title:
        ax.text(0.01, 0.99, title, color="black", transform=ax.transAxes, va="top", fontsize=9)
    present = [k for k in _NAMES if np.any(lab == k)]
    legend = fig.add_axes((0.0, 0.0, 1.0, 0.07))
    legend.set_facecolor("white")
    legend.set_axis_off()
    for i, k in enumerate(present):
        legend.add_patch(
            plt.Rectangle(
                (i / len(present) + 0.01, 0.35), 0.02, 0.3, color=lut[k], transform=legend.transAxes
            )
        )
        legend.text(
            i / len(present) + 0.035,
            0.5,
            _NAMES[k],
            color="black",
            va="center",
            fontsize=8,
            transform=legend.transAxes,
        )
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=120, facecolor="white")
    plt.close(fig)
    return atomic_write_bytes(path, buf.getvalue())
