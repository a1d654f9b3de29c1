"""Spatial tiles of the final pass: every stored point bucketed by where it lies, on disk.

The survey voxels of a whole flight grow with the surface seen (about 120 B per 5 cm voxel,
~110 MB a minute through a mine's new galleries), so the final pass never holds them all:
:class:`TileSpill` takes each scan's points at their final pose and appends them, grouped by
the tile of ``survey.tile`` metres holding them, to one unnamed file in the output folder
(as the scan store, gone when the run ends however it ends); :meth:`TileSpill.chunks` reads
one tile's points back, a bounded chunk at a time. A point near a tile's face is also
written to the neighbouring tile (its *halo*, :attr:`TileLayout.halo` voxels deep), so the
neighbourhood rules (the noise test's confirm cell, the 3×3×3 smoothing) see the same
points at a tile's edge as inside it: a tile's own voxels come out as from the whole flight.

Coordinates are float32 relative to the layout's origin (the survey.ply offset), the
precision survey.ply itself stores: a point's voxel and tile are taken from that rounded
position, so the tile that owns it and the tiles that see it as halo agree on its voxel.
"""

from __future__ import annotations

import math
import os
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from luojia_map.config import MapConfig
from luojia_map.native import grid_core

#: One spilled point: x y z relative to the layout's origin, time after its scan's end,
#: intensity and the scan's index (24 bytes).
TILE_RECORD = np.dtype(
    [("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("dt", "<f4"), ("i", "<f4"), ("scan", "<u4")]
)
_TILE_BITS = 21
_TILE_HALF = 1 << (_TILE_BITS - 1)


@dataclass(frozen=True)
class TileLayout:
    """Tiles of ``edge`` voxels of ``unit`` metres, each seeing ``halo`` voxels beyond its faces."""

    unit: float  # m, the survey voxel (survey.voxel, or confirm_voxel when every point is kept)
    edge: int  # voxels per tile edge: a multiple of the confirm cell and of the map voxel
    halo: int  # voxels of the neighbouring tiles each tile also reads
    origin: np.ndarray  # (3,) float64: the points are stored float32 relative to it

    @property
    def edge_m(self) -> float:
        return self.edge * self.unit

    @staticmethod
    def for_config(config: MapConfig, origin: np.ndarray) -> TileLayout:
        """The layout of ``survey.tile`` rounded up to whole confirm cells and map voxels (so
        no map voxel's mean is split between tiles), with the halo the rules need: the confirm
        cell of a voxel next to the tile (the smoothing reads those) must lie in the halo."""
        sv = config.survey
        unit = sv.voxel if sv.voxel > 0 else sv.confirm_voxel
        smooth = sv.voxel > 0 and sv.smooth
        step, aligned = 1, True
        for size in (sv.confirm_voxel, config.map.voxel):
            ratio = size / unit
            if abs(ratio - round(ratio)) < 1e-6 and round(ratio) >= 1:
                step = math.lcm(step, round(ratio))
            elif size == sv.confirm_voxel:
                aligned = False
        m = sv.confirm_voxel / unit
        if aligned:  # the cells next to the core fill the first round(m) rings: halo m or none
            halo = round(m) if smooth else 0
        else:  # a cell straddling the tile's face: its whole reach, plus the smoothing's ring
            halo = math.ceil(m - 1e-9) + (1 if smooth else 0)
        edge = step * max(1, math.ceil(sv.tile / unit / step - 1e-9))
        while edge < 2 * halo + 1:
            edge += step
        return TileLayout(unit, edge, halo, np.asarray(origin, float).reshape(3).copy())

    def voxel_of(self, xyz: np.ndarray) -> np.ndarray:
        """(N, 3) int64 voxel of world points, as the compiled tiles and voxels take it."""
        return np.floor(np.asarray(xyz, float) * (1.0 / self.unit)).astype(np.int64)

    def core_box(self, key: int) -> tuple[np.ndarray, np.ndarray]:
        """[lo, hi) voxel indices of a tile's own voxels."""
        t = unpack_tile(key)
        return t * self.edge, (t + 1) * self.edge


def unpack_tile(key: int) -> np.ndarray:
    """A tile key (21 bits per axis, x highest: the compiled TileBuffer's) → its index."""
    mask = (1 << _TILE_BITS) - 1
    return np.array(
        [(key >> (2 * _TILE_BITS)) & mask, (key >> _TILE_BITS) & mask, key & mask], np.int64
    ) - _TILE_HALF  # fmt: skip


class TileSpill:
    """Points bucketed by tile into one unnamed file (see the module doc).

    The compiled :class:`_grid_core.TileBuffer` buffers up to ``buffer_points`` records (a
    point and its halo copies), then hands them back grouped by tile (stably: each scan's
    points stay consecutive and in scan order, which the voxels' scan counts need); they are
    written as one run per tile, indexed by three int64 per tile and run.
    """

    def __init__(self, folder: str | Path, layout: TileLayout, buffer_points: int = 1 << 20):
        self.layout = layout
        self.buffer_points = int(buffer_points)
        self._file = tempfile.TemporaryFile(prefix=".survey-tiles-", dir=Path(folder))
        self._buffer: Any = grid_core.TileBuffer(
            layout.origin, layout.unit, layout.edge, layout.halo, self.buffer_points + (1 << 16)
        )
        self._written = 0  # records on disk
        self._index: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []  # key, offset, count
        self.points = 0  # points added (each once, however many tiles see it)
        self.largest_buffer = 0  # bytes of the largest buffer grouped and written

    def add(self, world: np.ndarray, dt: np.ndarray, intensity: np.ndarray, scan: int) -> None:
        """One scan's points (world, float64) with their times after the scan's end."""
        if len(world) == 0:
            return
        self._buffer.add(world, dt, intensity, scan)
        self.points += len(world)
        if len(self._buffer) >= self.buffer_points:
            self._flush()

    def add_stored(self, rec: np.ndarray, scan: int) -> None:
        """One scan's store records (:data:`~luojia_map.survey.store.RECORD`, the world at
        its odometry pose) as they are stored: the same records :meth:`add` makes of them."""
        if len(rec) == 0:
            return
        self._buffer.add_stored(np.asarray(rec).view(np.float32).reshape(-1, 5), scan)
        self.points += len(rec)
        if len(self._buffer) >= self.buffer_points:
            self._flush()

    def _flush(self) -> None:
        if not len(self._buffer):
            return
        held = self._buffer.bytes
        tiles, counts, rows = self._buffer.take()
        self.largest_buffer = max(self.largest_buffer, held + rows.nbytes)
        self._file.write(memoryview(rows))
        starts = np.r_[0, np.cumsum(counts)[:-1]]
        self._index.append((tiles, self._written + starts, counts))
        self._written += len(rows)

    @property
    def records(self) -> int:
        """Records written or buffered (points and their halo copies)."""
        return self._written + len(self._buffer)

    @property
    def disk_bytes(self) -> int:
        return self.records * TILE_RECORD.itemsize

    def tiles(self) -> list[tuple[int, np.ndarray, np.ndarray]]:
        """Each tile's key with its runs' (offsets, counts) in the file, in key order."""
        self._flush()
        self._file.flush()
        if not self._index:
            return []
        keys = np.concatenate([k for k, _, _ in self._index])
        offs = np.concatenate([o for _, o, _ in self._index])
        counts = np.concatenate([c for _, _, c in self._index])
        order = np.argsort(keys, kind="stable")  # runs of a tile stay in the order written
        keys, offs, counts = keys[order], offs[order], counts[order]
        starts = np.flatnonzero(np.r_[True, keys[1:] != keys[:-1]])
        ends = np.r_[starts[1:], len(keys)]
        return [(int(keys[a]), offs[a:b], counts[a:b]) for a, b in zip(starts, ends, strict=True)]

    def chunks(
        self, offsets: np.ndarray, counts: np.ndarray, max_points: int = 1 << 20
    ) -> Iterator[np.ndarray]:
        """A tile's records, in the order written, at most about ``max_points`` at a time."""
        fd, size = self._file.fileno(), TILE_RECORD.itemsize
        k = 0
        while k < len(offsets):
            j, n = k, 0
            while j < len(offsets) and (n == 0 or n + int(counts[j]) <= max_points):
                n += int(counts[j])
                j += 1
            # the runs read straight into one buffer (tiles filled while mapping come in
            # many short runs: one per flush; no list of parts and no concatenation)
            out = np.empty(n, TILE_RECORD)
            raw, at = out.view(np.uint8).data, 0
            for o, c in zip(offsets[k:j], counts[k:j], strict=True):
                want = int(c) * size
                if os.preadv(fd, [raw[at : at + want]], int(o) * size) != want:
                    raise OSError("the survey tiles' file ended early")
                at += want
            yield out
            k = j

    def close(self) -> None:
        self._file.close()

    def __enter__(self) -> TileSpill:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
