"""Static initialisation: gravity direction and magnitude, gyro bias and accelerometer scale.

FAST-LIO2 averages ~10 IMU samples (0.1 s) and keeps the first IMU frame as the world frame
(anchors §A.7). The LUOJIA Explorer paper rests for 2 s; we average that window, rotate the
world so the mean specific force points along +z (a z-up, gravity-aligned world), take the
mean gyro rate as its bias. A rest reading within ``imu.gravity_tolerance`` (5 %) of standard
gravity means an accelerometer bias along gravity; further off (a g-vs-m/s² slip, a badly
scaled driver) the accelerometer is scaled so rest reads standard gravity, as FAST-LIO2 always
does. A variance test decides whether the window was really at rest; if not, a warning is
raised and the first ``fallback`` seconds are used.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from luojia_map.config import ImuConfig
from luojia_map.errors import RecordingError
from luojia_map.geometry import so3_exp


@dataclass
class InitResult:
    R0: np.ndarray  # initial attitude, body → world (gravity aligned, zero yaw)
    gyro_bias: np.ndarray
    accel_bias: np.ndarray
    accel_scale: float
    gravity: np.ndarray  # world gravity vector (m/s²)
    measured_gravity: float  # |mean specific force| before scaling (m/s²)
    at_rest: bool
    window_s: float
    samples: int
    gyro_std: float
    accel_std: float
    warnings: list[str] = field(default_factory=list)

    def to_report(self) -> dict[str, Any]:
        return {
            "gravity": self.gravity.tolist(),
            "gravity_magnitude_measured": self.measured_gravity,
            "gyro_bias": self.gyro_bias.tolist(),
            "accel_bias": self.accel_bias.tolist(),
            "accel_scale": self.accel_scale,
            "at_rest": self.at_rest,
            "window_s": self.window_s,
            "samples": self.samples,
            "gyro_std": self.gyro_std,
            "accel_std": self.accel_std,
        }


def align_to_z(u: np.ndarray) -> np.ndarray:
    """The smallest rotation R with R·u ∥ +z (so its yaw is zero)."""
    u = np.asarray(u, dtype=float) / np.linalg.norm(u)
    z = np.array([0.0, 0.0, 1.0])
    axis = np.cross(u, z)
    s = np.linalg.norm(axis)
    c = float(np.dot(u, z))
    if s < 1e-12:
        return np.eye(3) if c > 0 else so3_exp(np.array([np.pi, 0.0, 0.0]))
    return so3_exp(axis / s * np.arctan2(s, c))


def static_init(t: np.ndarray, gyro: np.ndarray, accel: np.ndarray, cfg: ImuConfig) -> InitResult:
    """Initialise from the IMU samples (t (N,), gyro (N,3) rad/s, accel (N,3) m/s²).

    ``cfg`` gives the rest window and its fallback, the rest tests, the samples a window
    needs, standard gravity and the tolerance that tells an accelerometer bias from a scale
    slip.
    """
    window, fallback, gravity = cfg.init_time, cfg.fallback_init_time, cfg.gravity
    t = np.asarray(t, dtype=float)
    warnings: list[str] = []
    sel = t <= t[0] + window
    g_std = float(np.max(np.std(gyro[sel], axis=0)))
    a_std = float(np.max(np.std(accel[sel], axis=0)))
    at_rest = bool(
        g_std <= cfg.rest_gyro_std
        and a_std <= cfg.rest_accel_std
        and sel.sum() >= cfg.min_init_samples
    )
    used = window
    if not at_rest:
        warnings.append(
            f"the recording does not start at rest (first {window:g} s: gyro std {g_std:.3f} "
            f"rad/s, accel std {a_std:.3f} m/s²); initialised from the first {fallback:g} s"
        )
        sel = t <= t[0] + fallback
        if sel.sum() < 2:
            sel = np.arange(len(t)) < min(len(t), cfg.min_init_samples)
        used = fallback
    mean_a = accel[sel].mean(axis=0)
    mean_g = gyro[sel].mean(axis=0)
    mag = float(np.linalg.norm(mean_a))
    if mag < 1e-6:
        raise RecordingError("the accelerometer reads zero during initialisation")
    if abs(mag - 1.0) < 0.2:
        warnings.append(
            f"the accelerometer reads {mag:.3f} at rest: it looks like g, not m/s²; scaled"
        )
    # A moving start gives no clean bias: keep the gyro mean only when it is a rest window.
    bg = mean_g if at_rest else np.zeros(3)
    # A few % off standard gravity is an accelerometer bias along gravity (the MID-360's
    # ICM-40609 has tens of mg); more is a unit or scale problem, fixed by scaling.
    if abs(mag - gravity) <= cfg.gravity_tolerance * gravity:
        scale = 1.0
        # only at rest is the difference a bias; in motion it is the platform's acceleration
        ba = mean_a * (1.0 - gravity / mag) if at_rest else np.zeros(3)
    else:
        scale = gravity / mag
        ba = np.zeros(3)
    return InitResult(
        R0=align_to_z(mean_a),
        gyro_bias=bg,
        accel_bias=ba,
        accel_scale=scale,
        gravity=np.array([0.0, 0.0, -gravity]),
        measured_gravity=mag,
        at_rest=at_rest,
        window_s=used,
        samples=int(sel.sum()),
        gyro_std=g_std,
        accel_std=a_std,
        warnings=warnings,
    )
