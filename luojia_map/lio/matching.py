"""Point-to-plane measurement model against the thinned map (FAST-LIO2 ``h_share_model``).

Each scan point (IMU frame at scan end) is put in the world with the current iterate, its k
nearest map points are fitted with a plane, and the signed distance is the residual. A
plane is used only if the k-th neighbour is near enough, every neighbour lies within
``plane_threshold`` of it, and the residual passes FAST-LIO2's range-scaled s-test.

The plane normal is the covariance eigenvector of the smallest eigenvalue (total least
squares), computed in closed form for all points at once. FAST-LIO2 solves A·n = −1
instead; both give the same plane, but A·n = −1 is singular for planes through the world
origin, which our origin-at-first-pose world makes common. As in FAST-LIO2, neighbours and
planes are searched only on the first iteration and after an iteration converged; the
iterations in between re-use them (their cost is then a few dot products).
"""

from __future__ import annotations

import numpy as np

from luojia_map import native
from luojia_map.lio.state import NavState
from luojia_map.mapping.voxel_map import VoxelMap


def smallest_eigvec_sym3(C: np.ndarray) -> np.ndarray:
    """Unit eigenvector of the smallest eigenvalue of stacked symmetric 3×3 matrices."""
    return eig_sym3(C)[0]


def eig_sym3(C: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Smallest-eigenvalue unit eigenvector (M, 3) and the eigenvalues (M, 3), ascending.


    Trigonometric eigenvalues (Smith, CACM 4(4), 1961), then the eigenvector as the largest
    cross product of two rows of C − λI; ~10× faster than batched ``eigh`` for 3×3.
    """
    c00, c11, c22 = C[:, 0, 0], C[:, 1, 1], C[:, 2, 2]
    c01, c02, c12 = C[:, 0, 1], C[:, 0, 2], C[:, 1, 2]
    q = (c00 + c11 + c22) / 3.0
    p1 = c01**2 + c02**2 + c12**2
    p2 = (c00 - q) ** 2 + (c11 - q) ** 2 + (c22 - q) ** 2 + 2.0 * p1
    p = np.sqrt(np.maximum(p2 / 6.0, 1e-300))
    b00, b11, b22 = (c00 - q) / p, (c11 - q) / p, (c22 - q) / p
    b01, b02, b12 = c01 / p, c02 / p, c12 / p
    det = (
        b00 * (b11 * b22 - b12 * b12)
        - b01 * (b01 * b22 - b12 * b02)
        + b02 * (b01 * b12 - b11 * b02)
    )
    phi = np.arccos(np.clip(det / 2.0, -1.0, 1.0)) / 3.0
    lam = q + 2.0 * p * np.cos(phi + 2.0 * np.pi / 3.0)
    lam_max = q + 2.0 * p * np.cos(phi)
    lams = np.stack([lam, 3.0 * q - lam - lam_max, lam_max], axis=1)
    r0 = np.stack([c00 - lam, c01, c02], 1)
    r1 = np.stack([c01, c11 - lam, c12], 1)
    r2 = np.stack([c02, c12, c22 - lam], 1)
    cands = np.stack([np.cross(r0, r1), np.cross(r0, r2), np.cross(r1, r2)], 1)
    norms = np.einsum("mki,mki->mk", cands, cands)
    best = np.argmax(norms, axis=1)
    v = cands[np.arange(len(C)), best]
    nv = np.sqrt(norms[np.arange(len(C)), best])
    bad = nv < 1e-300
    v[bad] = (0.0, 0.0, 1.0)
    nv[bad] = 1.0
    return v / nv[:, None], lams


def fit_planes(
    nbrs: np.ndarray, with_spread: bool = False
) -> tuple[np.ndarray, np.ndarray, np.ndarray] | tuple[np.ndarray, ...]:
    """Planes through (M, k, 3) neighbour sets: unit normals (M, 3), offsets d, max |dist|.

    With ``with_spread`` also λ_mid/λ_max of the scatter: near 0 the neighbours are
    (almost) collinear, and the "normal" is then any direction around that line.
    """
    c = nbrs.mean(axis=1)
    x = nbrs - c[:, None, :]
    cov = np.einsum("mki,mkj->mij", x, x)
    n, lams = eig_sym3(cov)
    d = -np.einsum("mi,mi->m", n, c)
    dev = np.abs(np.einsum("mki,mi->mk", nbrs, n) + d[:, None]).max(axis=1)
    if with_spread:
        return n, d, dev, lams[:, 1] / np.maximum(lams[:, 2], 1e-300)
    return n, d, dev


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
        core = native.kernels()
        if core is not None:
            idx, n, d, dev = core.fit_planes(
                nbrs, d2, self.max_nn_dist2, self.plane_threshold, self.min_spread
            )
        else:
            idx, n, d, dev = _valid_planes(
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
    ) -> tuple[np.ndarray, np.ndarray, int, dict]:
        if research or self.searches == 0:
            self.search(x)
        # How many points the plane fits explain (a robust count, Cauchy at the kernel width
        # or the plane threshold): compares two predictions of the same scan.
        c = self.robust if self.robust > 0 else self.plane_threshold
        core = native.kernels()
        if core is not None:
            prior = _EMPTY if self._prior is None else self._prior
            hth, htz, m, inliers = core.accumulate(
                self._pb, self._n, self._d, self._sr, prior, x.R, x.p, self.s_test,
                self.robust, c,
            )  # fmt: skip
        else:
            hth, htz, m, inliers = self._accumulate(x, c)
        # The degeneracy guard lives in the update (ieskf.remove_degenerate): it needs no
        # point data, only these 6×6 sums.
        return hth, htz, int(m), {"raw_hth": hth, "inliers": float(inliers)}

    def _accumulate(self, x: NavState, c: float) -> tuple[np.ndarray, np.ndarray, int, float]:
        """numpy reference of the compiled ``accumulate``: HᵀWH, HᵀWr, count, inliers."""
        pb, n = self._pb, self._n
        r = np.einsum("mi,mi->m", n, pb @ x.R.T + x.p) + self._d
        good = 1.0 - 0.9 * np.abs(r) / self._sr > self.s_test
        pb, n, r = pb[good], n[good], r[good]
        # H row = [ (p_I × Rᵀn)ᵀ , nᵀ ] for the right perturbation R·Exp(δθ).
        H = np.empty((len(r), 6))
        H[:, :3] = np.cross(pb, n @ x.R)
        H[:, 3:] = n
        w = None if self._prior is None else self._prior[good]
        if self.robust > 0:
            # Cauchy weights, re-evaluated every iteration (IRLS): points straddling an edge
            # or a thin object count less, inliers (|r| ≪ c) keep weight ≈ 1.
            wr = 1.0 / (1.0 + (r / self.robust) ** 2)
            w = wr if w is None else w * wr
        if w is not None:
            Hw = H * w[:, None]
            hth, htz = Hw.T @ H, Hw.T @ r
        else:
            hth, htz = H.T @ H, H.T @ r
        return hth, htz, len(r), float(np.sum(1.0 / (1.0 + (r / c) ** 2)))


def _valid_planes(
    nbrs: np.ndarray, d2: np.ndarray, max_nn_dist2: float, plane_threshold: float, spread: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """numpy reference of the compiled ``fit_planes``: rows whose k neighbours are near and
    planar enough, with their normals, offsets and worst neighbour distances."""
    idx = np.flatnonzero(d2.max(axis=1) <= max_nn_dist2)
    if len(idx) == 0:
        return idx, np.zeros((0, 3)), np.zeros(0), np.zeros(0)
    n, d, dev, sp = fit_planes(nbrs[idx], with_spread=True)
    good = (dev <= plane_threshold) & (sp >= spread)
    return idx[good], n[good], d[good], dev[good]
