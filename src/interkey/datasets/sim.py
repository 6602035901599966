"""A simulated LiDAR sequence: the :class:`~interkey.types.ScanSequence` protocol over the
simulator (:mod:`interkey.sim`).

Frames: the ground-truth world frame W *is* the map frame G (x east, y north, metres). Poses are
planar: ``T_W_Lk`` has roll = pitch = 0 and z = 0 at the sensor (the road surface is at
z = -``cfg.sensor_height_m`` in W). The georeference is ``Georeference(lat0, lon0 of the map's
projection, alt0 = 0, "tmerc", identity)``. Odometry is :func:`~interkey.sim.odometry.simulate_odometry`
of the ground truth (seeded by ``cfg.seed``).

Scans are simulated lazily by :meth:`SimulatedSequence.scan`, deterministically per frame (the
seed is derived from ``(cfg.seed, k)``), so a pipeline that reads only keyframes never simulates
the others, and frame k is the same whichever frames were simulated before.

Which trajectory is "true": a random route is planned on the OSM centrelines and then carried into
the world by the world's offset field (the car drives on the real road, which OSM misplaces); a
KITTI or CSV trajectory is taken as the truth as given (the OSM map already differs from it by
its real error, and the world adds the simulated offset on top).
"""

from __future__ import annotations

import copy
import dataclasses
from pathlib import Path

import numpy as np

from ..bounds import check_route_length
from ..config import SimConfig
from ..errors import InterkeyError
from ..formats import kitti as kf
from ..geo import SE2, Georeference
from ..osm.rasters import has_raster, raster_areas, raster_trees
from ..sim.odometry import simulate_odometry
from ..sim.routes import check_inside, csv_route, kitti_route, random_route
from ..sim.segmentation import SegmentationModel
from ..sim.sensor import LidarModel, simulate_scan
from ..sim.world import OffsetField, World, map_extent
from ..types import MapData, Scan


def frame_seed(seed: int, k: int) -> int:
    """The sensor seed of frame k of a sequence seeded ``seed`` (independent streams per frame)."""
    return int(np.random.SeedSequence([int(seed), 0x5CA9, int(k)]).generate_state(1, np.uint64)[0] >> 1)


def planar_to_matrix(poses: np.ndarray) -> np.ndarray:
    """(N, 3) planar poses x, y, yaw -> (N, 4, 4) float64 (z = 0, no roll or pitch)."""
    poses = np.asarray(poses, dtype=float).reshape(-1, 3)
    T = np.tile(np.eye(4), (len(poses), 1, 1))
    c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
    T[:, 0, 0], T[:, 0, 1], T[:, 1, 0], T[:, 1, 1] = c, -s, s, c
    T[:, :2, 3] = poses[:, :2]
    return T


class SimulatedSequence:
    """A sequence simulated along planar poses in the world of a map.

    Parameters
    ----------
    world
        A :class:`~interkey.sim.world.World`, or the :class:`MapData` to build one from (then
        obstacles on the trajectory's path are cleared, see :meth:`World.build`).
    poses
        (N, 3) float64 ``x, y, yaw`` of the sensor in G (metres, radians): the ground truth.
    times
        (N,) float64 seconds, non-decreasing (shifted to start at 0).
    cfg
        Simulator configuration (sensor, errors, seeds).
    name
        Sequence name, used in messages.

    Raises
    ------
    InterkeyError
        Poses of the wrong shape or not finite, times not matching, or a pose outside the map.
    """

    def __init__(
        self,
        world: World | MapData,
        poses: np.ndarray,
        times: np.ndarray,
        cfg: SimConfig,
        *,
        name: str = "sim",
    ) -> None:
        poses = np.asarray(poses, dtype=float)
        times = np.asarray(times, dtype=float).reshape(-1)
        if poses.ndim != 2 or poses.shape[1] != 3 or len(poses) == 0:
            raise InterkeyError(f"trajectory {name!r}: expected (N, 3) planar poses, got shape {poses.shape}")
        if not np.isfinite(poses).all() or not np.isfinite(times).all():
            raise InterkeyError(f"trajectory {name!r}: poses or times are not finite")
        if len(times) != len(poses):
            raise InterkeyError(f"trajectory {name!r}: {len(poses)} poses but {len(times)} times")
        if np.any(np.diff(times) < 0):
            raise InterkeyError(f"trajectory {name!r}: times go backwards")
        if isinstance(world, MapData):
            check_inside(poses, map_extent(world), name=name, source=world.source)
            world = World.build(world, cfg, clear_path=poses[:, :2])
        if not isinstance(world, World):
            raise TypeError(f"world must be a World or MapData, got {type(world).__name__}")
        check_inside(poses, world.extent, name=name, source=world.source)
        self.name = name
        self.world = world
        self.cfg = cfg
        self.model = LidarModel.from_config(cfg)
        self.segmentation = SegmentationModel.from_config(cfg)
        self.poses = poses.copy()
        self.poses.setflags(write=False)
        self._times = times - times[0]
        self._times.setflags(write=False)
        self._ground_truth = planar_to_matrix(poses)
        self._ground_truth.setflags(write=False)
        self._odometry = simulate_odometry(self._ground_truth, cfg, seed=cfg.seed)
        self._odometry.setflags(write=False)
        p = world.projection
        self._georef = Georeference(p.lat0, p.lon0, 0.0, "tmerc", np.eye(4))
        self._saved: Path | None = None

    # -- convenience builders -------------------------------------------------------------------

    @classmethod
    def random(
        cls, data: MapData, length_m: float, cfg: SimConfig, *, name: str | None = None
    ) -> SimulatedSequence:
        """A random drive of ``length_m`` metres (:func:`~interkey.sim.routes.random_route`,
        seeded by ``cfg.seed``), carried from the OSM centrelines into the world; a length beyond
        :data:`~interkey.bounds.MAX_ROUTE_M` is an :class:`~interkey.errors.InterkeyError`."""
        check_route_length(length_m, key="route length")
        poses_map, times = random_route(data, length_m=length_m, seed=cfg.seed, cfg=cfg)
        poses = OffsetField.from_config(cfg).apply_poses(poses_map)
        world = World.build(data, cfg, clear_path=poses[:, :2])
        return cls(world, poses, times, cfg, name=name or f"random-{int(length_m)}m-seed{cfg.seed}")

    @classmethod
    def kitti(
        cls, data: MapData, data_dir: str | Path, sequence: str, cfg: SimConfig, *, name: str | None = None
    ) -> SimulatedSequence:
        """The trajectory of a real KITTI odometry sequence (:func:`~interkey.sim.routes.kitti_route`)
        placed on the map with its georeference. Where the map has no area polygons (the GeoJSON
        maps) and ``data_dir`` holds OrienterNet's OSM raster of the sequence, the world takes its
        parking, grass, park, forest and water areas and its mapped trees from it
        (``cfg.raster_areas``)."""
        T_W_L, times, georef = kitti_route(Path(data_dir), sequence)
        poses = georef.poses_in(data.projection, T_W_L)
        if cfg.raster_areas and not data.areas and has_raster(data_dir, sequence):
            # The benchmark's GeoJSON maps have no areas or trees; OSM has them (SOURCES.md §5).
            p = data.projection
            trees = data.trees if len(data.trees) else raster_trees(data_dir, sequence, p)
            data = dataclasses.replace(data, areas=raster_areas(data_dir, sequence, p), trees=trees)
        return cls(data, poses, times, cfg, name=name or f"kitti{sequence}-sim")

    @classmethod
    def from_csv(
        cls, data: MapData, path: str | Path, cfg: SimConfig, *, name: str | None = None
    ) -> SimulatedSequence:
        """A trajectory from a ``time, lat, lon, yaw`` CSV file (:func:`~interkey.sim.routes.csv_route`)."""
        poses, times = csv_route(Path(path), data.projection)
        return cls(data, poses, times, cfg, name=name or Path(path).stem)

    def with_saved_scans(self, folder: str | Path) -> SimulatedSequence:
        """This sequence, its :meth:`scan` read from ``folder`` where
        :func:`interkey.sim.export.write_kitti` wrote it (a frame without a file there is
        simulated): a scan is simulated once, not again for every later reader. The files hold
        the simulated arrays exactly (float32 points, uint32 labels), so only the time differs;
        :meth:`true_scan` is simulated as ever."""
        out = copy.copy(self)
        out._saved = Path(folder)
        return out

    def map_positions(self) -> np.ndarray | None:
        """(N, 2) float64 metres in G: where the map holds each frame's true position (carried
        along the world's nearest drivable road onto the map's, see
        :class:`~interkey.sim.world.discrepancy.RoadCorrespondence`); ``None`` for a world
        without its road correspondence. What a localizer that knew every true correspondence
        would estimate: the floor of the position error that OSM's own error allows."""
        if self.world.roads is None:
            return None
        return self.world.roads.map_position(self.poses[:, :2])

    # -- ScanSequence protocol ---------------------------------------------------------------

    def __len__(self) -> int:
        return len(self.poses)

    @property
    def odometry(self) -> np.ndarray:
        """(N, 4, 4) float64 ``T_O_Lk`` (drifting; O = W at frame 0)."""
        return self._odometry

    @property
    def ground_truth(self) -> np.ndarray:
        """(N, 4, 4) float64 ``T_W_Lk`` with W = G (planar, z = 0 at the sensor)."""
        return self._ground_truth

    @property
    def georef(self) -> Georeference:
        return self._georef

    @property
    def times(self) -> np.ndarray:
        """(N,) float64 seconds since the first frame."""
        return self._times

    def scan(self, k: int) -> Scan:
        """Simulate frame k: labels after the segmentation-error model (what a pipeline sees);
        read back where :meth:`with_saved_scans` names its file."""
        if self._saved is not None and 0 <= int(k) < len(self):
            velodyne = self._saved / kf.VELODYNE_DIR / kf.scan_file(k)
            if velodyne.is_file():
                labels = kf.read_labels(self._saved / kf.LABELS_DIR / kf.label_file(k))
                return Scan(points=kf.read_points(velodyne), labels=labels)
        return self._scan(k, label_errors=True)

    def true_scan(self, k: int) -> Scan:
        """Simulate frame k with its true labels (the same points as :meth:`scan`)."""
        return self._scan(k, label_errors=False)

    def _scan(self, k: int, *, label_errors: bool) -> Scan:
        k = int(k)
        if not 0 <= k < len(self):
            raise IndexError(f"frame {k} out of range for sequence {self.name} of {len(self)} frames")
        pose = SE2(*(float(v) for v in self.poses[k]))
        seg = self.segmentation if label_errors else None
        seed = frame_seed(self.cfg.seed, k)
        return simulate_scan(self.world, pose, self.model, seed=seed, segmentation=seg)

    def __repr__(self) -> str:
        return f"SimulatedSequence({self.name!r}, frames={len(self)}, world={self.world.source!r})"
