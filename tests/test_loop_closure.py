"""Loop closure on seeded, closed-form flights: drift corrected, look-alike places refused.

Scans are cast from the true pose (tests/support/repetitive.py) and a known drift with an
honest covariance is injected (tests/support/loop_drift.py), so every accepted closure can be
checked against the truth: its relative pose within 0.3 m and 3° (the issue's bound).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from luojia_map.config import LoopClosureConfig
from luojia_map.geometry import invert_pose, make_pose, quat_to_matrix
from luojia_map.loop.report import ClosureRecord
from luojia_map.loop.se3 import pose_error
from luojia_map.loop.stage import LoopClosure, LoopOutcome

from support.loop_drift import Drift, drifted
from support.repetitive import (
    OrbitFlight,
    RingFlight,
    TrueScan,
    ring_scene,
    symmetric_room,
    true_scans,
)

#: The filter's covariance where its scans fix the pose (rad², m²): the noise floor.
_FIXED = np.diag([1e-5] * 3 + [1e-4] * 3)


@dataclass(frozen=True)
class Flown:
    truth: np.ndarray  # (N, 4, 4) true body poses
    outcome: LoopOutcome


def _close(scans: list[TrueScan], drift: Drift) -> Flown:
    stamps = np.array([s.stamp for s in scans])
    truth = np.array([s.pose for s in scans])
    stage = LoopClosure(LoopClosureConfig())
    for d in drifted(
        stamps,
        truth,
        np.broadcast_to(_FIXED, (len(scans), 6, 6)),
        np.array([s.origin for s in scans]),
        [s.points_world for s in scans],
        [s.intensity for s in scans],
        drift,
    ):
        stage.add(d)
    return Flown(truth, stage.finish())


def _closure_error(flown: Flown, rec: ClosureRecord) -> tuple[float, float]:
    """A closure's relative pose against the truth: (metres, degrees)."""
    stamps = flown.outcome.stamps
    q = int(np.flatnonzero(stamps == rec.t_query)[0])
    m = int(np.flatnonzero(stamps == rec.t_match)[0])
    assert rec.relative_pose is not None
    rp = np.asarray(rec.relative_pose)
    est = make_pose(quat_to_matrix(rp[3:]), rp[:3])
    e = pose_error(invert_pose(flown.truth[m]) @ flown.truth[q], est)
    return float(np.linalg.norm(e[3:])), float(np.degrees(np.linalg.norm(e[:3])))


def _ate(poses: np.ndarray, truth: np.ndarray) -> float:
    """Position RMSE with the start shared (no alignment: the drift is what is measured)."""
    return float(np.sqrt(np.mean(np.sum((poses[:, :3, 3] - truth[:, :3, 3]) ** 2, axis=1))))


def _assert_no_wrong_closure(flown: Flown) -> None:
    for rec in flown.outcome.report.accepted:
        metres, degrees = _closure_error(flown, rec)
        assert metres < 0.3 and degrees < 3.0, (rec, metres, degrees)


@pytest.fixture(scope="module")
def ring_scans() -> list[TrueScan]:
    """1.3 laps of the ring of identical galleries (65 s, every second scan)."""
    flight = RingFlight()
    return list(true_scans(ring_scene(), flight, 1.3 * flight.lap / flight.speed))


def test_a_drifted_loop_is_closed_and_the_drift_removed(ring_scans: list[TrueScan]) -> None:
    # 0.09°/s of heading bias and 1 % slip: 1.3 m off at the end of the 130 m flight, with
    # the covariance an honest filter would report for it
    flown = _close(ring_scans, Drift(yaw_rate=0.0015, slip=0.01, yaw_var=1e-4, pos_var=4e-3))
    out = flown.outcome
    before, after = _ate(out.odometry, flown.truth), _ate(out.poses, flown.truth)
    end_before = float(np.linalg.norm(out.odometry[-1, :3, 3] - flown.truth[-1, :3, 3]))
    end_after = float(np.linalg.norm(out.poses[-1, :3, 3] - flown.truth[-1, :3, 3]))
    assert before > 0.6 and end_before > 1.0  # the drift is real
    assert after < 0.2 and after < before / 4, (before, after)
    assert end_after < 0.25, (end_before, end_after)
    assert len(out.report.accepted) >= 5
    _assert_no_wrong_closure(flown)
    assert out.moved and out.report.max_correction_m > 1.0
    assert len(out.segments) == len(out.report.accepted)


def test_metres_of_drift_in_a_ring_of_identical_corners_accept_no_wrong_closure(
    ring_scans: list[TrueScan],
) -> None:
    # 0.23°/s: 10° of heading and metres of position off by the return, so the gate holds
    # every corner of the ring, and each corner fits the query as well as the true one
    flown = _close(ring_scans, Drift(yaw_rate=0.004, slip=0.01, yaw_var=8e-4, pos_var=1e-2))
    closures = flown.outcome.report.closures
    look_alikes = [c for c in closures if c.translation_m is not None and c.translation_m > 10]
    fitted = [c for c in look_alikes if c.overlap is not None and c.overlap > 0.6]
    assert len(fitted) >= 2  # the trap was live: far corners registered with overlap ...
    assert not any(c.accepted for c in look_alikes)  # ... and refused
    _assert_no_wrong_closure(flown)
    out = flown.outcome
    before, after = _ate(out.odometry, flown.truth), _ate(out.poses, flown.truth)
    assert before > 2.0 and after < before / 4, (before, after)  # and the true ones close


@pytest.fixture(scope="module")
def room_scans() -> list[TrueScan]:
    """2.5 orbits of the room symmetric under a half turn (50 s, every second scan)."""
    return list(true_scans(symmetric_room(), OrbitFlight(), 50.0))


def test_a_room_symmetric_under_a_half_turn_gives_no_wrong_closure(
    room_scans: list[TrueScan],
) -> None:
    # heading uncertain by a radian by the first return: the half-turned room is in the gate
    flown = _close(room_scans, Drift(yaw_rate=0.003, slip=0.01, yaw_var=0.1, pos_var=0.05))
    closures = flown.outcome.report.closures
    assert len(closures) >= 5
    _assert_no_wrong_closure(flown)
    assert not flown.outcome.report.accepted  # each one fits both ways: all ambiguous
    assert {c.reason for c in closures} == {"ambiguous"}


def test_the_same_room_with_a_sure_heading_closes_and_corrects(
    room_scans: list[TrueScan],
) -> None:
    flown = _close(room_scans, Drift(yaw_rate=0.003, slip=0.01, yaw_var=2e-4, pos_var=4e-3))
    out = flown.outcome
    assert len(out.report.accepted) >= 5
    _assert_no_wrong_closure(flown)
    before, after = _ate(out.odometry, flown.truth), _ate(out.poses, flown.truth)
    assert after < before / 3, (before, after)
