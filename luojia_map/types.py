"""Sensor data types shared by the readers, the simulator and the estimator.

Everything here is in SI units: seconds (float64, in the recording's own clock), metres,
rad/s and m/s². Readers convert on the way in, so nothing downstream has to guess.
"""

from __future__ import annotations

import functools
import io
from dataclasses import dataclass, field
from typing import Any

import numpy as np

#: Standard gravity, used to convert the MID-360 driver's accelerations (in g) to m/s².
STANDARD_GRAVITY = 9.80665


@dataclass
class LidarScan:
    """One LiDAR frame with per-point timing, as a MID-360 delivers it.

    ``t0`` is the frame's start time (the driver's ``timebase`` / header stamp); ``offsets``
    are each point's time after ``t0`` in seconds, so a point was measured at ``t0 + offsets[i]``.
    """

    t0: float
    points: np.ndarray  # (N, 3) float32, sensor frame, metres
    offsets: np.ndarray  # (N,) float32 seconds after t0 (0 when the source has no per-point time)
    intensity: np.ndarray  # (N,) float32 (Livox reflectivity 0..255, or the cloud's intensity)
    tag: np.ndarray  # (N,) uint8 Livox tag (0 when the source has none)
    line: np.ndarray  # (N,) uint8 laser line / ring (0 when the source has none)
    frame_id: str = ""
    has_point_times: bool = True

    def __post_init__(self) -> None:
        n = len(self.points)
        for name in ("offsets", "intensity", "tag", "line"):
            arr = getattr(self, name)
            if len(arr) != n:
                raise ValueError(f"LidarScan.{name} has {len(arr)} entries for {n} points")

    @property
    def num_points(self) -> int:
        return len(self.points)

    @functools.cached_property
    def t_end(self) -> float:
        """Time of the last point (the time a deskewed scan is expressed at).

        Cached: the estimator asks at every IMU sample while the scan waits for the IMU.
        """
        return self.t0 + (float(self.offsets.max()) if len(self.offsets) else 0.0)

    def select(self, mask: np.ndarray) -> LidarScan:
        """A scan holding only the points where ``mask`` is true (or at the given indices)."""
        return LidarScan(
            t0=self.t0,
            points=self.points[mask],
            offsets=self.offsets[mask],
            intensity=self.intensity[mask],
            tag=self.tag[mask],
            line=self.line[mask],
            frame_id=self.frame_id,
            has_point_times=self.has_point_times,
        )

    @staticmethod
    def from_points(
        t0: float,
        points: np.ndarray,
        offsets: np.ndarray | None = None,
        intensity: np.ndarray | None = None,
        tag: np.ndarray | None = None,
        line: np.ndarray | None = None,
        frame_id: str = "",
    ) -> LidarScan:
        """Build a scan filling absent per-point fields with zeros."""
        pts = np.ascontiguousarray(points, dtype=np.float32).reshape(-1, 3)
        n = len(pts)

        def _or_zeros(a: np.ndarray | None, dtype: type) -> np.ndarray:
            return np.zeros(n, dtype) if a is None else np.ascontiguousarray(a, dtype=dtype)

        return LidarScan(
            t0=float(t0),
            points=pts,
            offsets=_or_zeros(offsets, np.float32),
            intensity=_or_zeros(intensity, np.float32),
            tag=_or_zeros(tag, np.uint8),
            line=_or_zeros(line, np.uint8),
            frame_id=frame_id,
            has_point_times=offsets is not None,
        )


@dataclass
class ImuSample:
    """One IMU reading: angular rate in rad/s, specific force in m/s² (REP-145 sense)."""

    t: float
    gyro: np.ndarray  # (3,) float64 rad/s
    accel: np.ndarray  # (3,) float64 m/s²


@dataclass
class Trajectory:
    """Timestamped poses: positions (N,3) and unit quaternions (N,4) in x, y, z, w order."""

    stamps: np.ndarray
    positions: np.ndarray
    quaternions: np.ndarray
    meta: dict[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.stamps)


def format_tum(
    traj: Trajectory,
    stamps_ns: np.ndarray | None = None,
    epoch: int = 0,
    header: bool = False,
) -> str:
    """TUM text ``t x y z qx qy qz qw``: 9 decimals (ns) for t and positions, 12 for q.

    With ``stamps_ns`` (integer ns after the whole-second ``epoch``) the stamps are printed
    exactly, digit for digit, instead of from float64 (which at 1.7e9 s is only good to
    about 0.2 µs). ``header`` adds a ``#`` comment line, which evo and our reader skip.
    """
    body = np.column_stack([traj.positions, traj.quaternions]).reshape(-1, 7)
    buf = io.StringIO()
    np.savetxt(buf, body, fmt=["%.9f"] * 3 + ["%.12f"] * 4)
    rows = buf.getvalue().splitlines()
    if stamps_ns is None:
        stamps = [f"{t:.9f}" for t in np.asarray(traj.stamps, dtype=float)]
    else:
        ns = np.asarray(stamps_ns, dtype=np.int64)
        sec, frac = np.divmod(ns, 1_000_000_000)
        stamps = [f"{epoch + a}.{b:09d}" for a, b in zip(sec.tolist(), frac.tolist(), strict=True)]
    head = "# timestamp tx ty tz qx qy qz qw\n" if header else ""
    return head + "".join(f"{t} {r}\n" for t, r in zip(stamps, rows, strict=True))
