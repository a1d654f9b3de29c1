"""The motion prior of every scan, chosen once: IMU propagation or constant velocity.

The estimator picks one when it initialises (:class:`Mode` says which) and asks it, per
scan, for the state and covariance at the scan's end with the trajectory over the scan (for
the deskew), where a stretch without data begins, and how unsure a held pose is.
:class:`ImuPropagation` integrates the IMU (FAST-LIO2 §IV-B); :class:`ConstantVelocity`
repeats the last scan's motion, for ``--no-imu`` and recordings whose IMU cannot be used.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from luojia_map.config import EstimatorConfig, MapConfig
from luojia_map.geometry import so3_exp, so3_log
from luojia_map.lio.ieskf import ImuNoise, Segments, propagate
from luojia_map.lio.imu_buffer import ImuBuffer, ImuGaps
from luojia_map.lio.init import InitResult
from luojia_map.lio.state import BA, BG, DIM, GRAV, POS, ROT, VEL, NavState


class Mode(enum.Enum):
    """What drives the prediction: the IMU, or the LiDAR alone at constant velocity."""

    LIDAR_INERTIAL = "lidar-inertial"
    LIDAR_ONLY = "lidar-only"


@dataclass(frozen=True)
class Prediction:
    """The state at a scan's end before the LiDAR update, and how it got there."""

    x: NavState
    P: np.ndarray
    segments: Segments  # the trajectory over the interval, for the backward deskew
    gaps: ImuGaps | None  # IMU intervals bridged at constant velocity, if any


class Predictor(Protocol):
    """One motion model behind the estimator (see the module doc)."""

    @property
    def mode(self) -> Mode: ...

    def start(self) -> tuple[NavState, np.ndarray]:
        """The first state and its covariance (the world origin, gravity aligned if known)."""
        ...

    def ready(self, t_end: float, waiting: int) -> bool:
        """Can a scan ending at ``t_end`` be predicted now (``waiting`` scans queued)?"""
        ...

    def predict(self, x: NavState, P: np.ndarray, ts: float, t_end: float) -> Prediction:
        """(x, P) at ``ts`` carried to ``t_end``."""
        ...

    def silence(self, ts: float, t0: float, t_end: float) -> float | None:
        """The time to resume from when [ts, t_end] holds a stretch without data longer than
        ``imu.max_gap`` (a clock jump, an outage), else None."""
        ...

    def held_covariance(self, P: np.ndarray) -> np.ndarray:
        """P for a pose held across such a stretch: the pose is much less sure."""
        ...

    def learn(self, x_prev: NavState, x_new: NavState, dt: float) -> None:
        """Take in a registered scan ``dt`` after the previous one (no stretch between)."""
        ...

    def consumed(self, t_end: float) -> None:
        """The data up to ``t_end`` is used: drop it."""
        ...


def _inflated(P: np.ndarray, es: EstimatorConfig, velocity: bool) -> np.ndarray:
    """P plus the ``estimator.reset_*`` variances; the velocity's only if it is in the state."""
    P = P.copy()
    eye = np.eye(3)
    P[ROT, ROT] += eye * es.reset_rot_std**2
    P[POS, POS] += eye * es.reset_pos_std**2
    if velocity:  # the velocity is kept: after a clock jump it is still right
        P[VEL, VEL] += eye * es.reset_vel_std**2
    return P


def _tilt_bias_prior(P: np.ndarray, init: InitResult, sigma: float) -> None:
    """Make the horizontal accelerometer bias and the gravity tilt one unknown, in place.

    At rest the accelerometer reads f = −Rᵀg + b_a: a bias ε across gravity and a tilt of
    gravity by R·ε read the same (b_a + ε, g + Rε leave f unchanged), so the rest window
    cannot tell them apart and the initialisation puts all of it in the attitude. Only a
    turn of the platform separates them. Giving both the std ``sigma`` with that perfect
    correlation lets the filter move them together; with independent priors (a tight
    gravity, a loose bias) it explains the first turns with the bias alone and, flying the
    other way, sees twice the bias as a false acceleration (metres in a plain gallery).
    """
    R0 = init.R0
    up = -(R0.T @ init.gravity)
    up /= np.linalg.norm(up)  # the body's up at rest
    across = sigma**2 * (np.eye(3) - np.outer(up, up))  # bias across gravity, body frame
    P[BA, BA] = sigma**2 * np.eye(3)  # across it as well as along it
    P[GRAV, GRAV] += R0 @ across @ R0.T
    P[GRAV, BA] = R0 @ across
    P[BA, GRAV] = P[GRAV, BA].T


class ImuPropagation:
    """The IESKF's prediction: integrate the buffered IMU samples over each scan interval."""

    mode = Mode.LIDAR_INERTIAL

    def __init__(self, imu: ImuBuffer, init: InitResult, cfg: MapConfig) -> None:
        im = cfg.imu
        self._imu = imu
        self._init = init
        self._es = cfg.estimator
        self._max_lag = im.max_scan_lag
        self._noise = ImuNoise(
            im.gyro_noise,
            im.accel_noise,
            im.gyro_bias_walk,
            im.accel_bias_walk,
            im.gap_gyro_noise,
            im.gap_accel_noise,
        )

    def start(self) -> tuple[NavState, np.ndarray]:
        init, es = self._init, self._es
        x = NavState(R=init.R0.copy(), bg=init.gyro_bias.copy())
        x.g = init.gravity.copy()
        x.ba = init.accel_bias.copy()
        vel_std = es.init_vel_std if init.at_rest else es.init_vel_std_moving
        P = np.zeros((DIM, DIM))
        P[ROT, ROT] = np.eye(3) * es.init_rot_std**2
        P[POS, POS] = np.eye(3) * es.init_pos_std**2
        P[VEL, VEL] = np.eye(3) * vel_std**2
        P[BG, BG] = np.eye(3) * es.init_gyro_bias_std**2
        P[BA, BA] = np.eye(3) * es.init_accel_bias_std**2
        P[GRAV, GRAV] = np.eye(3) * es.init_gravity_std**2
        if init.at_rest:
            _tilt_bias_prior(P, init, es.init_accel_bias_std)
        else:  # the world, the first scan's frame, may be tilted from gravity by much more
            horizontal = (
                np.diag([1.0, 1.0, 0.0])
                * (np.linalg.norm(init.gravity) * es.init_tilt_std_moving) ** 2
            )
            P[GRAV, GRAV] += horizontal
        return x, P

    def ready(self, t_end: float, waiting: int) -> bool:
        # An IMU that stopped must not hold the scans forever: past the lag, bridge them.
        return self._imu.last_time >= t_end or waiting > self._max_lag

    def predict(self, x: NavState, P: np.ndarray, ts: float, t_end: float) -> Prediction:
        idle = -(x.R.T @ x.g)  # the specific force of constant velocity, for no data at all
        iv = self._imu.interval(ts, t_end, self._init.accel_scale, idle)
        x_new, P_new, seg = propagate(x, P, iv.knots, iv.gyro, iv.accel, self._noise, iv.gap)
        return Prediction(x_new, P_new, seg, iv.gaps)

    def silence(self, ts: float, t0: float, t_end: float) -> float | None:
        return self._imu.silence(ts, t0, t_end)

    def held_covariance(self, P: np.ndarray) -> np.ndarray:
        return _inflated(P, self._es, velocity=True)

    def learn(self, x_prev: NavState, x_new: NavState, dt: float) -> None:
        """Nothing to learn: the filter's state already holds velocity and biases."""

    def consumed(self, t_end: float) -> None:
        self._imu.trim(t_end)


class ConstantVelocity:
    """LiDAR-only prediction: the body rate and world velocity of the last scan interval.

    Each scan's prior covariance is fixed (``lidar_only.rot_std``, ``pos_std``), not carried
    from the last update: the constant-velocity guess is only as good as one interval.
    """

    mode = Mode.LIDAR_ONLY

    def __init__(self, cfg: MapConfig) -> None:
        self._es = cfg.estimator
        self._max_gap = cfg.imu.max_gap
        lo = cfg.lidar_only
        self._prior = np.diag([lo.rot_std**2] * 3 + [lo.pos_std**2] * 3)
        self._w = np.zeros(3)  # body rate (rad/s)
        self._v = np.zeros(3)  # world velocity (m/s)

    def start(self) -> tuple[NavState, np.ndarray]:
        es = self._es
        P = np.zeros((6, 6))
        P[ROT, ROT] = np.eye(3) * es.init_rot_std**2
        P[POS, POS] = np.eye(3) * es.init_pos_std**2
        return NavState(R=np.eye(3), bg=np.zeros(3)), P

    def ready(self, t_end: float, waiting: int) -> bool:
        return True

    def predict(self, x: NavState, P: np.ndarray, ts: float, t_end: float) -> Prediction:
        dt = t_end - ts
        x = x.copy()
        seg = Segments(
            t=np.array([ts]),
            R=x.R[None].copy(),
            p=x.p[None].copy(),
            v=self._v[None].copy(),
            w=self._w[None].copy(),
            acc=np.zeros((1, 3)),
        )
        x.R = x.R @ so3_exp(self._w * dt)
        x.p = x.p + self._v * dt
        return Prediction(x, self._prior.copy(), seg, None)

    def silence(self, ts: float, t0: float, t_end: float) -> float | None:
        """No scan for longer than ``imu.max_gap``: resume at this scan's start."""
        if self._max_gap <= 0 or t0 - ts <= self._max_gap:
            return None
        return min(max(ts, t0), t_end)

    def held_covariance(self, P: np.ndarray) -> np.ndarray:
        return _inflated(P, self._es, velocity=False)

    def learn(self, x_prev: NavState, x_new: NavState, dt: float) -> None:
        self._w = so3_log(x_prev.R.T @ x_new.R) / dt
        self._v = (x_new.p - x_prev.p) / dt

    def consumed(self, t_end: float) -> None:
        """Nothing is buffered."""
