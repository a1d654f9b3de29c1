"""What went wrong in a run, counted: the problem counts, notes, outages and warning texts.

Messy input never raises in the estimator: empty scans, out-of-order stamps, IMU gaps and
degenerate geometry are counted here as they happen, and turned at the end into one
human-readable warning per kind of problem (``report.json["warnings"]``, ``["counts"]``).
"""

from __future__ import annotations

import numpy as np

from luojia_map.config import MapConfig
from luojia_map.lio.imu_buffer import ImuGaps
from luojia_map.lio.predictor import Mode
from luojia_map.lio.stretches import Stretch

#: The warning of each simply counted problem, in the order they are reported.
_COUNTED = {
    "empty_scans": "{n} scans had no usable points (all blind, out of range or noise)",
    "scan_time_not_increasing": "{n} scans skipped: their end time did not increase",
    "time_jumps": "{n} time jumps over {time_jump:g} s between scans",
    "imu_out_of_order": "{n} IMU samples out of order or duplicated, dropped",
    "imu_non_finite": "{n} IMU samples with NaN/inf, dropped",
    "no_effective_points": "{n} scans without enough plane matches: IMU-only pose",
}

_PRIOR = {Mode.LIDAR_INERTIAL: "IMU", Mode.LIDAR_ONLY: "constant-velocity prior"}


class Diagnostics:
    """Counts and notes of one run, with the bookkeeping its warnings need."""

    def __init__(self, cfg: MapConfig) -> None:
        self._max_gap = cfg.imu.max_gap
        self._time_jump = cfg.estimator.time_jump
        self._counts: dict[str, int] = {}
        self._notes: list[str] = []
        self._longest_closed_gap = 0.0  # longest IMU outage bridged at constant velocity (s) ...
        self._gap_open: tuple[float, float] | None = None  # ... but the latest (start, length)
        self._reset_time = -np.inf  # the last discontinuity reset (no outage before counts)
        self._longest_reset = 0.0  # longest stretch a reset skipped (s)
        # Σ uuᵀ over degenerate scans, u the weakest world direction of the position block.
        self._deg_scatter = np.zeros((3, 3))

    # ------------------------------------------------------------------ events
    def count(self, key: str, n: int = 1) -> None:
        self._counts[key] = self._counts.get(key, 0) + n

    def note(self, text: str) -> None:
        """A one-off warning (initialisation, a switch to LiDAR-only)."""
        self._notes.append(text)

    def scan_interval(self, dt: float) -> None:
        """The time from the last scan's end to this one's: a long one is a time jump."""
        if dt > self._time_jump:
            self.count("time_jumps")

    def discontinuity(self, skipped: float) -> None:
        """A stretch of ``skipped`` s without data was found (not yet decided how to cross)."""
        self.count("discontinuities")
        self._longest_reset = max(self._longest_reset, skipped)

    def held(self, resume: float, t_prev: float) -> None:
        """The pose was held across the stretch (prediction from ``resume``, not ``t_prev``)."""
        self.count("discontinuities_held")
        if self._gap_open is not None and self._gap_open[0] < t_prev:
            # an outage that ran into this one was bridged only up to the last scan
            self._gap_open = (self._gap_open[0], t_prev - self._gap_open[0])
        self._reset_time = resume

    def imu_gaps(self, gaps: ImuGaps) -> None:
        """IMU intervals bridged at constant velocity; the latest outage stays open, as a
        reset may still cut it short."""
        self.count("imu_gap_intervals", gaps.count)
        start, length = gaps.longest(self._reset_time)
        if self._gap_open is not None and self._gap_open[0] != start:
            self._longest_closed_gap = max(self._longest_closed_gap, self._gap_open[1])
        length = max(length, self._gap_open[1]) if self._gap_open else length
        self._gap_open = (start, length)

    def degenerate(self, weakest: np.ndarray) -> None:
        """A degenerate scan, ``weakest`` its least constrained world direction."""
        self.count("degenerate_scans")
        self._deg_scatter += np.outer(weakest, weakest)

    # ----------------------------------------------------------------- results
    @property
    def counts(self) -> dict[str, int]:
        return dict(self._counts)

    @property
    def degenerate_axis(self) -> list[float] | None:
        """The world direction most degenerate scans could not fix (principal axis of their
        weakest position eigenvectors, sign-free, largest component made positive)."""
        if not self._counts.get("degenerate_scans"):
            return None
        _, V = np.linalg.eigh(self._deg_scatter)
        u = V[:, -1]
        u = u if u[np.argmax(np.abs(u))] > 0 else -u
        return [float(v) for v in u]

    def warnings(self, mode: Mode, stretches: list[Stretch]) -> list[str]:
        """Human-readable warnings (one per kind of problem, with counts); ``mode`` names
        what carried the directions the LiDAR could not see during ``stretches``."""
        msgs = list(self._notes)
        c = self._counts
        for key, fmt in _COUNTED.items():
            if c.get(key):
                msgs.append(fmt.format(n=c[key], time_jump=self._time_jump))
        if stretches:
            msgs.append(_stretch_warning(stretches, _PRIOR[mode]))
        if c.get("discontinuities"):
            held = c.get("discontinuities_held", 0)
            msgs.append(
                f"{c['discontinuities']} stretches over {self._max_gap:g} s without "
                f"data (longest {self._longest_reset:.3f} s): {held} not bridged, the pose "
                "held (the next scan fit it better: a clock jump or a stop), "
                f"{c['discontinuities'] - held} bridged at constant velocity"
            )
        if c.get("imu_gap_intervals"):
            longest = max(self._longest_closed_gap, self._gap_open[1] if self._gap_open else 0.0)
            msgs.append(
                f"IMU gaps: {c['imu_gap_intervals']} intervals without IMU data (longest "
                f"{longest:.3f} s), bridged at constant velocity"
            )
        return msgs


def _stretch_warning(stretches: list[Stretch], prior: str) -> str:
    """One line on the stretches: how long in all, the longest, and how unsure it ended."""
    total = sum(s.t_end - s.t_start for s in stretches)
    longest = max(stretches, key=lambda s: s.t_end - s.t_start)
    u = np.round(np.asarray(longest.direction), 2) + 0.0  # + 0.0: no "-0.00"
    return (
        f"the LiDAR could not fix the position along one direction for {total:.1f} s in "
        f"{len(stretches)} stretch{'es' if len(stretches) > 1 else ''} (a plain gallery or "
        f"corridor; the {prior} carried it): the longest, {longest.t_end - longest.t_start:.1f} s "
        f"over {longest.length_m:.0f} m along [{u[0]:.2f}, {u[1]:.2f}, {u[2]:.2f}], ended "
        f"with a standard deviation of {longest.std_m:.2f} m along it "
        "(report.json degeneracy.stretches)"
    )
