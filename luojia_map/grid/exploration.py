"""The exploration figures of report.json: the site's box, explored volume, efficiencies.

:func:`exploration_stats` reads them off an :class:`~luojia_map.grid.occupancy.OccupancyGrid`;
:class:`TimedOccupancy` is the mapping pipeline's grid builder, which also times its own
updates, and :func:`get_occupancy_builder` makes one from ``MapConfig.occupancy``.
"""

from __future__ import annotations

import time
from collections.abc import Iterable
from typing import TYPE_CHECKING, Any

import numpy as np

from luojia_map.grid.occupancy import KEY_OFFSET, OccupancyGrid

if TYPE_CHECKING:
    from luojia_map.config import OccupancyConfig


def get_occupancy_builder(config: OccupancyConfig, evidence: bool = True) -> TimedOccupancy:
    """The pipeline's timed grid, every setting from the config's ``occupancy`` section;
    ``evidence``: count the scans that saw through and hit each cell (the survey's cleaning
    needs them; nothing else does)."""
    grid = OccupancyGrid(
        config.resolution,
        prob_hit=config.prob_hit,
        prob_miss=config.prob_miss,
        max_range=config.max_range,
        void_margin=config.void_margin,
        void_fraction=config.void_fraction,
        evidence=evidence,
    )
    return TimedOccupancy(grid)


def exploration_stats(
    grid: OccupancyGrid, flight_time_s: float, build_time_s: float
) -> dict[str, Any]:
    """Explored volume and exploration efficiency of a grid, both ways.

    - ``explored_volume_m3`` = known (free + occupied) cells × cell volume;
    - ``bbox_volume_m3`` = the site's box: gravity-aligned, at the yaw of least footprint,
      between the outer walls / floor / ceiling found in the occupied cells (see
      :func:`site_box`) — like a surveyor's 6.28 × 4.74 × 3 m, whatever the first
      pose's heading; rays leaving through openings do not grow it;
    - ``efficiency_flight_m3_per_s`` = explored volume / flight time;
    - ``efficiency_build_m3_per_s`` = bbox volume / map-building time — the LUOJIA paper's
      Table 2 figure (89.30 m³ / 88.83 m³/s = 1.005 s).
    """
    n_known, occ_keys = grid.known_summary()
    n_occ = len(occ_keys)
    size, yaw, zmin = np.zeros(3), 0.0, float("nan")
    if n_occ:
        c = (occ_keys - KEY_OFFSET + 0.5) * grid.resolution
        size, yaw = site_box(c, grid.resolution)
        zmin = float(c[:, 2].min())
    explored = n_known * grid.resolution**3
    bbox = float(np.prod(size))

    def _per(v: float, t: float) -> float:
        return float(v / t) if t and t > 0 else float("nan")

    return {
        "resolution_m": grid.resolution,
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
        "free_cells": int(n_known - n_occ),
    }


def site_box(centres: np.ndarray, res: float) -> tuple[np.ndarray, float]:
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
    """Distance between the two bounding surfaces along one axis (see :func:`site_box`)."""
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

    def __init__(self, grid: OccupancyGrid) -> None:
        self.grid = grid
        self.seconds = 0.0  # wall time inside insert_scan
        self.cpu_seconds = 0.0

    def insert_scan(self, origin_world: np.ndarray, points_world: np.ndarray) -> None:
        w, c = time.perf_counter(), time.thread_time()  # this thread's CPU, not the process's
        self.grid.insert_scan(origin_world, points_world)
        self.seconds += time.perf_counter() - w
        self.cpu_seconds += time.thread_time() - c

    def insert_scans(self, scans: Iterable[tuple[np.ndarray, np.ndarray]]) -> None:
        """Many scans at once, cast in parallel (:meth:`OccupancyGrid.insert_scans`)."""
        w = time.perf_counter()
        self.grid.insert_scans(scans)
        self.seconds += time.perf_counter() - w

    def report(self, flight_time_s: float, processing_time_s: float) -> dict[str, Any]:
        """Exploration figures (see :func:`exploration_stats`) plus timing.

        ``processing_time_s`` is the whole map-building wall time (the paper's denominator);
        ``occupancy_time_s`` is the wall time spent in :meth:`insert_scan`. When the grid runs
        on its own thread (``luojia map``) that time overlaps the estimator, so
        ``occupancy_share_of_mapping`` (it over the rest) is an upper bound on what the grid
        adds; ``luojia map`` adds ``occupancy_wait_s`` and ``occupancy_added_share``, the
        time the estimator waited for the grid thread, and ``benchmarks/bench_grid.py``
        measures the addition against a run without the grid.
        """
        out = exploration_stats(self.grid, flight_time_s, processing_time_s)
        rest = processing_time_s - self.seconds
        out["occupancy_time_s"] = self.seconds
        out["occupancy_share_of_mapping"] = self.seconds / rest if rest > 0 else float("nan")
        out["scans"] = self.grid.num_scans
        return out
