"""A stand-in for the compiled ``luojia_map._core`` made of the numpy references.

:class:`ReferenceCore` has the compiled module's functions with the same arguments and
results; :func:`use_reference_core` puts it where the library calls the compiled core, so a
whole odometry run can be repeated on the references and compared with the compiled one.
"""

from __future__ import annotations

import importlib
from typing import Any

import numpy as np
import pytest

from luojia_map.lio.ieskf import Segments

from . import codec, ieskf, matching, scan, voxel_map

Array = np.ndarray

#: The library modules that reach the compiled core through their module-level ``core``.
CALLERS = (
    "luojia_map.io.codec",
    "luojia_map.lio.ieskf",
    "luojia_map.lio.matching",
    "luojia_map.lio.scan",
    "luojia_map.mapping.voxel_map",
)


class ReferenceCore:
    """``luojia_map._core``'s interface, each kernel its numpy reference."""

    select_points = staticmethod(scan.select_points)
    propagate = staticmethod(ieskf.propagate)
    fit_planes = staticmethod(matching.valid_planes)
    custom_points = staticmethod(codec.custom_points)
    VoxelIndex = voxel_map.VoxelTable

    @staticmethod
    def deskew(q: Array, times: Array, *seg_and_end: Array) -> Array:
        """(points, times, seg t R p v w acc, R_end, p_end), as the compiled ``deskew``."""
        *seg, R_end, p_end = seg_and_end
        return scan.undistort(q, times, Segments(*seg), R_end, p_end)

    @staticmethod
    def accumulate(
        pb: Array, n: Array, d: Array, sqrt_range: Array, prior: Array, *rest: Any
    ) -> tuple:
        """An empty ``prior`` means none, as for the compiled ``accumulate``."""
        return matching.accumulate(pb, n, d, sqrt_range, prior if len(prior) else None, *rest)

    @staticmethod
    def voxel_centroids(points: Array, voxel: float, values: Array, has_values: bool) -> tuple:
        pts = np.asarray(points, float)
        return voxel_map.voxel_downsample(pts, voxel, values if has_values else None)


def use_reference_core(mp: pytest.MonkeyPatch) -> None:
    """Make every library caller of the compiled core call :class:`ReferenceCore` (undone
    when ``mp`` is)."""
    for name in CALLERS:
        mp.setattr(importlib.import_module(name), "core", ReferenceCore)
