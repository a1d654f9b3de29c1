"""The rebound optimisation: L-BFGS on λ1·J_s + λ2·J_c + λ3·J_d, re-checked after each solve.

After each solve the curve is re-checked; new obstacles get {p, v} pairs (rebound) and a
known obstacle still hit doubles λ2 (EGO-Planner's restart rule). With a distance field
(the ESDF baseline) J_c reads it instead of pairs.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from luojia_map.plan import costs
from luojia_map.plan.bspline import UniformBspline
from luojia_map.plan.config import PlanConfig
from luojia_map.plan.costs import DistanceField, PairSet
from luojia_map.plan.gridmap import PlanningMap
from luojia_map.plan.lbfgs import minimize_lbfgs
from luojia_map.plan.rebound import CollisionRun, collision_runs, is_known, make_pairs

#: watch(spline) -> the new collision runs of a solve's iterate (empty: carry on)
Watch = Callable[[UniformBspline], list[CollisionRun]]


@dataclass
class Objective:
    """λ1·J_s + λ2·J_c + λ3·J_d over the inner control points (ends fixed: rest states)."""

    Q0: np.ndarray
    ts: float
    cfg: PlanConfig
    lambda_c: float
    pairs: PairSet | None = None
    field_: DistanceField | None = None

    def full(self, Q: np.ndarray) -> tuple[float, np.ndarray]:
        cfg = self.cfg
        fs, gs = costs.smoothness(Q)
        fd, gd = costs.feasibility(
            Q, self.ts, cfg.max_vel, cfg.max_acc, cfg.max_jerk, cfg.feasibility_weights
        )
        if self.field_ is not None:
            fc, gc = costs.esdf_collision(Q, self.field_, cfg.clearance)
        elif self.pairs is not None:
            fc, gc = costs.pair_collision(Q, self.pairs, cfg.clearance)
        else:
            fc, gc = 0.0, np.zeros_like(Q)
        f = cfg.lambda_smooth * fs + self.lambda_c * fc + cfg.lambda_feasibility * fd
        g = cfg.lambda_smooth * gs + self.lambda_c * gc + cfg.lambda_feasibility * gd
        return f, g

    def __call__(self, x: np.ndarray) -> tuple[float, np.ndarray]:
        Q = self.Q0.copy()
        Q[3:-3] = x.reshape(-1, 3)
        f, g = self.full(Q)
        return f, g[3:-3].ravel()


def _solve(obj: Objective, watch: Watch | None) -> tuple[np.ndarray, int, list[CollisionRun]]:
    """L-BFGS on the inner control points.

    ``watch`` is called after each iteration past ``rebound_warmup`` (EGO's rebound check
    inside the optimiser): when it reports a new obstacle the solve stops early, before the
    smoothness term drags the curve through that obstacle.
    """
    Q = obj.Q0.copy()
    if len(Q) <= 6:
        return Q, 0, []
    met: list[CollisionRun] = []

    def callback(x: np.ndarray, it: int) -> bool:
        if watch is None or it <= obj.cfg.rebound_warmup:
            return False
        Qi = obj.Q0.copy()
        Qi[3:-3] = x.reshape(-1, 3)
        met.extend(watch(UniformBspline(Qi, obj.ts)))
        return bool(met)

    cfg = obj.cfg
    res = minimize_lbfgs(
        obj,
        Q[3:-3].ravel(),
        memory=cfg.lbfgs_memory,
        max_iter=cfg.lbfgs_max_iter,
        gtol=cfg.lbfgs_gtol,
        ftol=cfg.lbfgs_ftol,
        callback=callback,
    )
    Q[3:-3] = res.x.reshape(-1, 3)
    return Q, res.nit, met


@dataclass
class Attempt:
    """One optimisation's outcome: the curve, whether it clears the inflated obstacles."""

    spline: UniformBspline
    clear: bool
    iterations: int = 0
    rebounds: int = 0
    pairs: int = 0
    doublings: int = 0
    name: str = ""  # which stage of the planner made it (PlanResult.attempt)


def optimise(
    spline: UniformBspline, pmap: PlanningMap, cfg: PlanConfig, field_: DistanceField | None
) -> Attempt:
    """The rebound loop: solve, re-check, add pairs for new obstacles or raise λ2, repeat."""
    pairs = PairSet()
    lam = cfg.lambda_collision
    known_radius = max(cfg.control_points_distance, cfg.clearance + cfg.inflate, 3 * pmap.res)
    out = Attempt(spline=spline, clear=False)

    def new_runs(sp: UniformBspline) -> list[CollisionRun]:
        return [r for r in collision_runs(sp, pmap) if not is_known(r, sp, pairs, known_radius)]

    def add_pairs(runs: list[CollisionRun], sp: UniformBspline) -> bool:
        made_any = False
        for run in runs:
            made = make_pairs(run, sp, pmap, cfg)
            if made is not None:
                pairs.add(*made)
                made_any = True
        return made_any

    if field_ is None:
        add_pairs(collision_runs(spline, pmap), spline)
    watch: Watch | None = new_runs if field_ is None else None
    rounds = cfg.max_rebounds + cfg.max_lambda_doublings + 1
    for _ in range(rounds):
        obj = Objective(spline.control_points, spline.ts, cfg, lam, pairs, field_)
        Q, nit, met = _solve(obj, watch)
        out.iterations += nit
        spline = UniformBspline(Q, spline.ts)
        out.spline = spline
        if met:  # stopped early at a new obstacle
            if add_pairs(met, spline) and out.rebounds < cfg.max_rebounds:
                out.rebounds += 1
                continue
            watch = None  # no guide path there: let the solve run to its end
            continue
        runs = collision_runs(spline, pmap)
        if not runs:
            out.clear = True
            break
        new = field_ is None and add_pairs(
            [r for r in runs if not is_known(r, spline, pairs, known_radius)], spline
        )
        if new and out.rebounds < cfg.max_rebounds:
            out.rebounds += 1
            continue
        if out.doublings >= cfg.max_lambda_doublings:
            break
        lam *= 2.0
        out.doublings += 1
    out.pairs = len(pairs)
    return out
