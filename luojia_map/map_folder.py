"""What a ``luojia map`` folder holds, summarised: for ``luojia info`` and plan end points.

A map folder is an output, not a recording: ``luojia info`` describes it (scans, duration,
extent, the free space a plan's start and goal can be picked in, the files present) and
``luojia plan --start first-pose`` takes a pose of its trajectory.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from luojia_map.errors import InputError
from luojia_map.grid.dense import FREE, UNKNOWN, DenseGrid
from luojia_map.io.sources import MAP_FOLDER_FILES, is_map_folder

#: The two trajectory poses a plan can start or end at (``--start first-pose``).
PoseName = Literal["first-pose", "last-pose"]
POSE_NAMES: tuple[PoseName, ...] = ("first-pose", "last-pose")


@dataclass(frozen=True)
class Box:
    """An axis-aligned box in the world frame (metres)."""

    lo: tuple[float, float, float]
    hi: tuple[float, float, float]

    @classmethod
    def of(cls, points: np.ndarray) -> Box | None:
        """The box around ``points`` (N, 3); None for no points."""
        if not len(points):
            return None
        lo, hi = points.min(axis=0), points.max(axis=0)
        return cls(
            (float(lo[0]), float(lo[1]), float(lo[2])), (float(hi[0]), float(hi[1]), float(hi[2]))
        )

    def to_dict(self) -> dict[str, list[float]]:
        return {"min": list(self.lo), "max": list(self.hi)}


@dataclass(frozen=True)
class MapFolderSummary:
    """A map folder at a glance (``luojia info`` on a folder ``luojia map`` wrote)."""

    path: str
    recording: str | None  # the recording it was mapped from
    scans: int | None
    duration_s: float | None
    lidar_only: bool | None
    interrupted: bool | None
    poses: int  # in trajectory.tum
    first_pose: tuple[float, float, float] | None
    last_pose: tuple[float, float, float] | None
    extent: Box | None  # the known cells of occupancy.bt (else the points of map.ply)
    free_space: Box | None  # the free cells of occupancy.bt: where plan ends can be picked
    resolution_m: float | None  # of occupancy.bt
    files: list[str]  # the map folder files present
    warnings: list[str]

    def to_dict(self) -> dict[str, Any]:
        return {
            "path": self.path,
            "container": "luojia-map-folder",
            "recording": self.recording,
            "scans": self.scans,
            "duration_s": self.duration_s,
            "lidar_only": self.lidar_only,
            "interrupted": self.interrupted,
            "poses": self.poses,
            "first_pose": list(self.first_pose) if self.first_pose else None,
            "last_pose": list(self.last_pose) if self.last_pose else None,
            "extent": self.extent.to_dict() if self.extent else None,
            "free_space": self.free_space.to_dict() if self.free_space else None,
            "resolution_m": self.resolution_m,
            "files": list(self.files),
            "warnings": list(self.warnings),
        }


def _xyz(p: np.ndarray) -> tuple[float, float, float]:
    return float(p[0]), float(p[1]), float(p[2])


def trajectory_positions(folder: str | os.PathLike[str]) -> np.ndarray:
    """The trajectory's positions (N, 3) of a map folder; InputError when it has none."""
    from luojia_map.evaluation.trajectory_io import read_tum

    d = Path(folder)
    tum = d / "trajectory.tum"
    if not (d.is_dir() and tum.is_file()):
        raise InputError(
            f"{d}: first-pose and last-pose need a `luojia map` folder with trajectory.tum"
        )
    positions = np.asarray(read_tum(tum).positions, float)
    if not len(positions):
        raise InputError(f"{tum}: the trajectory is empty")
    return positions


def trajectory_pose(folder: str | os.PathLike[str], which: PoseName) -> np.ndarray:
    """The first or last trajectory position of a map folder (``--start first-pose``)."""
    positions = trajectory_positions(folder)
    return np.asarray(positions[0] if which == "first-pose" else positions[-1], float)


def map_extent(path: str | os.PathLike[str]) -> tuple[np.ndarray, np.ndarray]:
    """The box (lo, hi) a map covers: a grid file's cells, a cloud's points, or a map
    folder's occupancy.bt (else map.ply); for sizing a grid before it is built."""
    from luojia_map.grid.load import load_cloud, load_grid_info, resolve_map_source

    source = resolve_map_source(path)
    if source.suffix.lower() in (".bt", ".ot"):
        grid = load_grid_info(source, None)[0]
        return grid.origin, grid.origin + np.array(grid.shape) * grid.resolution
    points = load_cloud(source)[0]
    return points.min(axis=0), points.max(axis=0)


def summarise_map_folder(folder: str | os.PathLike[str]) -> MapFolderSummary:
    """Read a map folder's report, trajectory and grid into a :class:`MapFolderSummary`."""
    from luojia_map.grid.load import load_cloud
    from luojia_map.grid.octomap import read_bt
    from luojia_map.report.map_data import read_report_json

    d = Path(folder)
    if not is_map_folder(d):
        raise InputError(f"{d}: not a luojia map folder (no report.json with trajectory.tum)")
    report = read_report_json(d / "report.json")
    files = [name for name in MAP_FOLDER_FILES if (d / name).is_file()]
    positions = trajectory_positions(d) if "trajectory.tum" in files else np.zeros((0, 3))
    extent = free = None
    resolution = None
    if "occupancy.bt" in files:
        grid = read_bt(d / "occupancy.bt")
        resolution = grid.resolution
        extent = _cells_box(grid, grid.states != UNKNOWN)
        free = _cells_box(grid, grid.states == FREE)
    elif "map.ply" in files:
        extent = Box.of(load_cloud(d / "map.ply")[0])
    source = report.get("input")
    return MapFolderSummary(
        path=str(d),
        recording=source.get("path") if isinstance(source, dict) else None,
        scans=_number(report.get("scans"), int),
        duration_s=_number(report.get("duration_s"), float),
        lidar_only=_flag(report.get("lidar_only")),
        interrupted=_flag(report.get("interrupted")),
        poses=len(positions),
        first_pose=_xyz(positions[0]) if len(positions) else None,
        last_pose=_xyz(positions[-1]) if len(positions) else None,
        extent=extent,
        free_space=free,
        resolution_m=resolution,
        files=files,
        warnings=[str(w) for w in report.get("warnings", []) if isinstance(w, str)],
    )


def _cells_box(grid: DenseGrid, mask: np.ndarray) -> Box | None:
    """The box of the centres of the cells where ``mask`` holds (per-axis reductions, so no
    list of every cell is made)."""
    if not mask.any():
        return None
    ends = []
    for axis in range(3):
        present = np.flatnonzero(mask.any(axis=tuple(a for a in range(3) if a != axis)))
        ends.append((present[0], present[-1]))
    corners = grid.center_of(np.array(ends).T)  # (2, 3): lowest and highest cell centres
    return Box.of(corners)


def _number(value: object, kind: type[int] | type[float]) -> Any:
    return kind(value) if isinstance(value, int | float) and not isinstance(value, bool) else None


def _flag(value: object) -> bool | None:
    return value if isinstance(value, bool) else None
