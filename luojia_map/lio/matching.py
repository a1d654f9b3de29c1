"""Point-to-plane measurement model against the thinned map (FAST-LIO2 ``h_share_model``).

Each scan point (IMU frame at scan end) is put in the world with the current iterate, its k
nearest map points are fitted with a plane, and the signed distance is the residual. A
plane is used only if the k-th neighbour is near enough, every neighbour lies within
``plane_threshold`` of it, and the residual passes FAST-LIO2's range-scaled s-test.

The plane normal is the covariance eigenvector of the smallest eigenvalue (total least
squares), in closed form per plane in the compiled ``fit_planes``. FAST-LIO2 solves
A·n = −1 instead; both give the same plane, but A·n = −1 is singular for planes through the
world origin, which our origin-at-first-pose world makes common. The 6×6 normal equations
of each iteration are one compiled pass too (``accumulate``). As in FAST-LIO2, neighbours
and planes are searched only on the first iteration and after an iteration converged; the
iterations in between re-use them (their cost is then a few dot products).

What a scan cannot see (the degeneracy guard). In a plain gallery the walls, floor and roof
fix everything but the position along the axis u. Their fitted normals still lean a few
degrees along u at random (five noisy neighbours per plane), and thousands of them add up to
a fake information Σ w (n·u)² that, with the residuals' noise, drags the pose along u and
makes the filter sure of it. The kernel splits the information of each eigen-direction u of
the position block into what comes from planes that face u (|n·u| ≥ ``align_min``, the far
end wall) and what comes from planes that only graze it. Where the grazing part is the
larger, the grazing rows lose their component along u and the facing rows keep the weight
max(0, 1 − ``axis_points``/A): 300 points on a wall 35 m ahead count nearly in full, three
stray planes not at all. Unlike a yes/no threshold on λmin per residual (Zhang, Kaess &
Singh, ICRA 2016), a far wall seen beside thousands of side-wall points keeps its say; like
X-ICP's localizability (Tuna et al., T-RO 2023) it judges each direction by the normals that
point along it. The update (ieskf) then caps such a scan's information at the map's own
precision, and nothing else is remapped: position, velocity and biases follow the IMU along
u, and P grows there as the IMU model says.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from luojia_map.lio.state import NavState
from luojia_map.mapping.voxel_map import VoxelMap
from luojia_map.native import core

_EMPTY = np.zeros(0)


@dataclass(frozen=True)
class Visibility:
    """What the scan saw along each eigen-direction of its position information (last call).

    ``directions`` rows are world unit vectors, weakest first; ``information`` are the
    eigenvalues of Σ w n nᵀ, ``aligned`` the part from planes that face each direction,
    ``trust`` the weight its facing rows kept, and ``noisy`` whether the rest was mostly
    plane-fit noise (then taken out).
    """

    directions: np.ndarray  # (3, 3)
    information: np.ndarray  # (3,)
    aligned: np.ndarray  # (3,)
    trust: np.ndarray  # (3,)
    noisy: np.ndarray  # (3,) bool

    @property
    def degenerate(self) -> bool:
        """Some weak direction kept less than half its facing rows' weight: the scan could not
        see along it on its own (a plain gallery's axis), beyond a small scan's sparsity."""
        return bool(np.any(self.noisy & (self.trust < 0.5)))


@dataclass(frozen=True)
class Guard:
    """The degeneracy guard's settings (``estimator.alignment_min``, ``axis_points``,
    ``weak_points``), and
    the gate: residuals within ``gate`` predicted σ of the prior position covariance count."""

    align_min: float
    axis_points: float
    weak_points: float
    pos_cov: np.ndarray | None  # (3, 3) prior position covariance, or None: no gate
    gate: float


class PointToPlane:
    """Callable measurement for :func:`luojia_map.lio.ieskf.iterated_update`."""

    def __init__(
        self,
        vmap: VoxelMap,
        points: np.ndarray,
        ranges: np.ndarray,
        k: int = 5,
        max_nn_dist2: float = 5.0,
        plane_threshold: float = 0.1,
        s_test: float = 0.9,
        robust: float = 0.0,
        min_spread: float = 0.0,
        weights: np.ndarray | None = None,
        plane_sigma: float = 0.0,
        guard: Guard | None = None,
    ):
        self.map = vmap
        self.points = points
        self.sqrt_range = np.sqrt(np.maximum(ranges, 1e-6))
        self.k = k
        self.max_nn_dist2 = max_nn_dist2
        self.plane_threshold = plane_threshold
        self.s_test = s_test
        self.robust = robust
        self.min_spread = min_spread
        self.weights = weights  # prior per-point weights (mean 1), e.g. raw points per voxel
        self.plane_sigma = plane_sigma
        self.guard = guard
        self.visibility: Visibility | None = None  # of the last call
        self.searches = 0
        self._idx = np.zeros(0, np.int64)
        self._n = np.zeros((0, 3))
        self._d = np.zeros(0)
        self._pb = np.zeros((0, 3))
        self._sr = np.zeros(0)
        self._prior: np.ndarray | None = None

    def search(self, x: NavState) -> None:
        """Find neighbours and fit planes at the iterate ``x`` (cached for later iterations)."""
        pw = self.points @ x.R.T + x.p
        nbrs, d2 = self.map.knn(pw, self.k, self.max_nn_dist2)
        idx, n, d, dev = core.fit_planes(
            nbrs, d2, self.max_nn_dist2, self.plane_threshold, self.min_spread
        )
        self._idx, self._n, self._d = idx, n, d
        # Gathered once per search: the iterations in between only re-evaluate residuals.
        self._pb = self.points[idx]
        self._sr = self.sqrt_range[idx]
        prior = None if self.weights is None else self.weights[idx]
        if self.plane_sigma > 0:
            # plane-quality weight: neighbours spread off their plane (an edge, a curved
            # patch) make a less trustworthy plane
            wq = 1.0 / (1.0 + (dev / self.plane_sigma) ** 2)
            prior = wq if prior is None else prior * wq
        self._prior = prior
        self.searches += 1

    def __call__(
        self, x: NavState, research: bool = True
    ) -> tuple[np.ndarray, np.ndarray, int, dict[str, Any]]:
        if research or self.searches == 0:
            self.search(x)
        # How many points the plane fits explain (a robust count, Cauchy at the kernel width
        # or the plane threshold): compares two predictions of the same scan.
        c = self.robust if self.robust > 0 else self.plane_threshold
        prior = _EMPTY if self._prior is None else self._prior
        g = self.guard
        pos_cov = _EMPTY if g is None or g.pos_cov is None else g.pos_cov
        hth, htz, m, inliers, dirs, lam, aligned, trust, noisy = core.accumulate(
            self._pb, self._n, self._d, self._sr, prior, x.R, x.p, self.s_test, self.robust, c,
            pos_cov, 0.0 if g is None else g.gate, 0.0 if g is None else g.align_min,
            0.0 if g is None else g.axis_points, 0.0 if g is None else g.weak_points,
        )  # fmt: skip
        self.visibility = Visibility(dirs, lam, aligned, trust, noisy > 0.5)
        info = {"inliers": float(inliers), "degenerate": self.visibility.degenerate}
        return hth, htz, int(m), info
