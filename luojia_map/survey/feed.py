"""The survey's share of mapping: each deskewed scan into the scan store.

While the estimator runs, every deskewed scan (world points at its odometry pose, with the
returns ``preprocess.every_nth`` kept from the estimator beyond ``survey.every_point_beyond``) is
written to the :class:`~luojia_map.survey.store.ScanStore`, in the compiled core, on the
survey's own thread, and sorted into the final pass's tiles at the odometry pose (spilled
to disk a batch at a time: nothing grows in memory). The survey voxels are built after
mapping, tile by tile (:mod:`luojia_map.survey.final_pass`), at the final poses: from these
tiles when those are the odometry's, else from the store (no voxels summed live only to be
summed again when loop closure moves the scans).
"""

from __future__ import annotations

import numpy as np

from luojia_map.config import MapConfig
from luojia_map.survey.store import ScanStore


class SurveyFeed:
    """The scan store of one run."""

    def __init__(self, store: ScanStore, config: MapConfig) -> None:
        self.store = store
        self.config = config
        store.fill_tiles(config)  # the final pass's tiles, filled on this thread as it stores

    def add(
        self,
        stamp: float,
        R: np.ndarray,
        p: np.ndarray,
        points_world: np.ndarray,
        times: np.ndarray,
        intensity: np.ndarray,
        rest: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
    ) -> None:
        """One scan, its world points at the odometry pose (R, p) at ``stamp``; ``rest``:
        the returns the estimator skipped (``ScanResult.rest``), stored with them."""
        registered = len(points_world)
        if rest is not None and len(rest[0]):
            points_world = np.concatenate([np.asarray(points_world, np.float32), rest[0]])
            times = np.concatenate([times, rest[1]])
            intensity = np.concatenate([intensity, rest[2]])
        self.store.append(stamp, R, p, points_world, times, intensity, registered)
