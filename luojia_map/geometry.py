"""Rigid-body math, the one SO(3) module: exp/log, Jacobian, quaternions, poses, Umeyama.

Shared by the estimator, the evaluation and the export transforms.

Rotations are 3×3 matrices; quaternions are (x, y, z, w) as in TUM files and ROS. Functions
accept a single vector or a stack (..., 3) so per-point work stays vectorised.
"""

from __future__ import annotations

import math

import numpy as np

_EPS = 1e-10


def skew(v: np.ndarray) -> np.ndarray:
    """The cross-product matrix [v]× (stacked for (..., 3) input)."""
    v = np.asarray(v, dtype=float)
    out = np.zeros(v.shape[:-1] + (3, 3))
    out[..., 0, 1], out[..., 0, 2] = -v[..., 2], v[..., 1]
    out[..., 1, 0], out[..., 1, 2] = v[..., 2], -v[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -v[..., 1], v[..., 0]
    return out


def so3_exp(phi: np.ndarray) -> np.ndarray:
    """Exp map so(3) → SO(3) (Rodrigues), with a Taylor form near zero."""
    phi = np.asarray(phi, dtype=float)
    theta = np.linalg.norm(phi, axis=-1)[..., None, None]
    K = skew(phi)
    small = theta < 1e-6
    safe = np.where(small, 1.0, theta)
    a = np.where(small, 1.0 - theta**2 / 6.0, np.sin(safe) / safe)
    b = np.where(small, 0.5 - theta**2 / 24.0, (1.0 - np.cos(safe)) / safe**2)
    return np.eye(3) + a * K + b * (K @ K)


def so3_log(R: np.ndarray) -> np.ndarray:
    """Log map SO(3) → so(3) as a rotation vector, robust near 0 and π.

    One matrix away from π (the filter's case, each iteration) takes a closed form:
    w = vee(R − Rᵀ)/2 = sinθ·k, θ = atan2(|w|, (tr R − 1)/2), φ = θ/sinθ · w; scipy's
    per-call overhead was ~0.1 ms, a fifth of an update. Stacks and θ near π go to scipy.
    """
    R = np.asarray(R, dtype=float)
    if R.shape == (3, 3):
        w = 0.5 * np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
        c = 0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1.0)
        if c > -0.9:  # θ < 154°: w is well conditioned
            s = math.sqrt(w @ w)
            theta = math.atan2(s, c)
            return w * (1.0 + theta * theta / 6.0 if s < 1e-8 else theta / s)
    from scipy.spatial.transform import Rotation

    flat = R.reshape(-1, 3, 3)
    vec = Rotation.from_matrix(flat).as_rotvec()
    return vec.reshape(R.shape[:-2] + (3,))


def so3_right_jacobian(phi: np.ndarray) -> np.ndarray:
    """Right Jacobian J_r(φ) of SO(3), Exp(φ + δ) ≈ Exp(φ) Exp(J_r(φ) δ), for (..., 3) input.

    J_r = I − (1 − cosθ)/θ² [φ]× + (θ − sinθ)/θ³ [φ]×², with the series of both coefficients
    below θ = 1e-6 (the compiled propagation uses the same form).
    """
    phi = np.asarray(phi, dtype=float)
    theta = np.linalg.norm(phi, axis=-1)[..., None, None]
    K = skew(phi)
    small = theta < 1e-6
    safe = np.where(small, 1.0, theta)
    a = np.where(small, 0.5 - theta**2 / 24.0, (1.0 - np.cos(safe)) / safe**2)
    b = np.where(small, 1.0 / 6.0 - theta**2 / 120.0, (safe - np.sin(safe)) / safe**3)
    return np.eye(3) - a * K + b * (K @ K)


def quat_to_matrix(q_xyzw: np.ndarray) -> np.ndarray:
    """Unit quaternion(s) (x, y, z, w) → rotation matrix (matrices)."""
    from scipy.spatial.transform import Rotation

    q = np.asarray(q_xyzw, dtype=float)
    return Rotation.from_quat(q.reshape(-1, 4)).as_matrix().reshape(q.shape[:-1] + (3, 3))


def matrix_to_quat(R: np.ndarray) -> np.ndarray:
    """Rotation matrix (matrices) → unit quaternion(s) (x, y, z, w) with w ≥ 0."""
    from scipy.spatial.transform import Rotation

    R = np.asarray(R, dtype=float)
    q = Rotation.from_matrix(R.reshape(-1, 3, 3)).as_quat()
    q = np.where(q[:, 3:4] < 0, -q, q)
    return q.reshape(R.shape[:-2] + (4,))


def make_pose(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """4×4 homogeneous transform(s) from rotation(s) and translation(s)."""
    R = np.asarray(R, dtype=float)
    t = np.asarray(t, dtype=float)
    T = np.zeros(R.shape[:-2] + (4, 4))
    T[..., :3, :3] = R
    T[..., :3, 3] = t
    T[..., 3, 3] = 1.0
    return T


def invert_pose(T: np.ndarray) -> np.ndarray:
    """Inverse of rigid transform(s) without a general matrix inverse."""
    R = T[..., :3, :3]
    t = T[..., :3, 3]
    Rt = np.swapaxes(R, -1, -2)
    return make_pose(Rt, -(Rt @ t[..., None])[..., 0])


def umeyama(
    source: np.ndarray, target: np.ndarray, with_scale: bool = False
) -> tuple[np.ndarray, np.ndarray, float]:
    """Least-squares similarity (R, t, c) with target ≈ c·R·source + t.

    Umeyama, "Least-squares estimation of transformation parameters between two point
    patterns", IEEE PAMI 13(4), 1991, eqs. (34)-(43). ``source`` and ``target`` are (N, 3).
    """
    x = np.asarray(source, dtype=float)
    y = np.asarray(target, dtype=float)
    if x.shape != y.shape or x.ndim != 2 or x.shape[1] != 3:
        raise ValueError("umeyama needs two (N, 3) arrays of the same shape")
    if len(x) < 3:
        raise ValueError("umeyama needs at least 3 point pairs")
    mu_x, mu_y = x.mean(axis=0), y.mean(axis=0)
    xc, yc = x - mu_x, y - mu_y
    sigma_x = (xc**2).sum() / len(x)
    cov = yc.T @ xc / len(x)
    U, D, Vt = np.linalg.svd(cov)
    if np.linalg.matrix_rank(cov) < 2:
        raise ValueError("umeyama: points are degenerate (collinear or coincident)")
    S = np.eye(3)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:
        S[2, 2] = -1.0
    R = U @ S @ Vt
    c = float(np.trace(np.diag(D) @ S) / sigma_x) if with_scale else 1.0
    t = mu_y - c * R @ mu_x
    return R, t, c
