"""A dense 3-D voxel grid: the common currency between occupancy, planning and export.

States are int8: -1 unknown, 0 free, 1 occupied. Cell (i, j, k) spans
``origin + resolution * [i, i+1) × [j, j+1) × [k, k+1)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

UNKNOWN, FREE, OCCUPIED = -1, 0, 1


@dataclass
class DenseGrid:
    """Occupancy states on a regular lattice."""

    origin: np.ndarray  # (3,) world coordinates of the corner of cell (0, 0, 0)
    resolution: float
    states: np.ndarray  # (nx, ny, nz) int8

    @property
    def shape(self) -> tuple[int, int, int]:
        return tuple(self.states.shape)

    @property
    def occupied(self) -> np.ndarray:
        return self.states == OCCUPIED

    def index_of(self, points: np.ndarray) -> np.ndarray:
        """Integer cell indices (..., 3) of world points (may lie outside the grid)."""
        return np.floor((np.asarray(points, float) - self.origin) / self.resolution).astype(
            np.int64
        )

    def center_of(self, index: np.ndarray) -> np.ndarray:
        """World coordinates of cell centres for integer indices (..., 3)."""
        return self.origin + (np.asarray(index, float) + 0.5) * self.resolution

    def contains(self, index: np.ndarray) -> np.ndarray:
        """Whether integer indices (..., 3) lie inside the grid."""
        idx = np.asarray(index)
        return np.all((idx >= 0) & (idx < np.array(self.shape)), axis=-1)

    @staticmethod
    def from_points(points: np.ndarray, resolution: float, padding: int = 1) -> DenseGrid:
        """Occupied where points fall, unknown elsewhere; the box covers the points plus padding."""
        pts = np.asarray(points, float).reshape(-1, 3)
        if len(pts) == 0:
            raise ValueError("cannot build a grid from zero points")
        lo = np.floor(pts.min(axis=0) / resolution) * resolution - padding * resolution
        hi = pts.max(axis=0)
        shape = np.floor((hi - lo) / resolution).astype(int) + 1 + padding
        states = np.full(tuple(shape), UNKNOWN, dtype=np.int8)
        idx = np.floor((pts - lo) / resolution).astype(np.int64)
        states[idx[:, 0], idx[:, 1], idx[:, 2]] = OCCUPIED
        return DenseGrid(origin=lo, resolution=float(resolution), states=states)
