"""The per-scan point filter: blind range, max range, Livox noise tags, every Nth point."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from luojia_map.types import LidarScan


def noise_tagged(tag: np.ndarray) -> np.ndarray:
    """Returns whose Livox tag marks them noise: spatial (bits 0-1) or intensity (bits 2-3)
    confidence 01, high-confidence noise in the livox_ros_driver2 point format."""
    return ((tag & 0x03) == 0x01) | ((tag & 0x0C) == 0x04)


@dataclass
class ScanFilter:
    """Per-scan point filter: blind range, max range, Livox noise tags, every Nth point.

    Livox tag bits 0-1 (spatial) and 2-3 (intensity) equal to 01 mark high-confidence noise
    (dust, rain, near-range crosstalk) in the livox_ros_driver2 point format; those go when
    ``drop_noise_tags``. Non-finite and all-zero points (missing returns) always go.
    """

    blind: float = 0.5
    max_range: float | None = None
    drop_noise_tags: bool = True
    every_nth: int = 1

    def apply(self, scan: LidarScan) -> LidarScan:
        """The scan with only the points that pass (the same object when all of them do)."""
        p = scan.points
        r2 = np.einsum("ij,ij->i", p, p, dtype=np.float64) if len(p) else np.zeros(0)
        keep = np.isfinite(r2) & (r2 > 0) & (r2 >= self.blind * self.blind)
        if self.max_range is not None:
            keep &= r2 <= self.max_range * self.max_range
        if self.drop_noise_tags:
            keep &= ~noise_tagged(scan.tag)
        if self.every_nth > 1:
            idx = np.flatnonzero(keep)[:: self.every_nth]
            return scan.select(idx)
        return scan if keep.all() else scan.select(keep)
