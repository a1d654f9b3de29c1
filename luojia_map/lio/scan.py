"""Scan preprocessing and backward-propagation undistortion (deskew to the scan end)."""

from __future__ import annotations

import numpy as np

from luojia_map.lio.ieskf import Segments
from luojia_map.native import core
from luojia_map.types import LidarScan


def preprocess(
    scan: LidarScan,
    blind: float,
    max_range: float,
    drop_noise_tags: bool = True,
    every_nth: int = 1,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Valid points of a scan: (N, 3) float64 LiDAR-frame points, absolute times, intensity.

    Drops non-finite and zero points, points inside the blind radius or beyond range, Livox
    noise tags (FAST-LIO2 keeps tag & 0x30 ∈ {0x00, 0x10}) and points without a finite time,
    then keeps every n-th point: one compiled pass (``select_points``).
    """
    if scan.num_points == 0:
        return np.zeros((0, 3)), np.zeros(0), np.zeros(0, np.float32)
    return core.select_points(
        scan.points, scan.offsets, scan.intensity, scan.tag, scan.t0, blind, max_range,
        drop_noise_tags, every_nth,
    )  # fmt: skip


def undistort(
    points_imu: np.ndarray,
    times: np.ndarray,
    seg: Segments,
    R_end: np.ndarray,
    p_end: np.ndarray,
) -> np.ndarray:
    """Move each point, measured at its own time, into the IMU frame at the scan end.

    Backward propagation (FAST-LIO2 T-RO 2022 §IV-B.2): a point at t in IMU interval j sees
    the pose R(t) = R_j Exp(ω_j τ), p(t) = p_j + v_j τ + ½ a_j τ² (τ = t − t_j); the point
    becomes R_endᵀ (R(t) q + p(t) − p_end). The compiled ``deskew`` finds each point's
    interval by binary search (points in any order) and rotates it by exact Rodrigues.
    """
    q = np.asarray(points_imu, dtype=float)
    if len(q) == 0 or len(seg.t) == 0:
        return q.copy()
    times = np.asarray(times, dtype=float)
    return core.deskew(q, times, seg.t, seg.R, seg.p, seg.v, seg.w, seg.acc, R_end, p_end)
