"""numpy reference of the IESKF's IMU propagation (all intervals at once where it can)."""

from __future__ import annotations

import numpy as np

from luojia_map.geometry import skew, so3_exp, so3_right_jacobian
from luojia_map.lio.state import BA, BG, DIM, GRAV, POS, ROT, VEL


def propagate(
    R0: np.ndarray,
    p0: np.ndarray,
    v0: np.ndarray,
    bg: np.ndarray,
    ba: np.ndarray,
    g: np.ndarray,
    P: np.ndarray,
    t: np.ndarray,
    gyro: np.ndarray,
    accel: np.ndarray,
    noise: np.ndarray,
    gap: np.ndarray,
) -> tuple[np.ndarray, ...]:
    """The compiled ``propagate``: FAST-LIO2 T-RO 2022 §IV-B (eqs. 2-8), right perturbation.

    From the state (R0, p0, v0, biases, gravity) and covariance P at t[0], over the knots t
    with the IMU values at them; ``noise`` holds the gyro, accel, gyro-bias, accel-bias,
    gap-rate and gap-accel densities. Interval j uses the mean of its end samples, the exact
    rotation for a constant rate and the specific force rotated at the mid-attitude; a gap
    interval holds the rate at zero world acceleration. P ← F_x P F_xᵀ + F_w Q F_wᵀ interval
    by interval. Returns the end R, p, v, P and per interval its start R, p, v, its rate and world
    acceleration (the deskew segments).
    """
    t = np.asarray(t, dtype=float)
    m = len(t) - 1
    gap = np.asarray(gap, bool)
    q_gyro, q_accel, q_gyro_bias, q_accel_bias, q_gap_gyro, q_gap_accel = noise
    dts = np.diff(t)
    w = 0.5 * (gyro[:-1] + gyro[1:]) - bg
    a = 0.5 * (accel[:-1] + accel[1:]) - ba
    phi = w * dts[:, None]
    exps = so3_exp(phi)
    half = so3_exp(0.5 * phi)
    jrs = so3_right_jacobian(phi)
    # Attitudes at the interval starts: a chain of 3×3 products, the only sequential part.
    Rs = np.empty((m, 3, 3))
    R = R0
    for j in range(m):
        Rs[j] = R
        R = R @ exps[j]
    Rm = Rs @ half  # mid-interval attitudes
    a = np.where(gap[:, None], np.einsum("mji,j->mi", Rm, -g), a)  # gap: cancel gravity
    acc = np.einsum("mij,mj->mi", Rm, a) + g
    acc[gap] = 0.0
    dt = dts[:, None]
    dv = acc * dt
    vs = v0 + np.concatenate([np.zeros((1, 3)), np.cumsum(dv, axis=0)[:-1]])
    dp = vs * dt + 0.5 * acc * dt * dt
    ps = p0 + np.concatenate([np.zeros((1, 3)), np.cumsum(dp, axis=0)[:-1]])
    # Error-state transitions F_x (T-RO 2022 eq. 7); the specific force is rotated at the
    # mid-attitude R·Exp(φ/2), hence "half".
    d3 = dts[:, None, None]
    dv_dth = -np.einsum("mij,mjk->mik", Rs, skew(np.einsum("mij,mj->mi", half, a))) * d3
    eye3 = np.eye(3)
    F = np.tile(np.eye(DIM), (m, 1, 1))
    F[:, ROT, ROT] = np.swapaxes(exps, 1, 2)
    F[:, ROT, BG] = -jrs * d3
    F[:, POS, ROT] = 0.5 * dv_dth * d3
    F[:, POS, VEL] = eye3 * d3
    F[:, POS, BA] = -0.5 * Rm * d3 * d3
    F[:, POS, GRAV] = 0.5 * eye3 * d3 * d3
    F[:, VEL, ROT] = dv_dth
    F[:, VEL, BA] = -Rm * d3
    F[:, VEL, GRAV] = eye3 * d3
    # Discrete noise F_w Q F_wᵀ: isotropic densities make it diagonal, σ²·Δt per block.
    qd = np.zeros((m, DIM))
    # where the IMU is silent the held rate and velocity are guesses: the gap densities
    qd[:, ROT] = (np.where(gap, q_gap_gyro, q_gyro) ** 2 * dts)[:, None]
    qd[:, VEL] = (np.where(gap, q_gap_accel, q_accel) ** 2 * dts)[:, None]
    qd[:, BG] = (q_gyro_bias**2 * dts)[:, None]
    qd[:, BA] = (q_accel_bias**2 * dts)[:, None]
    diag = np.diag_indices(DIM)
    P = P.copy()
    for j in range(m):
        P = F[j] @ P @ F[j].T
        P[diag] += qd[j]
    P = 0.5 * (P + P.T)
    return R, ps[-1] + dp[-1], vs[-1] + dv[-1], P, Rs, ps, vs, w, acc
