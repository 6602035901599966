"""Odometry from the scans themselves: an adapter over KISS-ICP (Vizzo et al., RA-L 2023), the
point-to-point ICP against a local voxel map, through its Python package (``pip install
'interkey[odometry]'``; its Python API, no subprocess).

:func:`kiss_icp_odometry` registers frame after frame and returns ``T_O_Lk`` (N, 4, 4) float64 in
LiDAR axes, with O the LiDAR frame of frame 0 (``T_O_L0`` = identity): what
:class:`~interkey.types.ScanSequence` calls odometry, and what ``interkey odometry`` writes as TUM
with the sequence's stamps.

The loop is written here over KISS-ICP's stages (preprocessing, voxelization, adaptive threshold,
registration, local map), not its ``KissICP`` class, so that a frame it fails on does not poison
the map: a frame fails when it has too few points, no scan, the registration raises or returns a
pose that is not finite, or the step it implies is one no vehicle makes
(:func:`~interkey.odometry.files.implausible_steps`) or departs from the constant-velocity
prediction by more than a car can change its motion in one frame (``max_correction_m``). Then,
as the user chose (``on_failure``): ``"stop"`` raises :class:`OdometryFailure` naming the frame;
``"coast"`` carries the pose by the last good motion (constant velocity), keeps that frame out of
the local map and the threshold, flags it in :attr:`KissResult.failed`, and goes on.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from ..errors import InterkeyError, SequenceError
from ..progress import ProgressFn
from .files import MAX_SPEED_MPS, MAX_YAW_RATE_RAD_S, implausible_steps, interpolate_se3

log = logging.getLogger(__name__)

OnFailure = Literal["stop", "coast"]
ON_FAILURE: tuple[OnFailure, ...] = ("stop", "coast")

KISS_ICP = "kiss-icp"
"""The value of ``--odometry`` that computes the odometry from the scans with KISS-ICP."""


class OdometryFailure(SequenceError):
    """KISS-ICP failed on a frame and the user asked to stop (``on_failure="stop"``)."""


@dataclass(frozen=True)
class KissOptions:
    """Settings of the KISS-ICP run (its own defaults, but deskewing off).

    * ``max_range_m``, ``min_range_m`` -- points kept by range from the sensor, metres.
    * ``voxel_size_m`` -- the local map's voxel, metres; ``None``: ``max_range_m / 100`` (KISS-ICP's rule).
    * ``max_points_per_voxel`` -- points the local map keeps per voxel.
    * ``deskew`` -- motion-compensate each sweep; off, since interkey's readers give no per-point
      times (KITTI's scans are compensated already, the simulator's are instantaneous).
    * ``max_threads`` -- registration threads, 0 for all cores.
    * ``min_points`` -- a frame with fewer points in range fails (nothing to register).
    * ``max_correction_m`` -- a registered pose farther than this from the constant-velocity
      prediction fails: a car's velocity changes by well under a metre per frame, so an ICP that
      jumps this far has locked onto the wrong structure (and frame 1 at 50 m/s still passes).
    * ``max_speed_mps``, ``max_yaw_rate`` -- the step check of pose files, m/s and rad/s.
    * ``kitti_correction`` -- turn every point 0.205° about the horizontal axis across its ray
      (KISS-ICP's correction of the KITTI odometry scans, whose HDL-64E intrinsics bend the ground
      into a shallow bowl and shrink the recovered motion by about 1.5 %); for real KITTI scans
      only, not for other sensors or the simulator's.
    """

    max_range_m: float = 100.0
    min_range_m: float = 0.0
    voxel_size_m: float | None = None
    max_points_per_voxel: int = 20
    deskew: bool = False
    max_threads: int = 0
    min_points: int = 100
    max_correction_m: float = 5.0
    max_speed_mps: float = MAX_SPEED_MPS
    max_yaw_rate: float = MAX_YAW_RATE_RAD_S
    kitti_correction: bool = False


@dataclass(frozen=True)
class KissResult:
    """``T`` (N, 4, 4) float64 ``T_O_Lk`` (O = L_0, LiDAR axes, metres); ``failed`` the frames
    KISS-ICP failed on, whose pose was coasted (constant velocity), with ``reasons`` beside them;
    ``unscanned`` the frames without a scan (not failures: a keyframes-only export or a window
    of a longer drive has them by design), their poses interpolated by time between the scanned
    frames around them, the end poses held beyond the first and last scans."""

    T: np.ndarray
    failed: tuple[int, ...] = ()
    reasons: tuple[str, ...] = ()
    unscanned: tuple[int, ...] = ()


def require_kiss_icp() -> Any:
    """The ``kiss_icp`` package, or an :class:`InterkeyError` saying how to install it."""
    try:
        import kiss_icp
        from kiss_icp import kiss_icp as _  # noqa: F401  (the stages it imports)
    except ImportError as exc:
        raise InterkeyError(
            f"KISS-ICP is not installed ({exc.name or 'kiss_icp'}): pip install 'interkey[odometry]' "
            "(needed by `interkey odometry` and --odometry kiss-icp)"
        ) from exc
    return kiss_icp


class _Registrar:
    """KISS-ICP's stages for one sequence, and the state of its loop (last pose and motion)."""

    def __init__(self, options: KissOptions) -> None:
        require_kiss_icp()
        from kiss_icp.config import KISSConfig
        from kiss_icp.config.config import (
            AdaptiveThresholdConfig,
            DataConfig,
            MappingConfig,
            RegistrationConfig,
        )
        from kiss_icp.mapping import get_voxel_hash_map
        from kiss_icp.preprocess import get_preprocessor
        from kiss_icp.registration import get_registration
        from kiss_icp.threshold import get_threshold_estimator
        from kiss_icp.voxelization import voxel_down_sample

        voxel = options.voxel_size_m if options.voxel_size_m is not None else options.max_range_m / 100.0
        config = KISSConfig(
            data=DataConfig(
                max_range=options.max_range_m, min_range=options.min_range_m, deskew=options.deskew
            ),
            mapping=MappingConfig(voxel_size=voxel, max_points_per_voxel=options.max_points_per_voxel),
            registration=RegistrationConfig(max_num_threads=options.max_threads),
            adaptive_threshold=AdaptiveThresholdConfig(),
        )
        self.voxel = float(voxel)
        self.preprocessor = get_preprocessor(config)
        self.registration = get_registration(config)
        self.threshold = get_threshold_estimator(config)
        self.local_map = get_voxel_hash_map(config)
        self.down_sample = voxel_down_sample
        self.pose = np.eye(4)
        self.delta = np.eye(4)
        self.kitti_correction = options.kitti_correction

    def register(
        self, points: np.ndarray, min_points: int
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray] | str:
        """The pose of a frame's points (P, 3) float64 by ICP against the local map, the
        prediction it started from and the frame's map points; or why it failed (a string)."""
        if self.kitti_correction:
            from kiss_icp.pybind import kiss_icp_pybind

            points = np.asarray(kiss_icp_pybind._correct_kitti_scan(kiss_icp_pybind._Vector3dVector(points)))
        frame = self.preprocessor.preprocess(points, np.zeros(0), self.delta)
        if len(frame) < min_points:
            return f"{len(frame)} points in range (fewer than {min_points})"
        fine = self.down_sample(frame, self.voxel * 0.5)
        source = self.down_sample(fine, self.voxel * 1.5)
        sigma = self.threshold.get_threshold()
        guess = self.pose @ self.delta
        try:
            pose = self.registration.align_points_to_map(
                points=source,
                voxel_map=self.local_map,
                initial_guess=guess,
                max_correspondance_distance=3 * sigma,
                kernel=sigma,
            )
        except (RuntimeError, ValueError) as exc:
            return f"registration failed ({type(exc).__name__}: {exc})"
        pose = np.asarray(pose, dtype=float)
        if not np.isfinite(pose).all():
            return "registration returned a pose that is not finite"
        return pose, guess, fine

    def accept(self, pose: np.ndarray, guess: np.ndarray, fine: np.ndarray) -> None:
        """Take ``pose`` as the frame's: into the threshold, the map and the motion model."""
        self.threshold.update_model_deviation(np.linalg.inv(guess) @ pose)
        self.local_map.update(fine, pose)
        self.delta = np.linalg.inv(self.pose) @ pose
        self.pose = pose

    def coast(self) -> np.ndarray:
        """Carry the pose by the last good motion (the map and threshold untouched)."""
        self.pose = self.pose @ self.delta
        return self.pose


def kiss_icp_odometry(
    points: Callable[[int], np.ndarray | None],
    times: np.ndarray,
    *,
    options: KissOptions | None = None,
    on_failure: OnFailure = "stop",
    source: str | Path = "sequence",
    progress: ProgressFn | None = None,
) -> KissResult:
    """Odometry of a sequence from its scans by KISS-ICP (the module docstring gives the rules).

    Parameters
    ----------
    points
        ``points(k)`` -> (P, 3) float64 x, y, z of frame k, metres, frame L_k; ``None`` for a
        frame without a scan (:attr:`KissResult.unscanned`).
    times
        (N,) float64 seconds of the frames (any clock): N frames, and the step check's durations.
    options
        KISS-ICP settings (:class:`KissOptions`).
    on_failure
        ``"stop"``: raise :class:`OdometryFailure` at the first failed frame; ``"coast"``: carry the
        pose at constant velocity over it, flag it, go on.
    source
        The sequence, for messages.
    progress
        ``progress(done, N)`` after each frame.

    Returns
    -------
    :class:`KissResult` with ``T`` (N, 4, 4) float64 ``T_O_Lk``, ``T[0]`` the identity.
    """
    if on_failure not in ON_FAILURE:
        raise InterkeyError(f"on_failure: expected one of {', '.join(ON_FAILURE)}, got {on_failure!r}")
    opts = options or KissOptions()
    times = np.asarray(times, dtype=float)
    n = len(times)
    reg = _Registrar(opts)
    T = np.tile(np.eye(4), (n, 1, 1))
    failed: list[int] = []
    reasons: list[str] = []
    unscanned: list[int] = []
    for k in range(n):
        xyz = points(k)
        if xyz is None:
            T[k] = reg.coast() if k else reg.pose
            unscanned.append(k)
            if progress is not None:
                progress(k + 1, n)
            continue
        got = reg.register(np.asarray(xyz, dtype=np.float64), opts.min_points)
        if not isinstance(got, str):
            pose, guess, fine = got
            got = _implausible(reg.pose, pose, guess, times, k, opts) if k else None
            if got is None:
                reg.accept(pose, guess, fine)
                T[k] = pose
        if isinstance(got, str):
            if on_failure == "stop":
                raise OdometryFailure(
                    f"{source}: KISS-ICP failed on frame {k}: {got}; --on-failure coast carries the "
                    "pose over such frames at constant velocity"
                )
            log.warning(
                "%s: KISS-ICP failed on frame %d (%s); pose coasted at constant velocity", source, k, got
            )
            T[k] = reg.coast()
            failed.append(k)
            reasons.append(got)
        if progress is not None:
            progress(k + 1, n)
    if unscanned:
        log.info("%s: %d of %d frames have no scan; their poses are interpolated", source, len(unscanned), n)
        T = _fill_unscanned(T, times, unscanned)
    return KissResult(T=T, failed=tuple(failed), reasons=tuple(reasons), unscanned=tuple(unscanned))


def _fill_unscanned(T: np.ndarray, times: np.ndarray, unscanned: Sequence[int]) -> np.ndarray:
    """``T`` (N, 4, 4) with the poses of the ``unscanned`` frames interpolated by time between the
    scanned ones (:func:`~interkey.odometry.files.interpolate_se3`), held beyond the ends: the
    registrar's constant-velocity coasting is a fine guess for the next scan's ICP, but over a
    long stretch without scans its small roll and pitch compound into a tilted drive."""
    scanned = np.setdiff1d(np.arange(len(T)), np.asarray(unscanned, dtype=np.int64))
    out = T.copy()
    if scanned.size == 0:
        return np.tile(np.eye(4), (len(T), 1, 1))
    t = times[scanned]
    if scanned.size == 1 or not np.all(np.diff(t) > 0):
        nearest = scanned[np.clip(np.searchsorted(scanned, unscanned), 0, scanned.size - 1)]
        out[list(unscanned)] = T[nearest]
        return out
    out[list(unscanned)] = interpolate_se3(t, T[scanned], np.clip(times[list(unscanned)], t[0], t[-1]))
    return out


def _implausible(
    last: np.ndarray, pose: np.ndarray, guess: np.ndarray, times: np.ndarray, k: int, opts: KissOptions
) -> str | None:
    """Why the registered ``pose`` of frame k cannot be a vehicle's, after ``last``; or ``None``."""
    bad, step, turn, dt = implausible_steps(
        np.stack([last, pose]),
        times[k - 1 : k + 1],
        max_speed_mps=opts.max_speed_mps,
        max_yaw_rate=opts.max_yaw_rate,
    )
    if bad[0]:
        return (
            f"a step of {step[0]:.3g} m and {np.degrees(turn[0]):.1f}° in {dt[0]:.3g} s, beyond any vehicle "
            f"({opts.max_speed_mps:g} m/s, {np.degrees(opts.max_yaw_rate):.0f}°/s)"
        )
    correction = float(np.linalg.norm(pose[:3, 3] - guess[:3, 3]))
    if correction > opts.max_correction_m:
        return (
            f"the registration moved {correction:.3g} m from the constant-velocity prediction "
            f"(more than {opts.max_correction_m:g} m)"
        )
    return None


def flagged_frames_comment(result: KissResult, *, limit: int = 50) -> str:
    """``#`` comment lines for a TUM file naming the coasted frames (at most ``limit`` listed)."""
    if not result.failed:
        return ""
    shown = ", ".join(map(str, result.failed[:limit])) + (" ..." if len(result.failed) > limit else "")
    return f"# KISS-ICP failed on {len(result.failed)} frames, coasted at constant velocity: {shown}\n"


__all__: Sequence[str] = (
    "KISS_ICP",
    "ON_FAILURE",
    "KissOptions",
    "KissResult",
    "OdometryFailure",
    "flagged_frames_comment",
    "kiss_icp_odometry",
    "require_kiss_icp",
)
