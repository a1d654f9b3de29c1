"""``luojia demo``: every stage on a generated lab flight, with its figures.

Simulates a short MID-360 flight through the paper's 6.28 × 4.74 × 3 m lab, maps it (IESKF
odometry, thinned map, occupancy grid), scores the trajectory against the simulator's ground
truth, and plans a what-if flight across the lab on the map just built, so a new user sees
the whole toolkit work without a recording of their own.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from luojia_map.errors import PlanningError

if TYPE_CHECKING:
    from luojia_map.plan import PlanningMap

#: ``progress(stage, done, total)``; ``total`` is 0 when unknown.
StageProgress = Callable[[str, int, int], None]

DEMO_SCENE = "lab"
DEMO_PROFILE = "gentle"


def _plan_ends(pmap: PlanningMap, positions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """From near the first pose to near the flown position farthest from it.

    Both are places the UAV has flown through, but a short flight has not seen all around
    its start (the floor under the take-off stays unknown): each end is moved to the
    nearest point the planner can use, so every duration ``luojia demo`` accepts plans.
    """
    first = positions[0]
    far = positions[int(np.argmax(np.linalg.norm(positions - first, axis=1)))]
    ends = [pmap.nearest_free(p) for p in (first, far)]
    if ends[0] is None or ends[1] is None:
        raise PlanningError("the demo's map has no free space to plan in")
    return ends[0], ends[1]


def run_demo(
    out_dir: str | os.PathLike[str],
    *,
    duration: float = 15.0,
    seed: int = 0,
    force: bool = False,
    progress: StageProgress | None = None,
) -> dict[str, Any]:
    """Run simulate → map (+ occupancy) → evaluate → plan into ``out_dir``; return figures."""
    from luojia_map.config import MapConfig
    from luojia_map.evaluation.metrics import evaluate
    from luojia_map.evaluation.trajectory_io import read_tum
    from luojia_map.grid.load import load_grid
    from luojia_map.outputs import check_output_dir
    from luojia_map.pipeline import OUTPUT_NAMES, run_mapping
    from luojia_map.plan import (
        PLAN_FILES,
        PlanConfig,
        PlanningMap,
        plan_path,
        write_plan_outputs,
    )
    from luojia_map.sim import check_request, simulate_to_file

    out = Path(out_dir)
    report_progress = progress or (lambda stage, done, total: None)
    # Every output is checked before the first is written: a refused demo leaves nothing.
    check_request(DEMO_SCENE, out / f"{DEMO_SCENE}.bag", DEMO_PROFILE, duration, force)
    check_output_dir(out / f"{DEMO_SCENE}.luojia", OUTPUT_NAMES, force)
    check_output_dir(out / "plan", PLAN_FILES, force)

    def sim_progress(done: int, total: int, *_: object) -> None:
        report_progress("simulate", done, total)

    files = simulate_to_file(
        DEMO_SCENE,
        out / f"{DEMO_SCENE}.bag",
        DEMO_PROFILE,
        duration,
        seed,
        force=force,
        progress=sim_progress,
    )

    def map_progress(done: int, total: int, info: dict[str, Any]) -> None:
        report_progress("map", done, total)

    mapped = run_mapping(
        files["recording"],
        out / f"{DEMO_SCENE}.luojia",
        MapConfig(),
        force=force,
        progress=map_progress,
    )
    scores = evaluate(read_tum(files["ground_truth"]), mapped.trajectory)

    report_progress("plan", 0, 1)
    plan_cfg = PlanConfig()
    pmap = PlanningMap(load_grid(mapped.out_dir, 0.1), plan_cfg)
    start, goal = _plan_ends(pmap, mapped.trajectory.positions)
    plan = plan_path(pmap, start, goal, plan_cfg)
    write_plan_outputs(plan, out / "plan", pmap, force=force)
    report_progress("plan", 1, 1)

    rep, odo = mapped.report, mapped.report.odometry
    exploration = rep.exploration or {}
    return {
        "out_dir": str(out),
        "recording": str(files["recording"]),
        "map_dir": str(mapped.out_dir),
        "plan_dir": str(out / "plan"),
        "scans": odo.scans,
        "duration_s": odo.duration_s,
        "scans_per_s": rep.scans_per_s,
        "realtime_factor": rep.realtime_factor,
        "map_points": odo.map_points,
        "ate_rmse_m": scores.ate.rmse,
        "rpe_trans_pct": scores.rpe.trans_pct,
        "explored_volume_m3": exploration.get("explored_volume_m3"),
        "efficiency_flight_m3_per_s": exploration.get("efficiency_flight_m3_per_s"),
        "efficiency_build_m3_per_s": exploration.get("efficiency_build_m3_per_s"),
        "plan_success": bool(plan.success),
        "plan_length_m": plan.length_m,
        "plan_duration_s": plan.duration_s,
        "plan_min_clearance_m": plan.min_clearance_m,
        "plan_ms": float(sum(plan.planning_ms.values())),
        "warnings": list(odo.warnings),
    }
