"""Planning as a new user meets it (issue 16, items 1 and 8).

A start or goal the planner cannot use is refused saying which problem it has (an obstacle,
unknown space, too close, outside) and where the nearest free point is, which then plans;
``first-pose`` / ``last-pose`` take the map's own trajectory; and the demo plans across the
lab for every duration it accepts.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from support.cli import error_line, luojia, tree


@pytest.fixture(scope="module")
def cells(lab_map: Path) -> dict[str, np.ndarray]:
    """An occupied and an unknown cell centre well inside the lab map's box."""
    from luojia_map.grid.dense import OCCUPIED, UNKNOWN
    from luojia_map.grid.octomap import read_bt

    grid = read_bt(lab_map / "occupancy.bt")
    inner = np.zeros(grid.shape, bool)
    inner[5:-5, 5:-5, 3:-3] = True
    out = {}
    for name, state in (("obstacle", OCCUPIED), ("unknown", UNKNOWN)):
        idx = np.argwhere(inner & (grid.states == state))
        out[name] = grid.center_of(idx[len(idx) // 2])
    return out


def _xyz(p: np.ndarray) -> str:
    return ",".join(f"{v:.3f}" for v in p)


@pytest.mark.parametrize(
    ("where", "says"),
    [("obstacle", "is inside an obstacle"), ("unknown", "is in unknown space")],
)
def test_an_unusable_start_says_why_and_where_to_start_instead(
    where: str, says: str, cells: dict[str, np.ndarray], lab_map: Path, tmp_path: Path
) -> None:
    base = ["plan", "--map", str(lab_map), "--goal", "last-pose", "--out", "p"]
    proc = luojia([*base, "--start", _xyz(cells[where])], cwd=tmp_path)
    assert proc.returncode == 3
    line = error_line(proc)
    assert line.startswith("error: start (") and says in line, line
    assert "the nearest free point is (" in line
    near = line.split("the nearest free point is (")[1].split(")")[0]
    assert tree(tmp_path) == set()
    ok = luojia([*base, "--start", near.replace(" ", "")], cwd=tmp_path)
    assert ok.returncode == 0, ok.stderr  # the suggestion plans
    start = json.loads((tmp_path / "p" / "plan.json").read_text())["start"]
    assert np.linalg.norm(np.array(start) - cells[where]) < 1.0  # and it is near


def test_a_goal_outside_the_map_is_named(lab_map: Path, tmp_path: Path) -> None:
    args = ["plan", "--map", str(lab_map), "--start", "first-pose", "--goal", "0,0,50"]
    proc = luojia([*args, "--out", "p"], cwd=tmp_path)
    assert proc.returncode == 3
    line = error_line(proc)
    assert "goal (0.00, 0.00, 50.00) is outside the map" in line
    assert "the nearest free point is (" in line


def test_first_and_last_pose_plan_across_the_map(lab_map: Path, tmp_path: Path) -> None:
    from luojia_map.evaluation.trajectory_io import read_tum

    poses = read_tum(lab_map / "trajectory.tum").positions
    proc = luojia(
        ["plan", "--map", str(lab_map), "--start", "first-pose", "--goal", "last-pose"],
        cwd=tmp_path,
    )
    assert proc.returncode == 0, proc.stderr
    plan = json.loads((tmp_path / "plan_out" / "plan.json").read_text())  # working folder
    assert plan["success"]
    # each end is the pose, or (said on stdout) the nearest free point a cell or two away
    for key, pose in (("start", poses[0]), ("goal", poses[-1])):
        gap = float(np.linalg.norm(np.array(plan[key]) - pose))
        assert gap < 0.5, (key, gap)
        assert gap < 1e-9 or f"{key}: the " in proc.stdout


def test_named_poses_need_a_map_folder(lab_map: Path, tmp_path: Path) -> None:
    cloud = lab_map / "map.ply"
    args = ["plan", "--map", str(cloud), "--start", "first-pose", "--goal", "1,1,1"]
    proc = luojia([*args, "--out", "p"], cwd=tmp_path)
    assert proc.returncode == 2
    assert "need a `luojia map` folder with trajectory.tum" in error_line(proc)
    assert tree(tmp_path) == set()


@pytest.mark.parametrize(
    "duration", [4, pytest.param(6, marks=pytest.mark.slow), 10], ids=lambda d: f"{d}s"
)
def test_every_demo_duration_plans(duration: int, tmp_path: Path) -> None:
    proc = luojia(["demo", "--out", "d", "--duration", str(duration)], cwd=tmp_path, timeout=600)
    assert proc.returncode == 0, proc.stderr
    assert "plan across the lab" in proc.stdout and "success" in proc.stdout
    assert json.loads((tmp_path / "d" / "plan" / "plan.json").read_text())["success"]


def test_the_demo_refuses_too_short_a_flight(tmp_path: Path) -> None:
    proc = luojia(["demo", "--out", "d", "--duration", "3.9"], cwd=tmp_path)
    assert proc.returncode == 2 and "'--duration'" in error_line(proc)
    assert tree(tmp_path) == set()
