"""The estimator's math, pinned: manifold ops, propagation, the gain, undistortion, planes."""

from __future__ import annotations

import numpy as np
import pytest

from luojia_map.config import ImuConfig
from luojia_map.geometry import so3_exp, so3_log, so3_right_jacobian
from luojia_map.lio.ieskf import (
    ImuNoise,
    iterated_update,
    measurement_gain,
    propagate,
    state_gain,
)
from luojia_map.lio.init import align_to_z, static_init
from luojia_map.lio.scan import preprocess, undistort
from luojia_map.lio.state import BA, DIM, GRAV, NavState, boxminus, boxplus
from luojia_map.native import core
from luojia_map.types import LidarScan

from support.box_world import AnalyticMotion


def _random_state(rng: np.random.Generator) -> NavState:
    return NavState(
        R=so3_exp(rng.normal(size=3)),
        p=rng.normal(size=3),
        v=rng.normal(size=3),
        bg=rng.normal(size=3) * 0.01,
        ba=rng.normal(size=3) * 0.1,
        g=np.array([0, 0, -9.8]) + rng.normal(size=3) * 0.01,
    )


def test_so3_exp_log_round_trip() -> None:
    rng = np.random.default_rng(1)
    phi = rng.normal(size=(200, 3))
    phi *= (rng.uniform(0, 3.1, 200) / np.linalg.norm(phi, axis=1))[:, None]
    phi[:5] *= 1e-9  # near zero
    back = so3_log(so3_exp(phi))
    assert np.max(np.abs(back - phi)) < 1e-9


def test_boxplus_boxminus_round_trip() -> None:
    rng = np.random.default_rng(2)
    for _ in range(50):
        x = _random_state(rng)
        dx = rng.normal(size=DIM) * 0.3
        y = boxplus(x, dx)
        assert np.max(np.abs(boxminus(y, x) - dx)) < 1e-10
        # and x ⊞ (y ⊟ x) = y
        z = boxplus(x, boxminus(y, x))
        assert np.max(np.abs(z.R - y.R)) < 1e-12 and np.allclose(z.p, y.p)


def test_right_jacobian_first_order() -> None:
    """Exp(φ + δ) ≈ Exp(φ) Exp(J_r(φ) δ) to second order in δ."""
    rng = np.random.default_rng(3)
    phi = rng.normal(size=(20, 3))
    jr = so3_right_jacobian(phi)
    for k in range(20):
        d = rng.normal(size=3) * 1e-6
        lhs = so3_exp(phi[k] + d)
        rhs = so3_exp(phi[k]) @ so3_exp(jr[k] @ d)
        assert np.max(np.abs(lhs - rhs)) < 1e-11


def test_state_gain_equals_measurement_gain() -> None:
    """Paper Eq. 1, K = (HᵀR⁻¹H + P⁻¹)⁻¹HᵀR⁻¹, equals PHᵀ(HPHᵀ + R)⁻¹."""
    rng = np.random.default_rng(4)
    A = rng.normal(size=(DIM, DIM))
    P = A @ A.T / DIM + 1e-3 * np.eye(DIM)
    H = np.zeros((300, DIM))
    H[:, :6] = rng.normal(size=(300, 6))
    r = 0.001
    Ks = state_gain(P, H, r)
    Km = measurement_gain(P, H, r)
    assert Ks.shape == (DIM, 300)
    assert np.max(np.abs(Ks - Km)) < 1e-9
    # and the posterior covariances agree: (I − KH)P = (P⁻¹ + HᵀH/r)⁻¹
    post = (np.eye(DIM) - Ks @ H) @ P
    info = np.linalg.inv(np.linalg.inv(P) + H.T @ H / r)
    assert np.max(np.abs(post - info)) < 1e-9


def test_iterated_update_matches_linear_kalman_update() -> None:
    """For a linear position measurement one IESKF step is the Kalman update exactly."""
    rng = np.random.default_rng(5)
    x0 = _random_state(rng)
    A = rng.normal(size=(DIM, DIM))
    P = A @ A.T / DIM + 0.01 * np.eye(DIM)
    truth_p = x0.p + np.array([0.05, -0.02, 0.03])
    normals = rng.normal(size=(50, 3))
    normals /= np.linalg.norm(normals, axis=1)[:, None]
    offsets = -normals @ truth_p  # planes through the true position

    def measure(x: NavState, research: bool) -> tuple:
        H = np.zeros((50, 6))
        H[:, 3:] = normals
        z = normals @ x.p + offsets
        return H.T @ H, H.T @ z, 50, {}

    res = iterated_update(x0, P, measure, r=1e-4, max_iterations=5, eps=1e-9)
    H = np.zeros((50, DIM))
    H[:, 3:6] = normals
    K = measurement_gain(P, H, 1e-4)
    dx = K @ (-(normals @ x0.p + offsets))
    assert np.max(np.abs(res.state.p - (x0.p + dx[3:6]))) < 1e-9
    assert res.converged and res.iterations <= 3  # the linear problem is solved at once
    # one pass gives the Kalman covariance; later passes re-express it at the new rotation
    one = iterated_update(x0, P, measure, r=1e-4, max_iterations=1)
    assert np.max(np.abs(one.P - (np.eye(DIM) - K @ H) @ P)) < 1e-9


def test_schmidt_update_keeps_the_considered_components_and_its_true_covariance() -> None:
    """A ``consider`` projector E: the gain is E·K, the components E removes keep their prior
    estimate, and P is the Joseph form of that gain, i.e. the error covariance the estimate
    really has, checked against Monte Carlo draws of prior error and measurement noise."""
    rng = np.random.default_rng(11)
    x0 = _random_state(rng)
    A = rng.normal(size=(DIM, DIM))
    P = (A @ A.T / DIM + 0.01 * np.eye(DIM)) * 1e-4  # mrad, cm: the linear regime
    normals = rng.normal(size=(40, 3))
    normals /= np.linalg.norm(normals, axis=1)[:, None]
    r = 1e-3
    u = np.array([0.6, 0.8, 0.0])
    E = np.eye(DIM)
    E[BA, BA] -= np.outer(u, u)  # the bias along u and gravity entirely: kept
    E[GRAV, GRAV] = 0.0

    def linear(offsets: np.ndarray):
        def measure(x: NavState, research: bool) -> tuple:
            H = np.zeros((40, 6))
            H[:, 3:] = normals
            z = normals @ x.p + offsets
            return H.T @ H, H.T @ z, 40, {}

        return measure

    truth_p = x0.p + np.array([0.05, -0.02, 0.03])
    res = iterated_update(
        x0, P, linear(-normals @ truth_p), r=r, max_iterations=1, consider=lambda x, h, i: E
    )
    d = boxminus(res.state, x0)
    assert np.allclose(d[GRAV], 0.0, atol=1e-15) and abs(d[BA] @ u) < 1e-12
    assert np.max(np.abs(d[BA] - (d[BA] @ u) * u)) > 1e-5  # across u the bias is corrected
    H = np.zeros((40, DIM))
    H[:, 3:6] = normals
    K = E @ measurement_gain(P, H, r)
    joseph = (np.eye(DIM) - K @ H) @ P @ (np.eye(DIM) - K @ H).T + r * K @ K.T
    assert np.max(np.abs(res.P - joseph)) < 1e-13
    # nothing is learnt about gravity
    assert np.allclose(res.P[GRAV, GRAV], P[GRAV, GRAV], rtol=0.0, atol=1e-15)
    # the covariance is the estimate's: 4000 draws of prior error and noise
    L = np.linalg.cholesky(P)
    errs = []
    for _ in range(4000):
        e0 = L @ rng.normal(size=DIM)
        truth = boxplus(x0, e0)
        z_noise = rng.normal(0.0, np.sqrt(r), 40)
        out = iterated_update(
            x0, P, linear(-normals @ truth.p + z_noise), r=r, max_iterations=1,
            consider=lambda x, h, i: E,
        )  # fmt: skip
        errs.append(boxminus(out.state, truth))
    emp = np.cov(np.array(errs).T)
    sd = np.sqrt(np.diag(joseph))
    assert np.max(np.abs(emp - joseph) / np.outer(sd, sd)) < 0.1  # measured 0.04
    # the optimal update's (I − KH)P with this gain is not: 0.42 off in a correlation
    naive = (np.eye(DIM) - K @ H) @ P
    assert np.max(np.abs(emp - naive) / np.outer(sd, sd)) > 0.3
    # and without E it is the optimal update, whose bias variance is smaller
    full = iterated_update(x0, P, linear(-normals @ truth_p), r=r, max_iterations=1)
    assert u @ full.P[BA, BA] @ u < u @ res.P[BA, BA] @ u


def test_noise_free_imu_propagation_follows_truth() -> None:
    """4 s / 5.6 m of analytic motion integrated from 200 Hz exact IMU samples."""
    mot = AnalyticMotion(rest=0.5)
    t = np.arange(0.0, 4.0 + 1e-9, 1.0 / 200.0)
    gyro, accel = mot.imu(t)
    R0, p0 = mot.pose(t[:1])
    x = NavState(R=R0[0], p=p0[0], v=mot.velocity(t[:1])[0], g=np.array([0, 0, -9.80665]))
    xe, P, seg = propagate(x, np.eye(DIM) * 1e-6, t, gyro, accel, ImuNoise())
    Rt, pt = mot.pose(t[-1:])
    assert np.linalg.norm(xe.p - pt[0]) < 5e-4  # 0.5 mm after 5.6 m
    assert np.linalg.norm(so3_log(Rt[0].T @ xe.R)) < 2e-5
    assert np.linalg.norm(xe.v - mot.velocity(t[-1:])[0]) < 5e-4
    # every stored segment start is on the true trajectory as well
    _Rs, ps = mot.pose(seg.t)
    assert np.max(np.linalg.norm(seg.p - ps, axis=1)) < 5e-4
    # the covariance grew and stayed symmetric positive definite
    assert np.all(np.linalg.eigvalsh(P) > 0) and P[4, 4] > 1e-6


def test_propagation_jacobian_matches_finite_differences() -> None:
    """F_x of one step against manifold finite differences (|F| from P' = F e_i e_iᵀ Fᵀ)."""
    rng = np.random.default_rng(6)
    x = _random_state(rng)
    t = np.array([0.0, 0.005])
    gyro = np.tile(rng.normal(size=3), (2, 1))
    accel = np.tile(rng.normal(size=3) + [0, 0, 9.8], (2, 1))
    quiet = ImuNoise(0.0, 0.0, 0.0, 0.0)
    zero = np.zeros((DIM, DIM))
    base, _, _ = propagate(x, zero, t, gyro, accel, quiet)
    eps = 1e-7
    for i in range(DIM):
        d = np.zeros(DIM)
        d[i] = eps
        xi, _, _ = propagate(boxplus(x, d), zero, t, gyro, accel, quiet)
        col_num = boxminus(xi, base) / eps
        Pi = np.zeros((DIM, DIM))
        Pi[i, i] = 1.0
        _, Pn, _ = propagate(x, Pi, t, gyro, accel, quiet)
        col = np.sqrt(np.maximum(np.diag(Pn), 0.0))
        # only the gyro-bias effect on the mid-attitude (O(dt²·|a|)) is left out of F_x
        assert np.max(np.abs(col - np.abs(col_num))) < (2e-4 if 9 <= i < 12 else 1e-6), i


def test_undistortion_recovers_single_pose_geometry() -> None:
    """Points cast along one scan's moving trajectory, deskewed with the true motion, land
    where a scan cast from the end pose puts them."""
    mot = AnalyticMotion(rest=0.0, pos_amp=(2.0, 1.0, 0.5), ang_amp=(1.5, 0.3, 0.3))
    rng = np.random.default_rng(7)
    n = 5000
    t_end = 1.3
    times = np.sort(rng.uniform(t_end - 0.1, t_end, n))
    q_body = rng.normal(size=(n, 3)) * 4.0  # fixed world points seen in the body frame
    R_t, p_t = mot.pose(times)
    R_e, p_e = mot.pose(np.array([t_end]))
    world = rng.normal(size=(n, 3)) * 4.0
    q_body = np.einsum("nji,nj->ni", R_t, world - p_t)  # what each point measured
    expected = (world - p_e[0]) @ R_e[0]  # the same points in the end frame
    # segments from the true states at 200 Hz knots via exact-IMU propagation
    knots = np.arange(t_end - 0.1, t_end + 1e-9, 0.005)
    gyro, accel = mot.imu(knots)
    R0, p0 = mot.pose(knots[:1])
    x = NavState(R=R0[0], p=p0[0], v=mot.velocity(knots[:1])[0])
    xe, _, seg = propagate(x, np.eye(DIM), knots, gyro, accel, ImuNoise())
    out = undistort(q_body, times, seg, xe.R, xe.p)
    assert np.max(np.linalg.norm(out - expected, axis=1)) < 1e-3
    # without deskew the same scan is off by centimetres to decimetres
    assert np.median(np.linalg.norm(q_body - expected, axis=1)) > 0.05


def test_preprocess_filters_blind_noise_and_nan() -> None:
    pts = np.array([[0.1, 0, 0], [2, 0, 0], [np.nan, 0, 0], [0, 0, 0], [0, 3, 0], [200, 0, 0]])
    tag = np.array([0, 0, 0, 0, 0x20, 0], np.uint8)
    scan = LidarScan.from_points(5.0, pts, offsets=np.arange(6) * 0.01, tag=tag)
    p, t, _ = preprocess(scan, blind=0.5, max_range=100.0)
    assert p.tolist() == [[2.0, 0.0, 0.0]]
    assert t[0] == pytest.approx(5.01)


def test_closed_form_plane_normals() -> None:
    """The compiled plane fit on points exactly on known planes gives them back, also for a
    plane through the world origin (where FAST-LIO2's A·n = −1 would be singular)."""
    rng = np.random.default_rng(8)
    n_true = rng.normal(size=(500, 3))
    n_true /= np.linalg.norm(n_true, axis=1)[:, None]
    d_true = rng.uniform(-5, 5, 500)
    d_true[0] = 0.0
    base = rng.normal(size=(500, 5, 3))  # 5 points per plane
    off = np.einsum("mki,mi->mk", base, n_true) + d_true[:, None]
    nb = base - off[..., None] * n_true[:, None]
    idx, n, d, dev = core.fit_planes(nb, np.zeros((500, 5)), 1.0, 1.0, 0.0)
    assert np.array_equal(idx, np.arange(500))  # every plane passes the tests
    sign = np.sign(np.einsum("mi,mi->m", n, n_true))
    assert np.max(np.abs(n * sign[:, None] - n_true)) < 1e-6
    assert np.max(np.abs(d * sign - d_true)) < 1e-6
    assert np.max(dev) < 1e-6


def test_static_init_gravity_bias_and_units() -> None:
    rng = np.random.default_rng(9)
    t = np.arange(0, 2.5, 0.005)
    R_tilt = so3_exp(np.array([0.1, -0.05, 0.3]))
    g_body = R_tilt.T @ np.array([0, 0, 9.80665])
    bg = np.array([0.003, -0.004, 0.002])
    accel = g_body + rng.normal(0, 0.02, (len(t), 3))
    gyro = bg + rng.normal(0, 0.002, (len(t), 3))
    res = static_init(t, gyro, accel, ImuConfig())
    assert res.at_rest and not res.warnings
    assert np.max(np.abs(res.gyro_bias - bg)) < 5e-4
    z = res.R0 @ accel[t <= 2.0].mean(axis=0)
    assert np.linalg.norm(z[:2]) < 1e-9 and z[2] > 0
    # the world frame has the body's roll and pitch (zero yaw): R0 = Rz(ψ) R_tilt
    assert abs((res.R0 @ R_tilt.T)[2, 2] - 1.0) < 1e-6
    # data in g (driver units) are scaled and flagged
    res_g = static_init(t, gyro, accel / 9.80665, ImuConfig())
    assert res_g.accel_scale == pytest.approx(9.80665, rel=1e-3)
    assert any("looks like g" in w for w in res_g.warnings)
    # a start in motion is detected and falls back with a warning
    moving = accel + np.sin(t * 8.0)[:, None] * 2.0
    res_m = static_init(t, gyro + np.cos(t * 5)[:, None], moving, ImuConfig())
    assert not res_m.at_rest and res_m.window_s == pytest.approx(0.1)
    assert any("does not start at rest" in w for w in res_m.warnings)


def test_align_to_z_upside_down() -> None:
    for u in ([0, 0, 1.0], [0, 0, -1.0], [1.0, 2.0, -0.3]):
        R = align_to_z(np.array(u))
        v = R @ np.asarray(u)
        assert np.allclose(v / np.linalg.norm(v), [0, 0, 1], atol=1e-12)
