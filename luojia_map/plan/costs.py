"""Cost terms of the trajectory optimisation, each returning (value, gradient w.r.t. Q).

Paper (LUOJIA Explorer) Eq. 2: J = J_s + J_d + J_c, weighted λ1, λ3, λ2 as in EGO-Planner:
- Eq. 3, smoothness: Σ‖A_i‖² + Σ‖J_i‖² on control-point second and third differences
  (geometric, no ts scaling, as EGO's code does: ts is fixed while optimising);
- Eq. 4, feasibility: Σ w_v F(V_i) + w_a F(A_i) + w_j F(J_i) on the derivative control
  points (divided by ts^k), F(x) = (‖x‖ - x_max)² beyond the limit, 0 inside: quadratic and
  continuously differentiable; ω_k = ts^(2k) so each excess counts in metres. Norms, not
  per-axis values, because the convex hull of the derivative control points then bounds the
  curve's speed itself;
- Eq. 5, collision: Σ_i Σ_j j_c(s_f - (Q_i - p_ij)·v_ij) over {p, v} pairs, with EGO's
  j_c = c³ for 0 < c ≤ s_f and 3 s_f c² - 3 s_f² c + s_f³ beyond (C² at the joins).
The ESDF baseline replaces the pair distance by a trilinearly interpolated signed distance.
Everything is vectorised over control points; the gradients are analytic.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from luojia_map.plan.bspline import differences, differences_adjoint


def smoothness(Q: np.ndarray) -> tuple[float, np.ndarray]:
    """Eq. 3: squared control-point acceleration plus jerk."""
    n = len(Q)
    A = differences(Q, 2)
    J = differences(Q, 3)
    value = float(np.sum(A * A) + np.sum(J * J))
    grad = differences_adjoint(2.0 * A, 2, n) + differences_adjoint(2.0 * J, 3, n)
    return value, grad


def limit_penalty(X: np.ndarray, limit: float) -> tuple[float, np.ndarray]:
    """F of Eq. 4 summed over rows: (‖x‖ - limit)² where ‖x‖ > limit; gradient w.r.t. X."""
    norm = np.linalg.norm(X, axis=1)
    excess = norm - limit
    over = excess > 0
    value = float(np.sum(excess[over] ** 2))
    scale = np.zeros_like(norm)
    scale[over] = 2.0 * excess[over] / norm[over]
    return value, scale[:, None] * X


def feasibility(
    Q: np.ndarray,
    ts: float,
    max_vel: float,
    max_acc: float,
    max_jerk: float,
    weights: tuple[float, float, float] = (1.0, 1.0, 1.0),
) -> tuple[float, np.ndarray]:
    """Eq. 4 on velocity, acceleration and jerk control points."""
    n = len(Q)
    value = 0.0
    grad = np.zeros_like(Q)
    for order, limit, w in zip((1, 2, 3), (max_vel, max_acc, max_jerk), weights, strict=True):
        if w == 0:
            continue
        scale = ts**order
        # ω_k = ts^(2k): the excess is measured in metres of control-point difference,
        # the unit of J_s and J_c, so no term is 1/ts⁶ stiffer than the others.
        f, dX = limit_penalty(differences(Q, order) / scale, limit)
        value += w * scale**2 * f
        grad += w * scale * differences_adjoint(dX, order, n)
    return value, grad


def jc(c: np.ndarray, sf: float) -> tuple[np.ndarray, np.ndarray]:
    """EGO's collision penalty of the violation c = s_f - d, and its derivative dj/dc."""
    c = np.asarray(c, float)
    val = np.zeros_like(c)
    der = np.zeros_like(c)
    mid = (c > 0) & (c <= sf)
    far = c > sf
    val[mid] = c[mid] ** 3
    der[mid] = 3.0 * c[mid] ** 2
    val[far] = 3.0 * sf * c[far] ** 2 - 3.0 * sf**2 * c[far] + sf**3
    der[far] = 6.0 * sf * c[far] - 3.0 * sf**2
    return val, der


@dataclass
class PairSet:
    """{p, v} pairs: control-point index, obstacle-surface point p, unit push direction v."""

    idx: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    p: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    v: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))

    def __len__(self) -> int:
        return len(self.idx)

    def add(self, idx: np.ndarray, p: np.ndarray, v: np.ndarray) -> None:
        self.idx = np.concatenate([self.idx, np.asarray(idx, np.int64)])
        self.p = np.vstack([self.p, np.asarray(p, float).reshape(-1, 3)])
        self.v = np.vstack([self.v, np.asarray(v, float).reshape(-1, 3)])


def pair_collision(Q: np.ndarray, pairs: PairSet, sf: float) -> tuple[float, np.ndarray]:
    """Eq. 5: Σ j_c(s_f - (Q_i - p_ij)·v_ij), the ESDF-free collision term."""
    grad = np.zeros_like(Q)
    if len(pairs) == 0:
        return 0.0, grad
    d = np.einsum("md,md->m", Q[pairs.idx] - pairs.p, pairs.v)
    val, der = jc(sf - d, sf)
    np.add.at(grad, pairs.idx, -der[:, None] * pairs.v)
    return float(val.sum()), grad


@dataclass
class DistanceField:
    """A signed distance sampled at cell centres, with trilinear value and gradient."""

    values: np.ndarray  # (nx, ny, nz) metres
    origin: np.ndarray  # world corner of cell (0, 0, 0)
    res: float

    def query(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Distance (n,) and its gradient (n, 3) at world points (clamped to the field)."""
        shape = np.array(self.values.shape)
        x = (np.asarray(points, float) - self.origin) / self.res - 0.5
        hi = shape - 1
        xc = np.clip(x, 0.0, hi)
        i0 = np.minimum(np.floor(xc).astype(np.int64), np.maximum(hi - 1, 0))
        f = xc - i0
        i1 = np.minimum(i0 + 1, hi)
        F = self.values
        c = {}
        for a in (0, 1):
            for b in (0, 1):
                for e in (0, 1):
                    ix = (i1 if a else i0)[:, 0]
                    iy = (i1 if b else i0)[:, 1]
                    iz = (i1 if e else i0)[:, 2]
                    c[a, b, e] = F[ix, iy, iz]
        fx, fy, fz = f[:, 0], f[:, 1], f[:, 2]
        c00 = c[0, 0, 0] * (1 - fx) + c[1, 0, 0] * fx
        c01 = c[0, 0, 1] * (1 - fx) + c[1, 0, 1] * fx
        c10 = c[0, 1, 0] * (1 - fx) + c[1, 1, 0] * fx
        c11 = c[0, 1, 1] * (1 - fx) + c[1, 1, 1] * fx
        c0 = c00 * (1 - fy) + c10 * fy
        c1 = c01 * (1 - fy) + c11 * fy
        value = c0 * (1 - fz) + c1 * fz
        dx00 = c[1, 0, 0] - c[0, 0, 0]
        dx01 = c[1, 0, 1] - c[0, 0, 1]
        dx10 = c[1, 1, 0] - c[0, 1, 0]
        dx11 = c[1, 1, 1] - c[0, 1, 1]
        gx = (dx00 * (1 - fy) + dx10 * fy) * (1 - fz) + (dx01 * (1 - fy) + dx11 * fy) * fz
        gy = (c10 - c00) * (1 - fz) + (c11 - c01) * fz
        gz = c1 - c0
        grad = np.stack([gx, gy, gz], axis=1) / self.res
        # Clamped axes have no slope: the field is constant beyond its edge.
        grad[(x < 0) | (x > hi)] = 0.0
        return value, grad


def esdf_collision(Q: np.ndarray, field_: DistanceField, sf: float) -> tuple[float, np.ndarray]:
    """The ESDF baseline: Σ j_c(s_f - d(Q_i)) with d the interpolated signed distance."""
    d, g = field_.query(Q)
    val, der = jc(sf - d, sf)
    return float(val.sum()), -der[:, None] * g
