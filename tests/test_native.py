"""The compiled kernels (luojia_map._core) against their numpy references (tests/reference).

Each comparison runs the same call with the compiled core and with the references put in its
place (:func:`reference.core.use_reference_core`) and holds them to a stated tolerance, with
the reason beside each assert: the two are free to round differently, not to disagree.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from luojia_map.config import MapConfig
from luojia_map.lio.ieskf import ImuNoise, Segments, propagate
from luojia_map.lio.matching import PointToPlane
from luojia_map.lio.scan import preprocess, undistort
from luojia_map.lio.state import DIM, NavState
from luojia_map.mapping.voxel_map import VoxelMap, voxel_downsample
from luojia_map.pipeline import MessageStream, run_odometry
from luojia_map.sim import simulate
from luojia_map.types import LidarScan

from reference import matching as ref_matching
from reference.core import use_reference_core
from support.box_world import AnalyticMotion


def _both(fn: Callable[[], Any]) -> tuple[Any, Any]:
    """fn() with the compiled kernels, then with the numpy references in their place."""
    fast = fn()
    with pytest.MonkeyPatch.context() as mp:
        use_reference_core(mp)
        ref = fn()
    return fast, ref


def test_missing_build_is_a_clear_import_error(tmp_path: Path) -> None:
    """A checkout without the build does not import, and the error says how to build it."""
    pkg = Path(__file__).resolve().parents[1] / "luojia_map"
    shutil.copytree(pkg, tmp_path / "luojia_map", ignore=shutil.ignore_patterns("*.so", "*.pyd"))
    code = f"import sys; sys.path.insert(0, {str(tmp_path)!r}); import luojia_map"
    # -S: no site-packages, so no installed (or editable) luojia_map can stand in for the copy
    out = subprocess.run([sys.executable, "-S", "-c", code], capture_output=True, text=True)
    assert out.returncode != 0
    last = out.stderr.strip().splitlines()[-1]
    assert last.startswith("ImportError:") and "not built" in last, out.stderr
    assert "make setup" in last and "pip install ." in last


def test_no_kernel_switch_is_left() -> None:
    """The core is the only path: no environment variable or context chooses numpy."""
    env = {**os.environ, "LUOJIA_KERNELS": "numpy"}  # honoured by earlier versions
    code = "from luojia_map.lio import scan; print(scan.core.__name__)"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert out.stdout.strip() == "luojia_map._core", out.stderr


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
def test_deskew_matches_reference(rate: float) -> None:
    rng = np.random.default_rng(3)
    xe, seg = _segments(1.3, rate)
    n = 20000
    pts = rng.normal(size=(n, 3)) * 6.0
    times = rng.uniform(1.19, 1.31, n)  # unsorted, and some outside the knots on both sides
    fast, ref = _both(lambda: undistort(pts, times, seg, xe.R, xe.p))
    rel = np.linalg.norm(fast - ref, axis=1) / np.linalg.norm(pts, axis=1)
    # The reference's small-angle series (|ω|τ < 0.05) is the only difference: its error is
    # ≤ |ωτ|³/6 ≈ 2.1e-5 of the range; the compiled kernel is exact Rodrigues.
    assert np.max(rel) < 2.1e-5
    # Most points have |ωτ| ≪ 0.05: the series error is then below 1e-7 of the range.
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
    # at t = 0.5 the body has turned 90° and moved 0.5 m along x (exact up to rounding)
    assert np.allclose(out, [[0.5, 1.0, 0.0], [-1.5, 0.0, 0.0]], atol=1e-12)


def test_voxel_centroids_match_reference() -> None:
    rng = np.random.default_rng(4)
    pts = np.concatenate(
        [
            rng.normal(size=(30000, 3)) * 3.0,
            rng.uniform(-0.5, 0.5, (500, 3)) * 1e-3,  # many points in the voxels at the origin
            [[3e5, -3e5, 1.0]],  # beyond the 21-bit key range: clipped
        ]
    )
    vals = rng.uniform(0, 255, len(pts))
    (c1, v1, n1), (c0, v0, n0) = _both(lambda: voxel_downsample(pts, 0.2, vals, return_counts=True))
    # Voxels and counts are exact: both key a point by floor(p / voxel), one correctly
    # rounded division, so they agree on every point, face or not.
    assert np.array_equal(n1, n0) and len(n1) > 1000
    # Centroids: a sum of ≤ 500 points of |p| < 15 m, rounded differently at most at each
    # step: ≤ 500 · 2⁻⁵² · 15 m ≈ 2e-12 m; the values (< 255) likewise ≤ 3e-11.
    assert np.allclose(c1, c0, rtol=0, atol=2e-12) and np.allclose(v1, v0, rtol=0, atol=3e-11)
    (c1, v1), (c0, v0) = _both(lambda: voxel_downsample(pts, 0.5))
    assert v1 is None and v0 is None and np.allclose(c1, c0, rtol=0, atol=2e-12)


def _matching_case(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, NavState]:
    """Three noisy walls as map points, a scan of them with outliers, a pose slightly off."""
    walls = []
    for axis in range(3):
        p = rng.uniform(-4, 4, (6000, 3))
        p[:, axis] = 4.0 + rng.normal(0, 0.01, 6000)
        walls.append(p)
    walls_all = np.concatenate(walls)
    scan = walls_all[rng.choice(18000, 3000, replace=False)]
    scan += rng.normal(0, 0.3, scan.shape) * (rng.uniform(size=(3000, 1)) < 0.05)  # outliers
    return walls_all, scan, NavState(R=np.eye(3), p=np.array([0.02, -0.01, 0.015]))


@pytest.mark.parametrize("sigma, robust", [(0.02, 0.05), (0.0, 0.0)])
def test_plane_fits_and_normal_equations_match_reference(sigma: float, robust: float) -> None:
    rng = np.random.default_rng(5)
    walls, scan, x = _matching_case(rng)
    weights = rng.uniform(0.5, 1.5, len(scan))

    def run() -> tuple:
        vmap = VoxelMap(0.2, 200.0, "mean", 100)
        vmap.insert(walls)
        meas = PointToPlane(
            vmap, scan, np.linalg.norm(scan, axis=1), plane_threshold=0.05, s_test=0.9,
            robust=robust, weights=weights, plane_sigma=sigma,
        )  # fmt: skip
        hth, htz, m, info = meas(x)
        return meas._idx, meas._n, hth, htz, m, info["inliers"]

    (i1, n1, H1, z1, m1, in1), (i0, n0, H0, z0, m0, in0) = _both(run)
    # The same planes pass: a plane could only flip where its worst neighbour lies within
    # rounding (~1e-15 m) of plane_threshold, or a residual of the s-test's bound.
    assert np.array_equal(i1, i0) and m1 == m0 and m1 > 2000
    # Normals: eigenvectors of a 5-point scatter of walls with 1 cm noise; rounding of the
    # sums (~1e-16 relative) over the eigenvalue gap (> 1e-5) stays below 1e-9.
    assert np.max(np.abs(n1 - n0)) < 1e-9
    # HᵀWH, HᵀWr: ~3000 terms of magnitude ≤ 40, so summation rounding ≤ 3000 · 2⁻⁵² · 40
    # ≈ 3e-11 plus the 1e-9 of the normals times 4 m lever arms.
    assert np.allclose(H1, H0, rtol=1e-10, atol=1e-8)
    assert np.allclose(z1, z0, rtol=1e-10, atol=1e-9)
    assert in1 == pytest.approx(in0, rel=1e-10)  # a sum of 3000 weights ≤ 1, same bound


def test_odometry_matches_the_reference_kernels() -> None:
    """Four seconds of aggressive flight, every kernel compiled against every kernel numpy:
    the trajectories differ by the reference's small-angle deskew series and rounding."""
    sim = simulate("lab", "aggressive", 4.0, seed=1)
    msgs = list(sim.messages())
    fast, ref = _both(lambda: run_odometry(MessageStream.of(msgs), MapConfig()))
    assert fast.odometry.scans == ref.odometry.scans > 15
    err = np.abs(fast.trajectory.positions - ref.trajectory.positions).max()
    # ≤ 2e-5 of the range per deskewed point, averaged over thousands of planes: µm
    # (measured 1.8e-6 m); a different neighbour or plane choice would show as mm.
    assert err < 1e-5, f"{err:.2e} m"
    assert fast.odometry.kernels == "compiled"


@pytest.mark.parametrize("rule", ["mean", "nearest"])
def test_map_index_matches_reference_through_updates_and_crops(rule: str) -> None:
    """The compiled table holds the reference table's voxels, points, intensities and counts,
    and its k-NN returns the reference's neighbours for every query whose 5th neighbour is
    within max_d2, as the map is averaged, grown and cropped."""
    rng = np.random.default_rng(6)
    state = rng.bit_generator.state

    def build() -> tuple[list, VoxelMap]:
        rng.bit_generator.state = state
        vmap = VoxelMap(0.2, 12.0, rule, 5)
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

    (fast, m1), (ref, m0) = _both(build)
    assert type(m1._index).__module__ == "luojia_map._core" != type(m0._index).__module__
    # Voxels, counts and intensities are exact (keys as floor(p / voxel); a "nearest"
    # replacement compares two centre distances that differ by far more than rounding).
    for a, b in ((m1.keys, m0.keys), (m1.counts, m0.counts), (m1.intensity, m0.intensity)):
        assert np.array_equal(a, b)
    # Points: the running means, ≤ 12 updates of |p| < 25 m, rounded differently at most
    # once per update: ≤ 12 · 2⁻⁵² · 25 m ≈ 7e-14 m.
    assert np.allclose(m1.points, m0.points, rtol=0, atol=1e-13)
    assert m1.archived == m0.archived > 0
    (p1, i1), (p0, i0) = m1.all_points(), m0.all_points()
    assert np.allclose(p1, p0, rtol=0, atol=1e-13) and np.array_equal(i1, i0)
    checked = 0
    for (q1, d1), (q0, d0) in zip(fast, ref, strict=True):
        ok = d0[:, -1] <= 2.0
        assert np.array_equal(d1[:, -1] <= 2.0, ok)  # the same rows pass the distance test
        # exact search on both sides: distances and points to the same 1e-13 m as the points
        assert np.allclose(d1[ok], d0[ok], rtol=0, atol=1e-12)
        assert np.allclose(q1[ok], q0[ok], rtol=0, atol=1e-13)
        checked += int(ok.sum())
    assert checked > 5000


def test_preprocess_matches_reference() -> None:
    """Blind, range, tag, NaN and time filters and every-n-th: the same points."""
    rng = np.random.default_rng(8)
    n = 20000
    pts = (rng.normal(size=(n, 3)) * rng.uniform(0.1, 60.0, (n, 1))).astype(np.float32)
    pts[::97] = 0.0
    pts[5::101, 1] = np.nan
    offsets = rng.uniform(0, 0.1, n).astype(np.float32)
    offsets[7::89] = np.inf
    tag = rng.integers(0, 256, n).astype(np.uint8)
    scan = LidarScan.from_points(12.5, pts, offsets, rng.uniform(0, 255, n), tag)
    # r² of a float32 point is summed in float64 in either order; the orders can differ by
    # an ulp, which only matters for a point within 1e-12 of the blind or range bound: none.
    r2 = np.einsum("ij,ij->i", pts.astype(float), pts.astype(float))
    assert np.nanmin(np.abs(r2[:, None] / [0.25, 1600.0] - 1.0)) > 1e-12
    for nth in (1, 3):
        for drop in (True, False):
            fast, ref = _both(lambda: preprocess(scan, 0.5, 40.0, drop, nth))  # noqa: B023
            # then the points, times and intensities are copies: exact
            for a, b in zip(fast, ref, strict=True):
                assert a.dtype == b.dtype and np.array_equal(a, b)
            assert 1000 < len(fast[0]) < n


@pytest.mark.parametrize("with_gap", [False, True])
def test_propagation_matches_reference(with_gap: bool) -> None:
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
    # 100 steps of O(1) rotations, velocities (m/s) and positions (m): rounding accumulates
    # to ~100 · 2⁻⁵² · 10 ≈ 2e-13, well within 1e-12.
    assert np.allclose(x1.R, x0.R, rtol=0, atol=1e-12) and np.allclose(x1.p, x0.p, atol=1e-12)
    assert np.allclose(x1.v, x0.v, rtol=0, atol=1e-12)
    # P: 100 products of 18 × 18 matrices, each rounding ~18 · 2⁻⁵² relative: ≤ 1e-9.
    assert np.allclose(P1, P0, rtol=1e-9, atol=1e-15)
    for name in ("t", "R", "p", "v", "w", "acc"):
        assert np.allclose(getattr(s1, name), getattr(s0, name), rtol=0, atol=1e-12), name


def test_voxel_index_answers_a_non_finite_query_with_no_neighbours() -> None:
    """A diverged state (NaN pose) must get "no neighbours" back, not hang the ring search."""
    vmap = VoxelMap(0.2, 200.0, "mean", 100)
    vmap.insert(np.random.default_rng(0).uniform(-3, 3, (1000, 3)))
    _, d2 = vmap.knn(np.array([[np.nan, 0.0, 0.0], [0.0, np.inf, 0.0], [0.0, 0.0, 0.0]]), 5, 5.0)
    assert np.isinf(d2[:2]).all() and np.isfinite(d2[2]).all()


def test_reference_eigenvectors_equal_lapack() -> None:
    """The plane oracle's closed-form 3×3 eigenvectors are LAPACK's (the oracle is right)."""
    C = np.random.default_rng(10).normal(size=(300, 3, 3))
    C = C @ C.transpose(0, 2, 1)
    v, lams = ref_matching.eig_sym3(C)
    w, V = np.linalg.eigh(C)
    # |cos| between the two unit vectors: 1 up to the conditioning of random matrices
    assert np.min(np.abs(np.einsum("mi,mi->m", v, V[:, :, 0]))) > 1 - 1e-6
    assert np.allclose(lams, w, rtol=1e-9, atol=1e-9)
