"""The planner on the simulator's lab and cave, judged by the true scene mesh.

Maps are bare clouds sampled on the mesh surface; queries are feasible start/goal pairs in
the scene's free space (see support/plan_scenes.py). A query succeeds when the planner
returns a trajectory AND the scene's signed distance stays positive along it.
"""

from __future__ import annotations

import numpy as np
import pytest

from luojia_map.plan import PlanConfig, PlanningMap

from support.plan_scenes import evaluate_queries, feasible_queries, scene_grid, summarise

sim = pytest.importorskip("luojia_map.sim")


def run_scene(name: str, n: int, seed: int) -> dict:
    scene = sim.get_scene(name)
    cfg = PlanConfig()
    pmap = PlanningMap(scene_grid(scene, 0.1, seed=seed), cfg)
    queries = feasible_queries(scene, pmap, n, np.random.default_rng(seed))
    summary = summarise(evaluate_queries(scene, pmap, queries, cfg))
    # true distance >= map clearance - half-diagonal of a cell (surface point -> cell centre)
    floor = cfg.inflate - 0.37 * pmap.res - 0.87 * pmap.res
    assert summary["min_true_clearance_m"] >= floor
    assert summary["max_speed_ratio"] <= 1.05
    assert summary["max_acc_ratio"] <= 1.05
    assert summary["max_jerk_ratio"] <= 1.05
    return summary


@pytest.mark.parametrize("name", ["lab", "cave"])
def test_scene_10_pairs(name: str) -> None:
    s = run_scene(name, 10, seed=1)
    assert s["safe"] == 10, s


@pytest.mark.slow
@pytest.mark.parametrize("name", ["lab", "cave"])
def test_scene_100_pairs(name: str) -> None:
    s = run_scene(name, 100, seed=2)
    assert s["success_rate"] >= 0.98, s
    print(name, s)
