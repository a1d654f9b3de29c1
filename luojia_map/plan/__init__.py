"""What-if planning on a built map: the ESDF-free B-spline planner of the LUOJIA paper.

``plan_path(grid, start, goal, config) -> PlanResult`` and
``write_plan_outputs(result, out_dir, pmap)``; ``PlanningMap(grid, config)`` caches the
inflation, the connected components and the A* graph so many queries on one map share them.

* :mod:`~luojia_map.plan.config`: every setting (:class:`PlanConfig`, one typed error);
* :mod:`~luojia_map.plan.gridmap`: the planner's view of a grid (inflation, components);
* :mod:`~luojia_map.plan.astar` and :mod:`~luojia_map.plan.paths`: the lattice path search
  and its line-of-sight pruning;
* :mod:`~luojia_map.plan.bspline`, :mod:`~luojia_map.plan.timing`: the curve and its time;
* :mod:`~luojia_map.plan.costs`, :mod:`~luojia_map.plan.rebound`,
  :mod:`~luojia_map.plan.lbfgs`, :mod:`~luojia_map.plan.optimise`: the optimisation;
* :mod:`~luojia_map.plan.planner`: ``plan_path``, the pipeline of one query;
* :mod:`~luojia_map.plan.result`: the typed result and its plan.json form;
* :mod:`~luojia_map.plan.outputs`, :mod:`~luojia_map.plan.batch`: files, many queries.
"""

from luojia_map.plan.batch import random_queries, run_queries
from luojia_map.plan.config import PlanConfig
from luojia_map.plan.gridmap import PlanningMap
from luojia_map.plan.outputs import (
    CSV_HEADER,
    PLAN_FILES,
    QUERY_FILES,
    QueryRow,
    write_plan_outputs,
    write_query_table,
)
from luojia_map.plan.planner import plan_path
from luojia_map.plan.result import PlanResult

__all__ = [
    "CSV_HEADER",
    "PLAN_FILES",
    "QUERY_FILES",
    "PlanConfig",
    "PlanResult",
    "PlanningMap",
    "QueryRow",
    "plan_path",
    "random_queries",
    "run_queries",
    "write_plan_outputs",
    "write_query_table",
]
