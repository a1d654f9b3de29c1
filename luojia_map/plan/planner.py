"""``plan_path``: A* → B-spline → rebound optimisation → time reallocation → final check.

The pipeline follows the LUOJIA Explorer paper (§3.2.2, Eqs. 2-5) and EGO-Planner:
1. validate the query on the inflated grid (outside / occupied / unreachable are
   :class:`PlanningError`, exit code 3);
2. A* on the 26-connected lattice, then line-of-sight shortcutting of the cell path;
3. a uniform cubic B-spline through the path, sampled with a trapezoidal speed profile
   (:mod:`~luojia_map.plan.timing`);
4. L-BFGS (own, :mod:`~luojia_map.plan.lbfgs`) on λ1·J_s + λ2·J_c + λ3·J_d with analytic
   gradients, in the rebound loop of :mod:`~luojia_map.plan.optimise`;
5. time reallocation, so every limit holds with the path unchanged;
6. a final check of the densely sampled curve against the non-inflated grid.
If the optimisation cannot clear the inflated obstacles, it is retried with control points
at half the spacing and half the margin s_f (narrow gaps), and finally (``fallback``) a dense
spline hugging the shortcut A* path is used; ``PlanResult.attempt`` says which one produced
the trajectory.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from luojia_map.errors import InputError, PlanningError
from luojia_map.grid.dense import OCCUPIED, DenseGrid
from luojia_map.plan.bspline import UniformBspline
from luojia_map.plan.config import PlanConfig
from luojia_map.plan.costs import DistanceField
from luojia_map.plan.gridmap import PlanningMap
from luojia_map.plan.optimise import Attempt, optimise
from luojia_map.plan.paths import shortcut_path
from luojia_map.plan.rebound import collision_runs
from luojia_map.plan.result import PlanResult
from luojia_map.plan.timing import initial_spline, reallocate, setpoints

#: Control points of the fallback spline are at least this far apart (m), on a fine grid too.
FALLBACK_MIN_SPACING = 0.05

Point = Sequence[float] | np.ndarray


# --------------------------------------------------------------------------- validation
def _as_point(value: Point, name: str) -> np.ndarray:
    try:
        p = np.asarray(value, float).reshape(3)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be three numbers X,Y,Z, got {value!r}") from None
    if not np.all(np.isfinite(p)):
        raise InputError(f"{name} must be finite, got {p.tolist()}")
    return p


def _xyz(p: np.ndarray) -> str:
    """A point as "(x, y, z)" in cm steps, for the error messages."""
    return "(" + ", ".join(f"{v:.2f}" for v in p) + ")"


def _check_endpoint(pmap: PlanningMap, p: np.ndarray, name: str) -> np.ndarray:
    """Cell index of a start/goal that is usable, else PlanningError saying why (which of
    outside, obstacle, unknown space or too close) and where the nearest usable point is."""
    why = _endpoint_problem(pmap, p)
    if why is None:
        index: np.ndarray = pmap.index_of(p[None])[0]
        return index
    near = pmap.nearest_free(p)
    hint = (
        f"; the nearest free point is {_xyz(near)}, {np.linalg.norm(near - p):.2f} m away"
        if near is not None
        else f"; the map has no free space at inflation {pmap.inflate:.2f} m"
    )
    raise PlanningError(f"{name} {_xyz(p)} is {why}{hint}")


def _endpoint_problem(pmap: PlanningMap, p: np.ndarray) -> str | None:
    """What keeps ``p`` from being a start or goal, None when nothing does."""
    if not pmap.inside(p[None])[0]:
        return f"outside the map (box {_xyz(pmap.lo)} .. {_xyz(pmap.hi)})"
    index = pmap.index_of(p[None])[0]
    state = int(pmap.grid.states[tuple(index)])
    if state == OCCUPIED:
        return "inside an obstacle"
    if pmap.is_occupied_raw(p[None])[0]:  # unknown, and unknown space blocks this map
        return "in unknown space (no ray of the mapping run reached it)"
    if pmap.is_blocked(p[None])[0]:
        return (
            f"within the inflation radius ({pmap.inflate:.2f} m) of an obstacle, unknown "
            "space or the map's edge"
        )
    return None


def _as_map(grid: DenseGrid | PlanningMap, cfg: PlanConfig) -> PlanningMap:
    if isinstance(grid, PlanningMap):
        if abs(grid.inflate - cfg.inflate) > 1e-12:
            raise InputError(
                f"the PlanningMap was inflated by {grid.inflate} m but the config asks "
                f"{cfg.inflate} m"
            )
        return grid
    return PlanningMap(grid, cfg)


# ---------------------------------------------------------------------------- stages
@dataclass(frozen=True)
class _Route:
    """The query's A* cell path (exact end points), its pruned form, the A* expansions."""

    start: np.ndarray
    goal: np.ndarray
    path: np.ndarray
    shortcut: np.ndarray
    expansions: int


def _route(pmap: PlanningMap, p0: np.ndarray, p1: np.ndarray, cfg: PlanConfig) -> _Route:
    i0 = _check_endpoint(pmap, p0, "start")
    i1 = _check_endpoint(pmap, p1, "goal")
    if np.linalg.norm(p1 - p0) < 1e-6:
        raise InputError("start and goal are the same point")
    labels = pmap.components
    if labels[tuple(i0)] != labels[tuple(i1)]:
        raise PlanningError(
            f"goal {_xyz(p1)} is unreachable from start {_xyz(p0)}: no free passage at "
            f"inflation {pmap.inflate:.2f} m"
        )
    cells, expansions = pmap.lattice.search(i0, i1, cfg.max_expansions)
    if cells is None:
        raise PlanningError(
            f"A* found no path from {_xyz(p0)} to {_xyz(p1)} within {cfg.max_expansions} expansions"
        )
    path = pmap.center_of(cells)
    path[0], path[-1] = p0, p1
    return _Route(p0, p1, path, shortcut_path(pmap, path, cfg.shortcut_window), expansions)


def _distance_field(pmap: PlanningMap, path: np.ndarray, cfg: PlanConfig) -> DistanceField:
    """The ESDF baseline's field over the A* path's box plus ``esdf_margin``."""
    margin = cfg.esdf_margin
    values, corner = pmap.signed_distance_field(
        path.min(axis=0) - margin, path.max(axis=0) + margin
    )
    return DistanceField(values, corner, pmap.res)


def _optimised(
    shortcut: np.ndarray, pmap: PlanningMap, cfg: PlanConfig, field_: DistanceField | None
) -> Attempt:
    """The first attempt that clears the obstacles (else the last), named, with the
    iterations of every solve."""
    attempt: Attempt | None = None
    name = ""
    total_iter = 0
    for label, spacing, sf in (
        ("optimised", cfg.control_points_distance, cfg.clearance),
        ("dense", cfg.control_points_distance / 2, cfg.clearance / 2),
    ):
        init = initial_spline(shortcut, spacing, cfg)
        attempt = optimise(init, pmap, cfg.with_overrides(clearance=sf), field_)
        total_iter += attempt.iterations
        name = label
        if attempt.clear:
            break
    assert attempt is not None  # the loop ran
    if not attempt.clear and cfg.fallback:
        init = initial_spline(shortcut, max(pmap.res, FALLBACK_MIN_SPACING), cfg)
        if not collision_runs(init, pmap):
            attempt = Attempt(spline=init, clear=True)
            name = "fallback"
    return replace(attempt, name=name, iterations=total_iter)


def _verdict(attempt: Attempt, crosses_obstacle: bool) -> tuple[bool, str]:
    if not attempt.clear:
        return False, "the optimiser could not clear the inflated obstacles"
    if crosses_obstacle:
        return False, "final check: the trajectory crosses an occupied cell"
    return True, "ok"


def _result(
    route: _Route,
    cfg: PlanConfig,
    pmap: PlanningMap,
    attempt: Attempt,
    reallocated: tuple[UniformBspline, float],
    planning_ms: dict[str, float],
) -> PlanResult:
    """The query's result: the final curve measured on a dense sampling and checked against
    the non-inflated grid."""
    spline, ratio = reallocated
    t, pts = spline.sample_dense(pmap.res / 4)
    J = spline.derivative_control_points(3)
    success, message = _verdict(attempt, bool(pmap.is_occupied_raw(pts).any()))
    return PlanResult(
        success=success,
        message=message,
        config=cfg,
        spline=spline,
        samples=setpoints(spline, cfg.setpoint_rate_hz),
        start=route.start,
        goal=route.goal,
        path=route.path,
        shortcut=route.shortcut,
        astar_expansions=route.expansions,
        length_m=float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum()),
        duration_s=float(spline.duration),
        max_speed=float(np.linalg.norm(spline.evaluate(t, 1), axis=1).max()),
        max_acc=float(np.linalg.norm(spline.evaluate(t, 2), axis=1).max()),
        max_jerk=float(np.linalg.norm(J, axis=1).max()) if len(J) else 0.0,
        min_clearance_m=float(pmap.clearance(pts).min()),
        planning_ms=planning_ms,
        iterations=attempt.iterations,
        rebounds=attempt.rebounds,
        num_pairs=attempt.pairs,
        lambda_doublings=attempt.doublings,
        attempt=attempt.name,
        reallocation_ratio=ratio,
        pmap=pmap,
    )


def plan_path(
    grid: DenseGrid | PlanningMap,
    start: Point,
    goal: Point,
    config: PlanConfig | None = None,
) -> PlanResult:
    """Plan a rest-to-rest trajectory from start to goal through the grid.

    Pass a :class:`PlanningMap` to reuse its inflation, components and A* graph across many
    queries. Raises PlanningError when the query has no answer (start/goal outside, in an
    obstacle, unreachable), ConfigError for settings no trajectory can meet and InputError
    for malformed input; an optimisation that cannot produce a safe trajectory returns
    ``success=False`` with the reason in ``message``.
    """
    cfg = config or PlanConfig()
    cfg.validate()
    p0, p1 = _as_point(start, "start"), _as_point(goal, "goal")
    t_map = time.perf_counter()
    pmap = _as_map(grid, cfg)
    t_begin = time.perf_counter()
    map_ms = (t_begin - t_map) * 1e3 if not isinstance(grid, PlanningMap) else 0.0
    route = _route(pmap, p0, p1, cfg)
    t_search = time.perf_counter()

    field_ = None
    esdf_ms = 0.0
    if cfg.collision == "esdf":
        t0 = time.perf_counter()
        field_ = _distance_field(pmap, route.path, cfg)
        esdf_ms = (time.perf_counter() - t0) * 1e3
    attempt = _optimised(route.shortcut, pmap, cfg, field_)
    t_opt = time.perf_counter()

    reallocated = reallocate(attempt.spline, cfg)
    t_realloc = time.perf_counter()

    planning_ms = {
        "search": (t_search - t_begin) * 1e3,
        "optimisation": (t_opt - t_search) * 1e3,
        "reallocation": (t_realloc - t_opt) * 1e3,
        "total": (t_realloc - t_begin) * 1e3,
    }
    if cfg.collision == "esdf":
        planning_ms["esdf"] = esdf_ms
    if map_ms:
        planning_ms["map"] = map_ms  # inflation of a DenseGrid, outside "total"
    return _result(route, cfg, pmap, attempt, reallocated, planning_ms)
