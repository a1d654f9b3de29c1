"""Degenerate inputs survive with a warning (or a clear error), and absurd sizes are refused.

The streams are the simulator's, edited the way real drivers fail: an IMU that stalls for a
second, scans whose every point is inside the blind range, one sensor missing altogether, a
corridor longer than the LiDAR's range, and one PointCloud2 that claims 2^31 points.
"""

from __future__ import annotations

import dataclasses
import re
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

from luojia_cli.main import run
from luojia_map.config import MapConfig
from luojia_map.geometry import umeyama
from luojia_map.io import open_recording, write_recording
from luojia_map.pipeline import MessageStream, OdometryResult, run_odometry
from luojia_map.sim import simulate
from luojia_map.types import ImuSample, LidarScan

from support.cli import run_cli
from support.map_folder import check_map_folder
from support.stream_edits import blind_scans, drop_imu, only

LAB_S = 8.0  # 2 s at rest, then 6 s of flight: 80 scans


@pytest.fixture(scope="module")
def lab() -> tuple[list, object]:
    sim = simulate("lab", "gentle", LAB_S, 0)
    return list(sim.messages()), sim


def _errors(res: OdometryResult, sim) -> tuple[float, float]:
    """(ATE RMSE after SE(3) alignment, largest aligned error) against the ground truth."""
    est = res.trajectory.positions
    gt = sim.ground_truth(res.trajectory.stamps).positions
    R, t, _ = umeyama(est, gt)
    err = np.linalg.norm(est @ R.T + t - gt, axis=1)
    return float(np.sqrt(np.mean(err**2))), float(err.max())


def _scan_count(msgs: list) -> int:
    return sum(isinstance(m, LidarScan) for m in msgs)


# ------------------------------------------------------------------- blind, gaps


def test_scans_all_inside_the_blind_range_survive_with_a_warning(lab) -> None:
    msgs, sim = lab
    n = _scan_count(msgs)
    edited = list(blind_scans(msgs, lambda k, s: 40 <= k < 45))  # 0.5 s of flight, blind
    res = run_odometry(MessageStream.of(edited))
    assert len(res.trajectory) == n  # a pose for every scan, the blind ones too
    assert res.odometry.counts.get("empty_scans") == 5
    assert any("5 scans had no usable points" in w for w in res.warnings), res.warnings
    ate, worst = _errors(res, sim)
    assert ate < 0.02 and worst < 0.05, (ate, worst)  # the IMU carried the blind half second


@pytest.mark.slow
def test_blind_scans_at_the_very_start_survive(lab) -> None:
    """The first scans (the map would start from them) see nothing: still a map, a warning."""
    msgs, sim = lab
    edited = list(blind_scans(msgs, lambda k, s: k < 10))
    res = run_odometry(MessageStream.of(edited))
    assert len(res.trajectory) == _scan_count(msgs)
    assert any("10 scans had no usable points" in w for w in res.warnings), res.warnings
    assert len(res.map_points) > 1000
    ate, worst = _errors(res, sim)
    assert ate < 0.02 and worst < 0.05, (ate, worst)


@pytest.fixture(scope="module")
def imu_gap(lab) -> tuple[OdometryResult, object, int]:
    msgs, sim = lab
    t0 = next(m.t0 for m in msgs if isinstance(m, LidarScan))
    edited = list(drop_imu(msgs, t0 + 4.0, t0 + 5.0))  # in flight, not during the rest
    dropped = sum(isinstance(m, ImuSample) for m in msgs) - sum(
        isinstance(m, ImuSample) for m in edited
    )
    assert dropped == pytest.approx(200, abs=2)  # 1 s of a 200 Hz IMU
    return run_odometry(MessageStream.of(edited)), sim, _scan_count(msgs)


def test_one_second_imu_gap_survives_with_a_warning(imu_gap) -> None:
    res, sim, n = imu_gap
    assert len(res.trajectory) == n
    gap = [w for w in res.warnings if w.startswith("IMU gaps")]
    assert len(gap) == 1, res.warnings
    assert res.odometry.counts["imu_gap_intervals"] >= 10  # ten 0.1 s scan intervals
    ate, worst = _errors(res, sim)
    assert ate < 0.03 and worst < 0.08, (ate, worst)  # LiDAR-only bridging, then IMU again


def test_imu_gap_warning_gives_the_outage_length(imu_gap) -> None:
    res, _, _ = imu_gap
    gap = next(w for w in res.warnings if w.startswith("IMU gaps"))
    longest = float(re.search(r"longest ([0-9.]+) s", gap).group(1))
    assert 0.9 < longest < 1.1, gap


def _shifted(m, dt: float):
    """The same message ``dt`` seconds later on the recording clock."""
    if isinstance(m, LidarScan):
        return dataclasses.replace(m, t0=m.t0 + dt)
    return dataclasses.replace(m, t=m.t + dt)


JUMP_S = 10.0


@pytest.fixture(scope="module")
def clock_jump(lab) -> tuple[OdometryResult, np.ndarray, int]:
    """The driver's clock jumps 10 s forward at 5 s (the data themselves are seamless)."""
    msgs, sim = lab
    t0 = next(m.t0 for m in msgs if isinstance(m, LidarScan))
    at = t0 + 5.0
    jumped = [
        _shifted(m, JUMP_S) if (m.t0 if isinstance(m, LidarScan) else m.t) >= at else m
        for m in msgs
    ]
    res = run_odometry(MessageStream.of(jumped))
    true_stamps = res.trajectory.stamps.copy()
    after = true_stamps >= at + JUMP_S - 1e-6
    true_stamps[after] -= JUMP_S
    gt = sim.ground_truth(true_stamps).positions
    return res, gt, int(np.argmax(after))


def test_clock_jump_survives_with_a_warning(clock_jump, lab) -> None:
    res, gt, first_after = clock_jump
    assert len(res.trajectory) == _scan_count(lab[0])
    assert any("time jumps" in w for w in res.warnings), res.warnings
    before = np.linalg.norm(res.trajectory.positions[:first_after] - gt[:first_after], axis=1)
    assert before.max() < 0.05  # nothing before the jump is disturbed


def test_clock_jump_is_recovered_from(clock_jump) -> None:
    res, gt, first_after = clock_jump
    err = np.linalg.norm(res.trajectory.positions - gt, axis=1)
    assert err[first_after:].max() < 0.1, np.round(err[first_after:], 2)


def test_non_finite_imu_samples_are_dropped_with_a_warning(lab) -> None:
    msgs, sim = lab
    edited, k = [], 0
    for m in msgs:
        if isinstance(m, ImuSample):
            k += 1
            if k % 50 == 0:  # one sample in 50: a NaN accelerometer axis
                m = dataclasses.replace(m, accel=np.array([np.nan, 0.0, 9.8]))
        edited.append(m)
    res = run_odometry(MessageStream.of(edited))
    assert res.odometry.counts["imu_non_finite"] == k // 50
    assert any("NaN/inf" in w for w in res.warnings), res.warnings
    ate, worst = _errors(res, sim)
    assert ate < 0.02 and worst < 0.05, (ate, worst)


# ------------------------------------------------------------------ one sensor only


def test_lidar_without_imu_runs_lidar_only_and_says_so(lab, tmp_path: Path) -> None:
    msgs, _ = lab
    bag = write_recording(tmp_path / "lidar.bag", only(msgs, LidarScan))
    out = tmp_path / "out"
    assert run(["map", str(bag), "--out", str(out)]) == 0
    rep = check_map_folder(out)
    assert rep["lidar_only"] is True and rep["init"]["lidar_only"] is True
    assert rep["scans"] == _scan_count(msgs)
    assert any("LiDAR-only" in w for w in rep["warnings"]), rep["warnings"]
    assert "final_state" not in rep  # no IMU biases/gravity claimed without an IMU


def test_imu_without_lidar_is_a_clear_error(
    lab, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    msgs, _ = lab
    bag = write_recording(tmp_path / "imu.bag", only(msgs, ImuSample))
    out = tmp_path / "out"
    capsys.readouterr()
    assert run(["map", str(bag), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.startswith("error:")]
    assert len(lines) == 1 and "LiDAR" in lines[0] and "Traceback" not in err, err
    assert not out.exists() or not list(out.iterdir()), "no outputs for no scans"


# -------------------------------------------------------------------------- corridor


@pytest.fixture(scope="module")
def corridor() -> tuple[OdometryResult, object, MapConfig]:
    """A corridor longer than the sensor's reach, flown with an ideal IMU.

    The simulated corridor is 36 m long, so at the MID-360's full range its end walls pin x;
    an 8 m range makes the middle stretch (past x ≈ 10 m, from about 11 s on) featureless
    along the axis (world x), as in a tunnel longer than the sensor's reach. The IMU has
    no noise and no bias, so whatever drift appears along the axis is not the IMU's: a
    filter that leans on the IMU there keeps it at centimetres (0.025 m at full range).
    """
    from luojia_map.sim import SimOptions

    sim = simulate(
        "corridor", "gentle", 25.0, 0, options=SimOptions(imu_noise=False, imu_bias=False)
    )
    cfg = MapConfig().with_overrides({"preprocess.max_range": 8.0, "preprocess.every_nth": 4})
    return run_odometry(MessageStream.of(sim.messages()), cfg), sim, cfg


def test_featureless_corridor_is_reported_degenerate(corridor) -> None:
    res, _, cfg = corridor
    deg = res.odometry.degeneracy
    assert deg.threshold == cfg.estimator.degenerate_eig
    assert deg.degenerate_scans >= 80, deg  # the stretch past x ≈ 10 m, about 14 s
    assert deg.min_eig_pos_per_point is not None
    assert deg.min_eig_pos_per_point.min < cfg.estimator.degenerate_eig
    # the middle stretch was carried by the IMU, and the run says so in one warning
    assert deg.carried_scans >= 60 and deg.stretches, deg
    assert any("could not fix the position" in w for w in res.warnings), res.warnings


def _reported_axis(report: dict) -> np.ndarray | None:
    """A unit 3-vector the report gives for the degenerate direction, wherever it puts it."""
    for v in report["degeneracy"].values():
        if isinstance(v, list) and len(v) == 3 and all(isinstance(x, float) for x in v):
            return np.asarray(v) / np.linalg.norm(v)
    for w in report["warnings"]:
        m = re.search(r"along \(?\[?(-?[0-9.]+),\s*(-?[0-9.]+),\s*(-?[0-9.]+)", w)
        if m:
            v = np.array([float(x) for x in m.groups()])
            return v / np.linalg.norm(v)
    return None


def test_corridor_report_names_the_degenerate_axis(corridor) -> None:
    res, _, _ = corridor
    axis = _reported_axis(res.report.to_dict())
    assert axis is not None, res.odometry.degeneracy
    assert abs(axis[0]) > 0.9, axis  # the corridor runs along world x


def test_corridor_degenerate_axis_leans_on_the_imu(corridor) -> None:
    res, sim, _ = corridor
    est = res.trajectory.positions
    gt = sim.ground_truth(res.trajectory.stamps).positions
    # Both start at the origin, world-aligned (gravity): compare without re-alignment.
    along = np.abs(est[:, 0] - gt[:, 0])
    across = np.linalg.norm(est[:, 1:] - gt[:, 1:], axis=1)
    assert across.max() < 0.1, across.max()  # the walls constrain y and z well
    assert along.max() < 0.2, along.max()


# ------------------------------------------------------------------ absurd message


def _absurd_bag(tmp_path: Path, msgs: list, keep_good: bool) -> Path:
    """A ROS2 MCAP bag (rosbags' writer) whose 20th PointCloud2 claims 2^31 points.

    The good messages come from our own writer's ROS2 output, copied byte for byte; the
    absurd one is the 20th cloud deserialised, given width 2^31, and serialised again, so
    it is well-formed CDR whose size fields lie.
    """
    from rosbags.rosbag2 import Reader, StoragePlugin, Writer

    from luojia_map.io.msgdefs import ros2_store

    src = write_recording(tmp_path / "src.db3", iter(msgs))
    store = ros2_store()
    dst = tmp_path / ("absurd_mixed" if keep_good else "absurd_only")
    k = 0
    with Reader(src) as r, Writer(dst, version=8, storage_plugin=StoragePlugin.MCAP) as w:
        conns = {c.id: w.add_connection(c.topic, c.msgtype, typestore=store) for c in r.connections}
        for c, t, data in r.messages():
            if c.msgtype.endswith("PointCloud2"):
                k += 1
                if k == 20:
                    msg = store.deserialize_cdr(data, c.msgtype)
                    msg.width = 2**31
                    msg.row_step = (msg.point_step * 2**31) & 0xFFFFFFFF
                    data = store.serialize_cdr(msg, c.msgtype)
                elif not keep_good:
                    continue
            w.write(conns[c.id], t, data)
    return dst


def test_absurd_pointcloud2_is_skipped_without_allocating(lab, tmp_path: Path) -> None:
    msgs, _ = lab
    bag = _absurd_bag(tmp_path, msgs[: len(msgs) // 2], keep_good=True)
    n_good = _scan_count(msgs[: len(msgs) // 2]) - 1
    tracemalloc.start()
    try:
        with open_recording(bag) as rec:
            scans = 0
            for m in rec.messages():
                scans += isinstance(m, LidarScan)
            warnings = list(rec.warnings)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert scans == n_good
    assert any("2147483648" in w for w in warnings), warnings
    # A 2^31-point cloud would be 2^31 × 16 B = 32 GiB; reading stays at a few scans' worth.
    assert peak < 64 * 2**20, peak


def test_recording_of_only_an_absurd_cloud_is_refused_in_one_line(lab, tmp_path: Path) -> None:
    msgs, _ = lab
    bag = _absurd_bag(tmp_path, msgs[: len(msgs) // 2], keep_good=False)
    code, proc = run_cli(["map", str(bag), "--out", str(tmp_path / "out")], timeout=120)
    assert code == 2, proc.stderr[-2000:]
    errors = [m for m in proc.messages() if m.startswith("error:")]
    assert len(errors) == 1 and "Traceback" not in proc.stderr, proc.messages()
    # the whole luojia process (imports included) stayed far below one such allocation
    assert proc.max_rss_mb < 1024, proc.max_rss_mb
