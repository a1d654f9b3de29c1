"""3-D probabilistic occupancy, as OctoMap builds it, but vectorised with numpy.

Model (Hornung et al., "OctoMap: an efficient probabilistic 3D mapping framework based on
octrees", Autonomous Robots 34(3), 2013, eqs. 2-4): every cell holds the log-odds
``L = log(p / (1 - p))`` of being occupied. A return adds ``logit(prob_hit)`` to its cell, a
ray passing through a cell adds ``logit(prob_miss)``, and ``L`` is clamped to
``[logit(clamp_min), logit(clamp_max)]`` so the map stays updatable. A cell is occupied when
``L >= 0`` (threshold 0.5), free when ``L < 0``, unknown when it was never updated.
Within one scan a cell gets at most one update and a hit wins over a miss (OctoMap's
``insertPointCloud`` KeySet rule).

Cell keys are OctoMap's: ``key = floor(coord / res) + 32768`` per axis (16 bits), so a grid
converts to a ``.bt``/``.ot`` without resampling.

Storage is block-sparse ("voxel hashing", Nießner et al., SIGGRAPH Asia 2013, with a sorted
table instead of a hash): 16³-cell blocks in a growing pool, found by ``np.searchsorted`` in a
sorted table of block keys. Updates are plain fancy-index read-modify-writes, so memory grows
with the volume seen, not with the bounding box, and no per-scan sort of cell keys is needed.

Free-space ray casting: each ray is sampled every ``ray_step`` (half a cell by default) from
the origin to its return; the samples' cells, minus this scan's hit cells, get one miss each.
Two thinnings keep a 20k-point MID-360 scan near 10 ms of CPU with numpy, 1.5 ms compiled
(measured on the simulator's lab, see benchmarks/bench_grid.py):

- every return marks its cell occupied, but free space is cast from one return per
  ``free_ray_voxel`` cell (default two grid cells): on the lab this leaves the known volume
  within 1 % of one ray per cell, and fewer grazing rays erode thin surfaces;
- near the sensor the rays crowd together, so each distance band is cast only by one ray per
  direction bin fine enough for the band's far edge (:meth:`OccupancyGrid._segments`).

Sampling can skip a cell a ray only clips at a corner; other rays cover it, and it only ever
leaves a cell unknown, never wrong.

Two cores do the same work: the numpy code below, the reference, and the compiled
``_grid_core`` (luojia_map/csrc/grid_core.cpp), which repeats its arithmetic operation for
operation and so gives bit-identical cells and log-odds. numpy's fancy indexing holds the GIL,
so on the pipeline's background thread (``BackgroundBuilder``) the numpy grid mostly waited
for the estimator instead of running beside it; the compiled core releases the GIL for the
ray casting and the updates and is several times faster. ``core="auto"`` picks it when it is
built; ``core_name`` says which one runs.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from luojia_map import native
from luojia_map.geometry import sum_sq_rows
from luojia_map.grid.dense import FREE, OCCUPIED, UNKNOWN, DenseGrid

try:  # the compiled core; without it the numpy reference runs
    from luojia_map.grid import _grid_core
except ImportError:  # pragma: no cover - depends on the build
    _grid_core = None
if _grid_core is not None and not hasattr(_grid_core, "cast_points"):  # a stale, empty build
    _grid_core = None

#: Core choices of :class:`OccupancyGrid`: ``auto`` = compiled when built, else numpy.
CORES = ("auto", "numpy", "compiled")

#: OctoMap's tree depth and key offset (OcTreeKey.h: tree_max_val = 32768).
TREE_DEPTH = 16
KEY_OFFSET = 1 << (TREE_DEPTH - 1)

_BB = 4  # block side = 2**_BB cells
_BS = 1 << _BB
_BLOCK_CELLS = _BS**3
_SAMPLES_PER_CHUNK = 1 << 20


def logit(p: float) -> float:
    """Log-odds of a probability, in float32 as OctoMap stores it."""
    return float(np.float32(np.log(p / (1.0 - p))))


def pack_keys(keys: np.ndarray) -> np.ndarray:
    """Pack (..., 3) 16-bit keys into one int64 (x high, z low) for sorting and sets."""
    k = np.asarray(keys, np.int64)
    return (k[..., 0] << 32) | (k[..., 1] << 16) | k[..., 2]


def unpack_keys(packed: np.ndarray) -> np.ndarray:
    """Inverse of :func:`pack_keys`."""
    p = np.asarray(packed, np.int64)
    return np.stack([(p >> 32) & 0xFFFF, (p >> 16) & 0xFFFF, p & 0xFFFF], axis=-1)


def _direction_bins(unit: np.ndarray, alpha: float) -> np.ndarray:
    """Bin unit vectors on a cube map with cells of about ``alpha`` rad."""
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


class OccupancyGrid:
    """Log-odds occupancy with OctoMap's parameters, keys and update rule.

    ``max_range`` (metres, ``None`` = unlimited) truncates longer rays as OctoMap does: free
    space up to ``max_range``, no occupied cell at the end. ``core`` picks the implementation
    of :meth:`insert_scan` (see :data:`CORES`); both give the same cells and log-odds.
    """

    def __init__(
        self,
        resolution: float = 0.1,
        prob_hit: float = 0.7,
        prob_miss: float = 0.4,
        clamp_min: float = 0.1192,
        clamp_max: float = 0.971,
        max_range: float | None = 40.0,
        *,
        free_ray_voxel: float | None = None,
        ray_step: float | None = None,
        core: str = "auto",
    ) -> None:
        if core not in CORES:
            raise ValueError(f"core must be one of {CORES}, not {core!r}")
        if core == "compiled" and _grid_core is None:
            raise ImportError("luojia_map.grid._grid_core is not built (pip install -e .)")
        use = core == "compiled" or (core == "auto" and native.kernels() is not None)
        self._core = _grid_core if use else None
        #: ``"compiled"`` or ``"numpy"``: the core :meth:`insert_scan` runs.
        self.core_name = "numpy" if self._core is None else "compiled"
        if not resolution > 0:
            raise ValueError("resolution must be positive")
        if not (0.5 < prob_hit < 1 and 0 < prob_miss < 0.5 and 0 < clamp_min < clamp_max < 1):
            raise ValueError("need 0 < prob_miss < 0.5 < prob_hit < 1 and clamp_min < clamp_max")
        self.resolution = float(resolution)
        self.prob_hit, self.prob_miss = float(prob_hit), float(prob_miss)
        self.clamp_min, self.clamp_max = float(clamp_min), float(clamp_max)
        self.max_range = None if max_range is None or max_range <= 0 else float(max_range)
        self.free_ray_voxel = (
            2.0 * self.resolution if free_ray_voxel is None else float(free_ray_voxel)
        )
        self.ray_step = 0.5 * self.resolution if ray_step is None else float(ray_step)
        self.l_hit, self.l_miss = logit(prob_hit), logit(prob_miss)
        self.l_min, self.l_max = logit(clamp_min), logit(clamp_max)
        # OctoMap's coordToKey multiplies by 1/res; doing the same keeps keys identical.
        self._inv = 1.0 / self.resolution
        self._bkeys = np.zeros(0, np.int64)  # sorted block keys
        self._bslot = np.zeros(0, np.int64)  # pool slot of each sorted block key
        self._slot_bkey = np.zeros(0, np.int64)  # block key of each slot
        self._pool = np.full((0, _BLOCK_CELLS), np.nan, np.float32)  # log-odds, NaN = unknown
        self._nblocks = 0
        self.num_scans = 0
        self.num_points = 0
        self.num_updates = 0  # cell updates applied (at most one per cell per scan)

    @classmethod
    def from_cells(
        cls, keys: np.ndarray, logodds: np.ndarray, resolution: float, **kwargs: object
    ) -> OccupancyGrid:
        """A grid holding given cells (OctoMap keys (N, 3)) with given log-odds."""
        g = cls(resolution, **kwargs)  # type: ignore[arg-type]
        keys = np.asarray(keys, np.int64).reshape(-1, 3)
        if len(keys):
            if keys.min() < 0 or keys.max() >= 2 * KEY_OFFSET:
                raise ValueError("keys outside the 16-bit OctoMap range")
            addr = g._addresses(keys)  # may grow the pool: take the view afterwards
            g._pool.reshape(-1)[addr] = np.asarray(logodds, np.float32)
        return g

    @classmethod
    def from_dense(cls, dense: DenseGrid, **kwargs: object) -> OccupancyGrid:
        """A grid with a DenseGrid's cells at the clamping log-odds (max-likelihood)."""
        idx = np.argwhere(dense.states != UNKNOWN)
        st = dense.states[idx[:, 0], idx[:, 1], idx[:, 2]]
        inv = 1.0 / dense.resolution
        keys = np.floor(dense.center_of(idx) * inv).astype(np.int64) + KEY_OFFSET
        g = cls(dense.resolution, **kwargs)  # type: ignore[arg-type]
        return cls.from_cells(
            keys, np.where(st == OCCUPIED, g.l_max, g.l_min), dense.resolution, **kwargs
        )

    # ------------------------------------------------------------------ keys and storage
    def keys_of(self, points: np.ndarray) -> np.ndarray:
        """OctoMap keys (N, 3) int64 of world points; raises if outside the key range."""
        k = np.floor(np.asarray(points, np.float64) * self._inv).astype(np.int64) + KEY_OFFSET
        if len(k) and (k.min() < 0 or k.max() >= 2 * KEY_OFFSET):
            raise self._range_error()
        return k

    def _range_error(self) -> ValueError:
        return ValueError(
            f"points beyond ±{KEY_OFFSET * self.resolution:.0f} m cannot be keyed at "
            f"{self.resolution} m"
        )

    def _addresses(self, keys: np.ndarray) -> np.ndarray:
        """Flat pool addresses of keys, allocating the blocks they need."""
        bk = pack_keys(keys >> _BB)
        slot = np.empty(len(bk), np.int64)
        found = np.zeros(len(bk), bool)
        if len(self._bkeys):
            pos = np.minimum(np.searchsorted(self._bkeys, bk), len(self._bkeys) - 1)
            found = self._bkeys[pos] == bk
            slot[found] = self._bslot[pos[found]]
        if not found.all():
            new = np.unique(bk[~found])
            self._allocate(new)
            pos = np.searchsorted(self._bkeys, bk[~found])
            slot[~found] = self._bslot[pos]
        local = keys & (_BS - 1)
        return slot * _BLOCK_CELLS + (local[:, 0] | (local[:, 1] << _BB) | (local[:, 2] << 2 * _BB))

    def _allocate(self, new_bkeys: np.ndarray) -> None:
        n_new = len(new_bkeys)
        need = self._nblocks + n_new
        if need > len(self._pool):
            cap = max(need, 2 * len(self._pool), 64)
            pool = np.full((cap, _BLOCK_CELLS), np.nan, np.float32)
            pool[: self._nblocks] = self._pool[: self._nblocks]
            slot_bkey = np.zeros(cap, np.int64)
            slot_bkey[: self._nblocks] = self._slot_bkey[: self._nblocks]
            self._pool, self._slot_bkey = pool, slot_bkey
        slots = np.arange(self._nblocks, need, dtype=np.int64)
        self._slot_bkey[slots] = new_bkeys
        self._nblocks = need
        bkeys = np.concatenate([self._bkeys, new_bkeys])
        bslot = np.concatenate([self._bslot, slots])
        order = np.argsort(bkeys, kind="stable")
        self._bkeys, self._bslot = bkeys[order], bslot[order]

    def _update(self, addr: np.ndarray, delta: float) -> None:
        """Add ``delta`` once to each addressed cell and clamp.

        Duplicated addresses are harmless: numpy reads all old values before writing, so each
        duplicate writes the same result and the cell is updated exactly once.
        """
        flat = self._pool.reshape(-1)
        old = flat[addr]
        flat[addr] = np.clip(np.nan_to_num(old, nan=0.0) + delta, self.l_min, self.l_max)

    # ------------------------------------------------------------------ insertion
    def insert_occupied(self, points: np.ndarray) -> None:
        """Mark the cells of a bare cloud as hit once (no rays, so nothing becomes free)."""
        pts = np.asarray(points, np.float64).reshape(-1, 3)
        pts = pts[np.isfinite(pts).all(axis=1)]
        if len(pts) == 0:
            return
        addr = self._addresses(self.keys_of(pts))
        self._update(addr, self.l_hit)
        self.num_points += len(pts)
        self.num_updates += len(np.unique(addr))

    def insert_scan(self, origin: np.ndarray, points_world: np.ndarray) -> None:
        """Integrate one scan: returns are hits, cells between ``origin`` and them are misses."""
        o = np.asarray(origin, np.float64).reshape(3)
        pts = np.asarray(points_world, np.float64).reshape(-1, 3)
        if self._core is not None:  # all of it in C++, without the GIL
            if not np.isfinite(o).all():
                return
            cells = self._core.cast_points(pts, o, self.max_range or 0.0, *self._cast_args())
            if cells.num_points == 0:
                return
            self.num_scans += 1
            self.num_points += cells.num_points
            self._apply(cells)
            return
        finite = np.isfinite(pts).all(axis=1)
        if not finite.all():
            pts = pts[finite]
        if len(pts) == 0 or not np.isfinite(o).all():
            return
        self.num_scans += 1
        self.num_points += len(pts)
        ends, far = pts, np.zeros(len(pts), bool)
        if self.max_range is not None:
            d = pts - o
            rng = np.sqrt(sum_sq_rows(d))
            far = rng > self.max_range
            if far.any():
                ends = pts.copy()
                ends[far] = o + d[far] * (self.max_range / rng[far])[:, None]
        self._insert_numpy(o, ends, far)

    def _cast_args(self) -> tuple[float, float, float, np.ndarray]:
        return (
            self._inv,
            self.free_ray_voxel,
            float(np.float32(self.ray_step * self._inv)),
            self._bkeys,
        )

    def _apply(self, cells: Any) -> None:
        """Grow the pool for a cast scan (here, with the GIL), then update it (without)."""
        if not cells.in_range:
            raise self._range_error()
        # The numpy path allocates the free cells' new blocks, then the hit cells': same slots.
        for new in (cells.missing_free, cells.missing_hit):
            if len(new):
                self._allocate(new)
        self._core.apply_scan(
            cells,
            self._pool,
            self._bkeys,
            self._bslot,
            self.l_miss,
            self.l_hit,
            self.l_min,
            self.l_max,
        )
        self.num_updates += cells.num_free + cells.num_hit

    def _insert_numpy(self, o: np.ndarray, ends: np.ndarray, far: np.ndarray) -> None:
        """The numpy reference of the ray casting and updates."""
        self.keys_of(np.vstack([ends, o[None]]))  # range check before any state changes
        # Rays for free space: one per free_ray_voxel cell of the returns (see module doc).
        cell = np.floor(ends / self.free_ray_voxel).astype(np.int64)
        _, first = np.unique(pack_keys(cell - cell.min(axis=0)), return_index=True)
        free_keys, hit_keys = self._scan_cells(o, ends, first, far)
        self._update(self._addresses(free_keys), self.l_miss)
        self._update(self._addresses(hit_keys), self.l_hit)
        self.num_updates += len(free_keys) + len(hit_keys)

    def _scan_cells(
        self, o: np.ndarray, ends: np.ndarray, rays: np.ndarray, far: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Unique free and hit cell keys of one scan (a hit wins over a miss).

        Work happens in a scan-local box of cell units, in float32 relative to the box corner,
        so truncation equals floor and cells deduplicate in a scratch bitmap of the box.
        """
        q_o = o * self._inv
        q_e = ends * self._inv
        low = np.floor(np.minimum(q_o, q_e.min(axis=0))) - 1.0
        dims = (np.floor(np.maximum(q_o, q_e.max(axis=0))) - low + 2.0).astype(np.int64)
        n_box = int(np.prod(dims))
        strides = (int(dims[1] * dims[2]), int(dims[2]), 1)
        ityp = np.int32 if n_box < 1 << 31 else np.int64
        lo = (q_o - low).astype(np.float32)

        def linear(local_f: np.ndarray) -> np.ndarray:
            li = local_f[:, 2].astype(ityp)
            li += local_f[:, 0].astype(ityp) * ityp(strides[0])
            li += local_f[:, 1].astype(ityp) * ityp(strides[1])
            return li

        # Returns in float64, so their cells are exactly those of keys_of().
        hit_li = linear(q_e[~far] - low) if (~far).any() else None
        excl_li = hit_li
        if far.any():
            far_li = linear(q_e[far] - low)
            excl_li = far_li if hit_li is None else np.concatenate([hit_li, far_li])
        de = (q_e[rays] - q_o).astype(np.float32)
        length = np.sqrt(sum_sq_rows(de))
        unit = de / np.maximum(length, np.float32(1e-6))[:, None]
        seg_ray, seg_t0, seg_t1 = self._segments(unit, length)
        step = np.float32(self.ray_step * self._inv)
        n = ((seg_t1 - seg_t0) / step).astype(np.int64) + 2  # t0, t0 + s, ... and t1
        order = np.argsort(n, kind="stable")
        n_sorted = n[order]
        dense = n_box <= 1 << 26
        mark = np.zeros(n_box, bool) if dense else None
        parts: list[np.ndarray] = []
        start = 0
        while start < len(order):
            # Segments sorted by length: a chunk is a (segments × longest) grid, little padding.
            stop = int(np.searchsorted(n_sorted, n_sorted[start] * 1.25, side="right"))
            stop = min(stop, start + max(1, _SAMPLES_PER_CHUNK // int(n_sorted[start])))
            stop = max(stop, start + 1)
            m = int(n_sorted[stop - 1])
            sel = order[start:stop]
            r = seg_ray[sel]
            t = seg_t0[sel, None] + np.arange(m, dtype=np.float32) * step
            np.minimum(t, seg_t1[sel, None], out=t)  # past the end: stays at the end
            li = np.multiply(unit[r, 2, None], t).__iadd__(lo[2]).astype(ityp)
            for a in (0, 1):  # axis by axis: no (rays, samples, 3) temporary
                ia = np.multiply(unit[r, a, None], t).__iadd__(lo[a]).astype(ityp)
                li += ia * ityp(strides[a])
            li = li.reshape(-1)
            if dense:
                mark[li] = True
            else:
                parts.append(np.unique(li))
            start = stop
        if dense:
            if excl_li is not None:
                mark[excl_li] = False
            free_li = np.flatnonzero(mark)
        else:
            free_li = np.unique(np.concatenate(parts)) if parts else np.zeros(0, np.int64)
            if excl_li is not None:
                free_li = free_li[~np.isin(free_li, excl_li)]
        base = low.astype(np.int64) + KEY_OFFSET

        def keys_from(li: np.ndarray) -> np.ndarray:
            return np.stack(np.unravel_index(li, tuple(dims)), axis=1) + base

        hits = keys_from(np.unique(hit_li)) if hit_li is not None else np.zeros((0, 3), np.int64)
        return keys_from(free_li), hits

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
            b = _direction_bins(unit[alive], alpha)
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

    # ------------------------------------------------------------------ queries
    def known(self) -> tuple[np.ndarray, np.ndarray]:
        """Keys (M, 3) int64 and log-odds (M,) float32 of every known cell (block order)."""
        pool = self._pool[: self._nblocks]
        slot, local = np.nonzero(~np.isnan(pool))
        base = unpack_keys(self._slot_bkey[slot]) << _BB
        off = np.stack([local & (_BS - 1), (local >> _BB) & (_BS - 1), local >> 2 * _BB], axis=1)
        return base + off, pool[slot, local]

    def occupancy_of(self, points: np.ndarray) -> np.ndarray:
        """State (UNKNOWN/FREE/OCCUPIED) of the cells holding ``points`` (no allocation)."""
        keys = self.keys_of(np.asarray(points, float).reshape(-1, 3))
        bk = pack_keys(keys >> _BB)
        out = np.full(len(keys), UNKNOWN, np.int8)
        if not len(self._bkeys):
            return out
        pos = np.minimum(np.searchsorted(self._bkeys, bk), len(self._bkeys) - 1)
        ok = self._bkeys[pos] == bk
        local = keys & (_BS - 1)
        li = local[:, 0] | (local[:, 1] << _BB) | (local[:, 2] << 2 * _BB)
        val = self._pool[self._bslot[pos[ok]], li[ok]]
        out[ok] = np.where(np.isnan(val), UNKNOWN, np.where(val >= 0, OCCUPIED, FREE))
        return out

    @property
    def num_known(self) -> int:
        return int((~np.isnan(self._pool[: self._nblocks])).sum())

    def to_dense(self) -> DenseGrid:
        """The known cells on a dense lattice aligned with the keys (origin = a cell corner)."""
        keys, lo = self.known()
        if len(keys) == 0:
            raise ValueError("the occupancy grid is empty")
        kmin = keys.min(axis=0)
        shape = tuple(keys.max(axis=0) - kmin + 1)
        states = np.full(shape, UNKNOWN, np.int8)
        idx = keys - kmin
        states[idx[:, 0], idx[:, 1], idx[:, 2]] = np.where(lo >= 0, OCCUPIED, FREE)
        origin = (kmin - KEY_OFFSET).astype(float) * self.resolution
        return DenseGrid(origin=origin, resolution=self.resolution, states=states)

    def exploration_stats(self, flight_time_s: float, build_time_s: float) -> dict:
        """Explored volume and exploration efficiency, both ways.

        - ``explored_volume_m3`` = known (free + occupied) cells × cell volume;
        - ``bbox_volume_m3`` = the site's box: gravity-aligned, at the yaw of least footprint,
          between the outer walls / floor / ceiling found in the occupied cells (see
          :func:`_site_box`) — like a surveyor's 6.28 × 4.74 × 3 m, whatever the first
          pose's heading; rays leaving through openings do not grow it;
        - ``efficiency_flight_m3_per_s`` = explored volume / flight time;
        - ``efficiency_build_m3_per_s`` = bbox volume / map-building time — the LUOJIA paper's
          Table 2 figure (89.30 m³ / 88.83 m³/s = 1.005 s).
        """
        keys, lo = self.known()
        occ = lo >= 0
        n_occ = int(occ.sum())
        size, yaw, zmin = np.zeros(3), 0.0, float("nan")
        if n_occ:
            c = (keys[occ] - KEY_OFFSET + 0.5) * self.resolution
            size, yaw = _site_box(c, self.resolution)
            zmin = float(c[:, 2].min())
        explored = len(keys) * self.resolution**3
        bbox = float(np.prod(size))

        def _per(v: float, t: float) -> float:
            return float(v / t) if t and t > 0 else float("nan")

        return {
            "resolution_m": self.resolution,
            "explored_volume_m3": explored,
            "bbox_volume_m3": bbox,
            "bbox_size_m": size.tolist(),
            "bbox_yaw_deg": yaw,
            "bbox_z_min_m": zmin,
            "flight_time_s": float(flight_time_s),
            "processing_time_s": float(build_time_s),
            "efficiency_flight_m3_per_s": _per(explored, flight_time_s),
            "efficiency_build_m3_per_s": _per(bbox, build_time_s),
            "occupied_cells": n_occ,
            "free_cells": int(len(keys) - n_occ),
        }


def _site_box(centres: np.ndarray, res: float) -> tuple[np.ndarray, float]:
    """Size (x, y, z) and yaw (deg) of the gravity-aligned box of a site's occupied cells.

    The yaw minimises the footprint of the cells' convex hull (0.5° steps). At that yaw each
    side is the site's bounding surface (wall, floor, ceiling): the outermost layer of cells
    holding at least a fifth as many cells as the densest of the ten outer layers (so the
    few cells range noise puts behind a wall are skipped), placed at the count-weighted mean
    of that layer and its two neighbours — a sub-cell estimate, since a wall near a cell
    face spreads its returns over two layers.
    """
    xy = np.unique(centres[:, :2], axis=0)
    if len(xy) > 8:  # only the convex hull's corners decide the footprint
        from scipy.spatial import ConvexHull, QhullError

        try:
            xy = xy[ConvexHull(xy).vertices]
        except QhullError:  # collinear cells: keep them all
            pass
    ang = np.deg2rad(np.arange(0.0, 90.0, 0.5))
    pu = xy @ np.stack([np.cos(ang), np.sin(ang)])
    pv = xy @ np.stack([-np.sin(ang), np.cos(ang)])
    best = int(np.argmin(np.ptp(pu, axis=0) * np.ptp(pv, axis=0)))
    c, sn = np.cos(ang[best]), np.sin(ang[best])
    x, y = centres[:, 0], centres[:, 1]
    local = np.stack([x * c + y * sn, -x * sn + y * c, centres[:, 2]], axis=1)
    size = np.array([_span(local[:, a], res) for a in range(3)])
    return size, float(np.rad2deg(ang[best]))


def _span(v: np.ndarray, res: float) -> float:
    """Distance between the two bounding surfaces along one axis (see :func:`_site_box`)."""
    layer = np.floor((v - v.min()) / res).astype(np.int64)
    count = np.bincount(layer).astype(float)
    pos = np.bincount(layer, weights=v) / np.maximum(count, 1)  # mean position per layer
    if len(count) < 3:
        return float(np.ptp(v))

    def side(cnt: np.ndarray, p: np.ndarray) -> float:
        outer = cnt[:10]
        i = int(np.flatnonzero(outer >= 0.2 * outer.max())[0])
        sel = slice(max(i - 1, 0), i + 2)
        return float(np.sum(cnt[sel] * p[sel]) / np.sum(cnt[sel]))

    return side(count[::-1], pos[::-1]) - side(count, pos)


class TimedOccupancy:
    """The pipeline's ``grid_builder``: an OccupancyGrid that also times its own updates.

    ``luojia map`` passes one to ``run_odometry``; afterwards :meth:`report` gives the
    ``report.json`` exploration block with the occupancy's share of the mapping time.
    """

    def __init__(self, resolution: float = 0.1, **kwargs: object) -> None:
        self.grid = OccupancyGrid(resolution, **kwargs)  # type: ignore[arg-type]
        self.seconds = 0.0  # wall time inside insert_scan
        self.cpu_seconds = 0.0

    def insert_scan(self, origin_world: np.ndarray, points_world: np.ndarray) -> None:
        import time

        w, c = time.perf_counter(), time.thread_time()  # this thread's CPU, not the process's
        self.grid.insert_scan(origin_world, points_world)
        self.seconds += time.perf_counter() - w
        self.cpu_seconds += time.thread_time() - c

    def report(self, flight_time_s: float, processing_time_s: float) -> dict:
        """Exploration figures (see :meth:`OccupancyGrid.exploration_stats`) plus timing.

        ``processing_time_s`` is the whole map-building wall time (the paper's denominator);
        ``occupancy_time_s`` is the wall time spent in :meth:`insert_scan`. When the grid runs
        on its own thread (``luojia map``) that time overlaps the estimator, so
        ``occupancy_share_of_mapping`` (it over the rest) is an upper bound on what the grid
        adds; ``luojia map`` adds ``occupancy_wait_s`` and ``occupancy_added_share``, the
        time the estimator waited for the grid thread, and ``benchmarks/bench_grid.py``
        measures the addition against a run without the grid.
        """
        out = self.grid.exploration_stats(flight_time_s, processing_time_s)
        rest = processing_time_s - self.seconds
        out["occupancy_time_s"] = self.seconds
        out["occupancy_share_of_mapping"] = self.seconds / rest if rest > 0 else float("nan")
        out["scans"] = self.grid.num_scans
        return out
