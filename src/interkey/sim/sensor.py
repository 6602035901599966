"""The simulated sensor: a Velodyne HDL-64E-like spinning LiDAR cast into a
:class:`~interkey.sim.world.World`, and a RangeNet++-like segmentation-error model. (The
processing of real or simulated scans is :mod:`interkey.lidar`.)

Sensor (:class:`LidarModel`): 64 beams, the upper 32 evenly from +2.5 deg to -7.7 deg and the
lower 32 from -8.1 deg to -23.5 deg (the HDL-64E's two laser blocks, as KITTI's scans show them),
spinning at the azimuth resolution of ``cfg.azimuth_resolution_deg`` (0.18 deg: 2000 columns,
128 000 rays), the lowest beams hidden behind and ahead by the car's own body, mounted
``cfg.sensor_height_m`` above the road surface. Each beam stops at the first thing it meets
(ground, wall, roof, trunk, crown, car, fence, pole): the ray caster marches every azimuth column
through the world's raster cell by cell (an Amanatides-Woo DDA) and tests all still-flying beams
of the column against the cell's ground height and its two obstacle intervals, exactly, in one
pass. Porous materials (crowns, hedges, mesh fences) stop a beam after an exponentially
distributed optical depth, so shadows behind trees are dense but not empty. Beams that meet
nothing within ``cfg.max_range_m`` (sky), or hit water, return no point. Range noise is Gaussian
(``cfg.range_noise_m``) along the beam; remission is a per-class mean with noise.

Output order: the range image row-major, rows from the top beam (+2 deg) down, columns by
azimuth counter-clockwise from the rear (-180 deg); rays without a return are skipped. Points are
in the sensor frame L_k (x forward, y left, z up, origin at the sensor). Motion during a sweep is
not simulated (KITTI's scans are de-skewed likewise).

Segmentation errors are :mod:`interkey.sim.segmentation`'s (errors that persist in the world);
:func:`simulate_scan` applies them when given a model.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from ..config import SimConfig
from ..geo import SE2
from ..types import Scan
from .segmentation import SegmentationModel, predict_labels
from .world import (
    CELL_M,
    GROUND_HEIGHT_M,
    GROUND_LABEL,
    GROUND_RETURNS,
    MATERIAL_LABEL,
    TILE_CELLS,
    TILE_SHIFT,
    RasterView,
    World,
)

UPPER_BLOCK_DEG = (2.5, -7.7)
LOWER_BLOCK_DEG = (-8.1, -23.5)
"""Elevations of the top and bottom beam of the HDL-64E's two blocks of 32 (evenly spaced within
a block), degrees: measured on KITTI's own scans (ring medians of sequence 00, frames 0-5 and 15;
the data sheet's nominal +2.0 .. -24.9 deg differ from KITTI's calibrated sensor)."""
EGO_REAR = (math.radians(30.0), math.radians(-18.0))
EGO_FRONT = (math.radians(15.0), math.radians(-19.7))
"""The recording car's body hides the lowest beams: (half-width of the azimuth sector, elevation
below which the beam is hidden) behind and ahead of the sensor, as measured on KITTI's scans."""


@dataclass(frozen=True)
class LidarModel:
    """The sensor's geometry and noise. ``elevations_rad`` (64,) float64, ascending (lowest
    beam first); ``azimuths_rad`` (C,) float64 column angles in L_k (counter-clockwise from x,
    starting at -pi); heights and ranges in metres; ``ego_mask`` (64, C) bool, the rays the
    recording car's own body hides (no return; all False with ``cfg.ego_occlusion`` off)."""

    elevations_rad: np.ndarray
    azimuths_rad: np.ndarray
    height_m: float
    max_range_m: float
    min_range_m: float
    range_noise_m: float
    ego_mask: np.ndarray

    @staticmethod
    def from_config(cfg: SimConfig) -> LidarModel:
        upper = np.linspace(*UPPER_BLOCK_DEG, 32)
        lower = np.linspace(*LOWER_BLOCK_DEG, 32)
        elev = np.radians(np.sort(np.concatenate((upper, lower))))
        n = round(360.0 / cfg.azimuth_resolution_deg)
        az = -math.pi + np.arange(n) * (2.0 * math.pi / n)
        mask = np.zeros((len(elev), n), dtype=bool)
        if cfg.ego_occlusion:
            ahead = np.abs(az)
            behind = math.pi - ahead
            for sector, (half, below) in ((behind, EGO_REAR), (ahead, EGO_FRONT)):
                mask |= (elev[:, None] < below) & (sector[None, :] < half)
        mask.setflags(write=False)
        return LidarModel(
            elev,
            az,
            cfg.sensor_height_m,
            cfg.max_range_m,
            cfg.min_range_m,
            cfg.range_noise_m,
            mask,
        )

    @property
    def shape(self) -> tuple[int, int]:
        """(rows, columns) of the range image: (64, C)."""
        return len(self.elevations_rad), len(self.azimuths_rad)


# SemanticKITTI raw label -> mean remission (KITTI's are mostly below 0.5).
_REMISSION = {
    40: 0.22,
    44: 0.24,
    48: 0.28,
    50: 0.30,
    51: 0.32,
    70: 0.42,
    71: 0.36,
    72: 0.38,
    10: 0.18,
    80: 0.45,
}
_REMISSION_TABLE = np.full(256, 0.3, dtype=np.float32)
for _label, _value in _REMISSION.items():
    _REMISSION_TABLE[_label] = _value


_GROUND_TABLE = np.zeros(256, dtype=np.bool_)
_GROUND_TABLE[[40, 44, 48, 49, 72]] = True
_GRAZING_RAD = math.radians(1.5)
_RATED_RANGE_M = 120.0  # the HDL-64E's rated range: echoes weaken towards it (KITTI's data stop at 80 m)


@dataclass(frozen=True)
class RangeImage:
    """One sweep as a range image, lowest beam in row 0 (as cast; :func:`to_scan` flips it).

    * ``horizontal_m`` (64, C) float32 -- horizontal distance of each return, NaN where none.
    * ``label`` (64, C) uint16 -- true SemanticKITTI label, 0 where no return.
    * ``azimuth_rad`` (C,) float64 -- the columns' azimuths in L_k (this sweep's phase included).
    """

    horizontal_m: np.ndarray
    label: np.ndarray
    azimuth_rad: np.ndarray


def cast(world: World, pose: SE2, model: LidarModel, *, seed: int) -> RangeImage:
    """Cast one sweep from the planar pose ``T_G_L`` (metres, radians, frame G) of the sensor.

    ``seed`` draws the optical depths of porous materials and the sweep's azimuth phase (a
    spinning sensor does not start its columns at the same angle every sweep)."""
    rng = np.random.default_rng([int(seed), 1])
    view = world.raster(np.array([pose.x, pose.y]), model.max_range_m)
    nb, nc = model.shape
    phase = rng.uniform(0.0, 1.0) * (model.azimuths_rad[1] - model.azimuths_rad[0]) if nc > 1 else 0.0
    tau = rng.exponential(1.0, size=(nc, nb)).astype(np.float32)
    azimuth = model.azimuths_rad + phase
    beams = Beams(
        x_cells=(pose.x - view.origin[0]) / CELL_M,
        y_cells=(pose.y - view.origin[1]) / CELL_M,
        yaw=pose.yaw,
        height_m=model.height_m,
        azimuth_rad=azimuth,
        tan_elevation=np.tan(model.elevations_rad),
        max_range_m=model.max_range_m,
    )
    r, lab = _cast_columns(beams, view, Surfaces.of(world), tau)
    hidden = model.ego_mask.T
    r[hidden] = np.nan
    lab[hidden] = 0
    return RangeImage(np.ascontiguousarray(r.T), np.ascontiguousarray(lab.T).astype(np.uint16), azimuth)


@dataclass(frozen=True)
class Beams:
    """The beams of one sweep as the ray caster sees them: the sensor at (``x_cells``,
    ``y_cells``) in raster cells from the raster's origin, heading ``yaw`` (radians, frame G),
    ``height_m`` above the road surface; ``azimuth_rad`` (C,) float64 column angles in L_k,
    ``tan_elevation`` (B,) float64 tangents of the beam elevations (ascending); returns beyond
    ``max_range_m`` (horizontal) are not cast."""

    x_cells: float
    y_cells: float
    yaw: float
    height_m: float
    azimuth_rad: np.ndarray
    tan_elevation: np.ndarray
    max_range_m: float


@dataclass(frozen=True)
class Surfaces:
    """What the raster's codes mean to a beam (tables indexed by code, see
    :mod:`interkey.sim.world.constants`): per ground code its height above the road (float32,
    metres), label (uint8) and whether it returns a beam (bool); per material its label (uint8)
    and extinction (float32, 1/m; 0 = opaque)."""

    ground_height_m: np.ndarray
    ground_label: np.ndarray
    ground_returns: np.ndarray
    material_label: np.ndarray
    material_extinction: np.ndarray

    @staticmethod
    def of(world: World) -> Surfaces:
        """The tables of ``world`` (its crown extinction comes from its configuration)."""
        return Surfaces(GROUND_HEIGHT_M, GROUND_LABEL, GROUND_RETURNS, MATERIAL_LABEL, world.extinction)


def _cast_columns(
    beams: Beams, view: RasterView, surfaces: Surfaces, tau: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Cast every beam of a sweep into the raster ``view``; ``tau`` (C, B) float32 optical depths
    at which porous materials stop each beam. Returns the horizontal range (C, B) float32 (NaN:
    no return) and the label (C, B) uint8 (0: no return), indexed [azimuth column, beam]."""
    nc, nb = len(beams.azimuth_rad), len(beams.tan_elevation)
    out_r = np.empty((nc, nb), dtype=np.float32)
    out_lab = np.zeros((nc, nb), dtype=np.uint8)
    # The compiled kernel takes plain arrays and scalars, in this order.
    _cast_kernel(
        beams.x_cells, beams.y_cells, beams.yaw, beams.height_m, beams.azimuth_rad, beams.tan_elevation,
        beams.max_range_m,
        view.slot_of, view.ground, view.a_bot, view.a_top, view.a_mat, view.b_bot, view.b_top, view.b_mat,
        surfaces.ground_height_m, surfaces.ground_label, surfaces.ground_returns,
        surfaces.material_label, surfaces.material_extinction,
        tau, out_r, out_lab,
    )  # fmt: skip
    return out_r, out_lab


@numba.njit(cache=True, nogil=True)
def _cast_kernel(
    px, py, yaw, h, az, tan_e, max_r,
    slot_of, ground, a_bot, a_top, a_mat, b_bot, b_top, b_mat,
    g_height, g_label, g_returns, m_label, m_ext,
    tau, out_r, out_lab,
):  # fmt: skip  # pragma: no cover - compiled
    nb = tan_e.shape[0]
    ny, nx = slot_of.shape
    done = np.zeros(nb, dtype=np.bool_)
    depth = np.zeros(nb, dtype=np.float64)
    mask = TILE_CELLS - 1
    # The tiles' layers are read flat at one offset per cell (one index computation for all of
    # them, unsigned: no negative-index handling), the slot looked up only when the tile changes.
    gflat = ground.reshape(-1)
    amf = a_mat.reshape(-1)
    bmf = b_mat.reshape(-1)
    abf = a_bot.reshape(-1)
    atf = a_top.reshape(-1)
    bbf = b_bot.reshape(-1)
    btf = b_top.reshape(-1)
    for c in range(az.shape[0]):
        a = yaw + az[c]
        dx = math.cos(a)
        dy = math.sin(a)
        for j in range(nb):
            done[j] = False
            depth[j] = 0.0
            out_r[c, j] = np.nan
            out_lab[c, j] = 0
        remaining = nb
        lo = 0
        hi = nb - 1
        ix = math.floor(px)
        iy = math.floor(py)
        sx = 1 if dx > 0 else -1
        sy = 1 if dy > 0 else -1
        inf = 1e30
        tdx = abs(1.0 / dx) if dx != 0.0 else inf
        tdy = abs(1.0 / dy) if dy != 0.0 else inf
        tmx = ((ix + 1 - px) if dx > 0 else (px - ix)) * tdx if dx != 0.0 else inf
        tmy = ((iy + 1 - py) if dy > 0 else (py - iy)) * tdy if dy != 0.0 else inf
        t0 = 0.0
        cur_tx = -(1 << 40)
        cur_ty = -(1 << 40)
        base = -1
        while remaining > 0:
            t1 = min(tmx, tmy)
            r0 = t0 * CELL_M
            r1 = min(t1 * CELL_M, max_r)
            g = 0
            am = 0
            bm = 0
            tx = ix >> TILE_SHIFT
            ty = iy >> TILE_SHIFT
            if tx != cur_tx or ty != cur_ty:
                cur_tx = tx
                cur_ty = ty
                base = -1
                if 0 <= tx < nx and 0 <= ty < ny:
                    s = slot_of[ty, tx]
                    if s >= 0:
                        base = s * (TILE_CELLS * TILE_CELLS)
            f = np.uint64(0)
            if base >= 0:
                f = np.uint64(base + ((iy & mask) << TILE_SHIFT) + (ix & mask))
                g = gflat[f]
                am = amf[f]
                bm = bmf[f]
            gz = g_height[g]
            # Ground: only the lowest flying beam can reach it first (beams are sorted by
            # elevation, so a higher one is above it at every range).
            while lo <= hi:
                if done[lo]:
                    lo += 1
                    continue
                t = tan_e[lo]
                if t >= 0.0:
                    break
                z0 = h + r0 * t
                if z0 <= gz:
                    rh = r0  # the face of a kerb
                else:
                    if h + r1 * t > gz:
                        break
                    rh = (gz - h) / t
                done[lo] = True
                remaining -= 1
                if g_returns[g]:
                    out_r[c, lo] = rh
                    out_lab[c, lo] = g_label[g]
                lo += 1
            while hi >= lo and done[hi]:
                hi -= 1
            if am != 0 or bm != 0:
                # Only beams whose height range over this cell meets [z_lo, z_hi] can stop here;
                # heights grow with the beam index at any range, so find the first by bisection
                # and stop at the first beam entirely above.
                z_lo = inf
                z_hi = -inf
                if am != 0:
                    z_lo = abf[f] * 0.01
                    z_hi = atf[f] * 0.01
                if bm != 0:
                    z_lo = min(z_lo, bbf[f] * 0.01)
                    z_hi = max(z_hi, btf[f] * 0.01)
                j0 = lo
                j1 = hi + 1
                while j0 < j1:
                    jm = (j0 + j1) // 2
                    t = tan_e[jm]
                    if h + (r1 * t if t > 0.0 else r0 * t) < z_lo:
                        j0 = jm + 1
                    else:
                        j1 = jm
                for j in range(j0, hi + 1):
                    if done[j]:
                        continue
                    t = tan_e[j]
                    if h + (r0 * t if t > 0.0 else r1 * t) > z_hi:
                        break
                    best = inf
                    best_lab = 0
                    for layer in range(2):
                        if layer == 0:
                            mat = am
                            if mat == 0:
                                continue
                            zb = abf[f] * 0.01
                            zt = atf[f] * 0.01
                        else:
                            mat = bm
                            if mat == 0:
                                continue
                            zb = bbf[f] * 0.01
                            zt = btf[f] * 0.01
                        # Ranges where the beam is inside [zb, zt], clipped to this cell.
                        if t == 0.0:
                            if h < zb or h > zt:
                                continue
                            ra = r0
                            rb = r1
                        else:
                            ra = (zb - h) / t
                            rb = (zt - h) / t
                            if ra > rb:
                                ra, rb = rb, ra
                            ra = max(ra, r0)
                            rb = min(rb, r1)
                        if ra > rb:
                            continue
                        k = m_ext[mat]
                        if k <= 0.0:
                            rh = ra
                        else:
                            need = tau[c, j] - depth[j]
                            if k * (rb - ra) < need:
                                depth[j] += k * (rb - ra)
                                continue
                            rh = ra + need / k
                        if rh < best:
                            best = rh
                            best_lab = m_label[mat]
                    if best < inf:
                        done[j] = True
                        remaining -= 1
                        out_r[c, j] = best
                        out_lab[c, j] = best_lab
            if r1 >= max_r:
                break
            t0 = t1
            if tmx < tmy:
                tmx += tdx
                ix += sx
            else:
                tmy += tdy
                iy += sy


def to_scan(image: RangeImage, model: LidarModel, *, seed: int, labels: np.ndarray | None = None) -> Scan:
    """Points of a range image with range noise, dropouts and remission, in the sensor frame L_k.

    ``labels`` (64, C) uint16 replaces the image's true labels (e.g. a network's predictions).
    A return is lost with probability ``0.02 + 0.5 (range / 120 m)^3`` (weak echoes far
    away), plus ``0.6 exp(-|elevation| / 1.5 deg)`` on the ground (echoes at grazing incidence:
    far rings on the road break up, as in KITTI). Returns a :class:`Scan`: (P, 4) float32 x, y, z,
    remission and (P,) uint32 labels, in the order of the module docstring (top beam first)."""
    rng = np.random.default_rng([int(seed), 2])
    nb, nc = model.shape
    noise = rng.standard_normal((nb, nc), dtype=np.float32) * np.float32(model.range_noise_m)
    keep_u = rng.random((nb, nc), dtype=np.float32)
    rem_noise = rng.standard_normal((nb, nc), dtype=np.float32) * np.float32(0.06)
    lab = image.label if labels is None else labels
    e = model.elevations_rad[::-1]
    points, out_labels = _to_points(
        np.ascontiguousarray(image.horizontal_m[::-1]),
        np.ascontiguousarray(image.label[::-1]),
        np.ascontiguousarray(lab[::-1]),
        np.ascontiguousarray(e),
        np.cos(e),
        np.sin(e),
        np.cos(image.azimuth_rad),
        np.sin(image.azimuth_rad),
        noise,
        keep_u,
        rem_noise,
        _REMISSION_TABLE,
        _GROUND_TABLE,
        model.min_range_m,
        model.max_range_m,
    )
    return Scan(points=points, labels=out_labels)


@numba.njit(cache=True, nogil=True)
def _to_points(
    hr, true_lab, lab, elev, ce, se, ca, sa, noise, keep_u, rem_noise, rem_table, ground_lab, min_r, max_r
):  # pragma: no cover
    nb, nc = hr.shape
    rho = np.empty((nb, nc), dtype=np.float64)
    n = 0
    for i in range(nb):
        for j in range(nc):
            rho[i, j] = -1.0
            if true_lab[i, j] == 0 or not np.isfinite(hr[i, j]):
                continue
            r = hr[i, j] / ce[i] + noise[i, j]
            if r < min_r or r > max_r:
                continue
            q = r / _RATED_RANGE_M
            drop = 0.02 + 0.5 * q * q * q
            if ground_lab[true_lab[i, j]]:
                drop += 0.6 * math.exp(-abs(elev[i]) / _GRAZING_RAD)
            if keep_u[i, j] < drop:
                continue
            rho[i, j] = r
            n += 1
    points = np.empty((n, 4), dtype=np.float32)
    labels = np.empty(n, dtype=np.uint32)
    k = 0
    for i in range(nb):
        for j in range(nc):
            r = rho[i, j]
            if r < 0.0:
                continue
            h = r * ce[i]
            points[k, 0] = h * ca[j]
            points[k, 1] = h * sa[j]
            points[k, 2] = r * se[i]
            m = rem_table[true_lab[i, j]] + rem_noise[i, j]  # the surface, not its predicted class
            points[k, 3] = min(max(m, 0.0), 1.0)
            labels[k] = lab[i, j]
            k += 1
    return points, labels


def simulate_scan(
    world: World,
    pose: SE2,
    model: LidarModel,
    *,
    seed: int,
    segmentation: SegmentationModel | None = None,
) -> Scan:
    """One simulated sweep from ``pose`` (``T_G_L``, planar, frame G): ray casting, range noise,
    remission and, given a ``segmentation`` model, the labels a network predicts (else the true
    labels). ``seed`` is the frame's: it draws everything that changes from sweep to sweep."""
    image = cast(world, pose, model, seed=seed)
    labels = None
    if segmentation is not None and segmentation.active:
        labels = predict_labels(
            image.label, image.horizontal_m, image.azimuth_rad, np.tan(model.elevations_rad), pose,
            model.height_m, segmentation, frame_seed=seed,
        )  # fmt: skip
    return to_scan(image, model, seed=seed, labels=labels)
