"""Occupancy quality on the simulator's lab, built from ground-truth poses."""

from __future__ import annotations

import numpy as np
import pytest

from luojia_map.geometry import quat_to_matrix
from luojia_map.grid.occupancy import KEY_OFFSET, OccupancyGrid
from luojia_map.sensors import MID360_R_LI, MID360_T_LI
from luojia_map.types import LidarScan

sim_mod = pytest.importorskip("luojia_map.sim")

RES = 0.1


def _lidar_pose(sim, stamps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """LiDAR rotation (n,3,3) and origin (n,3): IMU pose ∘ extrinsic (p_I = R_LI p_L + t_LI)."""
    gt = sim.ground_truth(stamps)
    R = quat_to_matrix(gt.quaternions)
    return R @ MID360_R_LI, gt.positions + R @ MID360_T_LI


@pytest.fixture(scope="module")
def lab_grid():
    sim = sim_mod.simulate("lab", "gentle", 3.0, 0)
    grid = OccupancyGrid(RES)
    returns = []
    for msg in sim.messages():
        if not isinstance(msg, LidarScan) or msg.num_points == 0:
            continue
        R, o = _lidar_pose(sim, msg.t0 + msg.offsets.astype(float))  # per point time
        pts = np.einsum("nij,nj->ni", R, msg.points.astype(float)) + o
        _, origin = _lidar_pose(sim, np.array([0.5 * (msg.t0 + msg.t_end)]))
        grid.insert_scan(origin[0], pts)
        returns.append(pts)
    return sim, grid, np.vstack(returns)


def test_occupied_cells_lie_on_the_true_surface(lab_grid) -> None:
    sim, grid, _ = lab_grid
    keys, lo = grid.known()
    occ = keys[lo >= 0]
    assert len(occ) > 5000
    sd = sim.scene.signed_distance((occ - KEY_OFFSET + 0.5) * RES)
    assert (np.abs(sd) <= RES).mean() >= 0.95  # centre within one cell of the mesh


def test_surface_cells_seen_are_occupied(lab_grid) -> None:
    """Cells that hold a return and that the true surface passes through (centre within half
    a cell diagonal of the mesh) must be occupied."""
    sim, grid, returns = lab_grid
    seen = np.unique(grid.keys_of(returns), axis=0)
    centres = (seen - KEY_OFFSET + 0.5) * RES
    on_surface = np.abs(sim.scene.signed_distance(centres)) <= RES * np.sqrt(3) / 2
    assert on_surface.sum() > 5000
    st = grid.occupancy_of(centres[on_surface])
    assert (st == 1).mean() >= 0.90


def test_no_free_cell_inside_an_obstacle(lab_grid) -> None:
    """A free cell wholly inside solid material (centre deeper than half its diagonal) would
    be a ray through a wall; there must be none."""
    sim, grid, _ = lab_grid
    keys, lo = grid.known()
    free = keys[lo < 0]
    assert len(free) > 20000
    sd = sim.scene.signed_distance((free - KEY_OFFSET + 0.5) * RES)
    assert (sd < -RES * np.sqrt(3) / 2).sum() == 0
    # and the known volume stays inside the room's box (plus a cell of walls)
    lo_b, hi_b = sim.scene.bounds
    c = (free - KEY_OFFSET + 0.5) * RES
    assert ((c > lo_b - RES) & (c < hi_b + RES)).all()


def test_pipeline_hook_with_estimated_poses() -> None:
    """End to end through the estimator's grid_builder hook (``luojia map``'s path).

    The occupied-cell bound is the same as with true poses. Free space uses the estimated
    poses, whose cm-level errors can carry a ray end one cell into a wall, so here the check
    is that such cells are rare (≤ 0.05 % of the free cells), not absent as with true poses.
    """
    pipeline = pytest.importorskip("luojia_map.pipeline")
    from luojia_map.config import OccupancyConfig
    from luojia_map.grid.exploration import get_occupancy_builder

    sim = sim_mod.simulate("lab", "gentle", 4.0, 0)
    builder = get_occupancy_builder(OccupancyConfig(resolution=RES))
    res = pipeline.run_odometry(pipeline.MessageStream.of(sim.messages()), grid_builder=builder)
    assert builder.grid.num_scans == res.odometry.scans >= 30
    keys, lo = builder.grid.known()
    occ, free = keys[lo >= 0], keys[lo < 0]
    sd = sim.scene.signed_distance((occ - KEY_OFFSET + 0.5) * RES)
    assert (np.abs(sd) <= RES).mean() >= 0.95
    sd_free = sim.scene.signed_distance((free - KEY_OFFSET + 0.5) * RES)
    assert (sd_free < -RES * np.sqrt(3) / 2).mean() <= 5e-4
    rep = builder.report(res.odometry.duration_s, res.report.wall_s)
    assert rep["occupancy_time_s"] > 0 and rep["scans"] == builder.grid.num_scans
    assert rep["efficiency_build_m3_per_s"] == pytest.approx(
        rep["bbox_volume_m3"] / res.report.wall_s
    )
