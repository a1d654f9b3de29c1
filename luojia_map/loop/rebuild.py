"""``map.ply`` and ``occupancy.bt`` again, from kept scans placed at the optimised poses.

The thinned map and the grid are built while the filter runs, at its poses; once the loop
closure moves those poses, both are rebuilt by the same rules (each scan voxelised at
``preprocess.scan_voxel`` into a fresh :class:`~luojia_map.mapping.voxel_map.VoxelMap`, each
deskewed scan ray-cast into a fresh grid). The scans are kept in a :class:`ScanSpool`, a
temporary file of their deskewed points in the body frame (16 bytes a point, about 96 MB a
minute of MID-360 flight at the default ``every_nth``, on disk, never in memory), deleted
when the run ends. Runs without an accepted closure never read it.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

from luojia_map.config import MapConfig
from luojia_map.mapping.voxel_map import get_voxel_map, voxel_downsample


class ScanSpool:
    """Every scan's deskewed points (IMU body frame), intensities and LiDAR origin, on disk."""

    def __init__(self, folder: str | os.PathLike[str] | None = None) -> None:
        # unnamed (O_TMPFILE where the file system has it): even a kill -9 leaves nothing
        self._file = tempfile.TemporaryFile(prefix=".luojia-scans-", dir=folder)
        self._index: list[tuple[int, int, np.ndarray]] = []  # byte offset, points, origin
        self._reach: list[float] = []  # each scan's farthest return from the body origin
        self._offset = 0

    def __len__(self) -> int:
        return len(self._index)

    def append(
        self,
        R: np.ndarray,
        p: np.ndarray,
        origin: np.ndarray,
        points_world: np.ndarray,
        intensity: np.ndarray,
    ) -> None:
        """Keep one scan, given at the filter's pose (R, p)."""
        pts = np.asarray(points_world, float).reshape(-1, 3)
        body = ((pts - p) @ R).astype(np.float32)
        inten = np.asarray(intensity, np.float32).reshape(-1)[: len(body)]
        self._file.write(body.tobytes())
        self._file.write(inten.tobytes())
        self._index.append((self._offset, len(body), R.T @ (np.asarray(origin, float) - p)))
        self._reach.append(float(np.sqrt(np.max(np.sum(body**2, axis=1)))) if len(body) else 0.0)
        self._offset += body.nbytes + inten.nbytes

    @property
    def reach(self) -> np.ndarray:
        """(n,) each scan's farthest return from its body origin (m)."""
        return np.array(self._reach, float)

    def scans(self) -> Iterator[tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """(origin, points, intensity) of every scan in the body frame, in order."""
        self._file.flush()
        for offset, n, origin in self._index:
            self._file.seek(offset)
            raw = self._file.read(16 * n)
            pts = np.frombuffer(raw, np.float32, 3 * n).reshape(n, 3)
            inten = np.frombuffer(raw, np.float32, n, offset=12 * n)
            yield origin, pts, inten
        self._file.seek(0, os.SEEK_END)

    def close(self) -> None:
        self._file.close()


@dataclass
class Rebuilt:
    """The thinned map and (when asked for) the occupancy builder at the new poses."""

    points: np.ndarray
    intensity: np.ndarray
    occupancy: Any  # a TimedOccupancy, or None


def rebuild(spool: ScanSpool, poses: np.ndarray, cfg: MapConfig, grid: bool) -> Rebuilt:
    """Place every spooled scan at ``poses`` (N, 4, 4) and build the map (and grid) anew."""
    vmap = get_voxel_map(cfg.map)
    occupancy = _occupancy(cfg) if grid else None

    def into_map(origin: np.ndarray, body: np.ndarray, inten: np.ndarray, T: np.ndarray) -> None:
        if len(body):
            ds, ds_int = voxel_downsample(
                body.astype(float), cfg.preprocess.scan_voxel, inten.astype(float)
            )
            vmap.insert(ds @ T[:3, :3].T + T[:3, 3], ds_int)
        vmap.follow(origin)

    scans = placed(spool, poses, into_map)
    if occupancy is not None:
        occupancy.insert_scans(scans)
    else:
        for _ in scans:
            pass
    points, intensity = vmap.all_points()
    return Rebuilt(points, intensity, occupancy)


def cast_grid(spool: ScanSpool, poses: np.ndarray, cfg: MapConfig) -> Any:
    """Only the grid (a TimedOccupancy) of every spooled scan at ``poses`` (N, 4, 4): the
    grid ``luojia map`` leaves to the end when loop closure is on (see pipeline)."""
    occupancy = _occupancy(cfg)
    occupancy.insert_scans(placed(spool, poses))
    return occupancy


def placed(
    spool: ScanSpool,
    poses: np.ndarray,
    visit: Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray], None] | None = None,
) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """(origin, world points float32) of each spooled scan with points, at ``poses``, for a
    grid's casters; ``visit(origin, body points, intensity, pose)`` sees every scan first."""
    for T, (origin_b, pts, inten) in zip(poses, spool.scans(), strict=True):
        R, p = T[:3, :3], T[:3, 3]
        origin = R @ origin_b + p
        if visit is not None:
            visit(origin, pts, inten, T)
        if len(pts):
            yield origin, (pts @ R.T + p).astype(np.float32)


def _occupancy(cfg: MapConfig) -> Any:
    from luojia_map.grid import get_occupancy_builder

    return get_occupancy_builder(cfg.occupancy, evidence=cfg.survey.enabled)
