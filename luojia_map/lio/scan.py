"""Scan preprocessing and backward-propagation undistortion (deskew to the scan end)."""

from __future__ import annotations

import numpy as np

from luojia_map import native
from luojia_map.geometry import skew, sum_sq_rows
from luojia_map.lio.ieskf import Segments
from luojia_map.lio.state import rotate_by_rotvec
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
    noise tags (FAST-LIO2 keeps tag & 0x30 ∈ {0x00, 0x10}), then keeps every n-th point.
    """
    if scan.num_points == 0:
        return np.zeros((0, 3)), np.zeros(0), np.zeros(0, np.float32)
    core = native.kernels()
    if core is not None:
        return core.select_points(
            scan.points, scan.offsets, scan.intensity, scan.tag, scan.t0, blind, max_range,
            drop_noise_tags, every_nth,
        )  # fmt: skip
    pts = np.asarray(scan.points, dtype=np.float64)
    r2 = sum_sq_rows(pts)
    ok = np.isfinite(r2) & (r2 >= blind * blind) & (r2 <= max_range * max_range) & (r2 > 0)
    if drop_noise_tags:
        t = np.asarray(scan.tag) & 0x30
        ok &= (t == 0x00) | (t == 0x10)
    offsets = np.asarray(scan.offsets, dtype=np.float64)
    ok &= np.isfinite(offsets)
    idx = np.flatnonzero(ok)
    if every_nth > 1:
        idx = idx[::every_nth]
    return pts[idx], scan.t0 + offsets[idx], np.asarray(scan.intensity, np.float32)[idx]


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
    becomes R_endᵀ (R(t) q + p(t) − p_end). Points are grouped by interval (one
    ``searchsorted`` on time-sorted points) and each group is a few (n, 3) @ (3, 3) products:
    Exp(ω τ) ≈ I + τ[ω]× + ½τ²[ω]×² where |ω|τ < 0.05 rad (error < 2·10⁻⁵ of the range),
    exact Rodrigues otherwise (long intervals: IMU gaps, the LiDAR-only mode). The compiled
    kernel (exact Rodrigues per point) runs when built.
    """
    q = np.asarray(points_imu, dtype=float)
    n = len(q)
    m = len(seg.t)
    if n == 0 or m == 0:
        return q.copy()
    times = np.asarray(times, dtype=float)
    core = native.kernels()
    if core is not None:
        return core.deskew(q, times, seg.t, seg.R, seg.p, seg.v, seg.w, seg.acc, R_end, p_end)
    order = None
    if n > 1 and not np.all(times[1:] >= times[:-1]):
        order = np.argsort(times, kind="stable")
        times, q = times[order], q[order]
    cuts = np.concatenate([[0], np.searchsorted(times, seg.t[1:], side="left"), [n]])
    A = np.einsum("ji,mjk->mik", R_end, seg.R)  # R_endᵀ R_j
    b = (seg.p - p_end) @ R_end
    c = seg.v @ R_end
    d = seg.acc @ R_end
    out = np.empty_like(q)
    for j in range(m):  # loop over IMU intervals (~20 per scan), not points
        lo, hi = cuts[j], cuts[j + 1]
        if hi <= lo:
            continue
        qs = q[lo:hi]
        tau = (times[lo:hi] - seg.t[j])[:, None]
        w = seg.w[j]
        if float(np.linalg.norm(w)) * float(np.max(np.abs(tau))) < 0.05:
            W = skew(w)
            AW = A[j] @ W
            Y = qs @ np.hstack([A[j].T, AW.T, (AW @ W).T])  # one (n,3)@(3,9) product
            res = Y[:, :3] + tau * Y[:, 3:6] + (0.5 * tau * tau) * Y[:, 6:]
        else:
            res = rotate_by_rotvec(np.broadcast_to(w, qs.shape) * tau, qs) @ A[j].T
        res += b[j] + c[j] * tau + 0.5 * d[j] * tau * tau
        out[lo:hi] = res
    if order is not None:
        back = np.empty_like(out)
        back[order] = out
        out = back
    return out
