"""The degeneracy guard and the discontinuity handling of the estimator, in isolation.

The guard withholds the LiDAR's information along a degenerate world direction (solution
remapping, Zhang, Kaess & Singh, ICRA 2016): a corridor's walls then move neither the
position nor the velocity along its axis, and the covariance along it stays the prior's.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from luojia_map.config import MapConfig
from luojia_map.lio.ieskf import iterated_update, remove_degenerate
from luojia_map.lio.odometry import LioOdometry
from luojia_map.lio.state import DIM, POS, VEL, NavState
from luojia_map.types import LidarScan

from support.box_world import AnalyticMotion, synthetic_messages


def _corridor_measure(rng: np.random.Generator, truth_p: np.ndarray, n: int = 400):
    """Planes of a corridor along x: normals ±y and ±z, a little noise in x (wall edges)."""
    normals = np.zeros((n, 3))
    normals[: n // 2, 1] = rng.choice([-1.0, 1.0], n // 2)
    normals[n // 2 :, 2] = rng.choice([-1.0, 1.0], n - n // 2)
    normals[:, 0] = rng.normal(scale=0.01, size=n)  # spurious along-axis components
    normals /= np.linalg.norm(normals, axis=1)[:, None]
    lever = rng.normal(size=(n, 3)) * 3.0
    offsets = -normals @ truth_p + rng.normal(scale=0.01, size=n)  # biased along x, too

    def measure(x: NavState, research: bool) -> tuple:
        H = np.empty((n, 6))
        H[:, :3] = np.cross(lever, normals @ x.R)
        H[:, 3:] = normals
        z = normals @ x.p + offsets
        return H.T @ H, H.T @ z, n, {}

    return measure


def _prior(rng: np.random.Generator) -> tuple[NavState, np.ndarray]:
    A = rng.normal(size=(DIM, DIM))
    P = A @ A.T / DIM * 1e-3 + 1e-4 * np.eye(DIM)
    P[POS, POS] += np.eye(3) * 0.04  # the position and velocity are correlated, as after
    P[VEL, VEL] += np.eye(3) * 0.01  # propagation: the update would drag v along with p
    P[POS, VEL] = P[VEL, POS] = np.eye(3) * 0.015
    return NavState(p=np.array([1.0, 2.0, 0.5])), P


def test_remove_degenerate_drops_the_axis_and_its_cross_terms() -> None:
    rng = np.random.default_rng(0)
    x, _ = _prior(rng)
    hth, htz, n, _ = _corridor_measure(rng, x.p + 0.1)(x, True)
    hth2, htz2, axes = remove_degenerate(hth, htz, n, thr=0.02)
    assert axes.shape == (1, 3) and abs(axes[0, 0]) > 0.999  # world x
    assert np.allclose(hth2 @ np.r_[0, 0, 0, axes[0]], 0.0, atol=1e-12)  # no x information
    assert abs(htz2[3:] @ axes[0]) < 1e-12
    # the well-constrained directions keep their information
    for e in (np.r_[0, 0, 0, 0, 1, 0], np.r_[0, 0, 0, 0, 0, 1]):
        assert e @ hth2 @ e > 0.4 * n
    # nothing degenerate: unchanged
    full = hth2 + np.diag([0, 0, 0, n, 0, 0.0])
    h3, z3, a3 = remove_degenerate(full, htz2, n, 0.02)
    assert len(a3) == 0 and np.array_equal(h3, full) and np.array_equal(z3, htz2)


def test_guarded_update_leaves_the_axis_to_the_prior() -> None:
    rng = np.random.default_rng(1)
    x0, P = _prior(rng)
    truth = x0.p + np.array([0.0, 0.03, -0.02])
    measure = _corridor_measure(rng, truth)
    free = iterated_update(x0, P, measure, r=1e-3)
    guarded = iterated_update(x0, P, measure, r=1e-3, degenerate_eig=0.02)
    assert guarded.degenerate_axes.shape == (1, 3)
    # across the axis both find the walls
    assert np.allclose(guarded.state.p[1:], truth[1:], atol=3e-3)
    # along it: the unguarded update follows the biased, near-parallel wall normals
    assert abs(free.state.p[0] - x0.p[0]) > 1e-3
    u = guarded.degenerate_axes[0]
    assert abs((guarded.state.p - x0.p) @ u) < 1e-9
    assert abs((guarded.state.v - x0.v) @ u) < 1e-9  # no drag through P's correlations
    assert abs(guarded.state.p[0] - x0.p[0]) < 1e-4
    # ... and the covariance there is the prior's, the rest shrank (Joseph form, symmetric)
    assert np.isclose(u @ guarded.P[POS, POS] @ u, u @ P[POS, POS] @ u, rtol=1e-6)
    assert np.isclose(u @ guarded.P[VEL, VEL] @ u, u @ P[VEL, VEL] @ u, rtol=1e-6)
    assert guarded.P[4, 4] < 0.01 * P[4, 4]
    assert np.allclose(guarded.P, guarded.P.T) and np.all(np.linalg.eigvalsh(guarded.P) > 0)


def test_lidar_only_clock_jump_holds_the_pose() -> None:
    """Without an IMU a 5 s clock jump must not be bridged at constant velocity either."""
    jump, at = 5.0, 103.0
    msgs = []
    for m in synthetic_messages(duration=6.0, points_per_scan=3000, seed=4):
        if not isinstance(m, LidarScan):
            continue
        msgs.append(dataclasses.replace(m, t0=m.t0 + jump) if m.t0 >= at - 1e-9 else m)
    odo = LioOdometry(MapConfig(), use_imu=False)
    out = [r for m in msgs for r in odo.push(m)] + odo.flush()
    stamps = np.array([r.stamp for r in out])
    true_t = np.where(stamps >= at + jump, stamps - jump, stamps)
    _, p = AnalyticMotion().pose(true_t - 100.0)
    est = np.array([r.p for r in out])
    err = np.linalg.norm(est - (p - p[0]), axis=1)
    assert odo.counts.get("discontinuities_held") == 1, odo.counts
    assert err.max() < 0.05, err.max()
    assert any("not bridged" in w for w in odo.warnings), odo.warnings
