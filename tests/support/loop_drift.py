"""Odometry drift injected into per-scan results, with the covariance an honest filter has.

The drift is what a filter accumulates where its scans cannot fix the pose: every scan's
motion since the last one is taken with a small error, a heading rate ``yaw_rate`` (a gyro
bias the filter did not learn) and a speed-proportional slip ``slip`` along the body's
x axis (a gallery's axis), composed on the right, so the error grows with the path as real
drift does. The covariance grows by the same process: each scan adds ``Q·dt`` (heading
variance ``yaw_var`` per second, position variance ``pos_var`` per metre travelled) in the
body frame, carried into the world and given back in the filter's convention (attitude
error in the body frame, position error in the world frame).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from luojia_map.geometry import invert_pose, make_pose, skew, so3_exp
from luojia_map.loop.se3 import adjoint, transport


@dataclass(frozen=True)
class Drift:
    yaw_rate: float = 0.0  # rad/s, the heading error's growth
    slip: float = 0.0  # m of error per m travelled, along the body's x axis
    yaw_var: float = 0.0  # rad²/s added to the heading variance
    pos_var: float = 0.0  # m²/m added to the position variance (each axis)


@dataclass(frozen=True)
class DriftedScan:
    stamp: float
    R: np.ndarray
    p: np.ndarray
    pose_cov: np.ndarray  # 6×6 in the filter's convention
    origin: np.ndarray
    points_world: np.ndarray
    intensity: np.ndarray


def drifted(
    stamps: np.ndarray,
    poses: np.ndarray,
    covs: np.ndarray,
    origins: np.ndarray,
    clouds: list[np.ndarray],
    intensities: list[np.ndarray],
    drift: Drift,
) -> Iterator[DriftedScan]:
    """The scans with ``drift`` added to their poses (points moved with them) and covariance."""
    T_prev = poses[0]
    D = poses[0].copy()  # the drifted pose
    extra = np.zeros((6, 6))  # world-frame (left) covariance the drift adds
    for k in range(len(stamps)):
        if k:
            dt = stamps[k] - stamps[k - 1]
            step = invert_pose(T_prev) @ poses[k]
            dist = float(np.linalg.norm(step[:3, 3]))
            turn = so3_exp(np.array([0.0, 0.0, drift.yaw_rate * dt]))
            err = make_pose(turn, np.array([drift.slip * dist, 0.0, 0.0]))
            D = D @ step @ err
            Q = np.zeros((6, 6))
            Q[2, 2] = drift.yaw_var * dt
            Q[3:, 3:] = np.eye(3) * drift.pos_var * dist
            extra = extra + transport(adjoint(D), Q)
            T_prev = poses[k]
        move = D @ invert_pose(poses[k])  # world-frame motion of this scan
        R, p = D[:3, :3], D[:3, 3]
        J = np.zeros((6, 6))  # world (left) → filter convention
        J[:3, :3] = R.T
        J[3:, :3] = -skew(p)
        J[3:, 3:] = np.eye(3)
        yield DriftedScan(
            stamp=float(stamps[k]),
            R=R.copy(),
            p=p.copy(),
            pose_cov=covs[k] + transport(J, extra),
            origin=move[:3, :3] @ origins[k] + move[:3, 3],
            points_world=(clouds[k].astype(float) @ move[:3, :3].T + move[:3, 3]),
            intensity=intensities[k],
        )
