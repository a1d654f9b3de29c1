"""numpy references of the point-to-plane kernels: plane fits and the normal equations."""

from __future__ import annotations

import numpy as np


def eig_sym3(C: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Smallest-eigenvalue unit eigenvector (M, 3) and the eigenvalues (M, 3), ascending.

    Trigonometric eigenvalues (Smith, CACM 4(4), 1961), then the eigenvector as the largest
    cross product of two rows of C − λI (the compiled ``fit_planes`` does the same per row).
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


def fit_planes(nbrs: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Planes through (M, k, 3) neighbour sets: unit normals (M, 3), offsets d (n·x + d = 0),
    the worst neighbour's distance, and λ_mid/λ_max of the scatter (≈ 0: collinear)."""
    c = nbrs.mean(axis=1)
    x = nbrs - c[:, None, :]
    cov = np.einsum("mki,mkj->mij", x, x)
    n, lams = eig_sym3(cov)
    d = -np.einsum("mi,mi->m", n, c)
    dev = np.abs(np.einsum("mki,mi->mk", nbrs, n) + d[:, None]).max(axis=1)
    return n, d, dev, lams[:, 1] / np.maximum(lams[:, 2], 1e-300)


def valid_planes(
    nbrs: np.ndarray, d2: np.ndarray, max_nn_dist2: float, plane_threshold: float, spread: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The compiled ``fit_planes``: rows whose k neighbours are near and planar enough, with
    their normals, offsets and worst neighbour distances (FAST-LIO2's esti_plane test)."""
    idx = np.flatnonzero(d2.max(axis=1) <= max_nn_dist2)
    if len(idx) == 0:
        return idx, np.zeros((0, 3)), np.zeros(0), np.zeros(0)
    n, d, dev, sp = fit_planes(nbrs[idx])
    good = (dev <= plane_threshold) & (sp >= spread)
    return idx[good], n[good], d[good], dev[good]


def accumulate(
    pb: np.ndarray,
    n: np.ndarray,
    d: np.ndarray,
    sqrt_range: np.ndarray,
    prior: np.ndarray | None,
    R: np.ndarray,
    p: np.ndarray,
    s_test: float,
    robust: float,
    inlier_c: float,
) -> tuple[np.ndarray, np.ndarray, int, float]:
    """The compiled ``accumulate``: HᵀWH, HᵀWr, the residual count and Σ 1/(1 + (r/c)²).

    r = n·(R p_b + p) + d, kept by FAST-LIO2's s-test; H row [(p_b × Rᵀn)ᵀ, nᵀ] for the right
    perturbation R·Exp(δθ); W = prior × Cauchy(r / robust) (robust > 0, re-evaluated every
    iteration: IRLS).
    """
    r = np.einsum("mi,mi->m", n, pb @ R.T + p) + d
    good = 1.0 - 0.9 * np.abs(r) / sqrt_range > s_test
    pb, n, r = pb[good], n[good], r[good]
    H = np.empty((len(r), 6))
    H[:, :3] = np.cross(pb, n @ R)
    H[:, 3:] = n
    w = None if prior is None else prior[good]
    if robust > 0:
        wr = 1.0 / (1.0 + (r / robust) ** 2)
        w = wr if w is None else w * wr
    Hw = H if w is None else H * w[:, None]
    return Hw.T @ H, Hw.T @ r, len(r), float(np.sum(1.0 / (1.0 + (r / inlier_c) ** 2)))
