"""Collision runs of a B-spline and the {p, v} pairs that push it out (EGO-Planner §III).

A run is a stretch of densely sampled curve points inside the inflated occupancy. Its
guide path is an A* path (line-of-sight pruned) between free curve points about one knot
span before and after it. The optimiser looks for new runs after every L-BFGS iteration and
stops at the first (the rebound), so pairs describe obstacles where the curve meets them. For a
representative colliding point X of each spline segment, the plane through X normal to the
curve's tangent cuts the guide path at I; v = (I - X)/‖I - X‖ points out of the obstacle
and p is where the segment I→X first enters the obstacle, one step back on the free side.
The pair is attached to the control points of X's segment (when all four satisfy
(Q - p)·v ≥ s_f, X, a convex combination of them, does too), one pair per control point
and run.

A run counts as a known obstacle when one of its points already lies behind (d < 0) a
pair held by its segment's control points; pairs are made only for new obstacles, and a
known obstacle that is still hit asks the optimiser for a larger λ2 instead.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from luojia_map.plan.bspline import UniformBspline
from luojia_map.plan.config import PlanConfig
from luojia_map.plan.costs import PairSet
from luojia_map.plan.gridmap import PlanningMap
from luojia_map.plan.paths import shortcut_path


@dataclass
class CollisionRun:
    """Samples a..b (inclusive) of a dense curve sampling that lie in the inflated obstacles."""

    t: np.ndarray  # times of the run's samples
    points: np.ndarray  # (k, 3)
    before: np.ndarray  # a free sample about one knot span before the run
    after: np.ndarray  # a free sample about one knot span after it


def collision_runs(
    spline: UniformBspline, pmap: PlanningMap, step: float | None = None
) -> list[CollisionRun]:
    """Contiguous colliding stretches of the curve (inflated grid, outside the box blocks)."""
    t, pts = spline.sample_dense(step or pmap.res / 2)
    hit = pmap.is_blocked(pts)
    if not hit.any():
        return []
    edges = np.diff(np.concatenate([[0], hit.astype(np.int8), [0]]))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1
    # The guide path joins free curve points about one knot span before and after the run
    # (EGO joins the free control points around it): a guide between the samples right
    # beside a short run would cut the obstacle's corner and carry no direction.
    free_idx = np.flatnonzero(~hit)
    runs = []
    for a, b in zip(starts, ends, strict=True):
        lo = free_idx[(free_idx < a) & (t[free_idx] <= t[a] - spline.ts)]
        hi = free_idx[(free_idx > b) & (t[free_idx] >= t[b] + spline.ts)]
        ia = lo[-1] if len(lo) else (free_idx[free_idx < a][0] if np.any(free_idx < a) else a)
        ib = hi[0] if len(hi) else (free_idx[free_idx > b][-1] if np.any(free_idx > b) else b)
        runs.append(
            CollisionRun(t=t[a : b + 1], points=pts[a : b + 1], before=pts[ia], after=pts[ib])
        )
    return runs


def _representatives(
    run: CollisionRun, spline: UniformBspline
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One colliding sample per spline segment: (segments, points X, unit tangents)."""
    seg = np.minimum((run.t / spline.ts).astype(np.int64), spline.num_segments - 1)
    uniq, first, counts = np.unique(seg, return_index=True, return_counts=True)
    mid = first + counts // 2
    X = run.points[mid]
    tan = spline.evaluate(run.t[mid], derivative=1)
    norm = np.linalg.norm(tan, axis=1)
    chord = run.after - run.before
    fallback = chord / max(np.linalg.norm(chord), 1e-12)
    tan = np.where(norm[:, None] > 1e-9, tan / np.maximum(norm, 1e-12)[:, None], fallback)
    return uniq, X, tan


def is_known(run: CollisionRun, spline: UniformBspline, pairs: PairSet, radius: float) -> bool:
    """Whether a point of the run is behind (d < 0) a nearby pair of its segment's points.

    ``radius`` bounds how far from p a pair's plane still describes that obstacle: without
    it the half-space of one pillar "explains" a collision with the next one.
    """
    if len(pairs) == 0:
        return False
    seg, X, _ = _representatives(run, spline)
    # pairs of control points s..s+3 apply to segment s
    rel = pairs.idx[None, :] - seg[:, None]
    mine = (rel >= 0) & (rel <= 3)
    diff = X[:, None, :] - pairs.p[None, :, :]
    d = np.einsum("kmd,md->km", diff, pairs.v)
    near = np.einsum("kmd,kmd->km", diff, diff) <= radius**2
    return bool(np.any(mine & near & (d < 0)))


def _plane_cuts(X: np.ndarray, n: np.ndarray, guide: np.ndarray) -> np.ndarray:
    """For each point X_k, the point where its normal plane cuts the guide polyline nearest X_k.

    Falls back to the guide vertex nearest the plane when the plane misses the polyline.
    """
    s = np.einsum("kgd,kd->kg", guide[None, :, :] - X[:, None, :], n)  # (k, g)
    s0, s1 = s[:, :-1], s[:, 1:]
    cross = (s0 * s1 <= 0) & (s0 != s1)
    denom = np.where(cross, s0 - s1, 1.0)
    lam = np.clip(np.where(cross, s0 / denom, 0.0), 0.0, 1.0)
    seg_vec = guide[1:] - guide[:-1]
    P = guide[None, :-1, :] + lam[:, :, None] * seg_vec[None, :, :]  # (k, g-1, 3)
    dist = np.linalg.norm(P - X[:, None, :], axis=2)
    dist = np.where(cross, dist, np.inf)
    best = np.argmin(dist, axis=1)
    cut = P[np.arange(len(X)), best]
    missed = ~np.isfinite(dist[np.arange(len(X)), best])
    if missed.any():
        nearest = np.argmin(np.abs(s[missed]), axis=1)
        cut[missed] = guide[nearest]
    return cut


def make_pairs(
    run: CollisionRun, spline: UniformBspline, pmap: PlanningMap, config: PlanConfig
) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """{p, v} pairs (control-point idx, p, v) for one run, or None when no guide path exists."""
    search = pmap.lattice
    a, b = pmap.index_of(run.before), pmap.index_of(run.after)
    if not (search.is_free(a) and search.is_free(b)):
        return None
    cells, _ = search.search(a, b, max_expansions=config.guide_max_expansions)
    if cells is None:
        return None
    # Line-of-sight pruning turns the lattice staircase into straight legs, so the plane
    # cut I (and the push direction v) does not jitter with the cell steps.
    guide = shortcut_path(
        pmap,
        np.vstack([run.before, pmap.center_of(cells), run.after]),
        config.shortcut_window,
    )
    seg, X, tan = _representatives(run, spline)
    cut = _plane_cuts(X, tan, guide)
    out = cut - X
    length = np.linalg.norm(out, axis=1)
    ok = length > 1e-6
    if not ok.any():
        return None
    seg, X, cut, length = seg[ok], X[ok], cut[ok], length[ok]
    v = out[ok] / length[:, None]
    # March from I towards X in half-cell steps; p = last free sample before the obstacle.
    step = pmap.res / 2
    m = int(np.ceil(length.max() / step)) + 1
    frac = np.minimum(np.arange(m + 1)[None, :] * step / length[:, None], 1.0)  # (k, m+1)
    march = cut[:, None, :] + frac[:, :, None] * (X - cut)[:, None, :]
    blocked = pmap.is_blocked(march.reshape(-1, 3)).reshape(march.shape[:2])
    first = np.argmax(blocked, axis=1)
    has = np.any(blocked, axis=1, keepdims=True)
    p = march[np.arange(len(X)), np.maximum(first - 1, 0)]
    p = np.where(has, p, X)
    # Attach pairs to the optimisable control points of each segment (s..s+3), one pair per
    # control point and run: the segment centred nearest it. Without this, a point near a
    # long run holds up to four near-copies of one obstacle while the wall opposite holds
    # one, and the optimiser balances the vehicle against the weaker side.
    n = len(spline.control_points)
    idx = seg[:, None] + np.arange(4)[None, :]
    rows = np.repeat(np.arange(len(seg)), 4).reshape(-1, 4)
    keep = (idx >= 3) & (idx <= n - 4)
    idx, rows = idx[keep], rows[keep]
    if len(idx) == 0:
        return None
    priority = np.abs(seg[rows] + 1.5 - idx)
    order = np.lexsort((priority, idx))
    _, first = np.unique(idx[order], return_index=True)
    pick = order[first]
    return idx[pick], p[rows[pick]], v[rows[pick]]
