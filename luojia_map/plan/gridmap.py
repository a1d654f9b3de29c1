"""The planner's view of a DenseGrid: raw and inflated occupancy, components, clearance.

Everything outside the grid's bounding box is blocked ("outside the map"). Unknown cells
inside the box follow ``PlanConfig.unknown``: a bare point cloud has no free-space
information, so there "unknown" must mean free or nothing could be planned; a ray-cast
occupancy grid does know free space, so its unknown cells stay blocked.
"""

from __future__ import annotations

from functools import cached_property
from typing import cast

import numpy as np
from scipy import ndimage
from scipy.spatial import cKDTree

from luojia_map.errors import InputError
from luojia_map.grid.dense import FREE, OCCUPIED, UNKNOWN, DenseGrid
from luojia_map.plan.astar import LatticeSearch
from luojia_map.plan.config import PlanConfig


def ball(radius_cells: float) -> np.ndarray:
    """Spherical structuring element: offsets whose centre distance is <= radius_cells."""
    r = int(np.floor(radius_cells))
    ax = np.arange(-r, r + 1)
    gx, gy, gz = np.meshgrid(ax, ax, ax, indexing="ij")
    return gx**2 + gy**2 + gz**2 <= radius_cells**2 + 1e-9


class PlanningMap:
    """Occupancy for planning at the grid's resolution, inflated by the vehicle radius.

    The map's box edge counts as a wall for the inflation (outside is unknown), so plans
    keep the same clearance from it. The inflation ball has radius ``inflate/res + 0.5``
    cells so that any point of a free cell lies at least ``inflate - 0.37·res`` from every
    occupied cell centre (a centre-to-centre radius of exactly ``inflate`` would allow
    ``inflate - 0.87·res``).
    """

    def __init__(self, grid: DenseGrid, config: PlanConfig) -> None:
        if grid.states.ndim != 3 or min(grid.states.shape) < 1:
            raise InputError("the planning map must be a non-empty 3-D grid")
        self.grid = grid
        self.res = float(grid.resolution)
        self.origin = np.asarray(grid.origin, float)
        self.shape = np.array(grid.states.shape)
        self.inflate = float(config.inflate)
        self._search_limits = (config.astar_heap_budget, config.max_graph_edges)
        states = grid.states
        unknown = config.unknown
        if unknown == "auto":
            unknown = "occupied" if np.any(states == FREE) else "free"
        self.unknown_policy: str = unknown
        self.occupied = states == OCCUPIED
        blocked = self.occupied | (states == UNKNOWN) if unknown == "occupied" else self.occupied
        self.raw_blocked = blocked
        radius = self.inflate / self.res + 0.5 if self.inflate > 0 else 0.0
        if radius >= 1.0:
            # The box edge is inflated like a wall: beyond it nothing is known.
            r = int(np.floor(radius))
            padded = np.pad(blocked, r + 1, constant_values=True)
            grown = ndimage.binary_dilation(padded, structure=ball(radius))
            self.blocked = grown[(slice(r + 1, -(r + 1)),) * 3]
        else:
            self.blocked = blocked.copy()

    # ----------------------------------------------------------------------------- queries
    @property
    def lo(self) -> np.ndarray:
        return self.origin

    @property
    def hi(self) -> np.ndarray:
        return self.origin + self.shape * self.res

    def index_of(self, points: np.ndarray) -> np.ndarray:
        return np.floor((np.asarray(points, float) - self.origin) / self.res).astype(np.int64)

    def center_of(self, index: np.ndarray) -> np.ndarray:
        return self.origin + (np.asarray(index, float) + 0.5) * self.res

    def inside(self, points: np.ndarray) -> np.ndarray:
        idx = self.index_of(points)
        return np.all((idx >= 0) & (idx < self.shape), axis=-1)

    def _lookup(self, volume: np.ndarray, points: np.ndarray) -> np.ndarray:
        idx = self.index_of(points)
        ok = np.all((idx >= 0) & (idx < self.shape), axis=-1)
        out = np.ones(idx.shape[:-1], dtype=bool)  # outside the box counts as blocked
        good = idx[ok]
        out[ok] = volume[good[:, 0], good[:, 1], good[:, 2]]
        return out

    def is_blocked(self, points: np.ndarray) -> np.ndarray:
        """Inflated occupancy at world points (outside the box: blocked)."""
        return self._lookup(self.blocked, points)

    def is_occupied_raw(self, points: np.ndarray) -> np.ndarray:
        """Non-inflated occupancy (plus unknown when that policy blocks it) at world points."""
        return self._lookup(self.raw_blocked, points)

    # ------------------------------------------------------------------ derived, per map
    @cached_property
    def components(self) -> np.ndarray:
        """26-connected component label of every free (inflated) cell; 0 for blocked."""
        labels, _ = ndimage.label(~self.blocked, structure=np.ones((3, 3, 3), bool))
        return labels

    def query_region(self) -> tuple[int, bool]:
        """Label of the free region to draw random queries from, and whether it is enclosed.

        On a bare cloud, "free" includes the unknown space between the surveyed surfaces and
        the box (rock around a cave, space outside a building); that region touches the box
        edge, the surveyed interior does not. So: the largest component that stays clear of
        the box edge, else the largest one.
        """
        labels = self.components
        sizes = np.bincount(labels.ravel())
        sizes[0] = 0
        r = int(np.floor(self.inflate / self.res + 0.5)) + 1
        inner = tuple(slice(r, max(n - r, r)) for n in labels.shape)
        shell = np.ones(labels.shape, bool)
        shell[inner] = False
        enclosed = sizes.copy()
        enclosed[np.unique(labels[shell])] = 0
        if enclosed.max() > 0:
            return int(np.argmax(enclosed)), True
        return int(np.argmax(sizes)), False

    @cached_property
    def lattice(self) -> LatticeSearch:
        """The A* searcher over the inflated occupancy (kept so its graph is built once)."""
        heap_budget, max_graph_edges = self._search_limits
        return LatticeSearch(
            self.blocked,
            heap_budget=heap_budget,
            max_graph_edges=max_graph_edges,
            labels=self.components,
        )

    @cached_property
    def _obstacle_tree(self) -> cKDTree | None:
        idx = np.argwhere(self.raw_blocked)
        return cKDTree(self.center_of(idx)) if len(idx) else None

    def clearance(self, points: np.ndarray) -> np.ndarray:
        """Distance (m) from points to the nearest occupied cell centre (inf if none)."""
        pts = np.asarray(points, float).reshape(-1, 3)
        if self._obstacle_tree is None:
            return np.full(len(pts), np.inf)
        d, _ = self._obstacle_tree.query(pts)
        return cast(np.ndarray, d)  # scipy's stubs: a float for one point; (N, 3) in, (N,) out

    def free_cells(self) -> np.ndarray:
        """Indices (M, 3) of the inflated-free cells."""
        return np.argwhere(~self.blocked)

    def nearest_free(self, point: np.ndarray) -> np.ndarray | None:
        """Centre of the inflated-free cell nearest ``point`` (None: the map has none).

        Searched in growing cubes around the point's cell (clipped into the box), so a
        query near free space looks at a few hundred cells, not the whole grid. Every cell
        outside a cube of half-side r cells lies more than ``r - 0.5`` cells from the point
        (from its nearest point in the box, if it lies outside, which is nearer still), so
        the cube's nearest free cell is the answer once it is that close.
        """
        p = np.asarray(point, float).reshape(3)
        centre = np.clip(self.index_of(p[None])[0], 0, self.shape - 1)
        reach = int(self.shape.max())
        r = 4
        while True:
            lo = np.maximum(centre - r, 0)
            hi = np.minimum(centre + r + 1, self.shape)
            window = ~self.blocked[lo[0] : hi[0], lo[1] : hi[1], lo[2] : hi[2]]
            if window.any():
                pts = self.center_of(np.argwhere(window) + lo)
                d = np.linalg.norm(pts - p, axis=1)
                best = int(np.argmin(d))
                if d[best] <= (r - 0.5) * self.res or r >= reach:
                    return np.asarray(pts[best])
            elif r >= reach:
                return None
            r *= 2

    def signed_distance_field(
        self, lo: np.ndarray | None = None, hi: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Signed distance (m) to the inflated obstacle surface at cell centres, and the
        world corner of the first cell (the ESDF baseline).

        ``lo``/``hi`` (world) crop the box, as a local planner keeps an ESDF only around
        its path. Positive in free space, negative inside; two Euclidean distance
        transforms. Not cached: the benchmark charges it to every plan.
        """
        i0 = np.zeros(3, int) if lo is None else np.clip(self.index_of(lo), 0, self.shape - 1)
        i1 = self.shape if hi is None else np.clip(self.index_of(hi) + 1, i0 + 1, self.shape)
        sub = self.blocked[i0[0] : i1[0], i0[1] : i1[1], i0[2] : i1[2]]
        origin = self.origin + i0 * self.res
        if not sub.any():
            return np.full(sub.shape, 1e3), origin
        if sub.all():
            return np.full(sub.shape, -1e3), origin
        outside = ndimage.distance_transform_edt(~sub)
        inside = ndimage.distance_transform_edt(sub)
        # Cell centres sit half a cell from the boundary between free and blocked cells.
        return np.where(sub, -(inside - 0.5), outside - 0.5) * self.res, origin
