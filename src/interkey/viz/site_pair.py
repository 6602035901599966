"""A LiDAR site beside the true map site, both in the LiDAR site's frame and scale.

The map site's imprints (frame S_m, axes of G, centred on the OSM node) are resampled into the
LiDAR site's pixel grid (frame S_l) through the ground truth, so that a road or a building at the
same place in both panels is at the same place in the world: what the two modalities agree and
disagree on can be read by eye (``interkey benchmark --real``'s pictures).
"""

from __future__ import annotations

import io

import cv2
import numpy as np

from ..geo import SE2, metric_to_pixel, pixel_to_metric
from ..types import Site

_ROAD = (0.62, 0.62, 0.62)
_BUILDING = (0.10, 0.10, 0.10)
_BOTH = (0.45, 0.30, 0.55)


def site_to_site(src: Site, T_G_src: SE2, dst: Site, T_G_dst: SE2) -> np.ndarray:
    """(2, 3) float64 affine map of ``dst``'s pixel (col, row) to ``src``'s pixel (col, row),
    given each site frame's pose in G (``T_G_src``, ``T_G_dst``): cv2.warpAffine's inverse map."""
    T_src_dst = T_G_src.inverse() @ T_G_dst
    rc_dst = np.array([[0.0, 0.0], [0.0, 100.0], [100.0, 0.0]])  # (row, col) integer indices
    # OpenCV puts an integer index at the pixel's centre; our continuous (row, col) puts it at
    # the corner (geo.metric_to_pixel), hence the half-pixel shifts both ways.
    xy_dst = pixel_to_metric(rc_dst + 0.5, dst.size, dst.resolution)
    rc_src = metric_to_pixel(T_src_dst.apply(xy_dst), src.size, src.resolution) - 0.5
    return cv2.getAffineTransform(
        rc_dst[:, ::-1].astype(np.float32), rc_src[:, ::-1].astype(np.float32)
    ).astype(np.float64)


def resample(src: Site, T_G_src: SE2, dst: Site, T_G_dst: SE2) -> tuple[np.ndarray, np.ndarray]:
    """``src``'s road and building imprints, (M, M) bool each, on ``dst``'s pixel grid."""
    A = site_to_site(src, T_G_src, dst, T_G_dst)
    size = (dst.size, dst.size)
    flags = cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP

    def warp(img: np.ndarray) -> np.ndarray:
        return cv2.warpAffine(img.astype(np.uint8), A, size, flags=flags, borderValue=0).astype(bool)

    return warp(src.road), warp(src.building)


def _rgb(road: np.ndarray, building: np.ndarray) -> np.ndarray:
    # 1-px imprints are thickened for display only, so that they survive the figure's scaling.
    kernel = np.ones((3, 3), np.uint8)
    road = cv2.dilate(road.astype(np.uint8), kernel).astype(bool)
    building = cv2.dilate(building.astype(np.uint8), kernel).astype(bool)
    rgb = np.ones((*road.shape, 3))
    rgb[road] = _ROAD
    rgb[building] = _BUILDING
    rgb[road & building] = _BOTH
    return rgb


def render_site_pair(
    lidar: Site,
    map_site: Site,
    T_G_Lc: SE2,
    *,
    title: str,
    lidar_title: str,
    map_title: str,
    query_xy: np.ndarray | None = None,
    radius_m: float | None = None,
) -> bytes:
    """PNG bytes: ``lidar`` (frame S_l, pose ``T_G_Lc @ lidar.T_ref_S`` in G) beside
    ``map_site`` (a map site: ``T_ref_S`` is its pose in G) resampled into the same frame.
    ``query_xy`` (2,) metres in S_l marks the detected point and ``radius_m`` rings it (the
    descriptor's disk); the OSM node is marked in both panels."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle

    T_G_Sl = T_G_Lc @ lidar.T_ref_S
    road, building = resample(map_site, map_site.T_ref_S, lidar, T_G_Sl)
    node = T_G_Sl.inverse().apply(map_site.T_ref_S.xy)[0]
    half = lidar.size * lidar.resolution / 2.0
    extent = (-half, half, -half, half)
    fig, axes = plt.subplots(1, 2, figsize=(12.0, 6.6), dpi=100, sharex=True, sharey=True)
    for ax, (r, b), sub in (
        (axes[0], (lidar.road, lidar.building), lidar_title),
        (axes[1], (road, building), map_title),
    ):
        ax.imshow(_rgb(r, b), extent=extent, interpolation="nearest", origin="upper")
        ax.plot(*node, "s", color="tab:blue", ms=8, mec="k", label="OSM node")
        if query_xy is not None:
            ax.plot(*query_xy, "o", color="red", ms=7, mec="k", label="detected point")
            if radius_m is not None:
                ax.add_patch(Circle(tuple(query_xy), radius_m, fill=False, ec="red", lw=0.8, ls="--"))
        ax.set_title(sub, fontsize=11)
        ax.set_xlabel("x [m] (LiDAR site frame: x forward)")
        ax.set_aspect("equal")
    axes[0].set_ylabel("y [m] (left)")
    axes[0].plot([], [], color=_ROAD, lw=6, label="road")
    axes[0].plot([], [], color=_BUILDING, lw=6, label="building")
    axes[0].legend(loc="lower left", fontsize=9, framealpha=0.9)
    fig.suptitle(title, fontsize=12)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    return buf.getvalue()


def render_window_pair(
    lidar: Site,
    map_site: Site,
    T_G_Lc: SE2,
    *,
    sequence: str,
    frames: tuple[int, ...],
    distance_m: float,
    outer_radius_m: float,
) -> bytes:
    """PNG of one real window (``interkey benchmark --real``): its LiDAR site beside the true map
    site (the node nearest the detected point, ``distance_m`` from it) in one frame and scale, the
    descriptor's disk of radius ``outer_radius_m`` around the detected point."""
    return render_site_pair(
        lidar, map_site, T_G_Lc,
        title=f"KITTI {sequence} frames {frames[0]}-{frames[-1]}: the real scans beside the OSM "
        f"intersection nearest the detection ({distance_m:.1f} m), in one frame and scale",
        lidar_title="real LiDAR imprints (SemanticKITTI labels)",
        map_title=f"OSM imprints of node {map_site.node_id} (ground truth)",
        query_xy=lidar.position, radius_m=outer_radius_m,
    )  # fmt: skip
