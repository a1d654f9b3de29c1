"""The compiled kernels (luojia_map._core) against their numpy references, on the same data."""

from __future__ import annotations

import numpy as np
import pytest

from luojia_map import native
from luojia_map.config import MapConfig
from luojia_map.lio.ieskf import ImuNoise, Segments, propagate
from luojia_map.lio.matching import PointToPlane
from luojia_map.lio.scan import undistort
from luojia_map.lio.state import DIM, NavState
from luojia_map.lio.synthetic import AnalyticMotion
from luojia_map.mapping.voxel_map import VoxelMap, voxel_downsample
from luojia_map.pipeline import MessageStream, run_odometry
from luojia_map.sim import simulate

pytest.importorskip("luojia_map._core", reason="the compiled core is not built (make setup)")


def _both(fn):
    """fn() with the compiled kernels, then with numpy forced."""
    fast = fn()
    with native.numpy_only():
        ref = fn()
    return fast, ref


def test_numpy_only_switches_and_restores() -> None:
    assert native.name() == "compiled"
    with native.numpy_only():
        assert native.name() == "numpy" and native.kernels() is None
    assert native.name() == "compiled"


def test_environment_forces_numpy() -> None:
    import os
    import subprocess
    import sys

    code = "from luojia_map import native; print(native.name())"
    env = {**os.environ, "LUOJIA_KERNELS": "numpy"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert out.stdout.strip() == "numpy"


def _aggressive_imu(t0: float, t1: float, rate: float) -> tuple:
    """Knots, exact IMU readings at them and the true state at t0 of a fast motion."""
    mot = AnalyticMotion(rest=0.0, pos_amp=(2.0, 1.0, 0.5), ang_amp=(2.5, 0.6, 0.6))
    knots = np.arange(t0, t1 + 1e-9, 1.0 / rate)
    gyro, accel = mot.imu(knots)
    R0, p0 = mot.pose(knots[:1])
    return knots, gyro, accel, NavState(R=R0[0], p=p0[0], v=mot.velocity(knots[:1])[0])


def _segments(t_end: float, rate: float) -> tuple:
    """The end state and deskew segments of the last 0.1 s before t_end."""
    knots, gyro, accel, x = _aggressive_imu(t_end - 0.1, t_end, rate)
    xe, _, seg = propagate(x, np.eye(DIM), knots, gyro, accel, ImuNoise())
    return xe, seg


@pytest.mark.parametrize("rate", [200.0, 12.0])  # 12 Hz: long intervals, exact Rodrigues
def test_deskew_matches_numpy(rate: float) -> None:
    rng = np.random.default_rng(3)
    xe, seg = _segments(1.3, rate)
    n = 20000
    pts = rng.normal(size=(n, 3)) * 6.0
    times = rng.uniform(1.19, 1.31, n)  # unsorted, and some outside the knots on both sides
    fast, ref = _both(lambda: undistort(pts, times, seg, xe.R, xe.p))
    # numpy's small-angle series (|ω|τ < 0.05) is the only difference: ≤ |ωτ|³/6 ≈ 2.1e-5
    # of the range; the compiled kernel is exact
    rel = np.linalg.norm(fast - ref, axis=1) / np.linalg.norm(pts, axis=1)
    assert np.max(rel) < 2.1e-5
    assert np.median(rel) < 1e-7


def test_deskew_of_a_single_interval_is_one_rigid_motion() -> None:
    seg = Segments(
        t=np.array([0.0]),
        R=np.eye(3)[None],
        p=np.zeros((1, 3)),
        v=np.array([[1.0, 0.0, 0.0]]),
        w=np.array([[0.0, 0.0, np.pi]]),  # half a turn per second: the exact branch
        acc=np.zeros((1, 3)),
    )
    pts = np.array([[1.0, 0.0, 0.0], [0.0, 2.0, 0.0]])
    out = undistort(pts, np.array([0.5, 0.5]), seg, np.eye(3), np.zeros(3))
    # at t = 0.5 the body has turned 90° and moved 0.5 m along x
    assert np.allclose(out, [[0.5, 1.0, 0.0], [-1.5, 0.0, 0.0]], atol=1e-12)


def test_voxel_centroids_equal_numpy_bit_for_bit() -> None:
    rng = np.random.default_rng(4)
    pts = np.concatenate(
        [
            rng.normal(size=(30000, 3)) * 3.0,
            rng.uniform(-0.5, 0.5, (500, 3)) * 1e-3,  # many points in the voxels at the origin
            [[3e5, -3e5, 1.0]],  # beyond the 21-bit key range: clipped, as numpy clips
        ]
    )
    vals = rng.uniform(0, 255, len(pts))
    (c1, v1, n1), (c0, v0, n0) = _both(lambda: voxel_downsample(pts, 0.2, vals, return_counts=True))
    assert np.array_equal(n1, n0) and np.array_equal(c1, c0) and np.array_equal(v1, v0)
    (c1, v1), (c0, v0) = _both(lambda: voxel_downsample(pts, 0.5))
    assert v1 is None and v0 is None and np.array_equal(c1, c0)


def _matching_case(rng: np.random.Generator) -> tuple[VoxelMap, np.ndarray, NavState]:
    """A map of three noisy walls, a scan of them, and a pose slightly off."""
    walls = []
    for axis in range(3):
        p = rng.uniform(-4, 4, (6000, 3))
        p[:, axis] = 4.0 + rng.normal(0, 0.01, 6000)
        walls.append(p)
    vmap = VoxelMap(voxel=0.2)
    vmap.insert(np.concatenate(walls))
    scan = np.concatenate(walls)[rng.choice(18000, 3000, replace=False)]
    scan += rng.normal(0, 0.3, scan.shape) * (rng.uniform(size=(3000, 1)) < 0.05)  # outliers
    x = NavState(R=np.eye(3), p=np.array([0.02, -0.01, 0.015]))
    return vmap, scan, x


@pytest.mark.parametrize("sigma, robust", [(0.02, 0.05), (0.0, 0.0)])
def test_plane_matches_and_normal_equations_match_numpy(sigma: float, robust: float) -> None:
    rng = np.random.default_rng(5)
    vmap, scan, x = _matching_case(rng)
    weights = rng.uniform(0.5, 1.5, len(scan))

    def run() -> tuple:
        meas = PointToPlane(
            vmap,
            scan,
            np.linalg.norm(scan, axis=1),
            plane_threshold=0.05,
            s_test=0.9,
            robust=robust,
            weights=weights,
            plane_sigma=sigma,
        )
        hth, htz, m, info = meas(x)
        return meas._idx, meas._n, hth, htz, m, info["inliers"]

    (i1, n1, H1, z1, m1, in1), (i0, n0, H0, z0, m0, in0) = _both(run)
    assert np.array_equal(i1, i0) and m1 == m0 and m1 > 2000
    assert np.max(np.abs(n1 - n0)) < 1e-9
    assert np.allclose(H1, H0, rtol=1e-10, atol=1e-9)
    assert np.allclose(z1, z0, rtol=1e-10, atol=1e-12)
    assert in1 == pytest.approx(in0, rel=1e-12)


def test_odometry_is_the_same_with_either_kernels() -> None:
    """Four seconds of aggressive flight: the estimates differ by numpy's small-angle deskew
    series (a few µm) and floating-point rounding, nothing else.

    The numpy map rebuilds its one tree at every insertion here: its default second tree
    searches points where they were at its last rebuild (the running means move them a
    little since), while the compiled index always searches where they are.
    """
    sim = simulate("lab", "aggressive", 4.0, seed=1)
    msgs = list(sim.messages())
    cfg = MapConfig().with_overrides({"map.single_tree_max": 10**9})
    fast, ref = _both(lambda: run_odometry(MessageStream.of(msgs), cfg))
    assert fast.odometry.scans == ref.odometry.scans > 15
    err = np.abs(fast.trajectory.positions - ref.trajectory.positions).max()
    assert err < 1e-5, f"{err:.2e} m"  # measured 1.8e-6
    assert fast.odometry.kernels == "compiled" and ref.odometry.kernels == "numpy"


@pytest.mark.parametrize("rule", ["mean", "nearest"])
def test_compiled_map_equals_numpy_through_updates_and_crops(rule: str) -> None:
    """The compiled table holds the numpy table's voxels, points, intensities and counts,
    and its exact k-NN returns the two-tree search's neighbours for every query whose 5th
    neighbour is within max_d2, as the map is averaged, grown and cropped."""
    rng = np.random.default_rng(6)

    def build() -> tuple[list, VoxelMap]:
        vmap = VoxelMap(
            voxel=0.2, window_side=12.0, min_rebuild=50, single_tree_max=500, rule=rule,
            mean_cap=5,
        )  # fmt: skip
        out = []
        for step in range(12):
            centre = np.array([1.5 * step, 0.0, 0.0])
            pts = centre + rng.uniform(-4, 4, (4000, 3))
            pts[:2000, 2] = -1.0 + rng.normal(0, 0.01, 2000)  # a floor, seen again and again
            vmap.insert(pts, rng.uniform(0, 255, len(pts)))
            vmap.follow(centre)  # the window moves on: old points leave the searched map
            q = centre + rng.uniform(-5, 5, (1500, 3))
            q[:500, 2] = -1.0
            out.append(vmap.knn(q, 5, 2.0))
        return out, vmap

    state = rng.bit_generator.state
    fast, m1 = build()
    rng.bit_generator.state = state
    with native.numpy_only():
        ref, m0 = build()
    assert m1._index is not None and m0._index is None
    for a, b in zip((m1.keys, m1.points, m1.intensity, m1.counts),
                    (m0.keys, m0.points, m0.intensity, m0.counts), strict=True):  # fmt: skip
        assert np.array_equal(a, b)
    assert m1.archived == m0.archived > 0
    for a, b in zip(m1.all_points(), m0.all_points(), strict=True):
        assert np.array_equal(a, b)
    checked = 0
    for (p1, d1), (p0, d0) in zip(fast, ref, strict=True):
        ok = d0[:, -1] <= 2.0
        assert np.array_equal(d1[:, -1] <= 2.0, ok)  # the same rows pass the distance test
        assert np.allclose(d1[ok], d0[ok], rtol=0, atol=1e-12)
        assert np.allclose(p1[ok], p0[ok], rtol=0, atol=1e-12)
        checked += int(ok.sum())
    assert checked > 5000


def test_preprocess_matches_numpy() -> None:
    """Blind, range, tag, NaN and time filters and every-n-th: the same points, bit for bit."""
    from luojia_map.lio.scan import preprocess
    from luojia_map.types import LidarScan

    rng = np.random.default_rng(8)
    n = 20000
    pts = (rng.normal(size=(n, 3)) * rng.uniform(0.1, 60.0, (n, 1))).astype(np.float32)
    pts[::97] = 0.0
    pts[5::101, 1] = np.nan
    offsets = rng.uniform(0, 0.1, n).astype(np.float32)
    offsets[7::89] = np.inf
    tag = rng.integers(0, 256, n).astype(np.uint8)
    scan = LidarScan.from_points(12.5, pts, offsets, rng.uniform(0, 255, n), tag)
    for nth in (1, 3):
        for drop in (True, False):
            fast, ref = _both(lambda: preprocess(scan, 0.5, 40.0, drop, nth))  # noqa: B023
            for a, b in zip(fast, ref, strict=True):
                assert a.dtype == b.dtype and np.array_equal(a, b)
            assert 1000 < len(fast[0]) < n


@pytest.mark.parametrize("with_gap", [False, True])
def test_propagation_matches_numpy(with_gap: bool) -> None:
    """State, covariance and the deskew segments of 0.5 s of aggressive motion."""
    knots, gyro, accel, x = _aggressive_imu(1.0, 1.5, 200.0)
    x.bg = np.full(3, 0.01)
    x.ba = np.array([0.05, -0.02, 0.03])
    rng = np.random.default_rng(9)
    A = rng.normal(size=(DIM, DIM))
    P = A @ A.T * 1e-4
    gap = np.zeros(len(knots) - 1, bool)
    if with_gap:
        gap[40:60] = True
    (x1, P1, s1), (x0, P0, s0) = _both(lambda: propagate(x, P, knots, gyro, accel, ImuNoise(), gap))
    assert np.allclose(x1.R, x0.R, atol=1e-12) and np.allclose(x1.p, x0.p, atol=1e-12)
    assert np.allclose(x1.v, x0.v, atol=1e-12)
    assert np.allclose(P1, P0, rtol=1e-9, atol=1e-15)
    for name in ("t", "R", "p", "v", "w", "acc"):
        assert np.allclose(getattr(s1, name), getattr(s0, name), atol=1e-12), name


def test_voxel_index_answers_a_non_finite_query_with_no_neighbours() -> None:
    """A diverged state (NaN pose) must get "no neighbours" back, not hang the ring search."""
    vmap = VoxelMap(voxel=0.2)
    vmap.insert(np.random.default_rng(0).uniform(-3, 3, (1000, 3)))
    _, d2 = vmap.knn(np.array([[np.nan, 0.0, 0.0], [0.0, np.inf, 0.0], [0.0, 0.0, 0.0]]), 5, 5.0)
    assert np.isinf(d2[:2]).all() and np.isfinite(d2[2]).all()
