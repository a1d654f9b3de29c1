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
"""

from __future__ import annotations

from typing import Any

import numpy as np

from luojia_map.lio.state import NavState
from luojia_map.mapping.voxel_map import VoxelMap
from luojia_map.native import core

_EMPTY = np.zeros(0)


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
        hth, htz, m, inliers = core.accumulate(
            self._pb, self._n, self._d, self._sr, prior, x.R, x.p, self.s_test, self.robust, c
        )
        # The degeneracy guard lives in the update (ieskf.remove_degenerate): it needs no
        # point data, only these 6×6 sums.
        return hth, htz, int(m), {"raw_hth": hth, "inliers": float(inliers)}
