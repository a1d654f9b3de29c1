"""Many what-if queries on one map: random start/goal pairs and a loop that keeps its rows.

Pairs are drawn among the inflated-free cells of one connected free region, so every query
is feasible in principle and failures are the planner's own: the largest region enclosed by
the survey (not touching the box edge), see :meth:`PlanningMap.query_region`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from luojia_map.errors import InputError, PlanningError
from luojia_map.plan.config import PlanConfig
from luojia_map.plan.gridmap import PlanningMap
from luojia_map.plan.outputs import QueryRow, query_row
from luojia_map.plan.planner import plan_path

#: Draws per query before giving up: pairs closer than min_distance are drawn again.
DRAWS_PER_QUERY = 100

Query = tuple[np.ndarray, np.ndarray]
#: progress(queries done, queries asked for, the row just done)
QueryProgress = Callable[[int, int, QueryRow], None]


def random_queries(
    pmap: PlanningMap, n: int, rng: np.random.Generator, min_distance: float
) -> list[Query]:
    """``n`` (start, goal) cell-centre pairs, free, connected and min_distance apart or more."""
    if n < 1:
        raise InputError(f"--pairs must be >= 1, got {n}")
    label, _ = pmap.query_region()
    cells = np.argwhere(pmap.components == label) if label > 0 else np.zeros((0, 3), int)
    if len(cells) < 2:
        raise PlanningError("the map has no free region to draw queries from")
    centres = pmap.center_of(cells)
    out: list[Query] = []
    for _ in range(DRAWS_PER_QUERY * n):
        if len(out) == n:
            break
        a, b = centres[rng.integers(len(centres), size=2)]
        if np.linalg.norm(b - a) >= min_distance:
            out.append((a, b))
    if len(out) < n:
        raise PlanningError(f"could not draw {n} queries at least {min_distance} m apart")
    return out


def run_queries(
    pmap: PlanningMap,
    queries: Sequence[Query],
    config: PlanConfig,
    progress: QueryProgress | None = None,
) -> tuple[list[QueryRow], bool]:
    """Plan every query; returns (rows, interrupted). Ctrl-C keeps the rows already done."""
    rows: list[QueryRow] = []
    try:
        for i, (a, b) in enumerate(queries):
            try:
                row = query_row(i, a, b, plan_path(pmap, a, b, config))
            except PlanningError as exc:
                row = query_row(i, a, b, str(exc))
            rows.append(row)
            if progress is not None:
                progress(i + 1, len(queries), row)
    except KeyboardInterrupt:
        return rows, True
    return rows, False
