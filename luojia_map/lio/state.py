"""The navigation state on its manifold SO(3) × R¹⁵ and the ⊞/⊟ operators.

Following Xu et al., "FAST-LIO2: Fast Direct LiDAR-Inertial Odometry", IEEE T-RO 38(4), 2022
(§IV-A), the filter works on an error state δx whose rotation part is a *right* (body-frame)
perturbation, R = R̂·Exp(δθ). The error-state order is fixed so that a LiDAR measurement
touches only the first six columns (rotation, position), which keeps the update cheap:

    δx = [δθ (0:3), δp (3:6), δv (6:9), δb_g (9:12), δb_a (12:15), δg (15:18)]

Gravity is a free 3-vector with a tight prior (FAST-LIO2 uses S²; a 3-vector is simpler and
the magnitude is pinned by the rest initialisation).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from luojia_map.geometry import so3_exp, so3_log

DIM = 18
ROT, POS, VEL, BG, BA, GRAV = (slice(0, 3), slice(3, 6), slice(6, 9), slice(9, 12),
                               slice(12, 15), slice(15, 18))  # fmt: skip


@dataclass
class NavState:
    """IMU body pose in the world frame plus velocity, IMU biases and gravity (all SI)."""

    R: np.ndarray = field(default_factory=lambda: np.eye(3))
    p: np.ndarray = field(default_factory=lambda: np.zeros(3))
    v: np.ndarray = field(default_factory=lambda: np.zeros(3))
    bg: np.ndarray = field(default_factory=lambda: np.zeros(3))
    ba: np.ndarray = field(default_factory=lambda: np.zeros(3))
    g: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, -9.80665]))

    def copy(self) -> NavState:
        return NavState(
            self.R.copy(), self.p.copy(), self.v.copy(), self.bg.copy(), self.ba.copy(),
            self.g.copy(),
        )  # fmt: skip


def boxplus(x: NavState, dx: np.ndarray) -> NavState:
    """x ⊞ δx: rotate on the right by Exp(δθ), add the Euclidean parts."""
    dx = np.asarray(dx, dtype=float)
    out = NavState(
        R=x.R @ so3_exp(dx[ROT]),
        p=x.p + dx[POS],
        v=x.v + dx[VEL],
        bg=x.bg + dx[BG],
        ba=x.ba + dx[BA],
        g=x.g + dx[GRAV],
    )
    return out


def boxminus(x: NavState, y: NavState) -> np.ndarray:
    """x ⊟ y: the δx with y ⊞ δx = x (rotation part Log(Rᵧᵀ Rₓ))."""
    out = np.empty(DIM)
    out[ROT] = so3_log(y.R.T @ x.R)
    out[POS] = x.p - y.p
    out[VEL] = x.v - y.v
    out[BG] = x.bg - y.bg
    out[BA] = x.ba - y.ba
    out[GRAV] = x.g - y.g
    return out
