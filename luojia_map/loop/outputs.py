"""What ``luojia map`` takes from the loop closure: the trajectory, map and grid to write.

:func:`close_loops` runs the stage's :meth:`~luojia_map.loop.stage.LoopClosure.finish` and,
when the graph moved the poses, rebuilds the thinned map and the grid from the kept scans
(:mod:`.rebuild`); otherwise the filter's outputs stand unchanged.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from luojia_map.config import MapConfig
from luojia_map.loop.rebuild import cast_grid, rebuild
from luojia_map.loop.report import LoopClosureReport
from luojia_map.loop.stage import LoopClosure, LoopOutcome
from luojia_map.types import Trajectory


@dataclass
class Closed:
    """The loop closure's outputs; ``None`` fields keep what the filter made."""

    report: LoopClosureReport
    trajectory: Trajectory | None = None
    poses: np.ndarray | None = None  # (N, 4, 4) the optimised body pose of every scan
    map_points: np.ndarray | None = None
    map_intensity: np.ndarray | None = None
    occupancy: Any = None  # the rebuilt grid builder
    segments: np.ndarray | None = None  # (K, 2, 3) accepted closures, for overview.png


def close_loops(
    stage: LoopClosure,
    filtered: Trajectory,
    cfg: MapConfig,
    *,
    grid: bool,
    interrupted: bool,
    grid_pending: bool = False,
) -> Closed:
    """Close the run's loops; rebuild the map (and, with ``grid``, the grid) if poses moved.

    ``grid_pending``: no grid was cast while mapping (``luojia map`` leaves it to the end
    when loop closure is on, since closures would have it cast twice), so it is cast here
    at the final poses whatever the graph did. An interrupted run is left as the filter
    made it: the user asked for the outputs now.
    """
    if interrupted:
        closed = Closed(LoopClosureReport(enabled=True, skipped="interrupted"))
        final = stage.odometry_poses()
    else:
        outcome = stage.finish()
        closed, final = Closed(outcome.report, segments=outcome.segments), outcome.poses
        if outcome.moved:
            closed.trajectory = outcome.trajectory(filtered.meta)
            closed.poses = outcome.poses
            spool = stage.spool
            if spool is not None and (
                point_shift(outcome, spool.reach) > cfg.loop_closure.rebuild_shift
            ):
                built = rebuild(spool, outcome.poses, cfg, grid)
                closed.map_points, closed.map_intensity = built.points, built.intensity
                closed.occupancy = built.occupancy
    if grid_pending and closed.occupancy is None and stage.spool is not None:
        # a Ctrl-C may have landed between a scan's pose and its points being kept
        closed.occupancy = cast_grid(stage.spool, final[: len(stage.spool)], cfg)
    return closed


def point_shift(outcome: LoopOutcome, reach: np.ndarray | float) -> float:
    """The farthest a kept return moves from the filter's pose to the optimised one (m): the
    translation plus the rotation's chord at the scan's ``reach`` (its farthest return)."""
    a, b = outcome.odometry, outcome.poses
    if len(a) == 0:
        return 0.0
    dp = np.linalg.norm(b[:, :3, 3] - a[:, :3, 3], axis=1)
    dR = np.linalg.norm(b[:, :3, :3] - a[:, :3, :3], axis=(1, 2)) / np.sqrt(2.0)
    return float(np.max(dp + dR * reach))
