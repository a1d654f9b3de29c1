"""The IMU samples not yet consumed: checked on arrival, cut to a scan interval, gaps found.

The buffer keeps the samples from just before the last processed scan's end onwards (one
before it, so the next interval can interpolate from it). For a scan interval it gives the
IMU values at the knots of the propagation (every sample inside, the two ends interpolated),
flags the knot intervals with no data (longer than ``imu.gap``: bridged at constant
velocity), and finds a silence longer than ``imu.max_gap`` (a clock jump, a driver outage)
that the estimator should not integrate across.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from luojia_map.config import ImuConfig
from luojia_map.types import ImuSample

#: Why a sample was dropped (the diagnostics count key).
Rejection = Literal["imu_out_of_order", "imu_non_finite"]


@dataclass(frozen=True)
class ImuGaps:
    """The knot intervals of one prediction without IMU data, and the outages they lie in.

    An outage is the time between the samples around it, not the scan interval (a 1 s
    outage spans ten): from the last sample before it (or the interval's start) to the first
    after it (or, the IMU not back yet, the scan's end).
    """

    count: int  # knot intervals flagged as gaps
    start: np.ndarray  # (count,) outage start of each flagged interval
    end: np.ndarray  # (count,) outage end of each flagged interval

    def longest(self, floor: float) -> tuple[float, float]:
        """The longest outage (start, length), none counted from before ``floor``."""
        start = np.maximum(self.start, floor)
        length = self.end - start
        j = int(np.argmax(length))
        return float(start[j]), float(length[j])


@dataclass(frozen=True)
class ImuInterval:
    """The IMU over one prediction interval, at the knots the propagation integrates over."""

    knots: np.ndarray  # (M+1,) times: the start, every sample inside, the end
    gyro: np.ndarray  # (M+1, 3) rad/s at the knots
    accel: np.ndarray  # (M+1, 3) m/s² at the knots (scaled)
    gap: np.ndarray  # (M,) bool: no IMU data over the knot interval
    gaps: ImuGaps | None  # the flagged intervals' outages, None when there is none


class ImuBuffer:
    """Time-ordered, finite IMU samples, trimmed as scans are processed."""

    def __init__(self, cfg: ImuConfig) -> None:
        self._gap = cfg.gap
        self._max_gap = cfg.max_gap
        self._t: list[float] = []
        self._gyro: list[np.ndarray] = []
        self._accel: list[np.ndarray] = []

    def __len__(self) -> int:
        return len(self._t)

    def append(self, sample: ImuSample) -> Rejection | None:
        """Keep a sample, or say why not: a stamp not after the last one, or NaN/inf values."""
        if self._t and sample.t <= self._t[-1]:
            return "imu_out_of_order"
        g = np.asarray(sample.gyro, dtype=float)
        a = np.asarray(sample.accel, dtype=float)
        if not (np.all(np.isfinite(g)) and np.all(np.isfinite(a))):
            return "imu_non_finite"
        self._t.append(float(sample.t))
        self._gyro.append(g)
        self._accel.append(a)
        return None

    @property
    def first_time(self) -> float:
        return self._t[0] if self._t else -np.inf

    @property
    def last_time(self) -> float:
        """The newest sample's time (-inf when empty): scans ending later must wait."""
        return self._t[-1] if self._t else -np.inf

    @property
    def span(self) -> float:
        """Seconds between the oldest and the newest sample (0 when empty)."""
        return (self._t[-1] - self._t[0]) if self._t else 0.0

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Times (N,), gyro (N, 3) and accelerometer (N, 3) of every buffered sample."""
        return (
            np.asarray(self._t),
            np.asarray(self._gyro).reshape(-1, 3),
            np.asarray(self._accel).reshape(-1, 3),
        )

    def trim(self, t_end: float) -> None:
        """Drop the samples a scan ending at ``t_end`` consumed (keep the last one before)."""
        if not self._t:
            return
        k = int(np.searchsorted(np.asarray(self._t), t_end, side="right")) - 1
        if k > 0:
            del self._t[:k], self._gyro[:k], self._accel[:k]

    def interval(
        self, ts: float, t_end: float, accel_scale: float, idle_accel: np.ndarray
    ) -> ImuInterval:
        """The IMU over [ts, t_end]: values at the knots, gap flags and outages.

        Without any sample the whole interval is one gap, at zero rate and ``idle_accel``
        (the specific force of constant velocity); the accelerometer is multiplied by
        ``accel_scale`` (the rest initialisation's unit fix).
        """
        T, G, A = self.arrays()
        A = A * accel_scale
        knots = np.concatenate([[ts], T[(T > ts) & (T < t_end)], [t_end]])
        if len(T) == 0:
            gap = np.ones(len(knots) - 1, bool)
            gyro, accel = np.zeros((len(knots), 3)), np.tile(idle_accel, (len(knots), 1))
            outage = ImuGaps(len(gap), np.array([ts]), np.array([t_end]))
            return ImuInterval(knots, gyro, accel, gap, outage)
        gyro = np.stack([np.interp(knots, T, G[:, c]) for c in range(3)], axis=1)
        accel = np.stack([np.interp(knots, T, A[:, c]) for c in range(3)], axis=1)
        mids = 0.5 * (knots[:-1] + knots[1:])
        i = np.searchsorted(T, mids)
        prev = np.where(i > 0, T[np.maximum(i - 1, 0)], -np.inf)
        nxt = np.where(i < len(T), T[np.minimum(i, len(T) - 1)], np.inf)
        gap = (nxt - prev) > self._gap
        gaps: ImuGaps | None = None
        if gap.any():
            start = np.where(np.isfinite(prev), prev, knots[:-1])[gap]
            end = np.where(np.isfinite(nxt), nxt, t_end)[gap]
            gaps = ImuGaps(int(gap.sum()), start, end)
        return ImuInterval(knots, gyro, accel, gap, gaps)

    def silence(self, ts: float, t0: float, t_end: float) -> float | None:
        """The time to resume from when [ts, t_end] holds a stretch without a sample longer
        than ``imu.max_gap`` (the first sample after it, at most the scan start), else None.

        Bridging such a stretch at constant velocity is right if the platform kept moving,
        but a clock jump of 10 s (the data seamless) lands the pose metres off, beyond the
        reach of the scan-to-map matching. An IMU outage while the scans go on is never one:
        each scan interval is short, and the LiDAR bridges it.
        """
        if self._max_gap <= 0:
            return None
        T = np.asarray(self._t)
        edges = np.concatenate([[ts], T[(T > ts) & (T < t_end)], [t_end]])
        spans = np.diff(edges)
        k = int(np.argmax(spans))
        if spans[k] <= self._max_gap:
            return None
        back = edges[k + 1] if k + 1 < len(edges) - 1 else t_end  # first sample after it
        return float(min(max(ts, min(back, t0)), t_end))
