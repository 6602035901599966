"""The picture of how InterKey describes one site (``interkey describe``; the paper's Fig. 2).

The pattern's geometry comes from :mod:`interkey.describe.pattern` (:func:`ring_radii`,
:func:`cell_start_angles`), so the figure draws exactly the cells the descriptor samples.
"""

from __future__ import annotations

import io
import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np
from matplotlib.axes import Axes

from ..config import DescribeConfig
from ..describe import Mitigation
from ..describe.orient import determine_orientation
from ..describe.pattern import cell_start_angles, interkey_cells_per_ring, ring_radii
from ..types import Keypoint, Site

_ROAD = (0.05, 0.35, 0.85)
_REMOVED_ROAD = (0.75, 0.80, 1.0)
_BUILDING = (0.1, 0.1, 0.1)
_OCCLUDED = (0.78, 0.78, 0.78)


@dataclass(frozen=True)
class Panel:
    """One described site to draw: the site (frame S, metres), its mitigation, the keypoint whose
    pattern is drawn (keypoint ``which`` of ``n_keypoints``) and a title."""

    site: Site
    mitigation: Mitigation
    keypoint: Keypoint
    title: str
    n_keypoints: int = 1
    which: int = 1


def render_description(
    site: Site,
    mit: Mitigation,
    kp: Keypoint,
    cfg: DescribeConfig,
    *,
    title: str,
    n_keypoints: int = 1,
    which: int = 1,
) -> bytes:
    """PNG bytes of the description of one site (frame S, metres), like the paper's Fig. 2: the
    refined combined imprint, the sampling pattern turned to the keypoint's orientation, the
    branch lines, original and refined points, the characteristic orientation, and the unrolled
    descriptor ``kp.bits`` (keypoint ``which`` of ``n_keypoints``)."""
    return render_panels([Panel(site, mit, kp, title, n_keypoints, which)], cfg)


def render_panels(panels: Sequence[Panel], cfg: DescribeConfig, *, suptitle: str | None = None) -> bytes:
    """PNG bytes of several descriptions side by side (each as :func:`render_description` draws
    one): e.g. a LiDAR site beside its best map match, as the paper's Fig. 2 shows them."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    for p in panels:
        if p.mitigation.refined is None or p.mitigation.road is None or p.mitigation.building is None:
            raise ValueError(f"nothing to draw: {p.mitigation.reason}")
    n = len(panels)
    fig = plt.figure(figsize=(8.5 * n, 12.0 if suptitle is None else 12.4), dpi=110)
    top = 1.0 if suptitle is None else 12.0 / 12.4
    for i, p in enumerate(panels):
        x0 = i / n
        ax = fig.add_axes((x0 + 0.08 / n, 0.36 * top, 0.84 / n, 0.60 * top))
        bx = fig.add_axes((x0 + 0.08 / n, 0.04 * top, 0.84 / n, 0.18 * top))
        _draw_site(ax, p, cfg)
        _draw_bits(bx, p.keypoint, cfg)
    if suptitle is not None:
        fig.suptitle(suptitle, fontsize=11, y=0.99)
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    return buf.getvalue()


def _draw_site(ax: Axes, p: Panel, cfg: DescribeConfig) -> None:
    """The imprint, pattern, branches and orientations of one panel on ``ax``."""
    from matplotlib.patches import Circle

    d = cfg
    site, mit, kp = p.site, p.mitigation, p.keypoint
    assert mit.refined is not None and mit.road is not None and mit.building is not None
    ro, ri = d.outer_radius_m, d.inner_radius_m
    m, res = site.size, site.resolution
    half = m * res / 2.0
    extent = (-half, half, -half, half)

    # 1-px imprints are thickened for display only, so that they survive the figure's scaling.
    def thick(mask: np.ndarray) -> np.ndarray:
        return cv2.dilate(mask.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)

    rgb = np.ones((m, m, 3))
    rgb[thick(site.building)] = _OCCLUDED
    rgb[thick(site.road & ~mit.road)] = _REMOVED_ROAD
    rgb[thick(mit.building)] = _BUILDING
    rgb[thick(mit.road)] = _ROAD
    ax.imshow(rgb, extent=extent, interpolation="nearest", origin="upper")

    c = mit.refined
    cells = interkey_cells_per_ring(d.rings, d.base_cells)
    centred = d.cell_alignment == "centred"
    radii = ring_radii(ro, d.rings)
    for i, n in enumerate(cells):
        r_in, r_out = radii[i], radii[i + 1]
        ax.add_patch(Circle(tuple(c), r_out, fill=False, ec="tab:cyan", lw=0.6, alpha=0.8))
        a = cell_start_angles(int(n), kp.pose.yaw, centred=centred)
        xs = np.stack([c[0] + r_in * np.cos(a), c[0] + r_out * np.cos(a)])
        ys = np.stack([c[1] + r_in * np.sin(a), c[1] + r_out * np.sin(a)])
        ax.plot(xs, ys, color="tab:cyan", lw=0.4, alpha=0.7)
    ax.add_patch(Circle(tuple(mit.position), ri, fill=False, ec="tab:orange", ls="--", lw=1.2))
    ori = determine_orientation(c, mit.centroids, d.symmetry_threshold, "all")
    for b, v in zip(mit.branches, ori.branch_vectors, strict=True):
        u = b.through - b.start
        u = u / (np.linalg.norm(u) or 1.0)
        # From a little beyond the refined point to past the line's second point: what eq. 3 uses.
        t = np.array(
            [-1.2 * float(np.linalg.norm(b.start - c)), 2.0 * float(np.linalg.norm(b.through - b.start))]
        )
        ax.plot(b.start[0] + t * u[0], b.start[1] + t * u[1], color="m", lw=1.4, ls=(0, (4, 3)), zorder=4)
        ax.plot(*b.through, "o", color="m", ms=4)
        ax.plot(*b.start, "s", color="m", ms=4)
        ax.annotate(
            "",
            xy=tuple(c + 0.5 * ro * v),
            xytext=tuple(c),
            arrowprops={"arrowstyle": "->", "color": "gold", "lw": 1.8},
        )
    heading = np.array([math.cos(kp.pose.yaw), math.sin(kp.pose.yaw)])
    ax.annotate(
        "",
        xy=tuple(c + 0.75 * ro * heading),
        xytext=tuple(c),
        arrowprops={"arrowstyle": "-|>", "color": "red", "lw": 2.5},
    )
    ax.plot(*mit.position, "o", color="red", ms=7, mec="k", label="original point")
    ax.plot(*c, "o", color="cyan", ms=7, mec="k", label="refined point")
    ax.plot([], [], color=_ROAD, lw=3, label="refined road imprint")
    ax.plot([], [], color=_BUILDING, lw=3, label="buildings, ray cast from the refined point")
    ax.plot([], [], color=_OCCLUDED, lw=3, label="occluded building outlines (not sampled)")
    ax.plot([], [], color="m", ls="--", label="branch lines of eq. 3 (start \u25a0, second point \u25cf)")
    ax.plot([], [], color="gold", lw=2, label="branch orientations")
    ax.plot([], [], color="red", lw=2.5, label="characteristic orientation")
    ax.plot([], [], color="tab:orange", ls="--", label=f"discrepant region (R$^i$ = {ri:g} m)")
    lim = ro + ri
    ax.set_xlim(c[0] - lim, c[0] + lim)
    ax.set_ylim(c[1] - lim, c[1] + lim)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m] (site frame)")
    ax.set_ylabel("y [m]")
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.07), ncol=3, fontsize=7, frameon=False)
    sym = ", symmetric" if kp.symmetric else ""
    ax.set_title(
        f"{p.title}: {len(mit.branches)} branches, keypoint {p.which}/{p.n_keypoints}{sym}; "
        f"refined ({c[0]:.2f}, {c[1]:.2f}) m, orientation {math.degrees(kp.pose.yaw):.1f}°",
        fontsize=9,
    )


def _draw_bits(bx: Axes, kp: Keypoint, cfg: DescribeConfig) -> None:
    """The unrolled descriptor of ``kp`` on ``bx``, ring by ring."""
    from matplotlib.patches import Rectangle

    cells = interkey_cells_per_ring(cfg.rings, cfg.base_cells)
    centred = cfg.cell_alignment == "centred"
    bits = np.unpackbits(kp.bits, bitorder="big")
    first = 0
    for i, n in enumerate(cells):
        w = 360.0 / n
        starts = np.degrees(cell_start_angles(int(n), 0.0, centred=centred))
        for k in range(n):
            fc = "k" if bits[first + k] else "w"
            lo = float(starts[k])
            # The first cell of a centred ring straddles 0 degrees: draw both halves.
            for x0 in (lo, lo + 360.0) if lo < 0 else (lo,):
                bx.add_patch(Rectangle((x0, i), w, 1, fc=fc, ec="0.6", lw=0.3))
        first += n
    bx.set_xlim(0, 360)
    bx.set_ylim(len(cells), 0)
    bx.set_yticks(np.arange(len(cells)) + 0.5, [str(i) for i in range(1, len(cells) + 1)])
    bx.set_xticks([0, 90, 180, 270, 360], ["0°", "90°", "180°", "270°", "360°"])
    bx.set_ylabel("ring (inside out)")
    bx.set_xlabel("angle from the characteristic orientation (counter-clockwise)")
    bx.set_title(
        f"descriptor: {int(bits[:first].sum())} of {first} bits set ({len(kp.bits)} bytes)", fontsize=9
    )
