"""A scan's estimate that moved further than any IMU reading allows: detected, re-initialised.

Corrupt input that slips past the readers (a plausible but wrong stamp, a scan that matches
the map at a wrong place) can make the filter's state jump or blow up. No platform carrying
a MID-360 moves further in ``dt`` than its last velocity plus the IMU's full-scale
acceleration can take it, so a jump beyond that (plus a margin for the update's own
corrections) is an estimation failure. The scan is then left out (no map or grid insert, no
pose correction): the filter restarts at the last good pose with its velocity and a fresh,
wide covariance, as at the start of the run, and the run goes on.
"""

from __future__ import annotations

import numpy as np

from luojia_map.lio.diagnostics import Diagnostics
from luojia_map.lio.fit import Estimate, Fit
from luojia_map.lio.predictor import Mode, Predictor
from luojia_map.sensors import MID360_IMU_ACCEL_RANGE

#: Margins beyond the kinematic bound: what an update may legitimately correct at once.
POSITION_MARGIN_M = 1.0
VELOCITY_MARGIN_MPS = 5.0


def jump(prev: Estimate, fit: Fit, t_end: float, inertial: bool = True) -> float | None:
    """How far (m) the estimate jumped beyond what the IMU allows, None when it did not.

    Without an IMU (``inertial`` false: the state holds no velocity) only a state that is no
    longer finite counts as a jump.
    """
    dt = max(t_end - prev.t, 0.0)
    x0, x1 = prev.x, fit.x
    if not (np.isfinite(x1.p).all() and np.isfinite(x1.v).all() and np.isfinite(x1.R).all()):
        return float("inf")
    if not inertial:
        return None
    speed = float(np.linalg.norm(x0.v)) if np.isfinite(x0.v).all() else 0.0
    moved = float(np.linalg.norm(x1.p - x0.p))
    reach = speed * dt + 0.5 * MID360_IMU_ACCEL_RANGE * dt * dt + POSITION_MARGIN_M
    dv = float(np.linalg.norm(x1.v - x0.v)) if np.isfinite(x0.v).all() else 0.0
    if moved > reach or dv > MID360_IMU_ACCEL_RANGE * dt + VELOCITY_MARGIN_MPS:
        return moved
    return None


def checked_fit(
    fit: Fit, prev: Estimate | None, t_end: float, predictor: Predictor, diagnostics: Diagnostics
) -> Fit:
    """``fit``, or the re-initialised state in its place when it jumped (counted, noted).

    ``prev`` is the estimate the fit started from (None before the filter has one).
    """
    if prev is None:
        return fit
    moved = jump(prev, fit, t_end, inertial=predictor.mode is Mode.LIDAR_INERTIAL)
    if moved is None:
        return fit
    if not diagnostics.counts.get("state_jumps"):
        diagnostics.note(
            f"the estimate jumped {moved:.3g} m in {t_end - prev.t:.3f} s at t = {t_end:.3f} s, "
            "further than the IMU's full scale allows (corrupt data): re-initialised at the "
            'last good pose (report.json counts "state_jumps" says how often)'
        )
    diagnostics.count("state_jumps")
    x = prev.x.copy()
    if not np.isfinite(x.v).all():
        x.v = np.zeros(3)
    _, P = predictor.start()  # the covariance of a fresh start
    empty = np.zeros((0, 3))
    return Fit(
        x=x,
        P=P,
        q_end=empty,
        ds=empty,
        ds_int=np.zeros(0),
        gaps=fit.gaps,
        resume=fit.resume,
        timings_ms=fit.timings_ms,
    )
