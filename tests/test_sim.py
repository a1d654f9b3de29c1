"""Simulator: exact IMU kinematics, points on the mesh, MID-360 pattern, clearance, profiles."""

from __future__ import annotations

import numpy as np
import pytest

from luojia_map.errors import InputError
from luojia_map.geometry import quat_to_matrix, so3_log
from luojia_map.sim import PROFILES, SCENES, SimOptions, get_scene, simulate
from luojia_map.sim.simulator import GRAVITY
from luojia_map.types import ImuSample, LidarScan


def _world_points(sim, scan: LidarScan) -> tuple[np.ndarray, np.ndarray]:
    """Scan points in the world frame, each with the GT pose at its own time (non-zero only)."""
    valid = np.any(scan.points != 0, axis=1)
    t = scan.t0 + scan.offsets[valid].astype(np.float64)
    gt = sim.ground_truth(t)
    R = quat_to_matrix(gt.quaternions)
    p_I = scan.points[valid].astype(np.float64) @ sim.R_LI.T + sim.t_LI
    return np.einsum("nij,nj->ni", R, p_I) + gt.positions, valid


def _rk4_integrate(t, gyro, accel, R0, p0, v0):
    """Integrate IMU samples with classical RK4 over steps of two sample periods.

    The sample in the middle of each step is the RK4 mid-point evaluation, so the scheme is
    4th order in the step; the rotation is re-orthonormalised after every step.
    """
    R, p, v = R0.copy(), p0.copy(), v0.copy()

    def f(R, v, w, a):
        W = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
        return R @ W, R @ a + GRAVITY, v

    for i in range(0, len(t) - 2, 2):
        h = t[i + 2] - t[i]
        wm, am = gyro[i + 1], accel[i + 1]
        k1 = f(R, v, gyro[i], accel[i])
        k2 = f(R + 0.5 * h * k1[0], v + 0.5 * h * k1[1], wm, am)
        k3 = f(R + 0.5 * h * k2[0], v + 0.5 * h * k2[1], wm, am)
        k4 = f(R + h * k3[0], v + h * k3[1], gyro[i + 2], accel[i + 2])
        R = R + h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        v = v + h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
        p = p + h / 6 * (k1[2] + 2 * k2[2] + 2 * k3[2] + k4[2])
        U, _, Vt = np.linalg.svd(R)
        R = U @ Vt
    return R, p, v


@pytest.mark.parametrize(("scene", "profile"), [("lab", "aggressive"), ("cave", "gentle")])
def test_noise_free_imu_integrates_to_ground_truth(scene: str, profile: str) -> None:
    sim = simulate(scene, profile, duration=7.0, seed=3, options=SimOptions.noise_free())
    t, gyro, accel = sim.imu_arrays()
    # from inside the rest, through the take-off ramp, into full-speed flight
    sel = (t - sim.epoch >= 1.0) & (t - sim.epoch <= 7.0)
    t, gyro, accel = t[sel], gyro[sel], accel[sel]
    st0 = sim.state(t[:1])
    R, p, v = _rk4_integrate(t - t[0], gyro, accel, st0.R[0], st0.p[0], st0.v[0])
    end = sim.state(t[-1:])
    # measured: ≤ 1e-6 m and 1e-7 rad after 6 s; the brief asks for mm
    assert np.linalg.norm(p - end.p[0]) < 1e-5
    assert np.linalg.norm(v - end.v[0]) < 1e-5
    assert np.linalg.norm(so3_log(R.T @ end.R[0])) < 1e-6
    travelled = np.linalg.norm(np.diff(sim.state(t[::10]).p, axis=0), axis=1).sum()
    assert travelled > 1.0  # it really moved


def test_analytic_derivatives_match_finite_differences() -> None:
    """Velocity, acceleration and body rate are analytic; check them against the pose."""
    for scene in SCENES:
        for profile in PROFILES:
            sim = simulate(scene, profile, duration=20.0, seed=0)
            t = np.linspace(1.0, 19.0, 400)
            h = 1e-4
            st = sim.flight.state(t)
            sp, sm = sim.flight.state(t + h), sim.flight.state(t - h)
            assert np.allclose((sp.p - sm.p) / (2 * h), st.v, atol=1e-6)
            assert np.allclose((sp.v - sm.v) / (2 * h), st.a, atol=1e-5)
            # R(t+h) ≈ R(t) Exp(ω h): the body rate from the Euler-rate formula
            w_fd = so3_log(np.swapaxes(sm.R, 1, 2) @ sp.R) / (2 * h)
            assert np.allclose(w_fd, st.omega, atol=1e-6), (scene, profile)


def test_two_seconds_at_rest() -> None:
    sim = simulate("lab", "aggressive", duration=4.0, seed=5)
    t, gyro, accel = sim.imu_arrays()
    rel = t - sim.epoch
    rest = rel <= 2.0
    assert rest.sum() == 401  # 0, 5 ms, …, 2.000 s
    st = sim.state(t[rest])
    assert np.all(st.v == 0) and np.all(st.omega == 0) and np.all(st.p == 0)
    assert np.allclose(st.R, np.eye(3), atol=0)
    n = rest.sum()
    # gyro ≈ bias, accel ≈ −g in the (level) body frame + bias, within 4σ/√n of the noise
    assert np.allclose(gyro[rest].mean(0), sim.gyro_bias, atol=4 * 0.002 / np.sqrt(n))
    expected = np.array([0.0, 0.0, 9.80665]) + sim.accel_bias
    assert np.allclose(accel[rest].mean(0), expected, atol=4 * 0.02 / np.sqrt(n))
    assert 0.0015 < gyro[rest].std(0).mean() < 0.0025  # white noise as configured
    assert 0.002 <= np.abs(sim.gyro_bias).min() and np.abs(sim.gyro_bias).max() <= 0.005
    assert 0.02 <= np.abs(sim.accel_bias).min() and np.abs(sim.accel_bias).max() <= 0.05
    # and the flight starts right after
    moving = sim.state(sim.epoch + np.array([2.3]))
    assert np.linalg.norm(moving.v) > 1e-3


def test_points_lie_on_the_mesh_at_their_own_time() -> None:
    exact = simulate("lab", "aggressive", duration=6.0, seed=2, options=SimOptions.noise_free())
    scan = exact.scan(45)
    pw, valid = _world_points(exact, scan)
    assert valid.mean() > 0.99
    assert np.abs(exact.scene.signed_distance(pw)).max() < 1e-4  # float32 precision
    # the same points from one pose are far off: the motion distortion is really there
    gt = exact.ground_truth([scan.t_end])
    R = quat_to_matrix(gt.quaternions)[0]
    one = (scan.points[valid].astype(float) + exact.t_LI) @ R.T + gt.positions[0]
    assert np.percentile(np.abs(exact.scene.signed_distance(one)), 90) > 0.05

    noisy = simulate("lab", "aggressive", duration=6.0, seed=2)
    pw, _ = _world_points(noisy, noisy.scan(45))
    sd = noisy.scene.signed_distance(pw)
    assert np.abs(sd).max() < 6 * 0.02
    assert 0.01 < sd.std() < 0.021  # σ = 2 cm along the beam, less across the surface


def test_single_pose_scan_is_undistorted() -> None:
    sim = simulate("corridor", "aggressive", duration=8.0, seed=0, options=SimOptions.noise_free())
    scan = sim.scan(60, pose_time=sim.epoch + 6.05)
    valid = np.any(scan.points != 0, axis=1)
    gt = sim.ground_truth([sim.epoch + 6.05])
    R = quat_to_matrix(gt.quaternions)[0]
    pw = (scan.points[valid].astype(float) + sim.t_LI) @ R.T + gt.positions[0]
    assert np.abs(sim.scene.signed_distance(pw)).max() < 1e-4


def test_mid360_pattern_fov_rates_lines() -> None:
    sim = simulate("lab", "gentle", duration=3.0, seed=0, options=SimOptions(emit_missing=True))
    assert sim.num_scans == 30
    scans = [m for m in sim.messages() if isinstance(m, LidarScan)]
    assert len(scans) == 30
    assert np.allclose(np.diff([s.t0 for s in scans]), 0.1, atol=1e-6)  # 10 Hz
    pts = sum(s.num_points for s in scans)
    span = scans[-1].t_end - scans[0].t0
    assert pts / span == pytest.approx(200_000, rel=1e-3)  # firings per second
    s = scans[12]
    assert s.num_points == 20_000
    assert np.all(np.diff(s.offsets) > 0) and s.offsets[0] == 0.0
    assert s.offsets[-1] == pytest.approx(0.099995, abs=1e-7)
    # a 5 µs firing grid, to float32 resolution (±4 ns at 0.1 s)
    assert np.abs(s.offsets.astype(float) - np.arange(20_000) * 5e-6).max() < 4e-9
    assert set(np.unique(s.line)) == {0, 1, 2, 3}
    assert np.bincount(s.line).tolist() == [5000] * 4
    assert np.all(s.tag == 0)
    v = np.any(s.points != 0, axis=1)
    assert 0.97 < v.mean() < 0.995  # ≈1 % random dropouts (emitted as zero points)
    assert v[-1]  # the last firing is kept, so t_end is the nominal scan end
    r = np.linalg.norm(s.points[v], axis=1)
    assert r.min() >= 0.1 and r.max() <= 40.0
    el = np.degrees(np.arcsin(s.points[v, 2] / r))
    assert el.min() >= -7.01 and el.max() <= 52.01
    assert el.min() < -6.5 and el.max() > 51.5
    az = np.degrees(np.arctan2(s.points[v, 1], s.points[v, 0]))
    assert np.all(np.histogram(az, bins=72, range=(-180, 180))[0] > 100)  # full 360°
    assert np.all(np.histogram(el, bins=12, range=(-7, 52))[0] > 500)  # whole vertical FOV
    assert 1 <= s.intensity[v].min() and s.intensity.max() <= 255


def test_missing_returns_omitted_by_default() -> None:
    with_zeros = simulate("cave", "gentle", 3.0, seed=1, options=SimOptions(emit_missing=True))
    plain = simulate("cave", "gentle", 3.0, seed=1)
    for k in (0, 17, 29):
        a, b = with_zeros.scan(k), plain.scan(k)
        keep = np.any(a.points != 0, axis=1)
        assert np.all(np.any(b.points != 0, axis=1))
        assert np.array_equal(a.points[keep], b.points) and np.array_equal(
            a.offsets[keep], b.offsets
        )
        assert b.t_end == a.t_end  # the last firing is never lost


def test_noise_tagged_returns_are_what_the_tag_filter_removes() -> None:
    from luojia_map.io import ScanFilter
    from luojia_map.sim.simulator import NOISE_TAG

    clean = simulate("lab", "gentle", 2.0, seed=6)
    dusty = simulate("lab", "gentle", 2.0, seed=6, options=SimOptions(noise_rate=0.01))
    a, b = clean.scan(9), dusty.scan(9)
    noise = b.tag == NOISE_TAG
    assert 0.005 < noise.mean() < 0.015 and set(np.unique(b.tag)) == {0, NOISE_TAG}
    assert np.array_equal(a.points[~noise], b.points[~noise])
    pw, _ = _world_points(dusty, b)
    sd = dusty.scene.signed_distance(pw[noise])
    assert np.all(sd > 0) and np.median(sd) > 0.2  # short of the surface, in mid-air
    kept = ScanFilter(blind=0.0).apply(b)
    assert kept.num_points == (~noise).sum() and np.all(kept.tag == 0)


def test_pattern_is_non_repetitive() -> None:
    sim = simulate("lab", "gentle", duration=2.0, seed=0)
    d0, _ = sim.pattern.directions(0)
    d1, _ = sim.pattern.directions(1)
    d7, _ = sim.pattern.directions(7)
    # the same firing slot points elsewhere in the next frames
    assert np.median(np.linalg.norm(d0 - d1, axis=1)) > 0.1
    assert np.median(np.linalg.norm(d0 - d7, axis=1)) > 0.1

    # coverage of a fine direction grid grows as frames accumulate (at rest: pattern only)
    def cells(d):
        az = np.floor(np.degrees(np.arctan2(d[:, 1], d[:, 0])) / 0.5)
        el = np.floor(np.degrees(np.arcsin(np.clip(d[:, 2], -1, 1))) / 0.5)
        return set(zip(az.astype(int).tolist(), el.astype(int).tolist(), strict=True))

    one = cells(d0)
    five = set().union(*(cells(sim.pattern.directions(k)[0]) for k in range(5)))
    assert len(five) > 2.5 * len(one)


@pytest.mark.parametrize("scene", SCENES)
def test_trajectories_keep_clearance(scene: str) -> None:
    for profile in PROFILES:
        sim = simulate(scene, profile, duration=600.0, seed=0)
        t = np.arange(0.0, 600.0, 0.02)  # a 10-minute flight stays clear too
        st = sim.flight.state(t)
        assert sim.scene.signed_distance(st.p).min() >= 0.5, profile
        # and so does the LiDAR head, offset by the extrinsic
        head = st.p + st.R @ sim.t_LI
        assert sim.scene.signed_distance(head).min() >= 0.5, profile


@pytest.mark.parametrize("scene", [s for s in SCENES if s != "mine"])
def test_profiles_speed_and_yaw_rate(scene: str) -> None:
    t = np.arange(0.0, 30.0, 0.01)
    agg = simulate(scene, "aggressive", duration=30.0).flight.state(t)
    assert np.linalg.norm(agg.v, axis=1).max() >= 2.0
    yaw_rate = np.abs((agg.R @ agg.omega[..., None])[:, 2, 0])  # world-z component
    assert yaw_rate.max() >= 2.0
    gen = simulate(scene, "gentle", duration=30.0).flight.state(t)
    speed = np.linalg.norm(gen.v, axis=1)
    assert 0.5 <= speed.max() <= 1.1
    assert np.abs(gen.omega).max() < 0.6


def test_deterministic_by_seed() -> None:
    a = simulate("cave", "aggressive", duration=3.0, seed=11)
    b = simulate("cave", "aggressive", duration=3.0, seed=11)
    c = simulate("cave", "aggressive", duration=3.0, seed=12)
    ma, mb = list(a.messages()), list(b.messages())
    assert len(ma) == len(mb) == 30 + 601
    for x, y in zip(ma, mb, strict=True):
        assert type(x) is type(y)
        if isinstance(x, LidarScan):
            assert x.t0 == y.t0 and np.array_equal(x.points, y.points)
            assert np.array_equal(x.intensity, y.intensity)
        else:
            assert x.t == y.t and np.array_equal(x.accel, y.accel)
    assert not np.array_equal(a.scan(25).points, c.scan(25).points)
    assert not np.array_equal(a.imu_arrays()[1], c.imu_arrays()[1])
    # re-iterating the same simulation gives the same stream
    again = list(a.messages())
    assert np.array_equal(again[-5].accel, ma[-5].accel)


def test_message_order_and_ground_truth_stamps() -> None:
    sim = simulate("lab", "gentle", duration=2.5, seed=0)
    msgs = list(sim.messages())
    stamps = [m.t0 if isinstance(m, LidarScan) else m.t for m in msgs]
    assert np.all(np.diff(stamps) >= 0)
    imu = [m for m in msgs if isinstance(m, ImuSample)]
    assert len(imu) == 501 and np.allclose(np.diff([m.t for m in imu]), 0.005, atol=1e-6)
    assert imu[0].t == sim.epoch == 1.7e9
    gt = sim.ground_truth()
    assert np.all(np.diff(gt.stamps) > 0)
    assert np.allclose(gt.positions[0], 0) and np.allclose(gt.quaternions[0], [0, 0, 0, 1])
    ends = np.array([m.t_end for m in msgs if isinstance(m, LidarScan)])
    # every scan end is in the GT exactly (to the float64 resolution of the stamp)
    assert np.abs(gt.stamps[np.searchsorted(gt.stamps, ends - 1e-6)] - ends).max() < 1e-6
    assert len(gt) == 501 + 25


def test_scenes_geometry() -> None:
    lab = get_scene("lab")
    lo, hi = lab.bounds
    assert np.allclose(hi - lo, [6.28, 4.74, 3.0], atol=0.02)
    pillar = np.array([3.14, 2.37, 1.5]) - np.array([4.74, 2.37, 1.3])  # site → world
    sd = lab.signed_distance(np.array([pillar, [0.0, 0.0, 0.0], [0.0, 0.0, 5.0]]))
    assert sd[0] == pytest.approx(-0.2, abs=0.01)  # centre of the 0.2 m pillar: solid
    # the start: nearest is the top edge of the crate, 0.79 m across and 0.8 m down
    assert sd[1] == pytest.approx(np.hypot(4.74 - 3.95, 1.3 - 0.5), abs=1e-5)
    assert sd[2] < 0  # above the ceiling: not free
    rng = np.random.default_rng(0)
    for scene in SCENES:
        sc = get_scene(scene)
        assert sc.mesh.is_watertight() or scene != "cave"
        p = sc.sample_free(200, clearance=0.4, rng=rng)
        assert p.shape == (200, 3)
        assert np.all(sc.signed_distance(p) >= 0.4)
        assert np.all(sc.distance(p) >= 0.4) and not sc.is_inside(p).any()
    corridor = get_scene("corridor")
    assert np.allclose(corridor.bounds[1] - corridor.bounds[0], [36.0, 2.0, 2.5], atol=0.02)


def test_bad_arguments() -> None:
    with pytest.raises(InputError, match="unknown scene"):
        simulate("moon")
    with pytest.raises(InputError, match="unknown profile"):
        simulate("lab", "reckless")
    with pytest.raises(InputError, match="duration"):
        simulate("lab", duration=0.0)


def test_mine_laps_fly_at_the_profiles_speed_around_the_ring() -> None:
    """Gentle: 2 m/s (a survey of a mine level), aggressive 3 m/s with a yaw wobble; two
    laps come back to the start, and the ring's corners are flown without a jerk in speed."""
    from luojia_map.sim import laps_duration

    for profile, v in (("gentle", 2.0), ("aggressive", 3.0)):
        duration = laps_duration("mine", profile, 3, 2)
        sim = simulate("mine", profile, duration=duration, seed=3)
        t = np.arange(0.0, duration, 0.01)
        st = sim.flight.state(t)
        cruise = np.linalg.norm(st.v[(t > 5.0) & (t < duration - 2.0)], axis=1)
        assert np.median(cruise) == pytest.approx(v, rel=0.02), profile
        assert cruise.max() < 1.25 * v
        # lateral acceleration in the corners: v²κ with the 1.6 m turn radius, bounded
        assert np.linalg.norm(st.a, axis=1).max() < 2.0 * v * v / 1.6, profile
        # after two laps the flight is back near where it started (the ring is closed)
        assert np.linalg.norm(st.p[-1, :2] - st.p[0, :2]) < 3.0 * v, profile
