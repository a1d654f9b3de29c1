"""What ``luojia map`` writes of the loop closure: report keys, odometry.tum, the rebuilt map."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from matplotlib.figure import Figure

from luojia_map.config import MapConfig
from luojia_map.figures import _draw_closures
from luojia_map.geometry import make_pose
from luojia_map.grid import read_bt
from luojia_map.grid.dense import OCCUPIED, UNKNOWN
from luojia_map.loop.rebuild import ScanSpool, rebuild
from luojia_map.loop.se3 import rot_z
from luojia_map.pipeline import run_mapping

LOOP_KEYS = [
    "enabled",
    "submaps",
    "closures",
    "rejected",
    "max_correction_m",
    "optimisation_s",
    "search_s",
    "submap_mb",
    "unconstrained_submaps",
]
CLOSURE_KEYS = [
    "t_query",
    "t_match",
    "translation_m",
    "rotation_deg",
    "overlap",
    "accepted",
    "reason",
    "rmse_m",
    "relative_pose",
]


@pytest.fixture(scope="module")
def lab_bag(sim_bags: Callable[..., Path]) -> Path:
    """The 60 s lab flight test_pipeline runs (one simulation for both modules)."""
    return sim_bags("lab", 60.0)


def test_report_keys_and_no_loop_closure_keeps_the_filter_trajectory(
    lab_bag: Path, tmp_path: Path
) -> None:
    from luojia_cli.main import run

    on, off = tmp_path / "on", tmp_path / "off"
    run_mapping(lab_bag, on, MapConfig(), max_scans=120)
    lc = json.loads((on / "report.json").read_text())["loop_closure"]
    assert list(lc) == LOOP_KEYS
    assert lc["enabled"] is True and lc["submaps"] >= 2  # 12 s: a submap every 4 m or 10 s
    assert lc["rejected"] == sum(not c["accepted"] for c in lc["closures"])
    for c in lc["closures"]:
        assert list(c) == CLOSURE_KEYS
        assert (c["reason"] is None) == c["accepted"]
    assert lc["max_correction_m"] >= 0 and lc["optimisation_s"] >= 0
    assert 0 < lc["submap_mb"] < 5

    assert (
        run(["map", str(lab_bag), "--out", str(off), "--max-scans", "120", "--no-loop-closure"])
        == 0
    )
    rep = json.loads((off / "report.json").read_text())
    assert rep["loop_closure"]["enabled"] is False and rep["loop_closure"]["submaps"] == 0
    assert (off / "odometry.tum").read_bytes() == (off / "trajectory.tum").read_bytes()
    # the stage only reads the filter: its odometry is the same with the closures on or off
    assert (on / "odometry.tum").read_bytes() == (off / "odometry.tum").read_bytes()
    # with the closures on the grid is cast at the end from the spooled scans, at the final
    # poses (here the filter's: no closure moved them): the grid cast while mapping, but for
    # the float32 spool's rounding of a few returns onto a neighbouring cell
    assert lc["max_correction_m"] == 0.0
    at_end, live = read_bt(on / "occupancy.bt"), read_bt(off / "occupancy.bt")
    assert np.array_equal(at_end.origin, live.origin) and at_end.states.shape == live.states.shape
    known = live.states != UNKNOWN
    assert known.sum() > 50_000
    assert np.mean(at_end.states[known] != live.states[known]) < 1e-4
    assert np.sum((at_end.states != UNKNOWN) != known) < 1e-4 * known.sum()
    ex_on, ex_off = (json.loads((d / "report.json").read_text())["exploration"] for d in (on, off))
    assert ex_on["occupied_cells"] == pytest.approx(ex_off["occupied_cells"], rel=1e-3)


def test_map_and_grid_are_rebuilt_at_the_corrected_poses(tmp_path: Path) -> None:
    rng = np.random.default_rng(3)
    cfg = MapConfig()
    spool = ScanSpool(tmp_path)
    filt = [make_pose(rot_z(0.1 * k), np.array([k * 0.5, 0.0, 1.0])) for k in range(4)]
    wall = np.column_stack([np.full(400, 4.0), rng.uniform(-3, 3, (400, 2))])  # body frame
    for T in filt:
        spool.append(T[:3, :3], T[:3, 3], T[:3, 3], wall @ T[:3, :3].T + T[:3, 3], np.ones(400))
    moved = [make_pose(rot_z(0.3), np.array([2.0, -1.0, 0.5])) @ T for T in filt]
    at_filter = rebuild(spool, np.array(filt), cfg, grid=True)
    at_moved = rebuild(spool, np.array(moved), cfg, grid=True)
    spool.close()
    C = moved[0] @ np.linalg.inv(filt[0])  # the same correction for every scan
    expect = at_filter.points @ C[:3, :3].T + C[:3, 3]
    # the thinned map of the moved scans is the filter's map moved (to the voxel's half)
    d = np.min(np.linalg.norm(at_moved.points[:, None] - expect[None], axis=2), axis=1)
    assert len(at_moved.points) > 100 and np.percentile(d, 95) < cfg.map.voxel
    grid = at_moved.occupancy.grid

    hit = grid.occupancy_of(wall[:50] @ moved[2][:3, :3].T + moved[2][:3, 3])
    old = grid.occupancy_of(wall[:50] @ filt[2][:3, :3].T + filt[2][:3, 3])
    assert np.mean(hit == OCCUPIED) > 0.9 and np.mean(old == OCCUPIED) < 0.1


def test_overview_draws_each_closure_between_its_two_visits() -> None:
    ax = Figure().subplots()
    ends = np.array([[[0.0, 0.0, 1.0], [0.3, 0.1, 1.0]], [[5.0, 2.0, 1.0], [5.2, 2.4, 1.0]]])
    _draw_closures(ax, ends)
    lines = ax.get_lines()
    assert len(lines) == 2
    assert np.allclose(lines[1].get_xydata(), ends[1, :, :2])
    assert lines[0].get_label() == "loop closures (2)"


def test_a_correction_of_millimetres_keeps_the_filter_map() -> None:
    """The map and grid are cast again only when a scan's farthest return moves > 5 cm."""
    from luojia_map.loop.outputs import point_shift
    from luojia_map.loop.report import LoopClosureReport
    from luojia_map.loop.stage import LoopOutcome

    cfg = MapConfig()
    odo = np.stack([make_pose(np.eye(3), np.array([k, 0.0, 0.0])) for k in range(5)])

    def shift(poses: np.ndarray) -> float:
        report = LoopClosureReport(enabled=True)
        outcome = LoopOutcome(np.arange(5.0), odo, poses, report, np.zeros((0, 2, 3)))
        return point_shift(outcome, np.full(5, 20.0))

    nudged = odo.copy()
    nudged[2, :3, 3] += [0.0, 0.01, 0.0]
    assert shift(nudged) == pytest.approx(0.01)
    turned = odo.copy()
    turned[3, :3, :3] = rot_z(np.radians(0.2))  # 0.2 degrees: 7 cm at a return 20 m away
    assert shift(turned) == pytest.approx(np.radians(0.2) * 20.0, rel=1e-3)
    assert shift(nudged) <= cfg.loop_closure.rebuild_shift < shift(turned)
