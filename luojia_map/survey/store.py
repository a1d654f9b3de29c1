"""The scan store: every deskewed scan of a run, streamed to disk, read back one at a time.

``luojia map`` appends each scan as the estimator finishes it: the points in the world at the
scan's odometry pose, float32 exactly as the estimator gives them (nothing to transform while
mapping), each point's time after the scan's end (float32 s) and its intensity (float32),
with the scan's index, end time and odometry pose kept in a small index. The final pass
(:mod:`luojia_map.survey.final_pass`) reads the scans back in order and places them at their
*final* poses, which loop closure may have changed: a scan's points are moved by its final
pose times the inverse of its odometry pose, so nothing about its place is frozen into the
store. Memory stays flat (a scan is written and forgotten; the index holds about 0.1 MB per
minute); the disk holds 20 bytes per point: the estimator's (``preprocess.every_nth = 2``,
about 120 MB per minute of MID-360 flight) and the returns beyond
``survey.every_point_beyond`` it skips (130-150 MB per minute in all on the simulated lab,
corridor and cave, 200 MB in a mine, where most returns are far). The first
``registered`` points of a scan are the estimator's. The store is an unnamed file in
the output folder (``O_TMPFILE``): it is gone when the run ends, however it ends (a kill -9
included).
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from luojia_map.native import grid_core

if TYPE_CHECKING:
    from luojia_map.config import MapConfig
    from luojia_map.survey.tiles import TileSpill

#: Records the live tiles buffer before a flush (~8 MB while mapping, beside the estimator).
LIVE_TILE_BUFFER = 1 << 18

#: One stored point.
RECORD = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("dt", "<f4"), ("i", "<f4")])


@dataclass(frozen=True)
class StoredScan:
    """One scan read back from the store."""

    index: int  # the scan's index in the run (scans.csv row, survey.ply ``scan``)
    stamp: float  # end time (recording clock); the body frame is the IMU's at this time
    stored: np.ndarray  # (N, 3) float32, the world at the odometry pose (R_odo, p_odo)
    R_odo: np.ndarray
    p_odo: np.ndarray
    times: np.ndarray  # (N,) float64 absolute point times (recording clock)
    intensity: np.ndarray  # (N,) float32
    dt: np.ndarray | None = None  # (N,) float32 the stored times after ``stamp``
    registered: int = -1  # the first this many points are the estimator's (-1: all)

    @property
    def points(self) -> np.ndarray:
        """(N, 3) float64, the IMU body frame at ``stamp``."""
        return (self.stored.astype(np.float64) - self.p_odo) @ self.R_odo

    def world(self, R: np.ndarray, p: np.ndarray, n: int | None = None) -> np.ndarray:
        """The (first ``n``) points in the world at body pose (R, p); at the odometry pose,
        the stored values themselves (what the grid saw while mapping)."""
        R, p = np.asarray(R, float), np.asarray(p, float)
        stored = self.stored if n is None else self.stored[:n]
        if np.array_equal(R, self.R_odo) and np.array_equal(p, self.p_odo):
            return stored.astype(np.float64)
        return ((stored.astype(np.float64) - self.p_odo) @ self.R_odo) @ R.T + p


class ScanStore:
    """Append-only on-disk store of a run's deskewed scans (see the module doc)."""

    def __init__(self, folder: str | Path) -> None:
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self._file = tempfile.TemporaryFile(prefix=".scan-store-", dir=self.folder)
        self._stamps: list[float] = []
        self._R: list[np.ndarray] = []
        self._p: list[np.ndarray] = []
        self._counts: list[int] = []
        self._registered: list[int] = []
        self._reach: list[float] = []  # each scan's farthest point from the body origin
        self._tile_config: MapConfig | None = None
        self._live: TileSpill | None = None

    def fill_tiles(self, config: MapConfig) -> None:
        """Also sort every scan into the final pass's tiles as it is stored, at its odometry
        pose (:meth:`take_live_tiles`): when the final poses are the odometry's, the final
        pass then neither reads the store nor writes and sorts the tiles after mapping (on
        the corridor, 0.4 s of its 0.9 s); the work is done here, on the survey's thread."""
        self._tile_config = config

    def take_live_tiles(self) -> TileSpill | None:
        """The tiles filled while storing (the caller closes them), or None; once only."""
        live, self._live = self._live, None
        self._tile_config = None
        return live

    def __len__(self) -> int:
        return len(self._stamps)

    def append(
        self,
        stamp: float,
        R: np.ndarray,
        p: np.ndarray,
        points_world: np.ndarray,
        times: np.ndarray,
        intensity: np.ndarray,
        registered: int | None = None,
    ) -> None:
        """Store one scan given in the world at its odometry pose (R, p) at ``stamp``; the
        first ``registered`` points (None: all) are the estimator's, the rest only the
        survey's (the grid is cast again from the estimator's alone, as while mapping)."""
        p = np.asarray(p, float)
        rec, reach = grid_core.store_records(points_world, times, stamp, intensity, p)
        self._file.write(memoryview(rec))
        if self._tile_config is not None:
            self._tile(rec, p, reach)
        self._stamps.append(float(stamp))
        self._R.append(np.array(R, float))
        self._p.append(p.copy())
        self._counts.append(len(rec))
        self._registered.append(len(rec) if registered is None else int(registered))
        self._reach.append(reach)

    def _tile(self, rec: np.ndarray, p: np.ndarray, reach: float) -> None:
        """The scan's records into the live tiles (origin: the first scan's survey.ply
        offset); a point beyond the tiles' range drops them (the final pass says why)."""
        from luojia_map.survey.cloud import offset_for
        from luojia_map.survey.tiles import TileLayout, TileSpill

        assert self._tile_config is not None
        if self._live is None:
            layout = TileLayout.for_config(self._tile_config, offset_for(p - reach, p + reach))
            self._live = TileSpill(self.folder, layout, LIVE_TILE_BUFFER)
        try:
            self._live.add_stored(rec, len(self._stamps))
        except ValueError:
            self._live.close()
            self._live, self._tile_config = None, None

    @property
    def stamps(self) -> np.ndarray:
        return np.array(self._stamps, float)

    def odometry_poses(self) -> tuple[np.ndarray, np.ndarray]:
        """The pose (R (n, 3, 3), p (n, 3)) each scan was stored with."""
        n = len(self)
        return np.array(self._R, float).reshape(n, 3, 3), np.array(self._p, float).reshape(n, 3)

    @property
    def reach(self) -> np.ndarray:
        """(n,) each scan's farthest point from its body origin (m)."""
        return np.array(self._reach, float)

    @property
    def num_points(self) -> int:
        return int(sum(self._counts))

    @property
    def disk_bytes(self) -> int:
        return self.num_points * RECORD.itemsize

    def scans(self) -> Iterator[StoredScan]:
        """Every scan in order, read one at a time."""
        self._file.flush()
        fd, offset = self._file.fileno(), 0
        for k, n in enumerate(self._counts):
            rec = np.frombuffer(os.pread(fd, n * RECORD.itemsize, offset), RECORD)
            offset += n * RECORD.itemsize
            stamp = self._stamps[k]
            xyz = np.stack([rec["x"], rec["y"], rec["z"]], axis=1)
            times = stamp + rec["dt"].astype(np.float64)
            yield StoredScan(
                k, stamp, xyz, self._R[k], self._p[k], times, rec["i"], rec["dt"],
                self._registered[k],
            )  # fmt: skip

    def close(self) -> None:
        """Close the store (its unnamed files go with it)."""
        if self._live is not None:
            self._live.close()
            self._live = None
        self._file.close()

    def __enter__(self) -> ScanStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
