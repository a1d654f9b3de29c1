"""What a scan cannot see: the degeneracy guard, the capped update, the stretches, a mine.

The guard (lio.matching) splits the position information of a scan along each of its
eigen-directions into what comes from planes that face the direction and what comes from
planes that only graze it; along a plain gallery's axis the grazing part is plane-fit noise
and is taken out, while a far end wall keeps its say. These tests check it on a synthetic
gallery, then on a simulated mine flight: the along-axis error the IMU accumulates while it
carries the axis, and the standard deviation the filter reports for it.
"""

from __future__ import annotations

import numpy as np
import pytest

from luojia_map.config import MapConfig
from luojia_map.lio.ieskf import capped_information
from luojia_map.lio.init import InitResult
from luojia_map.lio.matching import Guard, PointToPlane
from luojia_map.lio.odometry import LioOdometry
from luojia_map.lio.predictor import ImuPropagation
from luojia_map.lio.state import BA, GRAV, NavState
from luojia_map.lio.stretches import StretchTracker
from luojia_map.mapping.voxel_map import VoxelMap
from luojia_map.pipeline import MessageStream, run_odometry
from luojia_map.sim import simulate
from luojia_map.types import LidarScan

from support.box_world import AnalyticMotion, synthetic_messages

# ------------------------------------------------------------------ a synthetic gallery

HALF_WIDTH, FLOOR, ROOF = 2.0, -1.5, 2.0


def _gallery_points(rng: np.random.Generator, x_lo: float, x_hi: float, n: int) -> np.ndarray:
    """Points on the two walls, the floor and the roof of a plain gallery along x (1 cm)."""
    x = rng.uniform(x_lo, x_hi, n)
    side = rng.integers(0, 4, n)
    t = rng.uniform(-1.0, 1.0, n)
    y = np.where(side == 0, -HALF_WIDTH, np.where(side == 1, HALF_WIDTH, t * HALF_WIDTH))
    zmid, zhalf = 0.5 * (FLOOR + ROOF), 0.5 * (ROOF - FLOOR)
    z = np.where(side == 2, FLOOR, np.where(side == 3, ROOF, zmid + t * zhalf))
    return np.column_stack([x, y, z]) + rng.normal(0.0, 0.01, (n, 3))


def _end_wall(rng: np.random.Generator, x: float, n: int) -> np.ndarray:
    y = rng.uniform(-HALF_WIDTH, HALF_WIDTH, n)
    z = rng.uniform(FLOOR, ROOF, n)
    return np.column_stack([np.full(n, x), y, z]) + rng.normal(0.0, 0.01, (n, 3))


def _measure(scan: np.ndarray, walls: np.ndarray, guard: Guard | None) -> PointToPlane:
    vmap = VoxelMap(0.2, 400.0, "mean", 100)
    vmap.insert(walls)
    return PointToPlane(
        vmap, scan, np.linalg.norm(scan, axis=1), plane_threshold=0.05, s_test=0.9,
        robust=0.05, plane_sigma=0.02, min_spread=0.1, guard=guard,
    )  # fmt: skip


GUARD = Guard(align_min=0.3, axis_points=10.0, weak_points=100.0, pos_cov=None, gate=0.0)


def _gallery_case(end_wall_points: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(3)
    walls = _gallery_points(rng, -60.0, 60.0, 150_000)
    scan = _gallery_points(rng, -35.0, 35.0, 3000)
    if end_wall_points:
        walls = np.vstack([walls, _end_wall(rng, 34.0, 4000)])
        scan = np.vstack([scan, _end_wall(rng, 34.0, end_wall_points)])
    return walls, scan


def test_guard_takes_the_plane_fit_noise_out_of_a_gallery_axis() -> None:
    walls, scan = _gallery_case(0)
    x = NavState()
    plain = _measure(scan, walls, None)
    hth0, _, n0, _ = plain(x)
    guarded = _measure(scan, walls, GUARD)
    hth, _, n, info = guarded(x)
    vis = guarded.visibility
    assert vis is not None and n == n0 > 2000
    # The axis is the weakest direction, its information is noise: nothing faces it.
    assert abs(vis.directions[0][0]) > 0.999
    assert vis.noisy[0] and vis.trust[0] == 0.0 and info["degenerate"]
    # Without the guard the walls' few-degree normal tilts add up to information along x
    # (a position "known" to centimetres: ~1/√(Σ n_x²/r)); with it, there is none.
    assert hth0[3, 3] > 0.5
    u = vis.directions[0]
    assert u @ hth[3:, 3:] @ u < 1e-9 * hth[4, 4]  # none along the axis the scan found
    # ... and only the tilt of that estimate (a few mrad) times the walls' information along
    # world x: the leak the update's map floor bounds
    assert hth[3, 3] < 0.02 * hth0[3, 3]
    # across the axis the walls, floor and roof are kept (facing rows, trust ~1)
    assert hth[4, 4] > 0.9 * hth0[4, 4] and hth[5, 5] > 0.9 * hth0[5, 5]


@pytest.mark.parametrize("points, trusted", [(300, True), (3, False)])
def test_a_far_end_wall_counts_by_how_many_points_face_it(points: int, trusted: bool) -> None:
    """300 points on a wall 34 m ahead fix the axis beside 3000 side-wall points; 3 do not."""
    walls, scan = _gallery_case(points)
    guarded = _measure(scan, walls, GUARD)
    hth, _, _, _ = guarded(NavState())
    vis = guarded.visibility
    assert vis is not None
    k = int(np.argmax(np.abs(vis.directions[:, 0])))  # the axis direction
    if trusted:
        assert vis.aligned[k] > 150  # the wall's rows (weights < 1: Cauchy, plane quality)
        assert vis.trust[k] == pytest.approx(1.0 - 10.0 / vis.aligned[k])
        assert hth[3, 3] > 0.8 * vis.aligned[k] * vis.trust[k]
    else:
        u = vis.directions[k]
        assert vis.trust[k] == 0.0 and u @ hth[3:, 3:] @ u < 1e-9 * hth[4, 4]


def test_capped_information_holds_each_direction_to_the_map() -> None:
    r = 1e-3
    J = np.diag([1e8, 1e4, 0.0, 1e6, 1e6, 0.0])  # HᵀH/r: one direction unseen
    hth, htz = J * r, np.array([1.0, 2.0, 0.0, 3.0, 4.0, 0.0]) * r
    floor = np.array([1e-6] * 3 + [1e-4] * 3)
    capped, g = capped_information(hth, htz, r, floor)
    expect = np.diag(J) / (1.0 + np.diag(J) * floor)  # (J⁻¹ + Σ)⁻¹, direction by direction
    assert np.allclose(np.diag(capped) / r, expect, rtol=1e-12)
    assert capped[2, 2] == capped[5, 5] == 0.0  # nothing seen stays nothing
    # the step the scan asks for, δ = J⁻¹g, is the same: only its weight is capped
    seen = np.diag(J) > 0
    assert np.allclose((g / r)[seen] / expect[seen], (htz / r)[seen] / np.diag(J)[seen])


def test_rest_prior_makes_horizontal_bias_and_gravity_tilt_one_unknown() -> None:
    """At rest only −Rᵀg + b_a is seen: its horizontal part is certain, the two are not."""
    cfg = MapConfig()
    R0 = np.array([[0.99, 0.0, 0.14], [0.0, 1.0, 0.0], [-0.14, 0.0, 0.99]])
    R0 = np.linalg.qr(R0)[0] * np.sign(np.linalg.qr(R0)[0][0, 0])
    init = InitResult(
        R0=R0, gyro_bias=np.zeros(3), accel_bias=np.zeros(3), accel_scale=1.0,
        gravity=np.array([0.0, 0.0, -9.80665]), measured_gravity=9.8, at_rest=True,
        window_s=2.0, samples=400, gyro_std=0.002, accel_std=0.02,
    )  # fmt: skip
    _, P = ImuPropagation(None, init, cfg).start()  # type: ignore[arg-type]
    sigma = cfg.estimator.init_accel_bias_std
    # f = −Rᵀg + b_a: its Jacobian in (δg, δb_a)
    A = np.hstack([-R0.T, np.eye(3)])
    idx = np.r_[GRAV, BA]
    cov_f = A @ P[np.ix_(idx, idx)] @ A.T
    up = -(R0.T @ init.gravity) / 9.80665
    across = np.eye(3) - np.outer(up, up)
    # the horizontal reading is as sure as gravity itself (init_gravity_std), not as the bias
    assert np.abs(across @ cov_f @ across).max() <= 1.01 * cfg.estimator.init_gravity_std**2
    assert np.allclose(np.diag(P[BA, BA]), sigma**2)  # ... but not how it splits
    assert np.linalg.eigvalsh(P).min() > -1e-12


def test_stretches_merge_glimpses_and_end_where_the_pose_is_relocated() -> None:
    es = MapConfig().estimator
    track = StretchTracker(es)
    u = np.array([1.0, 0.0, 0.0])
    t, p = 100.0, np.zeros(3)

    def step(carried: bool, std: float) -> None:
        nonlocal t, p
        t += 0.1
        p = p + np.array([0.2, 0.0, 0.0])
        track.scan(t, p, np.diag([std**2, 1e-4, 1e-4]), u if carried else None)

    for k in range(40):  # 4 s carried, the std growing
        step(True, 0.01 + 0.01 * k)
    for _ in range(3):  # a 0.3 s glimpse that does not re-locate: the same stretch
        step(False, 0.38)
    for k in range(20):
        step(True, 0.4 + 0.01 * k)
    step(False, 0.02)  # the far wall fixes it: the stretch ends here
    for _ in range(5):
        step(True, 0.03)  # half a second: too short to report
    for _ in range(20):
        step(False, 0.01)
    out = track.finish()
    assert len(out) == 1, out
    s = out[0]
    assert s.scans == 60 and s.t_end - s.t_start == pytest.approx(6.2, abs=1e-9)
    assert s.std_m == pytest.approx(0.59) and s.length_m == pytest.approx(12.4, abs=1e-9)
    assert s.direction == (1.0, 0.0, 0.0)
    assert track.carried_scans == 65


def test_room_sized_scans_are_not_degenerate() -> None:
    """In a box world the guard changes nothing: no stretch, no carried scan."""
    res = run_odometry(
        MessageStream.of(synthetic_messages(duration=4.0, points_per_scan=3000, seed=2)),
        MapConfig(),
    )
    deg = res.odometry.degeneracy
    assert deg.carried_scans == 0 and deg.stretches == ()
    _, p = AnalyticMotion().pose(res.trajectory.stamps - 100.0)
    err = np.sqrt(np.mean(np.sum((res.trajectory.positions - (p - p[0])) ** 2, axis=1)))
    assert err < 0.02


# ------------------------------------------------------------------ a mine flight


@pytest.fixture(scope="module")
def mine_flight() -> tuple[object, list[LidarScan]]:
    """30 s through gallery A of mine seed 0 (87 m between junctions): the stretch beyond
    the 40 m range of both ends is flown between about 16 and 24 s."""
    sim = simulate("mine", "gentle", 30.0, seed=0)
    return sim, list(sim.messages())


def _run(msgs: list, guard: bool) -> tuple[LioOdometry, list, np.ndarray]:
    """The estimator over ``msgs``: its results and the position std along x after each."""
    cfg = MapConfig().with_overrides({"estimator.degeneracy_guard": guard})
    odo = LioOdometry(cfg)
    out, std_x = [], []
    for m in msgs:
        for r in odo.push(m):
            out.append(r)
            std_x.append(float(np.sqrt(odo._est.P[3, 3])))  # type: ignore[union-attr]
    out += odo.flush()
    std_x += [std_x[-1]] * (len(out) - len(std_x))
    return odo, out, np.array(std_x)


@pytest.fixture(scope="module")
def guarded_run(mine_flight) -> tuple[LioOdometry, list, np.ndarray]:
    return _run(mine_flight[1], guard=True)


def test_mine_gallery_axis_carried_by_the_imu_with_an_honest_std(mine_flight, guarded_run) -> None:
    sim, _ = mine_flight
    odo, out, _ = guarded_run
    stamps = np.array([r.stamp for r in out])
    est = np.array([r.p for r in out])
    gt = sim.ground_truth(stamps).positions  # type: ignore[attr-defined]
    stretches = odo.finish_stretches()
    longest = max(stretches, key=lambda s: s.t_end - s.t_start)
    u = np.asarray(longest.direction)
    assert abs(u[0]) > 0.99  # the gallery's axis (world x: the flight starts along it)
    assert longest.t_end - longest.t_start > 4.0
    assert 12.0 < longest.t_start - sim.epoch < 20.0  # type: ignore[attr-defined]
    i0 = int(np.searchsorted(stamps, longest.t_start)) - 1
    i1 = int(np.searchsorted(stamps, longest.t_end))
    drift = float(((est[i1] - est[i0]) - (gt[i1] - gt[i0])) @ u)
    # The IMU alone over ~8 s: centimetres to decimetres, and the std says so. Measured:
    # drift 0.06 m, std 0.19 m at the end of the stretch.
    assert abs(drift) < 0.3, drift
    assert abs(drift) <= 3.0 * longest.std_m, (drift, longest.std_m)
    assert longest.std_m > 0.05  # the covariance grew along the axis (it starts at ~5 mm)
    err = np.linalg.norm(est - gt, axis=1)
    assert err.max() < 0.3, err.max()


def test_without_the_guard_the_walls_fake_a_fix_along_the_axis(mine_flight, guarded_run) -> None:
    """The same flight with the guard off: the side walls' noisy normals claim the axis to
    centimetres in the middle of the gallery, where nothing can fix it."""
    sim, msgs = mine_flight
    plain, out, std_plain = _run(msgs, guard=False)
    _, gout, std_guarded = guarded_run
    t = np.array([r.stamp for r in out]) - sim.epoch  # type: ignore[attr-defined]
    mid = (t > 20.0) & (t < 22.0)
    assert mid.sum() > 10 and len(gout) == len(out)
    # guard off: a few centimetres claimed; on: the dead reckoning's decimetres
    assert np.median(std_plain[mid]) < 0.05, np.median(std_plain[mid])
    assert np.median(std_guarded[mid]) > 2.0 * np.median(std_plain[mid])
    assert not plain.finish_stretches()  # nothing is ever reported as carried


def _bias_and_gravity_along(
    msgs: list, schmidt: bool
) -> tuple[list, np.ndarray, np.ndarray, np.ndarray]:
    """The estimator over ``msgs`` with (default) or without the Schmidt update of carried
    scans: its results, after each scan the accelerometer bias (body) and gravity, and
    whether the scan's update was a Schmidt update (its last linearisation left a direction
    to the IMU)."""
    odo = LioOdometry(MapConfig())
    fitter = odo._fitter
    consider, last = fitter._consider, [False]

    def logged(meas: object) -> object:
        inner = consider(meas)  # type: ignore[arg-type]

        def fn(x: NavState, hth: np.ndarray, info: dict) -> np.ndarray | None:
            E = inner(x, hth, info)
            last[0] = E is not None
            return E if schmidt else None  # without: the full update, every state corrected

        return fn

    fitter._consider = logged  # type: ignore[method-assign,assignment]
    out, ba, g, used = [], [], [], []
    for m in [*msgs, None]:
        for r in odo.push(m) if m is not None else odo.flush():
            out.append(r)
            ba.append(odo._est.x.ba.copy())  # type: ignore[union-attr]
            g.append(odo._est.x.g.copy())  # type: ignore[union-attr]
            used.append(last[0])
            last[0] = False
    return out, np.array(ba), np.array(g), np.array(used)


def test_carried_scans_leave_the_bias_and_gravity_along_the_axis_to_the_junctions(
    mine_flight, guarded_run
) -> None:
    """Schmidt update: in the scans that leave the gallery's axis to the IMU, the bias and
    gravity along it keep their estimate (the full update moves them through the
    correlations with the attitude, which the map's own tilt corrupts, and the IMU then
    integrates that into the dead reckoning along the axis: mine-s4 diverged by 41 m)."""
    _, msgs = mine_flight
    _, gout, _ = guarded_run
    out, ba, g, used = _bias_and_gravity_along(msgs, schmidt=True)
    assert np.allclose([r.p for r in out], [r.p for r in gout])  # the fixture's run, again
    full_out, ba_full, g_full, used_full = _bias_and_gravity_along(msgs, schmidt=False)
    assert used.sum() > 50 and len(full_out) == len(out), used.sum()  # the gallery's middle
    u = np.array([1.0, 0.0, 0.0])  # the gallery's axis; the flight holds its heading along it
    b = np.array([r.R.T @ u for r in out])

    def moved(ba: np.ndarray, g: np.ndarray, scans: np.ndarray) -> tuple[float, float]:
        """Σ|change| of the bias along the axis and of gravity along it over ``scans``."""
        k = np.flatnonzero(scans[1:]) + 1
        return (
            float(np.abs(np.einsum("ij,ij->i", ba[k] - ba[k - 1], b[k])).sum()),
            float(np.abs((g[k] - g[k - 1]) @ u).sum()),
        )

    kept, full = moved(ba, g, used), moved(ba_full, g_full, used_full)
    # Measured: 1.6e-5 m/s² and 4e-7 m/s² (what is left comes from the iterations of a scan
    # before its last linearisation found the direction carried), against 4.0e-3 and 4.0e-3
    # with the full update: a tenth of the 0.04 m/s² bias, moved by nothing the scans saw
    assert kept[0] < 5e-5 and kept[1] < 5e-6, kept
    assert full[0] > 2e-3 and full[1] > 2e-3, full
