"""Numbers that must not mislead (issue 16, item 7): evaluate's fit of the files, its
alignment, and the grid's resolution."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
from conftest import SimBags

from support.cli import error_line, luojia, tree


def _tum(path: Path, rows: np.ndarray) -> Path:
    np.savetxt(path, rows, fmt="%.9f")
    return path


@pytest.fixture(scope="module")
def traj(lab_map: Path) -> np.ndarray:
    return np.loadtxt(lab_map / "trajectory.tum")


def _evaluate(args: list[str], cwd: Path) -> dict:
    proc = luojia(["evaluate", *args, "--json"], cwd=cwd)
    assert proc.returncode == 0, proc.stderr
    return {"stderr": proc.stderr} | json.loads(proc.stdout)


def test_the_ground_truth_of_a_shorter_flight_is_warned_about(
    lab_map: Path, sim_bags: SimBags, tmp_path: Path
) -> None:
    """An 8 s estimate against the 6 s flight's ground truth: same clock, the wrong file."""
    gt = sim_bags("lab", 6.0).with_name("lab.gt.tum")
    res = _evaluate([str(lab_map / "trajectory.tum"), str(gt)], tmp_path)
    assert res["time_overlap"] == pytest.approx(0.75, abs=0.03)
    assert "warning: the ground truth covers only 75% of the estimate's time span" in res["stderr"]
    right = _evaluate(
        [str(lab_map / "trajectory.tum"), str(sim_bags("lab", 8.0).with_name("lab.gt.tum"))],
        tmp_path,
    )
    assert right["time_overlap"] > 0.98 and right["match_share"] == 1.0
    assert right["warnings"] == [] and "warning" not in right["stderr"]


def test_few_matched_poses_are_warned_about(traj: np.ndarray, tmp_path: Path) -> None:
    gt = traj.copy()
    gt[1::2, 0] += 0.03  # half the stamps 30 ms off: beyond --max-diff 0.01
    est = _tum(tmp_path / "est.tum", traj)
    res = _evaluate([str(est), str(_tum(tmp_path / "gt.tum", gt))], tmp_path)
    assert res["matched_poses"] == len(traj) // 2
    assert res["match_share"] == pytest.approx(0.5, abs=0.02)
    assert re.search(
        r"warning: only 40 of the 79 poses that could match did \(51%\)", res["stderr"]
    )


def test_align_none_se3_sim3(traj: np.ndarray, tmp_path: Path) -> None:
    """A half-scale, rotated, shifted copy: only sim3 recovers it, se3 the rigid part."""
    from luojia_map.geometry import so3_exp

    R = so3_exp(np.array([0.0, 0.0, 0.6]))
    moved = traj.copy()
    moved[:, 1:4] = 0.5 * traj[:, 1:4] @ R.T + [3.0, -1.0, 0.5]
    gt, est = _tum(tmp_path / "gt.tum", traj), _tum(tmp_path / "est.tum", moved)
    ate = {
        a: _evaluate([str(est), str(gt), "--align", a], tmp_path)["ate_rmse_m"]
        for a in ("none", "se3", "sim3")
    }
    assert ate["sim3"] < 1e-6 < ate["se3"] < ate["none"]
    sim3 = _evaluate([str(est), str(gt), "--align", "sim3"], tmp_path)
    assert sim3["alignment_scale"] == pytest.approx(2.0, rel=1e-6)
    assert sim3["settings"]["align"] == "sim3"
    default = _evaluate([str(est), str(gt)], tmp_path)
    assert default["ate_rmse_m"] == ate["se3"] and default["alignment_scale"] == 1.0


def test_a_finer_grid_than_the_map_is_said_and_adds_nothing(lab_map: Path, tmp_path: Path) -> None:
    same = luojia(["grid", str(lab_map), "--out", "a.bt"], cwd=tmp_path)
    fine = luojia(["grid", str(lab_map), "--out", "b.bt", "--resolution", "0.05"], cwd=tmp_path)
    assert same.returncode == fine.returncode == 0, fine.stderr
    assert "warning" not in same.stderr
    assert "warning: --resolution 0.05 m is finer than the map's 0.1 m grid" in fine.stderr
    explored = [re.search(r"explored volume ([\d.]+) m³", p.stdout) for p in (same, fine)]
    assert explored[0] and explored[1] and explored[0].group(1) == explored[1].group(1)


def test_a_grid_cell_larger_than_the_map_is_refused(lab_map: Path, tmp_path: Path) -> None:
    proc = luojia(["grid", str(lab_map), "--out", "g.bt", "--resolution", "1000"], cwd=tmp_path)
    assert proc.returncode == 2
    assert "--resolution 1000 m is larger than the whole map" in error_line(proc)
    assert tree(tmp_path) == set()
