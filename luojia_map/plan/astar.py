"""A* on the 3-D occupancy lattice, 26-connected, octile (diagonal-distance) heuristic.

The open list is a binary heap (heapq), the grid a padded bytearray so neighbour lookups
are plain integer offsets with no bounds checks: per expansion the work is 26 byte reads,
about 10 µs in CPython. The heuristic is the 3-D octile distance (exact cost on an empty
lattice), scaled by 1 + 1e-3 as a tie-breaker the way EGO-Planner's ``dyn_a_star`` does.

Measured (100×80×30 cells, pillars and a wall with a gap): a direct query expands ~1 k
nodes (15 ms); a query that must detour expands ~12 k (125 ms), while
``scipy.sparse.csgraph.dijkstra`` over the whole free-cell graph takes ~65 ms once the
graph exists. So A* runs first with a node budget, and a query that exhausts it is handed
to the compiled Dijkstra on a graph built once per map (when the graph is small enough).
"""

from __future__ import annotations

import heapq
import math

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

SQ2, SQ3 = math.sqrt(2.0), math.sqrt(3.0)
TIE_BREAK = 1.0 + 1e-3


class LatticeSearch:
    """A reusable A* searcher over a fixed blocked volume (one per map)."""

    def __init__(
        self,
        blocked: np.ndarray,
        *,
        heap_budget: int,
        max_graph_edges: int,
        labels: np.ndarray | None = None,
    ) -> None:
        self.shape = tuple(int(s) for s in blocked.shape)
        padded = np.pad(blocked.astype(np.uint8), 1, constant_values=1)
        self._pshape = padded.shape
        self._blocked = bytearray(padded.ravel().tobytes())
        sy, sz = self._pshape[1] * self._pshape[2], self._pshape[2]
        self._strides = (sy, sz)
        nbrs = []
        for dx in (-1, 0, 1):
            for dy in (-1, 0, 1):
                for dz in (-1, 0, 1):
                    n = abs(dx) + abs(dy) + abs(dz)
                    if n:
                        cost = (1.0, SQ2, SQ3)[n - 1]
                        nbrs.append((dx * sy + dy * sz + dz, cost, dx, dy, dz))
        self._nbrs = tuple(nbrs)
        self._free_mask = ~padded.astype(bool).ravel()
        # Component labels (26-connected free regions) let the graph cover only the region
        # a query lives in: a cave tube rather than the whole box around it.
        self._labels = None if labels is None else np.pad(labels.astype(np.int32), 1).ravel()
        self.heap_budget = heap_budget
        self.max_graph_edges = max_graph_edges
        self._graphs: dict[int, tuple[csr_matrix, np.ndarray, np.ndarray] | None] = {}
        self._hard_queries = 0

    def _build_graph(self, flat_start: int) -> tuple[csr_matrix, np.ndarray, np.ndarray] | None:
        """Graph of the free cells (of the start's component when labels are known), 26
        edges a cell, float32 weights; None if it would exceed ``max_graph_edges``."""
        key = int(self._labels[flat_start]) if self._labels is not None else 0
        if key in self._graphs:
            return self._graphs[key]
        free = self._free_mask if self._labels is None else self._labels == key
        nodes = np.flatnonzero(free)
        if len(nodes) * 26 > self.max_graph_edges:
            self._graphs[key] = None
            return None
        cid = np.full(free.size, -1, dtype=np.int64)
        cid[nodes] = np.arange(len(nodes))
        rows, cols, weights = [], [], []
        for off, cost, *_ in self._nbrs:
            nb = nodes + off
            ok = free[nb]
            rows.append(cid[nodes[ok]])
            cols.append(cid[nb[ok]])
            weights.append(np.full(int(ok.sum()), cost, dtype=np.float32))
        graph = csr_matrix(
            (np.concatenate(weights), (np.concatenate(rows), np.concatenate(cols))),
            shape=(len(nodes), len(nodes)),
        )
        self._graphs[key] = (graph, nodes, cid)
        return self._graphs[key]

    def prepare(self, cell: np.ndarray) -> bool:
        """Build the Dijkstra graph of ``cell``'s region now (a per-map cost, so benchmarks
        can keep it out of per-query times); False if the region is too large for one."""
        return self._build_graph(self._flat(cell)) is not None

    def _flat(self, idx: np.ndarray) -> int:
        i, j, k = (int(v) + 1 for v in idx)
        return i * self._strides[0] + j * self._strides[1] + k

    def _unflat(self, flat: np.ndarray) -> np.ndarray:
        sy, sz = self._strides
        i, rem = np.divmod(flat, sy)
        j, k = np.divmod(rem, sz)
        return np.stack([i, j, k], axis=-1) - 1

    def is_free(self, idx: np.ndarray) -> bool:
        if np.any(np.asarray(idx) < 0) or np.any(np.asarray(idx) >= self.shape):
            return False
        return not self._blocked[self._flat(idx)]

    def search(
        self, start: np.ndarray, goal: np.ndarray, max_expansions: int
    ) -> tuple[np.ndarray | None, int]:
        """Cell path (K, 3) from start to goal (both included), or None; and the expansions.

        Start and goal must be free cells (the caller reports why not). A* runs up to
        ``heap_budget`` expansions; then (from the second such query on, or once
        :meth:`prepare` ran) the compiled Dijkstra finishes the query if the region's graph
        fits ``max_graph_edges``, else A* restarts with ``max_expansions``.
        """
        budget = min(self.heap_budget, max_expansions)
        path, expansions = self._astar(start, goal, budget)
        if path is not None or expansions <= budget:
            return path, expansions
        # Building the graph costs about as much as a few long heap searches: worth it
        # from the second hard query on a map (batches), not for a single CLI query.
        self._hard_queries += 1
        flat = self._flat(start)
        key = int(self._labels[flat]) if self._labels is not None else 0
        built = self._build_graph(flat) if self._hard_queries > 1 or key in self._graphs else None
        if built is None:
            path, more = self._astar(start, goal, max_expansions)
            return path, expansions + more
        graph, nodes, cid = built
        s, g = cid[self._flat(start)], cid[self._flat(goal)]
        if g < 0:  # the goal lies in another component
            return None, expansions
        # A bounded search first (most detours are < 3x the straight distance), then all.
        d = np.abs(np.asarray(goal) - np.asarray(start))
        bound = 3.0 * float(np.linalg.norm(d)) + 30.0
        dist, pred = dijkstra(graph, indices=s, return_predecessors=True, limit=bound)
        if not np.isfinite(dist[g]):
            dist, pred = dijkstra(graph, indices=s, return_predecessors=True)
        if not np.isfinite(dist[g]):
            return None, expansions + int(np.isfinite(dist).sum())
        chain = [g]
        while pred[chain[-1]] >= 0:
            chain.append(pred[chain[-1]])
        return self._unflat(nodes[np.array(chain[::-1])]), expansions + int(np.isfinite(dist).sum())

    def _astar(
        self, start: np.ndarray, goal: np.ndarray, max_expansions: int
    ) -> tuple[np.ndarray | None, int]:
        """Heap A*; returns (None, budget + 1) when the budget ran out before the goal."""
        s, g = self._flat(start), self._flat(goal)
        blocked = self._blocked
        if blocked[s] or blocked[g]:
            return None, 0
        sy, sz = self._strides
        gi, gr = divmod(g, sy)
        gj, gk = divmod(gr, sz)
        a, b, c = SQ3 - SQ2, SQ2 - 1.0, 1.0

        def h(i: int, j: int, k: int) -> float:
            dx, dy, dz = abs(i - gi), abs(j - gj), abs(k - gk)
            lo, hi = min(dx, dy, dz), max(dx, dy, dz)
            mid = dx + dy + dz - lo - hi
            return (a * lo + b * mid + c * hi) * TIE_BREAK

        si, sr = divmod(s, sy)
        sj, sk = divmod(sr, sz)
        gcost: dict[int, float] = {s: 0.0}
        parent: dict[int, int] = {s: -1}
        closed = bytearray(len(blocked))
        heap = [(h(si, sj, sk), 0.0, s, si, sj, sk)]
        expansions = 0
        nbrs = self._nbrs
        push, pop = heapq.heappush, heapq.heappop
        found = False
        while heap:
            _, gc, node, i, j, k = pop(heap)
            if closed[node]:
                continue
            if node == g:
                found = True
                break
            closed[node] = 1
            expansions += 1
            if expansions > max_expansions:
                break
            for off, cost, dx, dy, dz in nbrs:
                nb = node + off
                if blocked[nb] or closed[nb]:
                    continue
                ng = gc + cost
                if ng < gcost.get(nb, math.inf):
                    gcost[nb] = ng
                    parent[nb] = node
                    ni, nj, nk = i + dx, j + dy, k + dz
                    push(heap, (ng + h(ni, nj, nk), ng, nb, ni, nj, nk))
        if not found:
            return None, expansions
        chain = [g]
        while parent[chain[-1]] != -1:
            chain.append(parent[chain[-1]])
        return self._unflat(np.array(chain[::-1], dtype=np.int64)), expansions
