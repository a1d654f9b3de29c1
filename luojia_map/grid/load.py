"""Load point clouds and grids from the files surveyors and ``luojia map`` produce."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from luojia_map.errors import InputError
from luojia_map.grid.dense import DenseGrid

CLOUD_SUFFIXES = (".ply", ".pcd", ".las", ".laz")
#: Files of a ``luojia map`` output folder, in order of preference for a grid.
MAP_GRID_FILE = "occupancy.bt"
MAP_CLOUD_FILE = "map.ply"


def load_cloud(path: str | os.PathLike[str]) -> tuple[np.ndarray, np.ndarray | None]:
    """Points (N, 3) float64 and intensity (N,) float32 or None, from PLY/PCD/LAS/LAZ."""
    p = Path(path)
    suffix = p.suffix.lower()
    if not p.is_file():
        raise InputError(f"{p}: no such file")
    if suffix not in CLOUD_SUFFIXES:
        raise InputError(
            f"{p}: unsupported point cloud type {suffix or '(none)'}; use .ply, .pcd, .las or .laz"
        )
    _check_magic(p, suffix)
    if suffix in (".las", ".laz"):
        pts, inten = _load_las(p)
    else:
        pts, inten = _load_o3d(p)
    if len(pts) == 0:
        raise InputError(f"{p}: the point cloud is empty (or unreadable)")
    ok = np.isfinite(pts).all(axis=1)
    pts = pts[ok]
    inten = inten[ok] if inten is not None else None
    if len(pts) == 0:
        raise InputError(f"{p}: the point cloud has no finite points")
    return pts, inten


def _check_magic(p: Path, suffix: str) -> None:
    """Refuse files that are not what their suffix says before a C reader prints noise."""
    try:
        with p.open("rb") as fh:
            head = fh.read(2048)
    except OSError as exc:
        raise InputError(f"{p}: cannot read ({exc.strerror or exc})") from None
    if not head:
        raise InputError(f"{p}: the file is empty")
    ok = {
        ".ply": head.startswith(b"ply"),
        ".pcd": b"FIELDS" in head and b"DATA" in head,
        ".las": head.startswith(b"LASF"),
        ".laz": head.startswith(b"LASF"),
    }[suffix]
    if not ok:
        raise InputError(f"{p}: not a valid {suffix[1:].upper()} file")


def _load_las(p: Path) -> tuple[np.ndarray, np.ndarray | None]:
    import laspy

    try:
        las = laspy.read(str(p))
    except Exception as exc:  # laspy raises many types for corrupt files
        raise InputError(f"{p}: cannot read LAS/LAZ ({exc})") from None
    pts = np.stack([np.asarray(las.x), np.asarray(las.y), np.asarray(las.z)], axis=1)
    names = set(las.point_format.dimension_names)
    inten = np.asarray(las.intensity, np.float32) if "intensity" in names else None
    return pts.astype(np.float64), inten


def _load_o3d(p: Path) -> tuple[np.ndarray, np.ndarray | None]:
    import open3d as o3d

    try:
        with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
            cloud = o3d.t.io.read_point_cloud(p)
    except Exception as exc:
        raise InputError(f"{p}: cannot read point cloud ({exc})") from None
    if "positions" not in cloud.point:
        return np.zeros((0, 3)), None
    pts = cloud.point.positions.numpy().astype(np.float64).reshape(-1, 3)
    inten = None
    if "intensity" in cloud.point:
        inten = cloud.point.intensity.numpy().astype(np.float32).reshape(-1)
    return pts, inten


def load_grid(path: str | os.PathLike[str], resolution: float | None = 0.1) -> DenseGrid:
    """A DenseGrid from a ``.bt``/``.ot``, a cloud (occupied only) or a ``luojia map`` folder.

    A folder gives its ``occupancy.bt`` (free and occupied, from ray casting) if present,
    else its ``map.ply`` as a bare cloud. An OctoMap file at another resolution is
    resampled (``None`` keeps the file's).
    """
    return load_grid_info(path, resolution)[0]


def load_grid_info(
    path: str | os.PathLike[str], resolution: float | None = 0.1
) -> tuple[DenseGrid, str]:
    """:func:`load_grid` plus its source kind: ``"bt"``, ``"ot"`` or ``"cloud"`` (no free cells)."""
    p = resolve_map_source(path)
    if resolution is not None and not resolution > 0:
        raise InputError(f"resolution must be positive, got {resolution}")
    if p.suffix.lower() in (".bt", ".ot"):
        from luojia_map.grid.octomap import read_bt, read_ot

        grid = read_bt(p) if p.suffix.lower() == ".bt" else read_ot(p)
        if resolution is not None and not np.isclose(grid.resolution, resolution, rtol=1e-6):
            grid = resample(grid, resolution)
        return grid, p.suffix.lower()[1:]
    pts, _ = load_cloud(p)
    return occupied_grid(pts, 0.1 if resolution is None else resolution), "cloud"


def resample(grid: DenseGrid, resolution: float) -> DenseGrid:
    """The grid on the key lattice of another resolution.

    Coarser: a new cell is occupied if any old cell in it is, else free if any is free.
    Finer: a new cell takes the state of the old cell holding its centre.
    """
    from luojia_map.grid.dense import UNKNOWN

    if resolution >= grid.resolution:
        idx = np.argwhere(grid.states != UNKNOWN)
        st = grid.states[idx[:, 0], idx[:, 1], idx[:, 2]]
        return cells_to_dense(grid.center_of(idx), st, resolution)
    lo = np.floor(grid.origin / resolution) * resolution
    hi = grid.origin + np.array(grid.shape) * grid.resolution
    shape = np.ceil((hi - lo) / resolution - 1e-9).astype(int)
    if np.prod(shape, dtype=float) > 2e9:
        raise InputError(f"resampling to {resolution} m gives too large a grid {tuple(shape)}")
    new = DenseGrid(origin=lo, resolution=float(resolution), states=np.empty(tuple(shape), np.int8))
    ii = np.indices(tuple(shape)).reshape(3, -1).T
    old = grid.index_of(new.center_of(ii))
    inside = grid.contains(old)
    st = np.full(len(ii), UNKNOWN, np.int8)
    st[inside] = grid.states[old[inside, 0], old[inside, 1], old[inside, 2]]
    new.states[...] = st.reshape(tuple(shape))
    return new


def cells_to_dense(centres: np.ndarray, states: np.ndarray, resolution: float) -> DenseGrid:
    """A key-aligned DenseGrid from cell centres and states; occupied wins over free."""
    from luojia_map.grid.dense import UNKNOWN

    c = np.asarray(centres, float).reshape(-1, 3)
    if len(c) == 0:
        raise InputError("the map is empty: no known cells")
    k = np.floor(c * (1.0 / resolution)).astype(np.int64)
    kmin = k.min(axis=0)
    shape = tuple(k.max(axis=0) - kmin + 1)
    if np.prod(shape, dtype=float) > 2e9:
        raise InputError(f"the map is too large for a dense grid {shape}")
    out = np.full(shape, UNKNOWN, np.int8)
    idx = k - kmin
    # UNKNOWN < FREE < OCCUPIED, so the maximum lets occupied win over free.
    np.maximum.at(out, (idx[:, 0], idx[:, 1], idx[:, 2]), np.asarray(states, np.int8))
    return DenseGrid(origin=kmin * float(resolution), resolution=float(resolution), states=out)


def occupied_grid(points: np.ndarray, resolution: float) -> DenseGrid:
    """Occupied cells of a bare cloud on the OctoMap key lattice (so it matches a ``.bt``)."""
    from luojia_map.grid.occupancy import OccupancyGrid

    grid = OccupancyGrid(resolution)
    try:
        grid.insert_occupied(points)
    except ValueError as exc:
        raise InputError(str(exc)) from None
    return grid.to_dense()


def resolve_map_source(path: str | os.PathLike[str]) -> Path:
    """The file a map argument stands for: a folder's occupancy.bt or map.ply, else itself."""
    p = Path(path)
    if p.is_dir():
        for name in (MAP_GRID_FILE, MAP_CLOUD_FILE):
            if (p / name).is_file():
                return p / name
        raise InputError(f"{p}: not a luojia map folder (no {MAP_GRID_FILE} or {MAP_CLOUD_FILE})")
    if not p.exists():
        raise InputError(f"{p}: no such file or folder")
    return p
