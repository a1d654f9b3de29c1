"""Planner settings: EGO-Planner's defaults unless a reason is given beside the field.

Sources: EGO-Planner ``advanced_param.xml`` / ``simple_run.launch`` (anchors §D.1) and the
LUOJIA Explorer paper, Eqs. 2-5. Every component of the planner takes its settings from here
(the map, the searches, the optimiser), so none carries defaults of its own that could drift.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, replace
from typing import Literal

from luojia_map.errors import ConfigError

UnknownPolicy = Literal["auto", "free", "occupied"]
CollisionModel = Literal["pairs", "esdf"]


@dataclass(frozen=True)
class PlanConfig:
    """Limits, cost weights and loop bounds of one planning query."""

    max_vel: float = 2.0  # m/s, norm of the velocity
    max_acc: float = 3.0  # m/s², norm
    max_jerk: float = 4.0  # m/s³, norm (EGO's value; the paper adds jerk to Eq. 4)
    inflate: float = 0.3  # m, vehicle radius + margin: occupied cells grow by this
    control_points_distance: float = 0.4  # m, spacing of the initial control points
    cruise_margin: float = 1.2  # the initial timing cruises at max_vel / this (EGO's
    # ``ts = d / v_max · 1.2``): headroom so the optimiser rarely has to push a limit
    lambda_smooth: float = 1.0  # λ1
    lambda_collision: float = 50.0  # λ2 (EGO: 0.5; see below)
    feasibility_weights: tuple[float, float, float] = (1.0, 1.0, 1.0)  # ω_v, ω_a, ω_j of Eq. 4
    lambda_feasibility: float = 10.0  # λ3 (EGO: 0.1; our F is in metres, ω_k = ts^(2k))
    # λ2 is 100x EGO's: our J_s has the paper's acceleration term besides the jerk and is
    # ~10x stiffer, and s_f is smaller (below), so with 0.5 the equilibrium penetration was
    # metres; measured on a pillar field, 20 resolves most collisions and 50 all of them.
    clearance: float = 0.2  # s_f: extra margin beyond the inflated surface that J_c asks for
    # EGO uses dist0 = 0.5 m with a 0.1 m inflation; with a 0.3 m inflation already in the
    # grid, 0.2 m keeps the same total push without closing doors.
    max_rebounds: int = 20  # new-obstacle rounds of the rebound loop
    max_lambda_doublings: int = 3  # λ2 doublings when a known obstacle is still hit
    rebound_warmup: int = 3  # L-BFGS iterations of a solve before the rebound check runs
    lbfgs_max_iter: int = 200  # per solve, as EGO
    lbfgs_gtol: float = 1e-2  # EGO's rebound-stage g_epsilon
    lbfgs_ftol: float = 1e-7  # relative decrease per iteration below which a solve stops
    lbfgs_memory: int = 16  # correction pairs kept, as EGO's lbfgs.hpp (mem_size)
    limit_tolerance: float = 0.0  # ratio > 1 + this triggers time reallocation
    unknown: UnknownPolicy = "auto"
    # "auto": unknown counts as free only when the grid has no free cell at all (a bare
    # point cloud carries no free-space information); a ray-cast grid keeps unknown blocked.
    collision: CollisionModel = "pairs"  # "esdf" is the benchmark's baseline
    esdf_margin: float = 1.0  # m around the A* path's box that the baseline's ESDF covers
    fallback: bool = True  # last resort: a dense spline hugging the shortcut A* path
    max_expansions: int = 3_000_000  # A* node budget of the query's path search
    guide_max_expansions: int = 200_000  # A* node budget of a rebound guide path (between
    # free curve points about one knot span before and after a collision)
    astar_heap_budget: int = 6000  # heap A* expansions (~10 µs each) before a hard query
    # goes to Dijkstra on the region's graph, which costs about as much (see astar.py)
    max_graph_edges: int = 12_000_000  # regions with more edges get no graph (its memory:
    # ~100 MB as a CSR matrix)
    shortcut_window: int = 80  # path vertices one line-of-sight check looks ahead (at
    # least 8 m of a 0.1 m lattice path), so each check's samples stay bounded
    setpoint_rate_hz: float = 50.0  # rate of plan.csv's setpoints (a flight controller's)
    pairs_min_distance: float = 1.0  # m; --pairs queries closer than this test nothing

    def with_overrides(self, **kwargs: object) -> PlanConfig:
        """A copy with some fields replaced (an unknown name is a ConfigError)."""
        names = {f.name for f in dataclasses.fields(self)}
        unknown = sorted(set(kwargs) - names)
        if unknown:
            raise ConfigError(f"unknown planner setting(s): {', '.join(unknown)}")
        return replace(self, **kwargs)  # type: ignore[arg-type]  # names checked above

    def validate(self) -> None:
        """Reject settings no trajectory can satisfy (a ConfigError naming the field)."""
        for name in ("max_vel", "max_acc", "max_jerk", "control_points_distance"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"{name} must be > 0, got {getattr(self, name)}")
        for name in ("inflate", "clearance", "lambda_smooth", "lambda_collision"):
            if getattr(self, name) < 0:
                raise ConfigError(f"{name} must be >= 0, got {getattr(self, name)}")
        if self.collision not in ("pairs", "esdf"):
            raise ConfigError(f"collision must be 'pairs' or 'esdf', got {self.collision!r}")
        if self.unknown not in ("auto", "free", "occupied"):
            raise ConfigError(f"unknown must be auto/free/occupied, got {self.unknown!r}")
