"""The 3-D log-odds occupancy grid, as OctoMap builds it, with the compiled ray caster.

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
sorted table of block keys, so memory grows with the volume seen, not with the bounding box.

Free-space ray casting runs in the compiled ``luojia_map._grid_core``
(``luojia_map/csrc/grid_core.cpp``), which releases the GIL for the casting and the updates so
the grid runs on the pipeline's background thread beside the estimator. Each ray is sampled
every ``ray_step`` (half a cell by default) from the origin to its return; the samples'
cells, minus this scan's return cells, get one miss each. Two thinnings keep a 20k-point
MID-360 scan near 1.5 ms (measured on the simulator's lab, see benchmarks/bench_grid.py):

- every return marks its cell occupied, but free space is cast from one return per
  ``free_ray_voxel`` cell (default two grid cells): on the lab this leaves the known volume
  within 1 % of one ray per cell, and fewer grazing rays erode thin surfaces;
- near the sensor the rays crowd together, so each distance band [8, 16), [16, 32) ... cells
  is cast only by the longest ray per direction bin of 0.7 / (band's far edge) rad, until a
  band would keep more than half the rays.

Sampling can skip a cell a ray only clips at a corner; other rays cover it, and it only ever
leaves a cell unknown, never wrong. The numpy reference of the caster is a test oracle
(``tests/reference/occupancy.py``).

Beside the log-odds every cell counts its evidence, for the survey's dynamic-object test
(DUFOMap's rule, Duberg et al., RA-L 2024: space a ray saw through is empty, so whatever lies
there at another time moved): the scans that *saw through* it (a ray sample more than
``void_margin`` cells short of its return, in no cell next to one of the scan's hits, so
range noise and a surface the ray grazes never count) and the scans that hit it. The log-odds
cannot tell this: a walker's trail is hit a few times and missed a few, and stays occupied.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Iterable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Any

import numpy as np

from luojia_map.grid.dense import FREE, OCCUPIED, UNKNOWN, DenseGrid
from luojia_map.native import grid_core

#: OctoMap's tree depth and key offset (OcTreeKey.h: tree_max_val = 32768).
TREE_DEPTH = 16
KEY_OFFSET = 1 << (TREE_DEPTH - 1)
#: OctoMap's sensor model defaults (OccupancyOcTreeBase: prob_hit, prob_miss, clamping).
PROB_HIT, PROB_MISS, CLAMP_MIN, CLAMP_MAX = 0.7, 0.4, 0.1192, 0.971

_BB = 4  # block side = 2**_BB cells
_BS = 1 << _BB
_BLOCK_CELLS = _BS**3
_CHUNK_BLOCKS = 64  # blocks read at a time by known()/to_dense() (262k cells)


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


class OccupancyGrid:
    """Log-odds occupancy with OctoMap's parameters, keys and update rule.

    ``max_range`` (metres, ``None`` = unlimited, OctoMap's default) truncates longer rays as
    OctoMap does: free space up to ``max_range``, no occupied cell at the end. The sensor
    model defaults are OctoMap's; the mapping pipeline's grid takes every value from
    ``MapConfig.occupancy`` (:func:`luojia_map.grid.exploration.get_occupancy_builder`).
    """

    def __init__(
        self,
        resolution: float,
        prob_hit: float = PROB_HIT,
        prob_miss: float = PROB_MISS,
        clamp_min: float = CLAMP_MIN,
        clamp_max: float = CLAMP_MAX,
        max_range: float | None = None,
        *,
        free_ray_voxel: float | None = None,
        ray_step: float | None = None,
        void_margin: float = 1.0,
        void_fraction: float = 0.0,
        near_hit: int = 1,
        evidence: bool = True,
    ) -> None:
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
        self.void_margin = float(void_margin)  # cells
        self.near_hit = int(near_hit)  # cells
        self.void_fraction = float(void_fraction)
        self.l_hit, self.l_miss = logit(prob_hit), logit(prob_miss)
        self.l_min, self.l_max = logit(clamp_min), logit(clamp_max)
        # OctoMap's coordToKey multiplies by 1/res; doing the same keeps keys identical.
        self._inv = 1.0 / self.resolution
        self._bkeys = np.zeros(0, np.int64)  # sorted block keys
        self._bslot = np.zeros(0, np.int64)  # pool slot of each sorted block key
        self._slot_bkey = np.zeros(0, np.int64)  # block key of each slot
        self._pool = np.full((0, _BLOCK_CELLS), np.nan, np.float32)  # log-odds, NaN = unknown
        # Evidence counts, for the survey's dynamic-object test only: two uint16 per cell, as
        # much again as the log-odds (43 MB on a mine flight), so a grid without a survey
        # keeps none.
        self._void: np.ndarray | None = None  # scans that saw through a cell
        self._hits: np.ndarray | None = None  # scans that hit it
        if evidence:
            self._void = np.zeros((0, _BLOCK_CELLS), np.uint16)
            self._hits = np.zeros((0, _BLOCK_CELLS), np.uint16)
        self._nblocks = 0
        self.num_scans = 0
        self.num_points = 0
        self.num_updates = 0  # cell updates applied (at most one per cell per scan)

    @classmethod
    def from_cells(
        cls, keys: np.ndarray, logodds: np.ndarray, resolution: float, **kwargs: object
    ) -> OccupancyGrid:
        """A grid holding given cells (OctoMap keys (N, 3)) with given log-odds."""
        g = cls(resolution, **kwargs)  # type: ignore[arg-type]  # __init__'s settings, by name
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
        g = cls(dense.resolution, **kwargs)  # type: ignore[arg-type]  # as in from_cells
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

    def _find_blocks(self, bk: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """For packed block keys ``bk``: whether each is allocated, and its row in the
        sorted block table (valid where found)."""
        if not len(self._bkeys) or not len(bk):
            return np.zeros(len(bk), bool), np.zeros(len(bk), np.int64)
        pos = np.minimum(np.searchsorted(self._bkeys, bk), len(self._bkeys) - 1)
        return self._bkeys[pos] == bk, pos

    def _addresses(self, keys: np.ndarray) -> np.ndarray:
        """Flat pool addresses of keys, allocating the blocks they need."""
        bk = pack_keys(keys >> _BB)
        slot = np.empty(len(bk), np.int64)
        found, pos = self._find_blocks(bk)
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
            # 1.5x growth: a doubling leaves up to half the pool unused at the end of a run
            # and holds three pools' worth while it copies (the grid is most of a run's
            # memory); the copies still cost amortised O(1) per block. The spare rows are
            # left untouched (np.empty: no resident pages) until a block takes them.
            cap = max(need, len(self._pool) * 3 // 2, 64)
            pool = np.empty((cap, _BLOCK_CELLS), np.float32)
            pool[: self._nblocks] = self._pool[: self._nblocks]
            slot_bkey = np.zeros(cap, np.int64)
            slot_bkey[: self._nblocks] = self._slot_bkey[: self._nblocks]
            self._pool, self._slot_bkey = pool, slot_bkey
            if self._void is not None and self._hits is not None:
                self._void = _grown(self._void, cap, self._nblocks)
                self._hits = _grown(self._hits, cap, self._nblocks)
        slots = np.arange(self._nblocks, need, dtype=np.int64)
        self._pool[self._nblocks : need] = np.nan  # unknown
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
        """Integrate one scan: returns are hits, cells between ``origin`` and them are misses.

        Non-finite returns are dropped, and rays longer than ``max_range`` only clear free
        space up to it (in the compiled caster, without the GIL).
        """
        self._integrate(self._cast(origin, points_world))

    def insert_scans(
        self, scans: Iterable[tuple[np.ndarray, np.ndarray]], threads: int = 2
    ) -> None:
        """Integrate many ``(origin, points_world)`` scans in order, as :meth:`insert_scan`
        one by one would, with ``threads`` casting ahead at once (a grid rebuilt from a whole
        flight's scans after loop closure is a minute of casting on one core).

        A scan's cells do not depend on the grid (the caster only lists the blocks the pool
        lacks when it ran, and :meth:`_apply` skips those allocated since), and the updates
        are applied in the scans' order, so the grid is the same to the bit.
        """
        ahead: deque[Future[Any]] = deque()
        with ThreadPoolExecutor(max(1, threads), thread_name_prefix="grid-cast") as pool:
            try:
                for origin, pts in scans:
                    ahead.append(pool.submit(self._cast, origin, pts))
                    if len(ahead) > 2 * threads:  # bounded: each holds a scan's cells
                        self._integrate(ahead.popleft().result())
                while ahead:
                    self._integrate(ahead.popleft().result())
            finally:
                for f in ahead:
                    f.cancel()

    def _cast(self, origin: np.ndarray, points_world: np.ndarray) -> Any:
        """The cells of one scan (compiled, without the GIL), or None when none are keyable."""
        o = np.asarray(origin, np.float64).reshape(3)
        pts = self.keyable(o, points_world)
        if pts is None:
            return None
        cells = grid_core.cast_points(pts, o, self.max_range or 0.0, *self._cast_args())
        return cells if cells.num_points else None

    def _integrate(self, cells: Any) -> None:
        if cells is None:
            return
        self.num_scans += 1
        self.num_points += cells.num_points
        self._apply(cells)

    def keyable(self, origin: np.ndarray, points_world: np.ndarray) -> np.ndarray | None:
        """The returns of a scan from ``origin`` that the 16-bit keys can hold, or None when
        the origin itself is beyond them (or not finite).

        Beyond the keys nothing can be stored: a diverged estimate's scan (or far returns) is
        left out, never an error that ends the run (issue 16).
        """
        pts = np.asarray(points_world, np.float64).reshape(-1, 3)
        reach = (KEY_OFFSET - 1) * self.resolution
        if not np.isfinite(origin).all() or np.abs(origin).max() >= reach:
            return None
        if (np.abs(pts) >= reach).any():
            pts = pts[(np.abs(pts) < reach).all(axis=1)]
        return pts

    def _cast_args(self) -> tuple[float, float, float, np.ndarray, float, float, int]:
        return (
            self._inv,
            self.free_ray_voxel,
            float(np.float32(self.ray_step * self._inv)),
            self._bkeys,
            self.void_margin,
            self.void_fraction,
            self.near_hit,
        )

    def _apply(self, cells: Any) -> None:
        """Grow the pool for a cast scan (here, with the GIL), then update it (without)."""
        if not cells.in_range:
            raise self._range_error()
        new = np.union1d(cells.missing_free, cells.missing_hit)
        new = new[~self._find_blocks(new)[0]]  # a scan cast ahead: some were allocated since
        if len(new):
            self._allocate(new)
        grid_core.apply_scan(
            cells,
            self._pool,
            self._bkeys,
            self._bslot,
            self.l_miss,
            self.l_hit,
            self.l_min,
            self.l_max,
            self._void,
            self._hits,
        )
        self.num_updates += cells.num_free + cells.num_hit

    # ------------------------------------------------------------------ queries
    def known(self) -> tuple[np.ndarray, np.ndarray]:
        """Keys (M, 3) int32 and log-odds (M,) float32 of every known cell (block order)."""
        keys = np.empty((self.num_known, 3), np.int32)
        lo = np.empty(self.num_known, np.float32)
        at = 0
        for k, v in self._known_chunks():
            keys[at : at + len(v)], lo[at : at + len(v)] = k, v
            at += len(v)
        return keys[:at], lo[:at]

    def known_summary(self) -> tuple[int, np.ndarray]:
        """The number of known cells and the keys (K, 3) int32 of the occupied ones, without
        gathering every known cell (the exploration figures need no more)."""
        total, occupied = 0, []
        for k, v in self._known_chunks():
            total += len(v)
            occupied.append(k[v >= 0])
        return total, np.concatenate(occupied) if occupied else np.zeros((0, 3), np.int32)

    def _known_chunks(
        self, slots: np.ndarray | None = None
    ) -> Iterator[tuple[np.ndarray, np.ndarray]]:
        """The known cells a few blocks at a time (of the block ``slots`` given, else all): a
        mine's millions of cells must not need a dozen (M, 3) int64 temporaries at once."""
        slots = np.arange(self._nblocks) if slots is None else np.asarray(slots, np.int64)
        for first in range(0, len(slots), _CHUNK_BLOCKS):
            chunk = slots[first : first + _CHUNK_BLOCKS]
            pool = self._pool[chunk]
            slot, local = np.nonzero(~np.isnan(pool))
            if not len(slot):
                continue
            base = unpack_keys(self._slot_bkey[chunk[slot]]) << _BB
            off = np.stack([local & (_BS - 1), (local >> _BB) & (_BS - 1), local >> 2 * _BB], 1)
            yield (base + off).astype(np.int32), pool[slot, local]

    def known_by_subtree(self, depth: int) -> Iterator[tuple[int, np.ndarray, np.ndarray]]:
        """The known cells grouped by their octree subtree at ``depth`` (≤ 12, so a block lies
        in one): (the subtree's key prefix as a Morton-ordered index, keys, log-odds), in
        Morton order. An OctoMap writer can then build one subtree at a time."""
        from luojia_map.grid.octomap import morton

        prefix = unpack_keys(self._slot_bkey[: self._nblocks]) >> (TREE_DEPTH - depth - _BB)
        code = morton(prefix)
        for c in np.unique(code):
            parts = list(self._known_chunks(np.flatnonzero(code == c)))
            if parts:
                keys, lo = zip(*parts, strict=True)
                yield int(c), np.concatenate(keys), np.concatenate(lo)

    def occupancy_of(self, points: np.ndarray) -> np.ndarray:
        """State (UNKNOWN/FREE/OCCUPIED) of the cells holding ``points`` (no allocation)."""
        keys = self.keys_of(np.asarray(points, float).reshape(-1, 3))
        out = np.full(len(keys), UNKNOWN, np.int8)
        ok, slot, local = self._locate(keys)
        val = self._pool[slot, local]
        out[ok] = np.where(np.isnan(val), UNKNOWN, np.where(val >= 0, OCCUPIED, FREE))
        return out

    def evidence_at(self, keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The scans that saw through and that hit each cell of ``keys`` (N, 3) (0 where
        never updated), without gathering every known cell (:meth:`evidence` on a mine's
        4.4 M cells made 400 MB of temporaries at the survey's memory peak)."""
        voids, hits = self._evidence_pools()
        keys = np.asarray(keys, np.int64).reshape(-1, 3)
        v, h = np.zeros(len(keys), np.uint16), np.zeros(len(keys), np.uint16)
        ok, slot, local = self._locate(keys)
        v[ok], h[ok] = voids[slot, local], hits[slot, local]
        return v, h

    def _locate(self, keys: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Which of ``keys`` (N, 3) lie in an allocated block, and the pool slot and local
        cell index of those that do."""
        ok, pos = self._find_blocks(pack_keys(keys >> _BB))
        local = keys[ok] & (_BS - 1)
        li = local[:, 0] | (local[:, 1] << _BB) | (local[:, 2] << 2 * _BB)
        return ok, self._bslot[pos[ok]], li

    @property
    def keeps_evidence(self) -> bool:
        """Whether the grid counts, per cell, the scans that saw through it and hit it."""
        return self._void is not None

    def _evidence_pools(self) -> tuple[np.ndarray, np.ndarray]:
        if self._void is None or self._hits is None:
            raise ValueError("this occupancy grid keeps no evidence counts (evidence=False)")
        return self._void, self._hits

    def evidence(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Keys (M, 3) of every known cell, with the scans that saw through it and hit it."""
        pool = self._pool[: self._nblocks]
        slot, local = np.nonzero(~np.isnan(pool))
        base = unpack_keys(self._slot_bkey[slot]) << _BB
        off = np.stack([local & (_BS - 1), (local >> _BB) & (_BS - 1), local >> 2 * _BB], axis=1)
        voids, hits = self._evidence_pools()
        return base + off, voids[slot, local], hits[slot, local]

    def dynamic_cells(
        self, min_scans: int, ratio: float, guard: float, floor: float = 1.0
    ) -> CellFlags:
        """The cells where a return at any time was a moving object (compiled
        ``classify_cells``): seen through by at least ``min_scans`` scans and ``ratio`` times
        as many as hit them, next to no surface (a cell hit over ``guard`` times as often as
        seen through, plus ``floor``)."""
        voids, hits = self._evidence_pools()
        flags = grid_core.classify_cells(
            voids, hits, self._bkeys, self._bslot, self._slot_bkey, self._nblocks,
            int(min_scans), float(ratio), float(guard), float(floor),
        )  # fmt: skip
        return CellFlags(self, flags)

    def set_cells(self, keys: np.ndarray, logodds: float) -> None:
        """Set known cells (OctoMap keys (N, 3)) to a log-odds value; NaN makes them unknown."""
        keys = np.asarray(keys, np.int64).reshape(-1, 3)
        if len(keys):
            self._pool.reshape(-1)[self._addresses(keys)] = np.float32(logodds)

    @property
    def num_known(self) -> int:
        return int((~np.isnan(self._pool[: self._nblocks])).sum())

    def to_dense(self) -> DenseGrid:
        """The known cells on a dense lattice aligned with the keys (origin = a cell corner)."""
        kmin = np.full(3, np.iinfo(np.int32).max, np.int64)
        kmax = np.full(3, np.iinfo(np.int32).min, np.int64)
        for keys, _ in self._known_chunks():  # the box first, then the cells: no (M, 3) at once
            kmin = np.minimum(kmin, keys.min(axis=0))
            kmax = np.maximum(kmax, keys.max(axis=0))
        if np.any(kmax < kmin):
            raise ValueError("the occupancy grid is empty")
        states = np.full(tuple(int(v) for v in kmax - kmin + 1), UNKNOWN, np.int8)
        for keys, lo in self._known_chunks():
            idx = keys - kmin.astype(np.int32)
            states[idx[:, 0], idx[:, 1], idx[:, 2]] = np.where(lo >= 0, OCCUPIED, FREE)
        origin = (kmin - KEY_OFFSET).astype(float) * self.resolution
        return DenseGrid(origin=origin, resolution=self.resolution, states=states)


def _grown(pool: np.ndarray, rows: int, used: int) -> np.ndarray:
    """A zeroed evidence pool of ``rows`` blocks holding the first ``used`` of ``pool``."""
    out = np.zeros((rows, _BLOCK_CELLS), pool.dtype)
    out[:used] = pool[:used]
    return out


class CellFlags:
    """A per-cell flag over a grid's blocks (taken at one moment: do not grow the grid)."""

    def __init__(self, grid: OccupancyGrid, flags: np.ndarray) -> None:
        self._inv = grid._inv
        self._bkeys, self._bslot = grid._bkeys, grid._bslot
        self._flags = flags

    def at(self, points: np.ndarray) -> np.ndarray:
        """The flag of each world point's cell (False where the grid has no cell)."""
        pts = np.ascontiguousarray(points, np.float64).reshape(-1, 3)
        return grid_core.lookup_cells(pts, self._inv, self._flags, self._bkeys, self._bslot) > 0

    @property
    def count(self) -> int:
        return int(np.count_nonzero(self._flags))
