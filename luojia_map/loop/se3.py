"""SE(3) for the pose graph: level frames, adjoints, small-angle errors and covariance algebra.

Conventions (those of open3d's pose graph, which the optimiser is): a 6-vector is
``(ω, ρ)``, rotation first; an edge's error is a *right* perturbation,
``T_true = T · Exp(e)``, so its covariance lives in the frame the edge maps from. World-frame
(left) perturbations, ``T_true = Exp(ε) · T``, add along a chain of edges, which is what
lets the candidate search sum a whole odometry chain with one prefix sum.
"""

from __future__ import annotations

import numpy as np

from luojia_map.geometry import invert_pose, make_pose, skew, so3_exp, so3_log


def yaw_of(R: np.ndarray) -> np.ndarray:
    """Heading (rad) of rotation(s) about the world z axis (the body's x axis projected)."""
    R = np.asarray(R, dtype=float)
    return np.arctan2(R[..., 1, 0], R[..., 0, 0])


def rot_z(yaw: np.ndarray | float) -> np.ndarray:
    """Rotation(s) about z by ``yaw``."""
    yaw = np.asarray(yaw, dtype=float)
    c, s = np.cos(yaw), np.sin(yaw)
    R = np.zeros(yaw.shape + (3, 3))
    R[..., 0, 0], R[..., 0, 1], R[..., 1, 0], R[..., 1, 1] = c, -s, s, c
    R[..., 2, 2] = 1.0
    return R


def level_frame(R: np.ndarray, p: np.ndarray) -> np.ndarray:
    """The gravity-aligned frame of a body pose: its position, its heading only.

    A submap kept in this frame has a horizontal floor whatever the drone's roll and pitch,
    so its bird's-eye image (:mod:`.place`) compares with any other by a 2-D motion.
    """
    return make_pose(rot_z(yaw_of(R)), p)


def adjoint(T: np.ndarray) -> np.ndarray:
    """Ad(T) for (ω, ρ) ordering: ``T·Exp(ξ)·T⁻¹ = Exp(Ad(T)·ξ)``; stacks (..., 4, 4) too."""
    R, t = T[..., :3, :3], T[..., :3, 3]
    A = np.zeros(T.shape[:-2] + (6, 6))
    A[..., :3, :3] = R
    A[..., 3:, 3:] = R
    A[..., 3:, :3] = skew(t) @ R
    return A


def transport(A: np.ndarray, S: np.ndarray) -> np.ndarray:
    """``A·S·Aᵀ`` (a covariance moved by a linear map), stacked over leading axes."""
    return A @ S @ np.swapaxes(A, -1, -2)


def pose_error(T_ref: np.ndarray, T: np.ndarray) -> np.ndarray:
    """The right-perturbation e with ``T = T_ref·Exp(e)`` (first order in the translation)."""
    D = invert_pose(T_ref) @ T
    return np.concatenate([so3_log(D[:3, :3]), D[:3, 3]])


def exp_small(e: np.ndarray) -> np.ndarray:
    """``Exp(e)`` with the translation taken as is (the inverse of :func:`pose_error`)."""
    e = np.asarray(e, dtype=float)
    return make_pose(so3_exp(e[:3]), e[3:])


def sym_abs(S: np.ndarray) -> np.ndarray:
    """|S| for a symmetric matrix: its eigenvalues made positive (V·|Λ|·Vᵀ)."""
    lam, V = np.linalg.eigh(0.5 * (S + S.T))
    return (V * np.abs(lam)) @ V.T


def psd_part(S: np.ndarray) -> np.ndarray:
    """The positive part of a symmetric matrix (its negative eigenvalues set to zero)."""
    lam, V = np.linalg.eigh(0.5 * (S + S.T))
    return (V * np.maximum(lam, 0.0)) @ V.T


def filter_to_world(R: np.ndarray, P6: np.ndarray) -> np.ndarray:
    """The filter's pose covariance with its rotation part moved into the world frame.

    The estimator perturbs the attitude on the right (body frame) and the position in the
    world frame (:mod:`luojia_map.lio.state`); rotating the attitude block by R makes both
    world-frame, so covariances of different scans can be compared and subtracted.
    """
    J = np.zeros((6, 6))
    J[:3, :3] = R
    J[3:, 3:] = np.eye(3)
    return transport(J, P6)


def interpolate_pose(A: np.ndarray, B: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Poses from A (w = 0) to B (w = 1): rotation along the geodesic, translation linear."""
    w = np.asarray(w, dtype=float).reshape(-1)
    axis = so3_log(A[:3, :3].T @ B[:3, :3])
    R = A[:3, :3] @ so3_exp(w[:, None] * axis)
    t = (1.0 - w)[:, None] * A[:3, 3] + w[:, None] * B[:3, 3]
    return make_pose(R, t)
