"""numpy references of the scan voxel filter and of the thinned map's table and k-NN."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from luojia_map.mapping.voxel_map import voxel_keys


def voxel_downsample(
    points: np.ndarray, voxel: float, values: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:
    """The compiled ``voxel_centroids``: centroid (and mean value) of every occupied voxel,
    in ascending key order, and the points per voxel."""
    keys = voxel_keys(points, voxel)
    _, inv, counts = np.unique(keys, return_inverse=True, return_counts=True)
    inv = inv.ravel()
    m = len(counts)
    out = np.stack([np.bincount(inv, weights=points[:, c], minlength=m) for c in range(3)], 1)
    vals = None if values is None else np.bincount(inv, weights=values, minlength=m) / counts
    return out / counts[:, None], vals, counts


def _centre_dist2(points: np.ndarray, voxel: float) -> np.ndarray:
    e = points - (np.floor(points / voxel) + 0.5) * voxel
    return np.einsum("ij,ij->i", e, e)


class VoxelTable:
    """The compiled ``VoxelIndex`` as a sorted-key numpy table, searched by a k-d tree.

    One row per voxel: the point nearest the voxel centre (``mean=False``, FAST-LIO2's rule)
    or the running mean of its observations, count capped at ``mean_cap``.
    """

    def __init__(self, voxel: float) -> None:
        self.voxel = voxel
        self.keys = np.zeros(0, np.int64)  # sorted
        self.points = np.zeros((0, 3))
        self.intensity = np.zeros(0, np.float32)
        self.counts = np.zeros(0, np.int32)

    def __len__(self) -> int:
        return len(self.keys)

    def insert(self, points: np.ndarray, intensity: np.ndarray, mean: bool, mean_cap: int) -> int:
        """Add world points under the thinning rule; returns the number of new voxels."""
        pts = np.asarray(points, dtype=float).reshape(-1, 3)
        inten = np.asarray(intensity, np.float32)
        keys = voxel_keys(pts, self.voxel)
        dist = _centre_dist2(pts, self.voxel)
        # Among new points sharing a voxel keep the one nearest its centre.
        order = np.lexsort((dist, keys))
        keys, pts, inten, dist = keys[order], pts[order], inten[order], dist[order]
        first = np.ones(len(keys), bool)
        first[1:] = keys[1:] != keys[:-1]
        keys, pts, inten, dist = keys[first], pts[first], inten[first], dist[first]
        pos = np.searchsorted(self.keys, keys)
        exists = np.zeros(len(keys), bool)
        inside = pos < len(self.keys)
        exists[inside] = self.keys[pos[inside]] == keys[inside]
        ex = pos[exists]
        if mean:
            c = self.counts[ex].astype(float)
            w = 1.0 / (np.minimum(c, mean_cap - 1) + 1.0)
            self.points[ex] += w[:, None] * (pts[exists] - self.points[ex])
            self.counts[ex] = np.minimum(self.counts[ex] + 1, mean_cap)
        else:
            better = dist[exists] < _centre_dist2(self.points[ex], self.voxel)
            self.points[ex[better]] = pts[exists][better]
            self.intensity[ex[better]] = inten[exists][better]
        new = ~exists
        self.keys = np.insert(self.keys, pos[new], keys[new])
        self.points = np.insert(self.points, pos[new], pts[new], axis=0)
        self.intensity = np.insert(self.intensity, pos[new], inten[new])
        self.counts = np.insert(self.counts, pos[new], np.ones(int(new.sum()), np.int32))
        return int(new.sum())

    def crop(self, centre: np.ndarray, half: float) -> tuple[np.ndarray, np.ndarray]:
        """Remove the points outside the cube |x − centre|∞ ≤ half; returns them."""
        keep = np.all(np.abs(self.points - centre) <= half, axis=1)
        gone = (self.points[~keep], self.intensity[~keep])
        self.keys, self.points = self.keys[keep], self.points[keep]
        self.intensity, self.counts = self.intensity[keep], self.counts[keep]
        return gone

    def table(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Keys, points, intensities and counts, one row per voxel in ascending key order."""
        return self.keys.copy(), self.points.copy(), self.intensity.copy(), self.counts.copy()

    def knn(
        self, query: np.ndarray, k: int, max_d2: float = np.inf
    ) -> tuple[np.ndarray, np.ndarray]:
        """k nearest table points of each query, ascending: (M, k, 3) and (M, k) squared
        distances (infinite where the table has fewer than k points). Exact for every row;
        ``max_d2`` (where the compiled search may stop) is not needed."""
        q = np.asarray(query, dtype=float).reshape(-1, 3)
        m = len(q)
        if len(self.points) == 0:
            return np.zeros((m, k, 3)), np.full((m, k), np.inf)
        d, i = cKDTree(self.points).query(q, k=k)
        d, i = d.reshape(m, k), i.reshape(m, k)
        p = self.points[np.minimum(i, len(self.points) - 1)]
        p[~np.isfinite(d)] = 0.0
        return p, d * d
