"""A tiny analytic world for testing the estimator without the simulator or any file.

A box room with box obstacles is ray-cast exactly; the IMU body follows closed-form
position and ZYX Euler angles (after a rest period), so angular rate and specific force are
exact, and a noise-free IMU can pin the propagation to numerical precision.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field

import numpy as np

from luojia_map.sensors import MID360_T_LI
from luojia_map.types import STANDARD_GRAVITY, ImuSample, LidarScan

GRAVITY = np.array([0.0, 0.0, -STANDARD_GRAVITY])


def _bump(tau: np.ndarray, w: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """f = (1 − cos wτ)² for τ > 0 (else 0) and its first two derivatives (C² at τ = 0)."""
    tau = np.maximum(tau, 0.0)
    c, s = np.cos(w * tau), np.sin(w * tau)
    f = (1 - c) ** 2
    f1 = 2 * (1 - c) * w * s
    f2 = 2 * w * w * (s * s + (1 - c) * c)
    return f, f1, f2


@dataclass
class AnalyticMotion:
    """Position A·f(ωτ) per axis and Euler angles B·f(ωτ), τ = t − rest (ZYX: yaw, pitch, roll)."""

    rest: float = 2.0
    pos_amp: tuple[float, float, float] = (0.8, 0.6, 0.3)
    pos_freq: tuple[float, float, float] = (0.9, 1.3, 0.7)
    ang_amp: tuple[float, float, float] = (0.5, 0.15, 0.12)  # yaw, pitch, roll (rad)
    ang_freq: tuple[float, float, float] = (0.8, 1.7, 1.1)
    start: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def _terms(self, t: np.ndarray):
        t = np.atleast_1d(np.asarray(t, dtype=float))
        tau = t - self.rest
        pos = [_bump(tau, w) for w in self.pos_freq]
        ang = [_bump(tau, w) for w in self.ang_freq]
        p = np.stack([a * f[0] for a, f in zip(self.pos_amp, pos, strict=True)], 1) + self.start
        acc = np.stack([a * f[2] for a, f in zip(self.pos_amp, pos, strict=True)], 1)
        e = np.stack([a * f[0] for a, f in zip(self.ang_amp, ang, strict=True)], 1)
        de = np.stack([a * f[1] for a, f in zip(self.ang_amp, ang, strict=True)], 1)
        return p, acc, e, de

    def pose(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Body → world rotations (N, 3, 3) and positions (N, 3)."""
        p, _, e, _ = self._terms(t)
        return euler_zyx(e[:, 0], e[:, 1], e[:, 2]), p

    def velocity(self, t: np.ndarray) -> np.ndarray:
        t = np.atleast_1d(np.asarray(t, dtype=float))
        tau = t - self.rest
        return np.stack(
            [a * _bump(tau, w)[1] for a, w in zip(self.pos_amp, self.pos_freq, strict=True)], 1
        )

    def imu(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Exact body angular rate (N, 3) and specific force Rᵀ(p̈ − g) (N, 3)."""
        _p, acc, e, de = self._terms(t)
        yaw, pitch, roll = e[:, 0], e[:, 1], e[:, 2]
        dy, dp, dr = de[:, 0], de[:, 1], de[:, 2]
        sr, cr, sp, cp = np.sin(roll), np.cos(roll), np.sin(pitch), np.cos(pitch)
        w = np.stack([dr - dy * sp, dp * cr + dy * cp * sr, -dp * sr + dy * cp * cr], axis=1)
        R = euler_zyx(yaw, pitch, roll)
        f = np.einsum("nji,nj->ni", R, acc - GRAVITY)
        return w, f


def euler_zyx(yaw: np.ndarray, pitch: np.ndarray, roll: np.ndarray) -> np.ndarray:
    """R = Rz(yaw)·Ry(pitch)·Rx(roll), stacked."""
    cy, sy, cp, sp, cr, sr = (np.cos(yaw), np.sin(yaw), np.cos(pitch), np.sin(pitch),
                              np.cos(roll), np.sin(roll))  # fmt: skip
    R = np.empty((len(yaw), 3, 3))
    R[:, 0, 0] = cy * cp
    R[:, 0, 1] = cy * sp * sr - sy * cr
    R[:, 0, 2] = cy * sp * cr + sy * sr
    R[:, 1, 0] = sy * cp
    R[:, 1, 1] = sy * sp * sr + cy * cr
    R[:, 1, 2] = sy * sp * cr - cy * sr
    R[:, 2, 0] = -sp
    R[:, 2, 1] = cp * sr
    R[:, 2, 2] = cp * cr
    return R


@dataclass
class BoxWorld:
    """An axis-aligned room (seen from inside) and solid boxes inside it."""

    room: tuple[tuple[float, ...], tuple[float, ...]] = ((-4.0, -3.5, -1.2), (5.0, 4.0, 2.3))
    boxes: tuple = (
        ((1.5, 1.0, -1.2), (2.3, 1.8, 0.2)),
        ((-3.0, -2.8, -1.2), (-2.0, -1.5, 1.0)),
        ((-1.0, 2.6, -0.5), (0.5, 4.0, 1.4)),
        ((3.2, -3.5, -1.2), (5.0, -2.2, 0.6)),
    )

    def raycast(self, origins: np.ndarray, dirs: np.ndarray) -> np.ndarray:
        """Range along each unit ray to the first surface (inf if none)."""
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / dirs
            lo, hi = np.asarray(self.room[0]), np.asarray(self.room[1])
            t1, t2 = (lo - origins) * inv, (hi - origins) * inv
            best = np.nanmin(np.maximum(t1, t2), axis=1)  # leaving the room
            for blo, bhi in self.boxes:
                a = (np.asarray(blo) - origins) * inv
                b = (np.asarray(bhi) - origins) * inv
                tn = np.nanmax(np.minimum(a, b), axis=1)
                tf = np.nanmin(np.maximum(a, b), axis=1)
                hit = (tn <= tf) & (tn > 1e-6)
                best = np.where(hit & (tn < best), tn, best)
        return best


def synthetic_messages(
    duration: float = 6.0,
    motion: AnalyticMotion | None = None,
    world: BoxWorld | None = None,
    points_per_scan: int = 4000,
    scan_rate: float = 10.0,
    imu_rate: float = 200.0,
    range_noise: float = 0.0,
    gyro_noise: float = 0.0,
    accel_noise: float = 0.0,
    t0: float = 100.0,
    seed: int = 0,
    t_li: np.ndarray = MID360_T_LI,
) -> Iterator[LidarScan | ImuSample]:
    """Time-ordered LidarScan/ImuSample stream (accel in m/s²; points in the LiDAR frame).

    A scan stamped t0 carries points measured over [t0, t0 + 1/rate); like a driver, it is
    emitted at its stamp, before the IMU samples of its own interval.
    """
    motion = motion or AnalyticMotion()
    world = world or BoxWorld()
    rng = np.random.default_rng(seed)
    imu_t = t0 + np.arange(0.0, duration + 1e-9, 1.0 / imu_rate)
    gyro, acc = motion.imu(imu_t - t0)
    gyro = gyro + gyro_noise * rng.standard_normal(gyro.shape)
    acc = acc + accel_noise * rng.standard_normal(acc.shape)
    scan_t = t0 + np.arange(0.0, duration - 1.0 / scan_rate + 1e-9, 1.0 / scan_rate)
    events = [(t, 1, i) for i, t in enumerate(imu_t)] + [(t, 0, i) for i, t in enumerate(scan_t)]
    events.sort()
    for t, kind, i in events:
        if kind == 1:
            yield ImuSample(t=float(t), gyro=gyro[i], accel=acc[i])
        else:
            yield make_scan(float(t), motion, world, points_per_scan, scan_rate, range_noise,
                            rng, t0, t_li)  # fmt: skip


def make_scan(
    t: float,
    motion: AnalyticMotion,
    world: BoxWorld,
    n: int,
    scan_rate: float,
    range_noise: float,
    rng: np.random.Generator,
    t0: float,
    t_li: np.ndarray = MID360_T_LI,
) -> LidarScan:
    """Cast one scan: each point from the LiDAR pose at its own time."""
    offsets = np.sort(rng.uniform(0.0, 1.0 / scan_rate, n))
    offsets[-1] = (1.0 / scan_rate) * (1 - 1e-6)
    az = rng.uniform(-np.pi, np.pi, n)
    el = np.deg2rad(rng.uniform(-7.0, 52.0, n))
    d_l = np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], 1)
    R, p = motion.pose(t - t0 + offsets)
    origin = p + np.einsum("nij,j->ni", R, t_li)
    d_w = np.einsum("nij,nj->ni", R, d_l)
    rng_m = world.raycast(origin, d_w)
    ok = np.isfinite(rng_m)
    rng_m = rng_m + range_noise * rng.standard_normal(n)
    pts = d_l * rng_m[:, None]
    return LidarScan.from_points(t, pts[ok], offsets=offsets[ok], intensity=np.full(ok.sum(), 50.0))
