"""numpy references of the point filter and the backward-propagation deskew."""

from __future__ import annotations

import numpy as np

from luojia_map.geometry import skew
from luojia_map.lio.ieskf import Segments


def select_points(
    points: np.ndarray,
    offsets: np.ndarray,
    intensity: np.ndarray,
    tag: np.ndarray,
    t0: float,
    blind: float,
    max_range: float,
    drop_noise_tags: bool,
    every_nth: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The compiled ``select_points``: finite points with blind² ≤ r² ≤ max_range², Livox tag
    bits 4-5 00 or 01 (if asked), a finite time; then every n-th. Points (float64), absolute
    times, intensity."""
    pts = np.asarray(points, dtype=np.float64)
    r2 = np.einsum("ij,ij->i", pts, pts)
    ok = np.isfinite(r2) & (r2 >= blind * blind) & (r2 <= max_range * max_range) & (r2 > 0)
    if drop_noise_tags:
        t = np.asarray(tag) & 0x30
        ok &= (t == 0x00) | (t == 0x10)
    offsets = np.asarray(offsets, dtype=np.float64)
    ok &= np.isfinite(offsets)
    idx = np.flatnonzero(ok)[:: max(every_nth, 1)]
    return pts[idx], t0 + offsets[idx], np.asarray(intensity, np.float32)[idx]


def rotate_by_rotvec(phi: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Exp(φᵢ)·qᵢ for stacked (N, 3) rotation vectors and vectors (Rodrigues on vectors)."""
    theta = np.linalg.norm(phi, axis=1)
    small = theta < 1e-9
    safe = np.where(small, 1.0, theta)
    k = phi / safe[:, None]
    c = np.cos(theta)[:, None]
    s = np.sin(theta)[:, None]
    kq = np.einsum("ij,ij->i", k, q)[:, None]
    out = q * c + np.cross(k, q) * s + k * kq * (1.0 - c)
    out[small] = q[small] + np.cross(phi[small], q[small])
    return out


def undistort(
    points_imu: np.ndarray, times: np.ndarray, seg: Segments, R_end: np.ndarray, p_end: np.ndarray
) -> np.ndarray:
    """The compiled ``deskew``: each point into the IMU frame at the scan end.

    A point at t in interval j sees R(t) = R_j Exp(ω_j τ), p(t) = p_j + v_j τ + ½ a_j τ²
    (τ = t − t_j) and becomes R_endᵀ (R(t) q + p(t) − p_end). Points are grouped by interval;
    Exp(ω τ) ≈ I + τ[ω]× + ½τ²[ω]×² where |ω|τ < 0.05 rad (error < 2·10⁻⁵ of the range),
    exact Rodrigues otherwise. The compiled kernel is exact Rodrigues everywhere.
    """
    q = np.asarray(points_imu, dtype=float)
    times = np.asarray(times, dtype=float)
    n, m = len(q), len(seg.t)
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
            res = qs @ A[j].T + tau * (qs @ AW.T) + (0.5 * tau * tau) * (qs @ (AW @ W).T)
        else:
            res = rotate_by_rotvec(np.broadcast_to(w, qs.shape) * tau, qs) @ A[j].T
        out[lo:hi] = res + b[j] + c[j] * tau + 0.5 * d[j] * tau * tau
    back = np.empty_like(out)
    back[order] = out
    return back
