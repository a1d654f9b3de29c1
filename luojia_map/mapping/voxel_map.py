"""The local point map: distance-based thinning, fast 5-NN queries, a window that follows the sensor.

Why a voxel map and not an incremental k-d tree: in Python the per-node work of an ikd-Tree
(Cai et al., arXiv 2102.10808) cannot be vectorised, while a *sorted-key* voxel table plus
scipy's C k-d tree can. The map keeps at most one point per thinning voxel, the one nearest
the voxel centre (FAST-LIO2's ``map_incremental`` rule: a new point enters only where no map
point already covers its cell better) or, by default, the running mean of its observations.
Neighbour queries go to two cKDTrees: a large "main" tree rebuilt only when the points added since its build exceed a fraction of it, and a small
"recent" tree over those additions, rebuilt at each insertion; their k-NN are merged. Points
that leave the cube around the sensor move to an archive (kept for ``map.ply`` but never
searched), so the searched map and the time per scan stay bounded on long tunnels.

With the compiled core built (``luojia_map._core``), the whole table and its search move
into its ``VoxelIndex`` (the numpy table and trees stay as the reference): the voxels'
points, intensities and counts in a hash of 2×2×2-voxel cells, updated in place by the same
thinning rule at each insertion and crop, and searched exactly (rings of cells until the
k-th distance is below everything unvisited). It answers what one tree rebuilt on the live
table would, without rebuilds: measured 1.9× (lab) to 3× (cave) faster k-NN per scan than
the trees, and the map stage 0.8–1.6 → 0.13–0.31 ms per scan. The ``*_rebuild`` and
``single_tree_max`` settings then do nothing.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from luojia_map import native
from luojia_map.geometry import sum_sq_rows

_OFFSET = 1 << 20  # voxel index offset so that packed keys are non-negative
_BITS = 21


def voxel_keys(points: np.ndarray, voxel: float) -> np.ndarray:
    """Pack integer voxel coordinates of (N, 3) points into sortable int64 keys."""
    ijk = np.floor(np.asarray(points, dtype=float) / voxel).astype(np.int64) + _OFFSET
    np.clip(ijk, 0, (1 << _BITS) - 1, out=ijk)
    return (ijk[:, 0] << (2 * _BITS)) | (ijk[:, 1] << _BITS) | ijk[:, 2]


def _centre_dist2(points: np.ndarray, voxel: float) -> np.ndarray:
    """Squared distance of points to their voxel centres (summed as the compiled table)."""
    return sum_sq_rows(points - (np.floor(points / voxel) + 0.5) * voxel)


def voxel_downsample(
    points: np.ndarray,
    voxel: float,
    values: np.ndarray | None = None,
    return_counts: bool = False,
) -> tuple[np.ndarray, ...]:
    """Centroid of the points (and mean of ``values``) in each occupied voxel.

    The centroid (not a random point) averages the range noise away, as PCL's VoxelGrid does
    for FAST-LIO2's ``filter_size_surf``. ``return_counts`` adds the points per voxel.
    Voxels come in ascending key order; the compiled kernel (one hash pass) gives the same.
    """
    if len(points) == 0 or voxel <= 0:
        pts = np.asarray(points, dtype=float)
        if return_counts:
            return pts, values, np.ones(len(pts), np.int64)
        return pts, values
    core = native.kernels()
    if core is not None:
        vals_in = np.zeros(0) if values is None else values
        out, vals, counts = core.voxel_centroids(points, voxel, vals_in, values is not None)
        return (out, vals, counts) if return_counts else (out, vals)
    keys = voxel_keys(points, voxel)
    _, inv, counts = np.unique(keys, return_inverse=True, return_counts=True)
    inv = inv.ravel()
    m = len(counts)
    out = np.empty((m, 3))
    for c in range(3):
        out[:, c] = np.bincount(inv, weights=points[:, c], minlength=m) / counts
    vals = None
    if values is not None:
        vals = np.bincount(inv, weights=values, minlength=m) / counts
    if return_counts:
        return out, vals, counts
    return out, vals


def _tree(points: np.ndarray) -> cKDTree:
    """A k-d tree built for frequent rebuilds: sliding-midpoint splits, no node shrinking
    (measured: ~40 % faster builds and ~10 % faster 5-NN queries than the defaults)."""
    return cKDTree(points, balanced_tree=False, compact_nodes=False)


class VoxelMap:
    """Thinned point map with one point per ``voxel`` and merged two-tree k-NN search.

    ``rule`` decides what the voxel's point is: ``"nearest"`` keeps the observation nearest
    the voxel centre (FAST-LIO2); ``"mean"`` keeps the running mean of the observations in
    the voxel (count capped at ``mean_cap``, then an exponential average), which averages the
    range noise down over scans, so planes fitted to map points get sharper with time.
    Maps up to ``single_tree_max`` points simply rebuild one tree per insertion (cheaper
    than querying and merging two). The trees index *keys*; coordinates are looked up in
    the live table at query time, so a point that moved (replacement or averaging) is never
    returned stale.
    """

    def __init__(
        self,
        voxel: float = 0.2,
        window_side: float = 200.0,
        rebuild_fraction: float = 0.15,
        min_rebuild: int = 2000,
        workers: int = 1,
        rule: str = "mean",
        mean_cap: int = 100,
        single_tree_max: int = 15000,
    ):
        if rule not in ("nearest", "mean"):
            raise ValueError(f"unknown map point rule {rule!r}")
        self.voxel = float(voxel)
        self.window_side = float(window_side)
        self.rebuild_fraction = float(rebuild_fraction)
        self.min_rebuild = int(min_rebuild)
        self.workers = int(workers)
        self.rule = rule
        self.mean_cap = int(mean_cap)
        self.single_tree_max = int(single_tree_max)
        self._keys = np.zeros(0, np.int64)  # sorted
        self._points = np.zeros((0, 3))
        self._intensity = np.zeros(0, np.float32)
        self._counts = np.zeros(0, np.int32)
        self._main: cKDTree | None = None
        self._main_pts = np.zeros((0, 3))
        self._main_keys = np.zeros(0, np.int64)
        self._recent: cKDTree | None = None
        self._recent_pts = np.zeros((0, 3))
        self._recent_keys = np.zeros(0, np.int64)
        self._window_center: np.ndarray | None = None
        self._archive_pts: list[np.ndarray] = []
        self._archive_int: list[np.ndarray] = []
        self.rebuilds = 0
        self._fresh = False
        # The compiled table with its exact k-NN, updated in place (no tree rebuilds).
        core = native.kernels()
        self._index = core.VoxelIndex(self.voxel) if core is not None else None
        self._stale = False  # the compiled table changed since _table() copied it

    def __len__(self) -> int:
        return len(self._index) if self._index is not None else len(self._keys)

    # The table, one row per voxel in ascending key order: the numpy arrays, or a copy of
    # the compiled table taken when asked (tests, all_points) and kept until it changes.
    @property
    def keys(self) -> np.ndarray:
        return self._table()[0]

    @property
    def points(self) -> np.ndarray:
        return self._table()[1]

    @property
    def intensity(self) -> np.ndarray:
        return self._table()[2]

    @property
    def counts(self) -> np.ndarray:
        return self._table()[3]

    def _table(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        if self._index is not None and self._stale:
            self._keys, self._points, self._intensity, self._counts = self._index.table()
            self._stale = False
        return self._keys, self._points, self._intensity, self._counts

    @property
    def archived(self) -> int:
        return sum(len(a) for a in self._archive_pts)

    def insert(self, points: np.ndarray, intensity: np.ndarray | None = None) -> int:
        """Add world points under the thinning rule; returns the number of new voxels."""
        pts = np.asarray(points, dtype=float).reshape(-1, 3)
        if len(pts) == 0:
            return 0
        inten = (
            np.zeros(len(pts), np.float32)
            if intensity is None
            else np.asarray(intensity, np.float32)
        )
        if self._index is not None:
            self._stale = True
            return int(self._index.insert(pts, inten, self.rule == "mean", self.mean_cap))
        keys = voxel_keys(pts, self.voxel)
        dist = _centre_dist2(pts, self.voxel)
        # Among new points sharing a voxel keep the one nearest its centre.
        order = np.lexsort((dist, keys))
        keys, pts, inten, dist = keys[order], pts[order], inten[order], dist[order]
        first = np.ones(len(keys), bool)
        first[1:] = keys[1:] != keys[:-1]
        keys, pts, inten, dist = keys[first], pts[first], inten[first], dist[first]

        self._fresh = False  # set again by a rebuild below
        pos = np.searchsorted(self._keys, keys)
        exists = np.zeros(len(keys), bool)
        inside = pos < len(self._keys)
        exists[inside] = self._keys[pos[inside]] == keys[inside]
        moved = False  # an averaged or replaced point
        if exists.any():
            ex = pos[exists]
            if self.rule == "mean":
                c = self._counts[ex].astype(float)
                w = 1.0 / (np.minimum(c, self.mean_cap - 1) + 1.0)
                self._points[ex] += w[:, None] * (pts[exists] - self._points[ex])
                self._counts[ex] = np.minimum(self._counts[ex] + 1, self.mean_cap)
                moved = True
            else:
                better = dist[exists] < _centre_dist2(self._points[ex], self.voxel)
                self._points[ex[better]] = pts[exists][better]
                self._intensity[ex[better]] = inten[exists][better]
                moved = bool(better.any())
        new = ~exists
        n_new = int(new.sum())
        if n_new:
            self._keys = np.insert(self._keys, pos[new], keys[new])
            self._points = np.insert(self._points, pos[new], pts[new], axis=0)
            self._intensity = np.insert(self._intensity, pos[new], inten[new])
            self._counts = np.insert(self._counts, pos[new], np.ones(n_new, np.int32))
            self._recent_pts = np.concatenate([self._recent_pts, pts[new]])
            self._recent_keys = np.concatenate([self._recent_keys, keys[new]])
            limit = max(self.min_rebuild, self.rebuild_fraction * len(self._main_pts))
            small = len(self._keys) <= self.single_tree_max  # a rebuild is cheaper than 2 trees
            if self._main is None or small or len(self._recent_pts) > limit:
                self._rebuild()
            else:
                self._recent = _tree(self._recent_pts)
        elif moved and len(self._keys) <= self.single_tree_max:
            self._rebuild()  # one-tree mode promises a tree on the live points
        return n_new

    def _rebuild(self) -> None:
        self._fresh = True
        self._main_pts = self._points.copy()
        self._main_keys = self._keys.copy()
        self._main = _tree(self._main_pts) if len(self._main_pts) else None
        self._recent_pts = np.zeros((0, 3))
        self._recent_keys = np.zeros(0, np.int64)
        self._recent = None
        self.rebuilds += 1

    def knn(
        self, query: np.ndarray, k: int = 5, max_d2: float = np.inf
    ) -> tuple[np.ndarray, np.ndarray]:
        """k nearest map points of each query: (M, k, 3) points and (M, k) squared distances,
        ascending.

        Missing neighbours (map smaller than k) have infinite distance; so may neighbours
        beyond ``max_d2`` with the compiled index, which stops searching there.
        """
        q = np.asarray(query, dtype=float).reshape(-1, 3)
        if self._index is not None:
            return self._index.knn(q, k, max_d2)
        m = len(q)
        if self._fresh and self._main is not None and len(self._keys) >= k:
            # The tree was built on the live table and nothing moved since: its indices and
            # distances are the answer (the common case: one tree rebuilt per insertion).
            d, i = self._main.query(q, k=k, workers=self.workers)
            d, i = d.reshape(m, k), i.reshape(m, k)
            return self._points[i], d * d
        parts_d, parts_k = [], []
        for tree, tkeys in ((self._main, self._main_keys), (self._recent, self._recent_keys)):
            if tree is None or len(tkeys) == 0:
                continue
            kk = min(k, len(tkeys))
            d, i = tree.query(q, k=kk, workers=self.workers)
            parts_d.append(d.reshape(m, kk))
            parts_k.append(tkeys[np.minimum(i, len(tkeys) - 1)].reshape(m, kk))
        if not parts_d:
            return np.zeros((m, k, 3)), np.full((m, k), np.inf)
        d = np.concatenate(parts_d, axis=1) if len(parts_d) > 1 else parts_d[0]
        kd = np.concatenate(parts_k, axis=1) if len(parts_k) > 1 else parts_k[0]
        if d.shape[1] > k:
            sel = np.argpartition(d, k - 1, axis=1)[:, :k]
            d = np.take_along_axis(d, sel, axis=1)
            kd = np.take_along_axis(kd, sel, axis=1)
        # live coordinates by key (every indexed key is still in the table)
        p = self._points[np.searchsorted(self._keys, kd)]
        d2 = np.einsum("mki,mki->mk", p - q[:, None, :], p - q[:, None, :])
        d2[~np.isfinite(d)] = np.inf
        order = np.argsort(d2, axis=1)  # ascending, as the one-tree and compiled answers
        d2 = np.take_along_axis(d2, order, axis=1)
        p = np.take_along_axis(p, order[..., None], axis=1)
        if d2.shape[1] < k:
            pad = k - d2.shape[1]
            d2 = np.concatenate([d2, np.full((m, pad), np.inf)], axis=1)
            p = np.concatenate([p, np.zeros((m, pad, 3))], axis=1)
        return p, d2

    def follow(self, sensor: np.ndarray) -> int:
        """Move the local window with the sensor; returns the number of points archived.

        The cube is re-centred once the sensor has moved a quarter side from its centre, so
        cropping (and the tree rebuild it forces) happens rarely.
        """
        sensor = np.asarray(sensor, dtype=float)
        if self._window_center is None:
            self._window_center = sensor.copy()
            return 0
        if np.max(np.abs(sensor - self._window_center)) < 0.25 * self.window_side:
            return 0
        self._window_center = sensor.copy()
        if self._index is not None:
            gone, gone_int = self._index.crop(sensor, 0.5 * self.window_side)
            if len(gone):
                self._stale = True
                self._archive_pts.append(gone)
                self._archive_int.append(gone_int)
            return len(gone)
        keep = np.all(np.abs(self._points - sensor) <= 0.5 * self.window_side, axis=1)
        dropped = int((~keep).sum())
        if dropped:
            self._archive_pts.append(self._points[~keep])
            self._archive_int.append(self._intensity[~keep])
            self._keys = self._keys[keep]
            self._points = self._points[keep]
            self._intensity = self._intensity[keep]
            self._counts = self._counts[keep]
            self._rebuild()
        return dropped

    def all_points(self) -> tuple[np.ndarray, np.ndarray]:
        """The whole thinned map (local window + archive), one point per voxel."""
        live, live_int = self.points, self.intensity
        pts = np.concatenate([live, *self._archive_pts]) if self._archive_pts else live
        inten = np.concatenate([live_int, *self._archive_int]) if self._archive_int else live_int
        if self._archive_pts:
            _, first = np.unique(voxel_keys(pts, self.voxel), return_index=True)
            pts, inten = pts[first], inten[first]
        return pts, inten
