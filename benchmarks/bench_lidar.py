"""Per-keyframe cost of the LiDAR side of Sec. III-B: accumulate, imprint, surface, centreline,
detection.

Synthetic scans of ~120k points (no simulator needed): a 64-beam sensor 1.73 m above a flat
ground of road (8 m wide streets crossing in a four-way junction), sidewalk and terrain, and
building walls along the streets, written to a temporary folder in the KITTI layout and read
back with :class:`interkey.datasets.kitti.KittiSequence`. The vehicle drives through the
junction in 1 m steps, so every 5th frame is a keyframe; the windows are processed in order,
so the keyframe cache is warm and one new scan enters per window (the steady state).

Run: ``.venv/bin/python -m benchmarks.bench_lidar [--windows N]``. Prints the median time per
stage in milliseconds on one core (numba and OpenCV are pinned to one thread); in parentheses the
libraries our own kernels replace, on the same images (skimage's thinning, OpenCV's closing and
opening), not counted in the total.
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import cv2
import numpy as np
from skimage.morphology import skeletonize

from interkey.config import Config
from interkey.datasets.kitti import KittiSequence
from interkey.lidar.accumulate import KeyframeCache, accumulate
from interkey.lidar.detect import detect
from interkey.lidar.imprint import LidarImprints, bounding_box, prune_spurs, rasterize, road_surface, thin
from interkey.lidar.keyframes import select_keyframes, windows
from interkey.lidar.morphology import disk

SENSOR_HEIGHT = 1.73
ROAD_HALF = 4.0
WALL_OFFSET = 9.0  # road half width + sidewalk + front yard
JUNCTION_X = 80.0


def _on_road(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    return (np.abs(y) <= ROAD_HALF) | (np.abs(x - JUNCTION_X) <= ROAD_HALF)


def synthetic_scan(pose_x: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """One scan at (pose_x, 0) heading +x: (P, 4) float32 points in the sensor frame, (P,) uint32."""
    az = np.radians(np.arange(0.0, 360.0, 0.2))
    # 40 beams hit the ground between ~3 m and ~60 m; 24 upper beams hit walls.
    ground_el = np.radians(np.linspace(-24.8, -1.7, 40))
    rng_ground = SENSOR_HEIGHT / np.tan(-ground_el)
    r = np.repeat(rng_ground, len(az)) * (1 + rng.normal(0, 0.003, len(ground_el) * len(az)))
    a = np.tile(az, len(ground_el))
    gx, gy = r * np.cos(a), r * np.sin(a)
    wx, wy = gx + pose_x, gy
    lab = np.where(_on_road(wx, wy), 40, np.where(np.abs(wy) < ROAD_HALF + 2.5, 48, 72)).astype(np.uint32)
    # Walls: both sides of both streets, leaving the junction corners open.
    t = rng.uniform(-60.0, 60.0, 48000)
    z = rng.uniform(-1.0, 6.0, t.size)
    side = rng.choice([-1.0, 1.0], t.size)
    along_x = rng.random(t.size) < 0.5
    bx = np.where(along_x, pose_x + t, JUNCTION_X + side * WALL_OFFSET)
    by = np.where(along_x, side * WALL_OFFSET, t)
    corner_gap = np.where(along_x, np.abs(bx - JUNCTION_X) > WALL_OFFSET, np.abs(by) > WALL_OFFSET)
    bx, by, z = bx[corner_gap], by[corner_gap], z[corner_gap]
    # The first 200 wall points are ground points mislabelled as building.
    z[:200] = -SENSOR_HEIGHT
    pts = np.concatenate(
        [
            np.column_stack((gx, gy, np.full(gx.size, -SENSOR_HEIGHT) + rng.normal(0, 0.02, gx.size))),
            np.column_stack((bx - pose_x, by, z)),
        ]
    )
    labels = np.concatenate([lab, np.full(bx.size, 50, np.uint32)])
    rem = rng.uniform(0, 1, len(pts))
    return np.column_stack((pts, rem)).astype(np.float32), labels


def write_sequence(folder: Path, n_frames: int, *, every: int = 5) -> None:
    """A KITTI-layout folder with a scan at every ``every``-th frame (the keyframes)."""
    (folder / "velodyne").mkdir(parents=True)
    (folder / "labels").mkdir()
    (folder / "calib.txt").write_text("Tr: 1 0 0 0 0 1 0 0 0 0 1 0\n")
    (folder / "times.txt").write_text("".join(f"{0.1 * k:.6f}\n" for k in range(n_frames)))
    poses = "".join(f"1 0 0 {float(k):.6f} 0 1 0 0 0 0 1 0\n" for k in range(n_frames))
    (folder / "poses.txt").write_text(poses)
    (folder / "odometry.txt").write_text(poses)
    rng = np.random.default_rng(0)
    for k in range(0, n_frames, every):
        pts, labels = synthetic_scan(float(k), rng)
        pts.tofile(folder / "velodyne" / f"{k:06d}.bin")
        labels.tofile(folder / "labels" / f"{k:06d}.label")


def _ms(t0: float) -> float:
    return (time.perf_counter() - t0) * 1e3


def _opencv_close_open(raw: np.ndarray, cfg: Config) -> np.ndarray:
    """The surface's closing and opening by ``cv2.morphologyEx`` on the same crop as
    :func:`road_surface` (which gets the same pixels from :mod:`interkey.lidar.morphology`)."""
    res = cfg.image.resolution
    rc, ro = round(cfg.lidar.closing_radius_m / res), round(cfg.lidar.opening_radius_m / res)
    box = bounding_box(raw, 2 * max(rc, ro) + 2)
    img = cv2.morphologyEx(raw[box].astype(np.uint8), cv2.MORPH_CLOSE, disk(rc))
    return cv2.morphologyEx(img, cv2.MORPH_OPEN, disk(ro))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--windows", type=int, default=20, help="windows timed after warm-up")
    args = parser.parse_args()
    cv2.setNumThreads(1)
    cfg = Config()
    K = cfg.keyframes.window
    n_keyframes = K + args.windows + 1
    n_frames = 5 * n_keyframes
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp) / "bench"
        write_sequence(folder, n_frames)
        seq = KittiSequence(folder)
        available = np.array([seq.has_scan(k) for k in range(len(seq))])
        keys = select_keyframes(seq.odometry, cfg.keyframes, available=available)
        wins = windows(keys, cfg.keyframes)
        cache = KeyframeCache(maxsize=2 * K)
        accumulate(seq, wins[0], cfg, cache=cache)  # fill the cache: K scans
        thin(np.zeros((8, 8), bool))  # numba compile / load outside the timing
        times: dict[str, list[float]] = {}
        n_points = []
        detections = 0
        for w in wins[1:]:
            t = time.perf_counter()
            cloud = accumulate(seq, w, cfg, cache=cache)
            times.setdefault("accumulate", []).append(_ms(t))
            n_points.append(len(cloud.road) + len(cloud.building))
            m, res = cfg.image.pixels, cfg.image.resolution
            t = time.perf_counter()
            raw = rasterize(cloud.road, m, res)
            building = rasterize(cloud.building, m, res)
            times.setdefault("imprint (rasterise)", []).append(_ms(t))
            t = time.perf_counter()
            surface = road_surface(raw, cfg)
            times.setdefault("close/fill/open", []).append(_ms(t))
            t = time.perf_counter()
            _opencv_close_open(raw, cfg)
            times.setdefault("(OpenCV closing + opening, not used)", []).append(_ms(t))
            t = time.perf_counter()
            sk = thin(surface)
            times.setdefault("skeletonize (thin)", []).append(_ms(t))
            t = time.perf_counter()
            skeletonize(surface)
            times.setdefault("(skimage skeletonize, not used)", []).append(_ms(t))
            t = time.perf_counter()
            sk = prune_spurs(sk, cfg.lidar.spur_length_m / res)
            times.setdefault("prune spurs", []).append(_ms(t))
            t = time.perf_counter()
            det = detect(LidarImprints(raw, surface, sk, building, res), cfg)
            times.setdefault("detect (harris+junction+refine)", []).append(_ms(t))
            detections += det.position is not None
        scan_pts = len(seq.scan(int(keys[0])).points)
    total = 0.0
    print(f"scan points: {scan_pts}; accumulated points per window (median): {int(np.median(n_points))}")
    print(
        f"windows timed: {len(wins) - 1}; detections: {detections}; "
        f"cache hits/misses {cache.hits}/{cache.misses}"
    )
    print(f"{'stage':34s} median ms")
    for name, values in times.items():
        med = statistics.median(values)
        if not name.startswith("("):
            total += med
        print(f"{name:34s} {med:8.2f}")
    print(f"{'total (sum of medians)':34s} {total:8.2f}")


if __name__ == "__main__":
    main()
