"""The survey's share of mapping: each scan into the scan store and the live survey voxels.

While the estimator runs, every deskewed scan (world points at its odometry pose) is written
to the :class:`~luojia_map.survey.store.ScanStore` and summed into the survey voxels
(:class:`_grid_core.VoxelCloud`) at once, both in the compiled core. When the final poses
are the odometry's, the final pass takes these voxels as they are (it only leaves out the
dynamic ones), so survey.ply costs no second read of the flight; when loop closure moves
the scans, the final pass reads the store again at the new poses.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from luojia_map.config import MapConfig
from luojia_map.native import grid_core
from luojia_map.survey.store import ScanStore


class SurveyFeed:
    """The scan store and the live survey voxels of one run."""

    def __init__(self, store: ScanStore, config: MapConfig) -> None:
        self.store = store
        self.voxels: Any = grid_core.VoxelCloud(survey_voxel(config))

    def add(
        self,
        stamp: float,
        R: np.ndarray,
        p: np.ndarray,
        points_world: np.ndarray,
        times: np.ndarray,
        intensity: np.ndarray,
    ) -> None:
        """One scan, its world points at the odometry pose (R, p) at ``stamp``."""
        index = len(self.store)
        self.store.append(stamp, R, p, points_world, times, intensity)
        self.voxels.add(points_world, intensity, times, index)


def survey_voxel(config: MapConfig) -> float:
    """The voxel the survey sums points in: ``survey.voxel``, or with 0 (every point kept)
    ``survey.confirm_voxel``, where the noise test counts scans."""
    sv = config.survey
    return sv.voxel if sv.voxel > 0 else sv.confirm_voxel
