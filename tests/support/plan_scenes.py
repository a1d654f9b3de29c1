"""Planning on the simulator's scenes, checked against the true mesh (tests and benchmark).

The map is what a survey of the scene yields as a bare cloud: points sampled uniformly on
the mesh surface (~9 per cell face at the grid resolution, so walls have no holes), turned
into a DenseGrid with unknown space treated as free. Queries are drawn from the scene's own
free space, at least ``clearance`` from every surface, and kept only when both ends lie in
one free component of the inflated grid (a feasible query). Each trajectory is then judged
by the scene's signed distance, which the planner never saw.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

from luojia_map.errors import PlanningError
from luojia_map.grid.dense import DenseGrid
from luojia_map.plan.config import PlanConfig
from luojia_map.plan.gridmap import PlanningMap
from luojia_map.plan.planner import plan_path

if TYPE_CHECKING:
    from luojia_map.sim.scenes import Scene

#: One query's figures (a benchmark table row: JSON numbers, strings and the end points).
SceneRow = dict[str, Any]


def scene_grid(scene: Scene, resolution: float = 0.1, seed: int = 0) -> DenseGrid:
    """Occupied cells of a dense surface sampling of ``scene.mesh`` (a bare-cloud map)."""
    import open3d as o3d

    area = float(scene.mesh.get_surface_area())
    n = math.ceil(area / (resolution / 3.0) ** 2)
    o3d.utility.random.seed(seed)
    cloud = scene.mesh.sample_points_uniformly(number_of_points=n)
    return DenseGrid.from_points(np.asarray(cloud.points), resolution)


def feasible_queries(
    scene: Scene,
    pmap: PlanningMap,
    n: int,
    rng: np.random.Generator,
    clearance: float = 0.5,
    min_distance: float = 2.0,
) -> list[tuple[np.ndarray, np.ndarray]]:
    """``n`` start/goal pairs in the scene's free space, connected in the inflated grid."""
    out: list[tuple[np.ndarray, np.ndarray]] = []
    labels = pmap.components
    for _ in range(50):
        pts = scene.sample_free(8 * n, clearance=clearance, rng=rng)
        idx = pmap.index_of(pts)
        ok = pmap.inside(pts)
        lab = np.zeros(len(pts), np.int64)
        lab[ok] = labels[idx[ok, 0], idx[ok, 1], idx[ok, 2]]
        pts, lab = pts[lab > 0], lab[lab > 0]
        for i in range(0, len(pts) - 1, 2):
            a, b = pts[i], pts[i + 1]
            if lab[i] == lab[i + 1] and np.linalg.norm(a - b) >= min_distance:
                out.append((a, b))
                if len(out) == n:
                    return out
    raise PlanningError(f"scene {scene.name!r}: could not draw {n} feasible queries")


def evaluate_queries(
    scene: Scene,
    pmap: PlanningMap,
    queries: list[tuple[np.ndarray, np.ndarray]],
    config: PlanConfig,
) -> list[SceneRow]:
    """Plan every query; per query: success, true-mesh clearance, limits, time, length."""
    rows = []
    for a, b in queries:
        row: SceneRow = {"start": a.tolist(), "goal": b.tolist()}
        try:
            r = plan_path(pmap, a, b, config)
        except PlanningError as exc:
            row.update(success=False, message=str(exc))
            rows.append(row)
            continue
        sp = r.spline
        _, pts = sp.sample_dense(pmap.res / 4)
        sd = scene.signed_distance(pts)
        row.update(
            success=bool(r.success),
            message=r.message,
            attempt=r.attempt,
            planning_ms=r.planning_ms["total"],
            search_ms=r.planning_ms["search"],
            optimisation_ms=r.planning_ms["optimisation"],
            reallocation_ms=r.planning_ms["reallocation"],
            esdf_ms=r.planning_ms.get("esdf", 0.0),
            length_m=r.length_m,
            duration_s=r.duration_s,
            speed_ratio=r.max_speed / config.max_vel,
            acc_ratio=r.max_acc / config.max_acc,
            jerk_ratio=r.max_jerk / config.max_jerk,
            min_clearance_map_m=r.min_clearance_m,
            min_clearance_true_m=float(sd.min()),
            iterations=r.iterations,
        )
        rows.append(row)
    return rows


def summarise(rows: list[SceneRow]) -> dict[str, Any]:
    """Success rate (planner says ok AND the true mesh is never touched), limits, times."""
    n = len(rows)
    planned = [r for r in rows if r.get("success")]
    safe = [r for r in planned if r["min_clearance_true_m"] > 0]

    def pct(key: str, q: float) -> float:
        v = [r[key] for r in planned]
        return float(np.percentile(v, q)) if v else math.nan

    attempts: dict[str, int] = {}
    for r in planned:
        attempts[r["attempt"]] = attempts.get(r["attempt"], 0) + 1
    return {
        "queries": n,
        "planned": len(planned),
        "safe": len(safe),
        "success_rate": len(safe) / n if n else math.nan,
        "attempts": attempts,
        "min_true_clearance_m": min((r["min_clearance_true_m"] for r in planned), default=math.nan),
        "max_speed_ratio": max((r["speed_ratio"] for r in planned), default=math.nan),
        "max_acc_ratio": max((r["acc_ratio"] for r in planned), default=math.nan),
        "max_jerk_ratio": max((r["jerk_ratio"] for r in planned), default=math.nan),
        "planning_ms_median": pct("planning_ms", 50),
        "planning_ms_p95": pct("planning_ms", 95),
        "length_m_median": pct("length_m", 50),
        "duration_s_median": pct("duration_s", 50),
        "clearance_true_median_m": pct("min_clearance_true_m", 50),
    }
