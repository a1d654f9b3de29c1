"""What one planning query produced, as typed data, and its ``plan.json`` form."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from luojia_map.plan.bspline import UniformBspline
from luojia_map.plan.config import PlanConfig
from luojia_map.plan.timing import Setpoints

if TYPE_CHECKING:
    from luojia_map.evaluation.results import JsonObject
    from luojia_map.plan.gridmap import PlanningMap


@dataclass(frozen=True)
class PlanResult:
    """Everything one query produced, built once at the end of :func:`plan_path`.

    ``min_clearance_m`` is the smallest distance from the densely sampled trajectory to an
    occupied cell centre of the map (not inflated); ``max_speed``/``max_acc`` are norms on
    the same sampling, ``max_jerk`` the exact peak (piecewise-constant for a cubic spline).
    ``attempt`` names the stage that produced the trajectory: "optimised", "dense" (retry
    with half the control-point spacing and margin) or "fallback" (spline on the A* path).
    """

    success: bool
    message: str
    start: np.ndarray
    goal: np.ndarray
    config: PlanConfig
    path: np.ndarray  # A* cell centres, with the exact start and goal
    shortcut: np.ndarray  # the line-of-sight pruned path the spline starts from
    spline: UniformBspline
    samples: Setpoints  # the plan.csv rows
    length_m: float
    duration_s: float
    max_speed: float
    max_acc: float
    max_jerk: float
    min_clearance_m: float
    planning_ms: dict[str, float]  # search, optimisation, reallocation, total (esdf, map)
    iterations: int
    rebounds: int
    num_pairs: int
    lambda_doublings: int
    reallocation_ratio: float
    attempt: str
    astar_expansions: int
    pmap: PlanningMap | None = field(default=None, repr=False)  # the map it was planned on

    def to_json(self) -> JsonObject:
        """The ``plan.json`` object (contract keys first; the map's keys are added beside)."""
        cfg = self.config
        return {
            "success": bool(self.success),
            "length_m": self.length_m,
            "duration_s": self.duration_s,
            "max_speed": self.max_speed,
            "max_acc": self.max_acc,
            "min_clearance_m": self.min_clearance_m,
            "planning_ms": dict(self.planning_ms),
            "iterations": int(self.iterations),
            "message": self.message,
            "start": self.start.tolist(),
            "goal": self.goal.tolist(),
            "max_jerk": self.max_jerk,
            "limits": {
                "max_vel": cfg.max_vel,
                "max_acc": cfg.max_acc,
                "max_jerk": cfg.max_jerk,
                "inflate": cfg.inflate,
            },
            "rebounds": int(self.rebounds),
            "pairs": int(self.num_pairs),
            "lambda_doublings": int(self.lambda_doublings),
            "reallocation_ratio": self.reallocation_ratio,
            "attempt": self.attempt,
            "astar_expansions": int(self.astar_expansions),
            "collision_model": cfg.collision,
        }
