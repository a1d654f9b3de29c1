"""Error-state iterated Kalman filter: IMU propagation and the iterated LiDAR update.

Equations follow Xu & Zhang, "FAST-LIO", RA-L 2021, and Xu et al., "FAST-LIO2", T-RO 2022:
- propagation (T-RO 2022 §IV-B, eqs. 2-8): x ← x ⊞ (Δt·f(x, u)), P ← F_x P F_xᵀ + F_w Q F_wᵀ;
- iterated update (T-RO 2022 §IV-C, eqs. 11-18) with the gain in *state* dimension,
  K = (HᵀR⁻¹H + P⁻¹)⁻¹HᵀR⁻¹ (LUOJIA Explorer paper Eq. 1), which for point-to-plane residuals
  with R = r·I only needs the 6×6 accumulation HᵀH, however many points there are.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from luojia_map.geometry import so3_right_jacobian
from luojia_map.lio.state import DIM, ROT, NavState, boxminus, boxplus
from luojia_map.native import core


@dataclass(frozen=True)
class ImuNoise:
    """Continuous-time noise densities; discrete covariances are σ²·Δt per interval.

    Stating them as densities (not FAST-LIO's per-sample ``acc_cov``) makes the filter
    independent of the IMU rate.
    """

    gyro: float = 0.01  # rad/s/√Hz
    accel: float = 0.1  # m/s²/√Hz
    gyro_bias: float = 1e-4  # rad/s²/√Hz (random walk)
    accel_bias: float = 1e-4  # m/s³/√Hz (random walk)
    gap_gyro: float = 0.1  # rad/s/√Hz: how far the rate held across an IMU gap may be off
    gap_accel: float = 1.0  # m/s²/√Hz: ... and the velocity (a drone's manoeuvres)


@dataclass
class Segments:
    """Per-interval states of a forward propagation, kept for the backward undistortion.

    Interval j starts at ``t[j]`` with pose (``R[j]``, ``p[j]``), velocity ``v[j]``, and has a
    constant body rate ``w[j]`` and world acceleration ``acc[j]`` (gravity included).
    """

    t: np.ndarray  # (M,)
    R: np.ndarray  # (M, 3, 3)
    p: np.ndarray  # (M, 3)
    v: np.ndarray  # (M, 3)
    w: np.ndarray  # (M, 3)
    acc: np.ndarray  # (M, 3)


def propagate(
    x: NavState,
    P: np.ndarray,
    t: np.ndarray,
    gyro: np.ndarray,
    accel: np.ndarray,
    noise: ImuNoise,
    gap: np.ndarray | None = None,
) -> tuple[NavState, np.ndarray, Segments]:
    """Integrate the IMU over the knots ``t`` (len M+1) from state ``x`` at ``t[0]``.

    ``gyro``/``accel`` are the IMU values at the knots; interval j uses their mean
    (trapezoid), rotation integrated exactly for a constant rate and the specific force
    rotated at the interval's mid-attitude. Intervals flagged in ``gap`` (no IMU data) hold
    the rate and assume zero world acceleration (constant velocity), so a dropped IMU stream
    degrades gracefully while the covariance grows with Δt. The compiled ``propagate`` runs
    the intervals one by one, P ← F_x P F_xᵀ + Q_d with F_x of T-RO 2022 eq. 7 (right
    perturbation); P is the full DIM × DIM covariance.
    """
    t = np.asarray(t, dtype=float)
    m = len(t) - 1
    x = x.copy()
    if m <= 0:
        e = np.zeros((0, 3))
        return x, P.copy(), Segments(t[:0], np.zeros((0, 3, 3)), e, e, e, e)
    gap = np.zeros(m, bool) if gap is None else np.asarray(gap, bool)
    n = noise
    q = np.array([n.gyro, n.accel, n.gyro_bias, n.accel_bias, n.gap_gyro, n.gap_accel])
    gyro, accel = np.asarray(gyro, float), np.asarray(accel, float)
    x.R, x.p, x.v, P, *seg = core.propagate(
        x.R, x.p, x.v, x.bg, x.ba, x.g, P, t, gyro, accel, q, gap
    )
    return x, P, Segments(t[:-1].copy(), *seg)


def state_gain(P: np.ndarray, H: np.ndarray, r: float) -> np.ndarray:
    """K = (HᵀR⁻¹H + P⁻¹)⁻¹HᵀR⁻¹ for R = r·I (paper Eq. 1): inverts only n×n matrices."""
    S = np.linalg.inv(P) + H.T @ H / r
    return np.linalg.solve(S, H.T / r)


def measurement_gain(P: np.ndarray, H: np.ndarray, r: float) -> np.ndarray:
    """The textbook K = PHᵀ(HPHᵀ + R)⁻¹, an N×N inverse: the oracle for :func:`state_gain`."""
    S = H @ P @ H.T + r * np.eye(len(H))
    return P @ H.T @ np.linalg.inv(S)


#: A measurement model: (state, research) → (HᵀH (6×6), Hᵀz (6,), residual count, info).
#: z are the residuals h(x) at the state; H their Jacobian w.r.t. [δθ, δp]. ``research``
#: False lets the model re-use its data association (neighbours, planes) from the last call.
MeasurementFn = Callable[[NavState, bool], tuple[np.ndarray, np.ndarray, int, dict[str, Any]]]

#: Which error-state components a linearisation may correct: (state, used HᵀH, info) → an
#: n × n projector E applied to the gain (K' = E K), or None for the full update.
ConsiderFn = Callable[[NavState, np.ndarray, dict[str, Any]], np.ndarray | None]


@dataclass
class UpdateResult:
    state: NavState
    P: np.ndarray
    iterations: int
    converged: bool
    num_residuals: int
    hth: np.ndarray  # (6, 6) at the final linearisation point, as the update used it
    info: dict[str, Any]


def capped_information(
    hth: np.ndarray, htz: np.ndarray, r: float, floor: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The scan's normal equations with its information capped at the map's precision.

    The scan alone estimates δ̂ = J⁻¹g with covariance J⁻¹ (J = HᵀH/r, g = Hᵀz/r). If the map
    it is matched against is itself only known to Σ = diag(``floor``), the covariance is
    J⁻¹ + Σ, i.e. information J' = (I + JΣ)⁻¹J and gradient g' = (I + JΣ)⁻¹g (push-through
    identity; no inverse of a singular J is needed). Directions the scan barely sees keep
    their information, the ones it pins to a millimetre are held to Σ. Returned in HᵀH, Hᵀz
    form (times r), so the update's algebra is unchanged.
    """
    M = np.linalg.inv(np.eye(6) + (hth / r) * floor[None, :])
    capped = M @ hth
    return 0.5 * (capped + capped.T), M @ htz


def iterated_update(
    x_prior: NavState,
    P_prior: np.ndarray,
    measure: MeasurementFn,
    r: float,
    max_iterations: int = 5,
    eps: float = 1e-3,
    min_residuals: int = 6,
    research_tol: float = 0.0,
    information_floor: np.ndarray | None = None,
    consider: ConsiderFn | None = None,
) -> UpdateResult:
    """Iterated error-state update (T-RO 2022 eq. 18) with the state-dimension gain.

    Each iteration relinearises at x_j: δ = −K z_j − (I − K H) J⁻¹ (x_j ⊟ x̂), where J⁻¹
    maps the prior error to the tangent space at x_j (J_r of the rotation difference). Stops
    when every pose component of δ (rad, m) is below ``eps`` right after a fresh data
    association (FAST-LIO2: neighbours are searched again only once an iteration has
    converged, and the loop ends when it converges with them). If the pose moved less than
    ``research_tol`` (rad / m, every component) since the last search, that search is trusted
    as final. Works for any state size n ≥ 6 whose first six error components are [δθ, δp]
    (the LiDAR-only mode uses n = 6). With an
    ``information_floor`` (6 variances: rotation, position), a linearisation whose model
    reports ``info["degenerate"]`` (a direction it could not see) has its information capped
    at that precision (:func:`capped_information`).

    With ``consider``, a linearisation it returns a projector E for is a Schmidt ("consider")
    update (Schmidt 1966; Simon, *Optimal State Estimation*, 2006, §7.5): the gain is E·K, so
    the components E removes keep their prior estimate, and P is the Joseph form
    (I − EKH) P (I − EKH)ᵀ + EKRKᵀEᵀ, the true covariance of that sub-optimal gain, in which
    their variances are not reduced and their correlations with the corrected states are
    carried on. The LiDAR-inertial fit uses it for the accelerometer bias and gravity along a
    direction the scan left to the IMU (:meth:`luojia_map.lio.fit.ScanFitter._consider`).
    """
    n = P_prior.shape[0]
    x = x_prior.copy()
    hth = np.zeros((6, 6))
    K_H = np.zeros((n, n))
    E: np.ndarray | None = None
    Pj = P_prior
    converged = False
    count = 0
    info: dict[str, Any] = {}
    it = 0
    research = True
    x_search = x
    for it in range(1, max_iterations + 1):
        if research:
            x_search = x
        hth, htz, count, info = measure(x, research)
        if count < min_residuals:
            return UpdateResult(x_prior.copy(), P_prior.copy(), it, False, count, hth, info)
        hth_used = hth
        if information_floor is not None and info.get("degenerate"):
            hth_used, htz = capped_information(hth, htz, r, information_floor)
        d = _boxminus_n(x, x_prior, n)
        Jinv = np.eye(n)
        Jinv[ROT, ROT] = so3_right_jacobian(d[ROT])
        Pj = Jinv @ P_prior @ Jinv.T
        S = np.linalg.inv(Pj)
        S[:6, :6] += hth_used / r
        S_inv = np.linalg.inv(S)
        K_z = S_inv[:, :6] @ htz / r
        K_H[:, :6] = S_inv[:, :6] @ hth_used / r
        E = consider(x, hth_used, info) if consider is not None else None
        if E is not None:
            K_z, K_H = E @ K_z, E @ K_H
            S_cols = E @ S_inv[:, :6]
        mu0 = -Jinv @ d
        dx = -K_z + mu0 - K_H @ mu0
        x = _boxplus_n(x, dx, n)
        if np.all(np.abs(dx[:6]) < eps):
            moved = np.max(np.abs(boxminus(x, x_search)[:6]))
            if research or moved < research_tol:
                converged = True
                break
            research = True
        else:
            research = False
    if E is None:
        P = (np.eye(n) - K_H) @ Pj
    else:  # Joseph form: K R Kᵀ = S⁻¹ (HᵀH/r) S⁻¹ for R = r·I, with the rows E keeps
        A = np.eye(n) - K_H
        P = A @ Pj @ A.T + S_cols @ (hth_used / r) @ S_cols.T
    P = 0.5 * (P + P.T)
    return UpdateResult(x, P, it, converged, count, hth_used, info)


def _boxplus_n(x: NavState, dx: np.ndarray, n: int) -> NavState:
    if n == DIM:
        return boxplus(x, dx)
    full = np.zeros(DIM)
    full[:n] = dx
    return boxplus(x, full)


def _boxminus_n(x: NavState, y: NavState, n: int) -> np.ndarray:
    return boxminus(x, y)[:n]
