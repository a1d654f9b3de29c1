"""A small L-BFGS (two-loop recursion, Armijo backtracking) for the trajectory problem.

Why not ``scipy.optimize.minimize(method="L-BFGS-B")``: measured on this 2-core machine
under load, its ``setulb`` step cost 0.2-2.6 ms per evaluation for 100-400 variables with
OpenBLAS's default threads (0.04-0.1 ms with one thread), i.e. it dominated planning time,
and a library cannot pin BLAS threads for its caller. This loop does a few dozen numpy
vector operations per iteration, and a ``callback`` may stop it between iterations (EGO's
rebound check), like EGO-Planner's own ``lbfgs.hpp`` (memory 16).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np


@dataclass
class LbfgsResult:
    """Where a solve ended and why."""

    x: np.ndarray
    fun: float
    nit: int
    nfev: int
    stopped: bool  # the callback asked to stop
    converged: bool


def minimize_lbfgs(
    fun: Callable[[np.ndarray], tuple[float, np.ndarray]],
    x0: np.ndarray,
    *,
    memory: int,
    max_iter: int,
    gtol: float,
    ftol: float,
    callback: Callable[[np.ndarray, int], bool] | None = None,
) -> LbfgsResult:
    """Minimise a smooth ``fun(x) -> (f, grad)``, keeping ``memory`` correction pairs.

    Stops when max|grad| < gtol·max(1, max|x|) (EGO's relative g-epsilon), when an
    iteration lowers f by less than ftol·max(|f|, 1), after ``max_iter`` iterations, or when
    ``callback(x, iteration)`` returns True.
    """
    x = np.asarray(x0, float).copy()
    f, g = fun(x)
    nfev = 1
    S: list[np.ndarray] = []
    Y: list[np.ndarray] = []
    rho: list[float] = []
    it = 0
    converged = stopped = False
    while it < max_iter:
        if np.abs(g).max() < gtol * max(1.0, np.abs(x).max()):
            converged = True
            break
        # two-loop recursion: d = -H g
        q = g.copy()
        alpha = []
        for s, y, r in zip(reversed(S), reversed(Y), reversed(rho), strict=True):
            a = r * float(s @ q)
            alpha.append(a)
            q -= a * y
        if S:
            q *= float(S[-1] @ Y[-1]) / float(Y[-1] @ Y[-1])
        else:
            q /= max(np.linalg.norm(g), 1e-12)  # first step: unit length
        for s, y, r, a in zip(S, Y, rho, reversed(alpha), strict=True):
            b = r * float(y @ q)
            q += (a - b) * s
        d = -q
        slope = float(g @ d)
        if slope >= 0:  # not a descent direction: restart from steepest descent
            S.clear()
            Y.clear()
            rho.clear()
            d = -g / max(np.linalg.norm(g), 1e-12)
            slope = float(g @ d)
        step = 1.0
        for _ in range(40):
            xn = x + step * d
            fn, gn = fun(xn)
            nfev += 1
            if fn <= f + 1e-4 * step * slope:
                break
            step *= 0.5
        else:
            converged = True  # no decrease possible along d: at numerical precision
            break
        s_vec, y_vec = xn - x, gn - g
        sy = float(s_vec @ y_vec)
        if sy > 1e-12 * float(y_vec @ y_vec):
            S.append(s_vec)
            Y.append(y_vec)
            rho.append(1.0 / sy)
            if len(S) > memory:
                del S[0], Y[0], rho[0]
        decrease = f - fn
        x, f, g = xn, fn, gn
        it += 1
        if callback is not None and callback(x, it):
            stopped = True
            break
        if decrease < ftol * max(abs(f), 1.0):
            converged = True
            break
    return LbfgsResult(x=x, fun=float(f), nit=it, nfev=nfev, stopped=stopped, converged=converged)
