"""The exploration figures of report.json and the pipeline's timed grid builder."""

from __future__ import annotations

import numpy as np
import pytest

from luojia_map.config import MapConfig
from luojia_map.grid.exploration import exploration_stats, get_occupancy_builder
from luojia_map.grid.occupancy import OccupancyGrid


def test_exploration_stats_definitions() -> None:
    g = OccupancyGrid(0.1)
    g.insert_occupied(np.array([[0.05, 0.05, 0.05], [0.95, 0.05, 0.05]]))
    g.insert_scan(np.array([0.05, 0.05, 0.05]), np.array([[0.55, 0.05, 0.05]]))
    s = exploration_stats(g, flight_time_s=2.0, build_time_s=0.5)
    assert s["occupied_cells"] == 3 and s["free_cells"] == 4  # 0.15 .. 0.45 along x
    assert s["explored_volume_m3"] == pytest.approx(7 * 1e-3)
    assert s["efficiency_flight_m3_per_s"] == pytest.approx(7e-3 / 2.0)
    assert s["flight_time_s"] == 2.0 and s["processing_time_s"] == 0.5
    assert np.isnan(exploration_stats(g, 0.0, 0.0)["efficiency_build_m3_per_s"])
    # the paper's Table 2 arithmetic: 6.28 × 4.74 × 3 m³ built in 1.0053 s is 88.83 m³/s
    assert 6.28 * 4.74 * 3 / 1.0053 == pytest.approx(88.83, abs=0.01)


def test_site_box_of_a_rotated_room() -> None:
    """The bbox is the room's own box, whatever the heading of the map frame."""
    rng = np.random.default_rng(7)
    size = np.array([6.28, 4.74, 3.0])
    u = rng.uniform(0, 1, size=(60000, 3)) * size
    face = rng.integers(0, 6, len(u))  # put every point on one of the six walls
    axis, side = face // 2, face % 2
    u[np.arange(len(u)), axis] = side * size[axis]
    # range noise: 3 % of the returns land 6 cm behind their wall
    out = rng.random(len(u)) < 0.03
    u[out, axis[out]] += np.where(side[out] == 1, 0.06, -0.06)
    yaw = np.deg2rad(30.0)
    R = np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]])
    g = OccupancyGrid(0.05)
    g.insert_occupied((u - size / 2) @ R.T + [0.3, -0.2, 1.0])
    s = exploration_stats(g, flight_time_s=20.0, build_time_s=1.0053)
    assert s["bbox_yaw_deg"] == pytest.approx(30.0, abs=1.0)
    assert np.allclose(sorted(s["bbox_size_m"][:2]), [4.74, 6.28], atol=0.05)
    assert s["bbox_size_m"][2] == pytest.approx(3.0, abs=0.05)
    assert s["bbox_volume_m3"] == pytest.approx(89.30, rel=0.03)
    assert s["efficiency_build_m3_per_s"] == pytest.approx(88.83, rel=0.03)


def test_builder_takes_every_setting_from_the_config() -> None:
    cfg = MapConfig().with_overrides(
        {"occupancy": {"resolution": 0.25, "prob_hit": 0.8, "prob_miss": 0.3, "max_range": 7.5}}
    )
    builder = get_occupancy_builder(cfg.occupancy)
    g = builder.grid
    assert (g.resolution, g.prob_hit, g.prob_miss, g.max_range) == (0.25, 0.8, 0.3, 7.5)
    builder.insert_scan(np.zeros(3), np.array([[2.0, 0.1, 0.1], [20.0, 0.1, 0.1]]))
    assert builder.seconds > 0 and builder.cpu_seconds >= 0
    rep = builder.report(flight_time_s=1.0, processing_time_s=1.0)
    assert rep["scans"] == 1 and rep["occupied_cells"] == 1  # the 20 m ray ends at 7.5 m
    assert rep["occupancy_time_s"] == builder.seconds
