"""The local point map: distance-based thinning, exact k-NN, a window that follows the sensor.

The map keeps at most one point per thinning voxel: by default the running mean of its
observations, or the observation nearest the voxel centre (FAST-LIO2's ``map_incremental``
rule: a new point enters only where no map point already covers its cell better). Points
that leave the cube around the sensor move to an archive (kept for ``map.ply`` but never
searched), so the searched map and the time per scan stay bounded on long tunnels.

The table and its search are the compiled core's ``VoxelIndex`` (``csrc/core.cpp``): the
voxels' points, intensities and counts in a hash of 2×2×2-voxel cells, updated in place at
each insertion and crop (the role of FAST-LIO2's ikd-Tree, Cai et al., arXiv 2102.10808,
without its rebuilds), and searched exactly: rings of cells until the k-th distance is below
everything unvisited.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Literal, overload

import numpy as np

from luojia_map.native import core

if TYPE_CHECKING:
    from luojia_map.config import MapSectionConfig

_OFFSET = 1 << 20  # voxel index offset so that packed keys are non-negative
_BITS = 21


def voxel_keys(points: np.ndarray, voxel: float) -> np.ndarray:
    """Pack integer voxel coordinates of (N, 3) points into sortable int64 keys."""
    ijk = np.floor(np.asarray(points, dtype=float) / voxel).astype(np.int64) + _OFFSET
    np.clip(ijk, 0, (1 << _BITS) - 1, out=ijk)
    return (ijk[:, 0] << (2 * _BITS)) | (ijk[:, 1] << _BITS) | ijk[:, 2]


@overload
def voxel_downsample(
    points: np.ndarray, voxel: float, values: np.ndarray, return_counts: Literal[True]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]: ...
@overload
def voxel_downsample(
    points: np.ndarray,
    voxel: float,
    values: np.ndarray | None = None,
    return_counts: bool = False,
) -> tuple[np.ndarray | None, ...]: ...
def voxel_downsample(
    points: np.ndarray,
    voxel: float,
    values: np.ndarray | None = None,
    return_counts: bool = False,
) -> tuple[np.ndarray | None, ...]:
    """Centroid of the points (and mean of ``values``) in each occupied voxel.

    The centroid (not a random point) averages the range noise away, as PCL's VoxelGrid does
    for FAST-LIO2's ``filter_size_surf``. ``return_counts`` adds the points per voxel.
    Voxels come in ascending key order (:func:`voxel_keys`), from one compiled hash pass.
    """
    if len(points) == 0 or voxel <= 0:
        pts = np.asarray(points, dtype=float)
        if return_counts:
            return pts, values, np.ones(len(pts), np.int64)
        return pts, values
    vals_in = np.zeros(0) if values is None else values
    out, vals, counts = core.voxel_centroids(points, voxel, vals_in, values is not None)
    return (out, vals, counts) if return_counts else (out, vals)


def get_voxel_map(config: MapSectionConfig) -> VoxelMap:
    """The estimator's map, every setting from the config's ``map`` section."""
    return VoxelMap(config.voxel, config.window_side, config.point_rule, config.mean_cap)


class VoxelMap:
    """Thinned point map with one point per ``voxel`` and exact k-NN search.

    ``rule`` decides what the voxel's point is: ``"nearest"`` keeps the observation nearest
    the voxel centre (FAST-LIO2); ``"mean"`` keeps the running mean of the observations in
    the voxel (count capped at ``mean_cap``, then an exponential average), which averages the
    range noise down over scans, so planes fitted to map points get sharper with time.
    ``window_side`` is the edge of the searched cube around the sensor (:meth:`follow`).
    Build it from the config with :func:`get_voxel_map`.
    """

    #: report.json's ``map.tree_rebuilds``: the index is updated in place, never rebuilt.
    rebuilds = 0

    def __init__(self, voxel: float, window_side: float, rule: str, mean_cap: int) -> None:
        if rule not in ("nearest", "mean"):
            raise ValueError(f"unknown map point rule {rule!r}")
        self.voxel = float(voxel)
        self.window_side = float(window_side)
        self.rule = rule
        self.mean_cap = int(mean_cap)
        self._index = core.VoxelIndex(self.voxel)
        self._window_center: np.ndarray | None = None
        self._archive_pts: list[np.ndarray] = []
        self._archive_int: list[np.ndarray] = []
        self._table_copy: tuple[np.ndarray, ...] | None = None  # until the index changes

    def __len__(self) -> int:
        return len(self._index)

    # The table, one row per voxel in ascending key order: a copy of the compiled index,
    # taken when asked (tests, all_points) and kept until the index changes.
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

    def _table(self) -> tuple[np.ndarray, ...]:
        if self._table_copy is None:
            self._table_copy = tuple(self._index.table())
        return self._table_copy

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
        self._table_copy = None
        return int(self._index.insert(pts, inten, self.rule == "mean", self.mean_cap))

    def knn(
        self, query: np.ndarray, k: int = 5, max_d2: float = np.inf
    ) -> tuple[np.ndarray, np.ndarray]:
        """k nearest map points of each query: (M, k, 3) points and (M, k) squared distances,
        ascending.

        Exact for every query whose k-th neighbour is within ``max_d2``; the search stops
        there, so other rows (and missing neighbours: a map smaller than k) have a k-th
        distance beyond ``max_d2`` or infinite.
        """
        return self._index.knn(np.asarray(query, dtype=float).reshape(-1, 3), k, max_d2)

    def follow(self, sensor: np.ndarray) -> int:
        """Move the local window with the sensor; returns the number of points archived.

        The cube is re-centred once the sensor has moved a quarter side from its centre, so
        cropping happens rarely.
        """
        sensor = np.asarray(sensor, dtype=float)
        if self._window_center is None:
            self._window_center = sensor.copy()
            return 0
        if np.max(np.abs(sensor - self._window_center)) < 0.25 * self.window_side:
            return 0
        self._window_center = sensor.copy()
        gone, gone_int = self._index.crop(sensor, 0.5 * self.window_side)
        if len(gone):
            self._table_copy = None
            self._archive_pts.append(gone)
            self._archive_int.append(gone_int)
        return len(gone)

    def all_points(self) -> tuple[np.ndarray, np.ndarray]:
        """The whole thinned map (local window + archive), one point per voxel."""
        live, live_int = self.points, self.intensity
        pts = np.concatenate([live, *self._archive_pts]) if self._archive_pts else live
        inten = np.concatenate([live_int, *self._archive_int]) if self._archive_int else live_int
        if self._archive_pts:
            _, first = np.unique(voxel_keys(pts, self.voxel), return_index=True)
            pts, inten = pts[first], inten[first]
        return pts, inten
