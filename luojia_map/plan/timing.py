"""Time along a plan: the initial trapezoid timing, the final reallocation, the setpoints.

The initial spline cruises at ``max_vel / cruise_margin`` (EGO's ``ts = d / v_max · 1.2``).
Reallocation afterwards lengthens the knot span by ratio = max(v/v_max, √(a/a_max),
∛(j/j_max)) over the derivative control points: refitting the same curve at the longer span is
exact for a uniform B-spline (the control points stay, derivatives scale by 1/ratio^k), so the
limits then hold everywhere (convex hull) and the path is unchanged.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from luojia_map.plan.bspline import UniformBspline, fit_bspline, resample_polyline
from luojia_map.plan.config import PlanConfig


def _trapezoid_times(
    length: float, v: float, a: float
) -> tuple[float, Callable[[np.ndarray], np.ndarray]]:
    """Duration and s(t) of a rest-to-rest trapezoidal (or triangular) speed profile."""
    t_acc = v / a
    if a * t_acc**2 >= length:  # triangular: never reaches v
        t_acc = math.sqrt(length / a)
        v = a * t_acc
        t_cruise = 0.0
    else:
        t_cruise = (length - a * t_acc**2) / v
    total = 2 * t_acc + t_cruise

    def s_of(t: np.ndarray) -> np.ndarray:
        t = np.clip(t, 0, total)
        s1 = 0.5 * a * np.minimum(t, t_acc) ** 2
        s2 = v * np.clip(t - t_acc, 0, t_cruise)
        td = np.clip(t - t_acc - t_cruise, 0, t_acc)
        s3 = v * td - 0.5 * a * td**2
        result: np.ndarray = np.minimum(s1 + s2 + s3, length)
        return result

    return total, s_of


def initial_spline(polyline: np.ndarray, spacing: float, cfg: PlanConfig) -> UniformBspline:
    """B-spline through the polyline, timed by a trapezoid at the cruise speed."""
    seg = np.linalg.norm(np.diff(polyline, axis=0), axis=1)
    s_cum = np.concatenate([[0.0], np.cumsum(seg)])
    length = float(s_cum[-1])
    margin = cfg.cruise_margin
    v_c, a_c = cfg.max_vel / margin, cfg.max_acc / margin
    total, s_of = _trapezoid_times(length, v_c, a_c)
    ts = spacing / cfg.max_vel * margin
    K = max(math.ceil(total / ts), 4)
    s = s_of(np.linspace(0.0, total, K + 1))
    # Sample the polyline at arc-lengths s; densify it first so interpolation stays on it.
    dense = resample_polyline(polyline, min(spacing, 0.05))
    ds = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(dense, axis=0), axis=1))])
    ds *= length / max(ds[-1], 1e-12)
    way = np.stack([np.interp(s, ds, dense[:, d]) for d in range(3)], axis=1)
    return fit_bspline(way, total / K)


def reallocation_ratio(spline: UniformBspline, cfg: PlanConfig) -> float:
    """max(v/v_max, √(a/a_max), ∛(j/j_max)) over the derivative control points."""
    ratios = [1e-12]
    for order, limit in ((1, cfg.max_vel), (2, cfg.max_acc), (3, cfg.max_jerk)):
        D = spline.derivative_control_points(order)
        if len(D):
            ratios.append((np.linalg.norm(D, axis=1).max() / limit) ** (1.0 / order))
    return float(max(ratios))


def reallocate(spline: UniformBspline, cfg: PlanConfig) -> tuple[UniformBspline, float]:
    """Lengthen the knot span so every limit holds (ratio 1 means already feasible)."""
    ratio = reallocation_ratio(spline, cfg)
    if ratio <= 1.0 + cfg.limit_tolerance:
        return spline, 1.0
    ratio *= 1.0 + 1e-9
    return UniformBspline(spline.control_points.copy(), spline.ts * ratio), ratio


@dataclass(frozen=True)
class Setpoints:
    """The trajectory sampled for a flight controller (the rows of plan.csv)."""

    t: np.ndarray  # (n,) s from the start, the end time included
    pos: np.ndarray  # (n, 3) m
    vel: np.ndarray  # (n, 3) m/s
    acc: np.ndarray  # (n, 3) m/s²
    yaw: np.ndarray  # (n,) rad, along the horizontal velocity


def setpoints(spline: UniformBspline, rate_hz: float) -> Setpoints:
    """Time, position, velocity, acceleration and yaw at ``rate_hz`` (end time included)."""
    T = spline.duration
    t = np.arange(0.0, T, 1.0 / rate_hz)
    if len(t) == 0 or T - t[-1] > 1e-9:
        t = np.append(t, T)
    pos, vel, acc = (spline.evaluate(t, k) for k in (0, 1, 2))
    speed = np.linalg.norm(vel[:, :2], axis=1)
    yaw = np.arctan2(vel[:, 1], vel[:, 0])
    moving = speed > 1e-3
    if moving.any():
        # Hold the heading where the vehicle (nearly) stops: nearest moving sample's yaw.
        idx = np.flatnonzero(moving)
        pick = idx[np.clip(np.searchsorted(idx, np.arange(len(t))), 0, len(idx) - 1)]
        yaw = np.where(moving, yaw, yaw[pick])
    else:
        yaw = np.zeros(len(t))
    return Setpoints(t=t, pos=pos, vel=vel, acc=acc, yaw=yaw)
