"""End to end on simulated MID-360 flights: real accuracy bounds, degenerate input survived."""

from __future__ import annotations

import numpy as np
import pytest

from luojia_map.config import MapConfig
from luojia_map.geometry import umeyama
from luojia_map.pipeline import MessageStream, run_odometry
from luojia_map.sim import simulate
from luojia_map.types import ImuSample, LidarScan

from support.box_world import synthetic_messages


def ate_rmse(est: np.ndarray, gt: np.ndarray) -> float:
    """Translation RMSE after SE(3) Umeyama alignment (as evo's APE with -a)."""
    R, t, _ = umeyama(est, gt)
    return float(np.sqrt(np.mean(np.sum((est @ R.T + t - gt) ** 2, axis=1))))


def _run(scene: str, profile: str, duration: float, no_imu: bool = False, seed: int = 0):
    sim = simulate(scene, profile, duration, seed=seed)
    res = run_odometry(MessageStream.of(sim.messages()), MapConfig(), no_imu=no_imu)
    gt = sim.ground_truth(res.trajectory.stamps)
    return sim, res, gt


@pytest.mark.parametrize("profile", ["gentle", "aggressive"])
def test_lab_short_flight_accuracy(profile: str) -> None:
    sim, res, gt = _run("lab", profile, 10.0)
    assert res.odometry.scans == sim.num_scans
    # the stamps are the scan end times of the simulator exactly
    assert np.allclose(res.trajectory.stamps, sim.epoch + sim.scan_end_ns() * 1e-9, atol=1e-6)
    err = ate_rmse(res.trajectory.positions, gt.positions)
    assert err < 0.006, f"ATE {err * 100:.2f} cm"  # measured 0.26 / 0.41 cm
    assert np.allclose(res.trajectory.positions[0], 0.0)
    init = res.odometry.init.result
    assert init is not None and init.at_rest  # gravity aligned at rest
    assert np.max(np.abs(init.gyro_bias - sim.gyro_bias)) < 5e-4
    assert not res.lidar_only and not res.interrupted


def test_lab_lidar_only_mode() -> None:
    _sim, res, gt = _run("lab", "gentle", 10.0, no_imu=True)
    assert res.lidar_only and res.odometry.init.lidar_only and res.odometry.final_state is None
    err = ate_rmse(res.trajectory.positions, gt.positions)
    assert err < 0.01, f"ATE {err * 100:.2f} cm"  # measured 0.28 cm


def test_start_in_flight_falls_back_with_warning() -> None:
    """A recording cut 3 s in (aggressive flight, no rest): FAST-LIO-style 0.1 s init."""
    sim = simulate("lab", "aggressive", 8.0, seed=0)
    t_cut = sim.epoch + 3.0
    msgs = (m for m in sim.messages() if (m.t if isinstance(m, ImuSample) else m.t0) >= t_cut)
    res = run_odometry(MessageStream.of(msgs), MapConfig())
    init = res.odometry.init.result
    assert init is not None and not init.at_rest
    assert any("does not start at rest" in w for w in res.warnings)
    gt = sim.ground_truth(res.trajectory.stamps)
    err = ate_rmse(res.trajectory.positions, gt.positions)
    assert err < 0.03, f"ATE {err * 100:.2f} cm"  # measured about 1.3 cm


def drift_pct(stamps: np.ndarray, est_R, est_p, gt, seg_m: float = 5.0) -> float:
    """Mean relative-pose translation error over ``seg_m`` of path, in % (frame-free)."""
    from luojia_map.geometry import invert_pose, make_pose, quat_to_matrix

    G = make_pose(quat_to_matrix(gt.quaternions), gt.positions)
    E = make_pose(est_R, est_p)
    cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(gt.positions, axis=0), axis=1))])
    j = np.searchsorted(cum, cum + seg_m)
    i = np.flatnonzero(j < len(cum))
    j = j[i]
    err = invert_pose(invert_pose(G[i]) @ G[j]) @ (invert_pose(E[i]) @ E[j])
    return float(100 * np.mean(np.linalg.norm(err[:, :3, 3], axis=1) / (cum[j] - cum[i])))


@pytest.mark.slow
@pytest.mark.parametrize("scene", ["lab", "corridor", "cave"])
@pytest.mark.parametrize("profile", ["gentle", "aggressive"])
def test_long_flight_accuracy(scene: str, profile: str) -> None:
    from luojia_map.geometry import quat_to_matrix

    _sim, res, gt = _run(scene, profile, 30.0)
    err = ate_rmse(res.trajectory.positions, gt.positions)
    assert err < 0.012, f"ATE {err * 100:.2f} cm"  # measured 0.31-0.59 cm
    traj = res.trajectory
    d = drift_pct(traj.stamps, quat_to_matrix(traj.quaternions), traj.positions, gt)
    assert d < 0.3, f"drift {d:.3f} % of path"


def _messy_stream():
    """Synthetic flight with an IMU gap, empty and all-blind scans and a stamp going back."""
    for msg in synthetic_messages(duration=7.0, points_per_scan=3000, seed=3):
        t = msg.t if isinstance(msg, ImuSample) else msg.t0
        if isinstance(msg, ImuSample) and 104.0 < t < 105.0:
            continue  # a one-second IMU gap in flight
        if isinstance(msg, LidarScan) and abs(t - 103.0) < 1e-6:
            yield LidarScan.from_points(t, np.zeros((0, 3)))  # empty scan
            continue
        if isinstance(msg, LidarScan) and abs(t - 103.5) < 1e-6:
            pts = np.asarray(msg.points) / np.linalg.norm(msg.points, axis=1)[:, None] * 0.2
            yield LidarScan.from_points(t, pts, offsets=msg.offsets)  # all inside blind range
            continue
        if isinstance(msg, LidarScan) and abs(t - 106.0) < 1e-6:
            yield LidarScan.from_points(t - 2.0, msg.points, offsets=msg.offsets)  # clock jump
        yield msg


def test_messy_input_survives_with_warnings() -> None:
    from support.box_world import AnalyticMotion

    res = run_odometry(MessageStream.of(_messy_stream()), MapConfig())
    w = " | ".join(res.warnings)
    assert "no usable points" in w
    assert "IMU gaps" in w
    assert "did not increase" in w
    st = res.trajectory.stamps
    assert np.all(np.diff(st) > 0)
    _R, p = AnalyticMotion().pose(st - 100.0)
    err = ate_rmse(res.trajectory.positions, p - p[0])
    assert err < 0.02, f"ATE {err * 100:.2f} cm through the gaps"
    assert res.odometry.counts["empty_scans"] == 2  # the empty one and the all-blind one


def test_lidar_without_imu_and_imu_without_lidar() -> None:
    from support.box_world import AnalyticMotion

    only_lidar = (
        m
        for m in synthetic_messages(duration=6.0, points_per_scan=3000, seed=4)
        if isinstance(m, LidarScan)
    )
    res = run_odometry(MessageStream.of(only_lidar), MapConfig())
    assert res.lidar_only and res.report.to_dict()["lidar_only"]
    assert any("no IMU data" in w for w in res.warnings)
    _, p = AnalyticMotion().pose(res.trajectory.stamps - 100.0)
    assert ate_rmse(res.trajectory.positions, p - p[0]) < 0.02
    only_imu = (
        m
        for m in synthetic_messages(duration=3.0, points_per_scan=100, seed=5)
        if isinstance(m, ImuSample)
    )
    res = run_odometry(MessageStream.of(only_imu), MapConfig())
    assert res.odometry.scans == 0 and len(res.trajectory) == 0


def test_featureless_corridor_is_flagged_degenerate_and_imu_carries() -> None:
    """Two walls, floor and ceiling, no ends: translation along x is unobservable."""
    from support.box_world import AnalyticMotion, BoxWorld

    world = BoxWorld(room=((-500.0, -1.5, -1.2), (500.0, 1.5, 1.8)), boxes=())
    motion = AnalyticMotion(pos_amp=(1.0, 0.3, 0.2), ang_amp=(0.3, 0.1, 0.1))
    msgs = synthetic_messages(duration=7.0, motion=motion, world=world, points_per_scan=3000,
                              seed=6)  # fmt: skip
    res = run_odometry(MessageStream.of(list(msgs)), MapConfig())
    deg = res.odometry.degeneracy
    assert deg.degenerate_scans >= 0.8 * res.odometry.scans
    assert deg.min_eig_pos_per_point is not None
    assert deg.min_eig_pos_per_point.median < 0.01  # along-axis information ~ 0
    assert deg.stretches and any("could not fix the position" in w for w in res.warnings)
    _, p = motion.pose(res.trajectory.stamps - 100.0)
    err = ate_rmse(res.trajectory.positions, p - p[0])
    # The along-axis motion (about 4 m) comes from the IMU alone: measured 1.1 cm ATE over
    # the 7 s with the guard taking the walls' plane-fit noise out of that direction, 12.2 cm
    # without it (the noise, summed over thousands of wall normals, drags the pose).
    assert err < 0.03, f"ATE {err * 100:.2f} cm"
    x_travel = float(np.ptp(p[:, 0]))
    assert x_travel > 3.0 and err < 0.03 * x_travel
