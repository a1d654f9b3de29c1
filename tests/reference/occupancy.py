"""numpy reference of the occupancy ray caster (``_grid_core.cast_points`` + ``apply_scan``)."""

from __future__ import annotations

import numpy as np

from luojia_map.grid.occupancy import KEY_OFFSET, OccupancyGrid, pack_keys, unpack_keys


def direction_bins(unit: np.ndarray, alpha: float) -> np.ndarray:
    """Bin (float32) unit vectors on a cube map with cells of about ``alpha`` rad."""
    a = np.abs(unit)
    major = np.argmax(a, axis=1)
    rows = np.arange(len(unit))
    m = unit[rows, major]
    u = unit[rows, (major + 1) % 3] / np.abs(m)
    v = unit[rows, (major + 2) % 3] / np.abs(m)
    n = int(np.ceil(2.0 / alpha))
    iu = np.clip(((u + 1.0) * (0.5 * n)).astype(np.int64), 0, n - 1)
    iv = np.clip(((v + 1.0) * (0.5 * n)).astype(np.int64), 0, n - 1)
    face = 2 * major + (m < 0)
    return (face * n + iu) * n + iv


class ReferenceGrid(OccupancyGrid):
    """An :class:`OccupancyGrid` whose :meth:`insert_scan` is the numpy reference.

    The same model as the compiled caster: returns are hits (rays longer than ``max_range``
    end there without one), one ray per ``free_ray_voxel`` cell casts free space, sampled
    every ``ray_step`` in float32 cell units from the origin, thinned by distance band
    (:meth:`_segments`); a cell gets at most one update per scan and a return's cell is
    never free.
    """

    def insert_scan(self, origin: np.ndarray, points_world: np.ndarray) -> None:
        o = np.asarray(origin, np.float64).reshape(3)
        keyable = self.keyable(o, points_world)  # what the keys hold, as the compiled grid
        if keyable is None:
            return
        pts = keyable[np.isfinite(keyable).all(axis=1)]
        if len(pts) == 0:
            return
        self.num_scans += 1
        self.num_points += len(pts)
        d = pts - o
        rng = np.sqrt(np.einsum("ij,ij->i", d, d))
        far = rng > self.max_range if self.max_range is not None else np.zeros(len(pts), bool)
        ends = pts.copy()
        ends[far] = o + d[far] * (self.max_range / rng[far])[:, None]
        free, hits = self._scan_cells(o, ends, far)
        self._update(self._addresses(free), self.l_miss)
        self._update(self._addresses(hits), self.l_hit)
        self.num_updates += len(free) + len(hits)

    def _scan_cells(
        self, o: np.ndarray, ends: np.ndarray, far: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Unique free and hit cell keys (N, 3) of one scan (a return's cell is never free)."""
        return_keys = self.keys_of(ends)
        hits = np.unique(return_keys[~far], axis=0)
        # Rays for free space: the first return of each free_ray_voxel cell.
        cell = np.floor(ends / self.free_ray_voxel).astype(np.int64)
        _, rays = np.unique(pack_keys(cell - cell.min(axis=0)), return_index=True)
        # Samples in float32 cell units relative to a corner below every cell of the scan,
        # so truncation is floor.
        low = np.floor(np.minimum(o, ends.min(axis=0)) * self._inv) - 1.0
        lo = (o * self._inv - low).astype(np.float32)
        de = (ends[rays] * self._inv - o * self._inv).astype(np.float32)
        length = np.sqrt(np.einsum("ij,ij->i", de, de))
        unit = de / np.maximum(length, np.float32(1e-6))[:, None]
        seg_ray, seg_t0, seg_t1 = self._segments(unit, length)
        step = np.float32(self.ray_step * self._inv)
        n = ((seg_t1 - seg_t0) / step).astype(np.int64) + 2  # t0, t0 + s, ... and t1
        seg = np.repeat(np.arange(len(n)), n)
        k = np.arange(len(seg)) - np.repeat(np.cumsum(n) - n, n)
        t = np.minimum(seg_t0[seg] + k.astype(np.float32) * step, seg_t1[seg])
        local = (unit[seg_ray[seg]] * t[:, None] + lo).astype(np.int64)
        free = np.unique(pack_keys(local + low.astype(np.int64) + KEY_OFFSET))
        free = free[~np.isin(free, pack_keys(return_keys))]
        return unpack_keys(free).reshape(-1, 3), hits

    def _segments(
        self, unit: np.ndarray, length: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Split rays (cell units) into (ray, t0, t1) segments, thinned near the sensor.

        Rays fan out from the sensor, so near it a few rays already cross every cell. Bands
        [0, 8), [8, 16), [16, 32) ... cells: band [a, b) is cast only by the longest ray in
        each direction bin of ``0.7 / b`` rad (≤ 0.7 cell apart at the band's far edge),
        until a band would keep more than half the rays; from there every ray is cast to
        its end. Only real rays are cast, so thinning can leave a cell unknown, never make a
        wrong one free. It cuts the samples several-fold for indoor scans.
        """
        rays = np.arange(len(length))
        segs_r, segs_0, segs_1 = [], [], []
        inner = np.float32(0.0)
        outer = np.float32(8.0)
        while True:
            alive = rays[length[rays] > inner]
            if len(alive) == 0:
                break
            alpha = 0.7 / float(outer)
            b = direction_bins(unit[alive], alpha)
            o = np.lexsort((-length[alive], b))
            first = o[np.r_[True, b[o][1:] != b[o][:-1]]]
            if len(first) > 0.5 * len(alive):
                break
            pick = alive[first]
            segs_r.append(pick)
            segs_0.append(np.full(len(pick), inner, np.float32))
            segs_1.append(np.minimum(length[pick], outer))
            inner, outer = outer, np.float32(2 * outer)
            rays = alive
        last = rays[length[rays] > inner]
        segs_r.append(last)
        segs_0.append(np.full(len(last), inner, np.float32))
        segs_1.append(length[last])
        return np.concatenate(segs_r), np.concatenate(segs_0), np.concatenate(segs_1)
