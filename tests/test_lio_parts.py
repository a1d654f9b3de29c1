"""The estimator's parts alone: the IMU buffer, the two predictors, the diagnostics, the report."""

from __future__ import annotations

import numpy as np
import pytest

from luojia_map.config import MapConfig
from luojia_map.geometry import so3_exp
from luojia_map.lio.diagnostics import Diagnostics
from luojia_map.lio.imu_buffer import ImuBuffer
from luojia_map.lio.init import static_init
from luojia_map.lio.predictor import ConstantVelocity, ImuPropagation, Mode
from luojia_map.lio.state import POS, ROT, VEL, NavState
from luojia_map.lio.stretches import Stretch
from luojia_map.map_report import (
    DegeneracyReport,
    InitReport,
    LocalMapReport,
    MapReport,
    OdometryReport,
    stage_timings,
)
from luojia_map.types import ImuSample

REST = np.array([0.0, 0.0, 9.80665])


def _sample(t: float, gyro: object = (0.0, 0.0, 0.0), accel: object = REST) -> ImuSample:
    return ImuSample(t=t, gyro=np.asarray(gyro, float), accel=np.asarray(accel, float))


def _buffer(times: np.ndarray, cfg: MapConfig | None = None) -> ImuBuffer:
    buf = ImuBuffer((cfg or MapConfig()).imu)
    for t in times:
        assert buf.append(_sample(float(t))) is None
    return buf


# ------------------------------------------------------------------ IMU buffer


def test_buffer_rejects_late_and_non_finite_samples_and_trims_to_one_before() -> None:
    buf = _buffer(np.arange(0.0, 1.0, 0.01))
    assert buf.append(_sample(0.5)) == "imu_out_of_order"
    assert buf.append(_sample(0.99)) == "imu_out_of_order"  # a duplicate stamp
    assert buf.append(_sample(1.0, gyro=(np.nan, 0, 0))) == "imu_non_finite"
    assert len(buf) == 100 and buf.span == pytest.approx(0.99)
    buf.trim(0.505)
    t, g, a = buf.arrays()
    assert t[0] == pytest.approx(0.50) and len(t) == 50  # the last sample before stays
    assert g.shape == a.shape == (50, 3)


def test_buffer_interval_flags_the_hole_and_measures_the_outage() -> None:
    """Samples every 5 ms with a hole from 0.3 to 0.7 s: the knot intervals inside it are
    gaps, and the outage runs from the sample before it to the one after."""
    T = np.concatenate([np.arange(0.0, 0.3, 0.005), np.arange(0.7, 1.0, 0.005)])
    buf = _buffer(T)
    iv = buf.interval(0.25, 0.45, accel_scale=2.0, idle_accel=np.zeros(3))
    assert iv.knots[0] == 0.25 and iv.knots[-1] == 0.45
    assert np.all(np.diff(iv.knots) > 0) and len(iv.gyro) == len(iv.knots)
    assert np.allclose(iv.accel, 2.0 * REST)  # scaled
    assert iv.gaps is not None and iv.gaps.count == int(iv.gap.sum()) == 1
    start, length = iv.gaps.longest(floor=-np.inf)
    assert start == pytest.approx(T[T < 0.3][-1]) and length == pytest.approx(0.7 - start)
    assert iv.gaps.longest(floor=0.4) == pytest.approx((0.4, 0.3))  # a reset cut it short
    # no sample at all: one gap at constant velocity, over the whole interval
    empty = ImuBuffer(MapConfig().imu).interval(1.0, 1.1, 1.0, np.array([0.0, 0.0, 9.8]))
    assert list(empty.gap) == [True] and np.allclose(empty.accel, [0.0, 0.0, 9.8])
    assert empty.gaps is not None and empty.gaps.longest(-np.inf) == pytest.approx((1.0, 0.1))


def test_buffer_silence_is_a_stretch_longer_than_max_gap() -> None:
    T = np.concatenate([np.arange(0.0, 1.0, 0.005), np.arange(2.0, 3.0, 0.005)])
    buf = _buffer(T)
    assert buf.silence(0.9, 0.9, 1.0) is None  # samples all through
    assert buf.silence(0.95, 1.95, 2.05) == pytest.approx(1.95)  # resume at the scan start
    assert buf.silence(0.95, 2.02, 2.05) == pytest.approx(2.0)  # ... or the first sample back
    off = _buffer(T, MapConfig().with_overrides({"imu.max_gap": 0.0}))
    assert off.silence(0.95, 1.95, 2.05) is None  # 0 turns it off


# ------------------------------------------------------------------ predictors


def test_constant_velocity_repeats_the_last_motion_with_a_fixed_prior() -> None:
    cfg = MapConfig()
    cv = ConstantVelocity(cfg)
    x0, P0 = cv.start()
    assert cv.mode is Mode.LIDAR_ONLY and P0.shape == (6, 6)
    assert np.allclose(np.diag(P0), [0.01**2] * 3 + [0.001**2] * 3)
    x1 = x0.copy()
    x1.p = np.array([0.1, 0.0, 0.0])
    x1.R = so3_exp(np.array([0.0, 0.0, 0.02]))
    cv.learn(x0, x1, 0.1)  # 1 m/s and 0.2 rad/s about z
    pred = cv.predict(x1, P0, 1.0, 1.2)
    assert np.allclose(pred.x.p, [0.3, 0.0, 0.0])
    assert np.allclose(pred.x.R, so3_exp(np.array([0.0, 0.0, 0.06])))
    lo = cfg.lidar_only
    assert np.allclose(np.diag(pred.P), [lo.rot_std**2] * 3 + [lo.pos_std**2] * 3)
    assert pred.gaps is None and np.allclose(pred.segments.v, [[1.0, 0.0, 0.0]])
    assert cv.ready(10.0, waiting=0)  # never waits for an IMU
    held = cv.held_covariance(P0)
    es = cfg.estimator
    assert held[3, 3] == pytest.approx(P0[3, 3] + es.reset_pos_std**2)
    assert cv.silence(1.0, 1.4, 1.5) is None and cv.silence(1.0, 2.0, 2.1) == 2.0


def test_imu_propagation_starts_from_the_rest_window_and_waits_for_the_imu() -> None:
    cfg = MapConfig()
    buf = _buffer(np.arange(0.0, 2.5, 0.005))
    t, g, a = buf.arrays()
    init = static_init(t, g, a, cfg.imu)
    imu = ImuPropagation(buf, init, cfg)
    x0, P0 = imu.start()
    es = cfg.estimator
    assert imu.mode is Mode.LIDAR_INERTIAL and P0.shape == (18, 18)
    assert P0[VEL, VEL][0, 0] == pytest.approx(es.init_vel_std**2)  # at rest
    assert P0[POS, POS][0, 0] == pytest.approx(es.init_pos_std**2)
    assert np.allclose(x0.g, [0.0, 0.0, -9.80665])
    # resting IMU: the prediction stays put, the covariance grows
    pred = imu.predict(x0, P0, 2.0, 2.1)
    assert np.linalg.norm(pred.x.p) < 1e-9 and pred.gaps is None
    assert pred.P[POS, POS][0, 0] > P0[POS, POS][0, 0]
    held = imu.held_covariance(P0)
    assert held[VEL, VEL][0, 0] == pytest.approx(P0[VEL, VEL][0, 0] + es.reset_vel_std**2)
    assert held[ROT, ROT][0, 0] == pytest.approx(P0[ROT, ROT][0, 0] + es.reset_rot_std**2)
    assert imu.ready(2.4, waiting=1) and not imu.ready(2.6, waiting=1)
    assert imu.ready(2.6, waiting=cfg.imu.max_scan_lag + 1)  # a stalled IMU holds no scan
    moving = static_init(t, g + np.sin(t * 9)[:, None], a, cfg.imu)
    _, P_moving = ImuPropagation(buf, moving, cfg).start()
    assert P_moving[VEL, VEL][0, 0] == pytest.approx(es.init_vel_std_moving**2)
    imu.consumed(2.2)
    assert buf.arrays()[0][0] == pytest.approx(2.2)


# ------------------------------------------------------------------ diagnostics


def test_diagnostics_count_and_word_every_problem() -> None:
    cfg = MapConfig().with_overrides({"estimator.time_jump": 0.5})
    diag = Diagnostics(cfg)
    diag.scan_interval(0.1)
    diag.scan_interval(0.6)
    diag.count("empty_scans", 2)
    diag.degenerate(np.array([0.0, -1.0, 0.0]))
    diag.degenerate(np.array([0.1, 0.99, 0.0]))
    assert diag.counts == {"time_jumps": 1, "empty_scans": 2, "degenerate_scans": 2}
    axis = diag.degenerate_axis
    assert axis is not None and axis[1] > 0.99  # sign-free, largest component positive
    gallery = [
        Stretch(10.0, 14.0, (1.0, 0.0, 0.0), 8.0, 0.12, 40),
        Stretch(30.0, 52.5, (0.9999, 0.01, 0.0), 45.3, 0.81, 225),
    ]
    imu_text = diag.warnings(Mode.LIDAR_INERTIAL, gallery)
    cv_text = diag.warnings(Mode.LIDAR_ONLY, gallery)
    assert imu_text[0].startswith("2 scans had no usable points")
    assert "1 time jumps over 0.5 s between scans" in imu_text
    # the λmin count alone is no warning any more: only what the IMU really carried is
    assert not any("geometrically degenerate" in w for w in imu_text)
    assert imu_text[-1].startswith("the LiDAR could not fix the position along one direction "
                                   "for 26.5 s in 2 stretches")  # fmt: skip
    assert "the longest, 22.5 s over 45 m along [1.00, 0.01, 0.00]" in imu_text[-1]
    assert "standard deviation of 0.81 m" in imu_text[-1] and "the IMU carried it" in imu_text[-1]
    assert "the constant-velocity prior carried it" in cv_text[-1]
    assert diag.warnings(Mode.LIDAR_INERTIAL, []) == imu_text[:-1]


def test_diagnostics_outages_are_cut_at_a_reset() -> None:
    """An IMU outage bridged for a while, then a held discontinuity: the outage reported is
    the part before the reset, the one after it starts at the resume time."""
    buf = _buffer(np.concatenate([np.arange(0.0, 1.0, 0.005), np.arange(3.0, 3.5, 0.005)]))
    diag = Diagnostics(MapConfig())
    bridged = buf.interval(1.0, 1.1, 1.0, np.zeros(3)).gaps
    assert bridged is not None
    diag.imu_gaps(bridged)  # open: from 0.995 to the first sample back, 3.0
    diag.discontinuity(1.9)
    diag.held(resume=3.0, t_prev=1.1)
    assert diag.counts == {"imu_gap_intervals": 1, "discontinuities": 1, "discontinuities_held": 1}
    text = diag.warnings(Mode.LIDAR_INERTIAL, [])
    assert any("longest 1.900 s): 1 not bridged" in w for w in text), text
    assert any("IMU gaps: 1 intervals" in w and "longest 0.105 s" in w for w in text), text


# ------------------------------------------------------------------ report


def test_report_without_input_or_imu_omits_their_keys() -> None:
    odo = OdometryReport(
        scans=0,
        duration_s=0.0,
        map_points=0,
        init=InitReport(imu_units=None, result=None),
        timings_ms=stage_timings(("update",), []),
        degeneracy=DegeneracyReport.summarise([], 0.01, None, [], 0),
        lidar_only=True,
        kernels="compiled",
        interrupted=False,
        warnings=["w"],
        counts={},
        map=LocalMapReport(0.2, 200.0, 0, 0, 0),
        final_state=None,
    )
    rep = MapReport(odo, wall_s=0.0).to_dict()
    assert "final_state" not in rep and "input" not in rep and "exploration" not in rep
    assert rep["scans_per_s"] == rep["realtime_factor"] == 0.0
    assert rep["init"] == {"imu_units": None, "lidar_only": True, "gravity_aligned": False}
    assert rep["timings_ms"] == {"update": {"median": None, "p95": None}}
    assert rep["degeneracy"] == {
        "threshold": 0.01,
        "min_eig_hth": None,
        "min_eig_pos_per_point": None,
        "degenerate_scans": 0,
        "carried_scans": 0,
        "stretches": [],
    }


def test_degeneracy_summary_names_the_axis_only_with_degenerate_scans() -> None:
    eigs = [(5.0, 0.2), (float("nan"), float("nan")), (3.0, 0.001), (4.0, 0.1)]
    deg = DegeneracyReport.summarise(eigs, 0.01, [0.123456, 0.99, 0.0], [], 0)
    assert deg.degenerate_scans == 1 and deg.degenerate_axis_world == [0.1235, 0.99, 0.0]
    assert deg.min_eig_hth is not None and deg.min_eig_hth.min == 3.0
    assert deg.min_eig_hth.median == 4.0  # the scan without an update is left out
    none = DegeneracyReport.summarise(eigs[:1], 0.01, [1.0, 0.0, 0.0], [], 0)
    assert none.degenerate_axis_world is None and "degenerate_axis_world" not in none.to_dict()


def test_navstate_unchanged_by_a_prediction() -> None:
    """Predictions do not touch the state they start from (the fit tries two)."""
    cfg = MapConfig()
    cv = ConstantVelocity(cfg)
    x, P = cv.start()
    x.p = np.array([1.0, 2.0, 3.0])
    before = x.copy()
    cv.learn(NavState(), x, 1.0)
    cv.predict(x, P, 0.0, 0.1)
    assert np.array_equal(x.p, before.p) and np.array_equal(x.R, before.R)
