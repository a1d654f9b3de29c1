"""Where the IMU carried a direction: the stretches of a run the LiDAR could not see along it.

A scan carries a direction when the degeneracy guard found it weak and the scan's information
along it, after the guard, pins the position there to worse than ``estimator.carried_std``
on its own (the axis of a plain gallery beyond the range of both ends). A
stretch is a run of such scans whose direction stays the same (within 30°); a glimpse of
the direction shorter than ``estimator.stretch_merge`` does not end it, unless it re-located
the pose (the standard deviation along the direction fell to half or less). For each stretch the
report gives the times, the direction, the path length flown and the position standard
deviation along the direction at its last carried scan: how far the dead reckoning may be
off there (``report.json["degeneracy"]["stretches"]``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from luojia_map.config import EstimatorConfig
from luojia_map.lio.matching import Visibility

#: Two carried directions within this angle belong to the same stretch (|cos| above it).
_SAME_DIRECTION_COS = float(np.cos(np.deg2rad(30.0)))


@dataclass(frozen=True)
class Stretch:
    """One stretch the IMU carried (times in the recording's clock, world frame)."""

    t_start: float
    t_end: float
    direction: tuple[float, float, float]  # unit, sign-free (largest component positive)
    length_m: float  # path length flown during the stretch
    std_m: float  # position std along the direction at its last carried scan
    scans: int

    def to_dict(self) -> dict[str, object]:
        return {
            "t_start": self.t_start,
            "t_end": self.t_end,
            "duration_s": self.t_end - self.t_start,
            "direction": [round(c, 4) for c in self.direction],
            "length_m": self.length_m,
            "std_m": self.std_m,
            "scans": self.scans,
        }


def carried_direction(
    vis: Visibility | None, hth: np.ndarray | None, r: float, max_std: float
) -> np.ndarray | None:
    """The direction a scan left to the IMU, or None: its least trusted weak direction u,
    when the information the update used along it, uᵀHᵀH u / r, is below 1/max_std²."""
    if vis is None or hth is None or not vis.degenerate:
        return None
    trust = np.where(vis.noisy, vis.trust, np.inf)
    u = vis.directions[int(np.argmin(trust))]
    information = float(u @ hth[3:, 3:] @ u) / r
    return u.copy() if information * max_std**2 < 1.0 else None


def _sign_free(u: np.ndarray) -> np.ndarray:
    return u if u[np.argmax(np.abs(u))] > 0 else -u


@dataclass
class _Open:
    """The stretch being collected."""

    t_start: float
    t_last: float  # the last carried scan
    length: float = 0.0  # path flown so far
    length_last: float = 0.0  # ... up to the last carried scan
    std: float = 0.0  # position std along the direction at the last carried scan
    scans: int = 0
    scatter: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))  # Σ uuᵀ

    def axis(self) -> np.ndarray:
        _, V = np.linalg.eigh(self.scatter)
        return _sign_free(V[:, -1])


class StretchTracker:
    """Collects the stretches scan by scan (bounded: one open stretch, a list of closed)."""

    def __init__(self, es: EstimatorConfig) -> None:
        self._r = es.meas_cov
        self._max_std = es.carried_std
        self._merge = es.stretch_merge
        self._closed: list[Stretch] = []
        self._open: _Open | None = None
        self._last_p: np.ndarray | None = None
        self.carried_scans = 0

    def carried(self, vis: Visibility | None, hth: np.ndarray | None) -> np.ndarray | None:
        """The direction a scan with this visibility and used HᵀH left to the IMU, or None."""
        return carried_direction(vis, hth, self._r, self._max_std)

    def scan(self, t: float, p: np.ndarray, P_pos: np.ndarray, u: np.ndarray | None) -> None:
        """Take in one scan: its end time, position, position covariance and the direction
        it left to the IMU (:meth:`carried`), if any."""
        if self._open is not None and self._last_p is not None:
            self._open.length += float(np.linalg.norm(p - self._last_p))
        self._last_p = p.copy()
        op = self._open
        if op is not None and u is not None and abs(float(u @ op.axis())) < _SAME_DIRECTION_COS:
            self._close()  # another direction: another stretch
            op = None
        if u is None:
            if op is not None and (t - op.t_last >= self._merge or self._relocated(op, P_pos)):
                self._close()
            return
        self.carried_scans += 1
        if op is None:
            op = self._open = _Open(t_start=t, t_last=t)
        op.scatter += np.outer(u, u)
        op.scans += 1
        op.t_last = t
        op.length_last = op.length
        op.std = float(np.sqrt(max(float(u @ P_pos @ u), 0.0)))

    @staticmethod
    def _relocated(op: _Open, P_pos: np.ndarray) -> bool:
        """The LiDAR fixed the direction again: its std is half what it was or less."""
        u = op.axis()
        return float(np.sqrt(max(float(u @ P_pos @ u), 0.0))) <= 0.5 * op.std

    def _close(self) -> None:
        op, self._open = self._open, None
        if op is None or op.t_last - op.t_start < self._merge:  # a moment: not a stretch
            return
        d = op.axis()
        self._closed.append(
            Stretch(
                t_start=op.t_start,
                t_end=op.t_last,
                direction=(float(d[0]), float(d[1]), float(d[2])),
                length_m=op.length_last,
                std_m=op.std,
                scans=op.scans,
            )
        )

    def finish(self) -> list[Stretch]:
        """Close the open stretch (the run ended) and return them all, in time order."""
        self._close()
        return list(self._closed)
