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
    pos_cov: np.ndarray | None = None,
    gate: float = 0.0,
    align_min: float = 0.0,
    axis_points: float = 0.0,
    weak_points: float = 0.0,
) -> tuple:
    """The compiled ``accumulate``: HᵀWH, HᵀWr, the residual count, Σ 1/(1 + (r/c)²) and what
    the scan saw along each eigen-direction (directions, information, aligned, trust, noisy).

    r = n·(R p_b + p) + d, kept by FAST-LIO2's s-test or within ``gate`` σ of the position
    covariance (σ² = nᵀPn); H row [(p_b × Rᵀn)ᵀ, mᵀ] for the right perturbation R·Exp(δθ),
    m the normal less its components along the noisy directions for the rows that only
    graze them; W = prior × Cauchy(r / max(robust, σ)) × the trust of the directions a row
    faces (see luojia_map.lio.matching).
    """
    r = np.einsum("mi,mi->m", n, pb @ R.T + p) + d
    keep = 1.0 - 0.9 * np.abs(r) / sqrt_range > s_test
    sigma = np.zeros(len(r))
    if pos_cov is not None and len(pos_cov):
        sigma = np.sqrt(np.maximum(np.einsum("mi,ij,mj->m", n, pos_cov, n), 0.0))
        keep |= np.abs(r) < gate * sigma
    pb, n, r, sigma = pb[keep], n[keep], r[keep], sigma[keep]
    w = np.ones(len(r)) if prior is None else prior[keep].astype(float)
    if robust > 0:
        w = w / (1.0 + (r / np.maximum(robust, sigma)) ** 2)
    inliers = float(np.sum(1.0 / (1.0 + (r / inlier_c) ** 2)))
    lam, V = np.zeros(3), np.eye(3)
    aligned, trust, noisy = np.zeros(3), np.ones(3), np.zeros(3, bool)
    m = n.copy()
    if align_min > 0 and len(r):
        lam, vecs = np.linalg.eigh((n * w[:, None]).T @ n)
        V = vecs.T
        a = n @ V.T  # (rows, directions)
        facing = np.abs(a) >= align_min
        aligned = np.sum(np.where(facing, w[:, None] * a * a, 0.0), axis=0)
        noisy = aligned < np.maximum(lam - aligned, weak_points)
        trust = np.where(
            aligned > axis_points, 1.0 - axis_points / np.maximum(aligned, 1e-300), 0.0
        )
        for k in range(3):
            w = np.where(facing[:, k], w * trust[k], w)
            if noisy[k]:
                graze = ~facing[:, k]
                m[graze] -= np.outer(m[graze] @ V[k], V[k])
    H = np.empty((len(r), 6))
    H[:, :3] = np.cross(pb, n @ R)
    H[:, 3:] = m
    Hw = H * w[:, None]
    return Hw.T @ H, Hw.T @ r, len(r), inliers, V, lam, aligned, trust, noisy.astype(float)
