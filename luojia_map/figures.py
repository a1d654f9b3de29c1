"""``overview.png``: top and side views of the thinned map with the trajectory on top.

The map is drawn as a binned image (height in the top view, point density in the side
view) rather than a scatter plot: rendering stays ~0.1 s however big the map is.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING, Protocol

import numpy as np

from luojia_map.outputs import atomic_path

if TYPE_CHECKING:
    from matplotlib.axes import Axes

    from luojia_map.grid.dense import DenseGrid


class Densifiable(Protocol):
    """An occupancy grid that can be drawn: anything with ``to_dense()``."""

    def to_dense(self) -> DenseGrid: ...


_MAX_BINS = 900


def _binned(u: np.ndarray, v: np.ndarray, val: np.ndarray | None) -> tuple[np.ndarray, list[float]]:
    """A (rows, cols) image over the u-v extent: max of ``val`` per cell, or log density."""
    lo_u, hi_u, lo_v, hi_v = u.min(), u.max(), v.min(), v.max()
    span = max(hi_u - lo_u, hi_v - lo_v, 1e-6)
    cell = max(span / _MAX_BINS, 0.05)
    nu = int((hi_u - lo_u) / cell) + 1
    nv = int((hi_v - lo_v) / cell) + 1
    iu = ((u - lo_u) / cell).astype(np.int64)
    iv = ((v - lo_v) / cell).astype(np.int64)
    img = np.full((nv, nu), np.nan)
    if val is None:
        cnt = np.zeros((nv, nu))
        np.add.at(cnt, (iv, iu), 1.0)
        img = np.where(cnt > 0, np.log1p(cnt), np.nan)
    else:
        flat = np.full(nv * nu, -np.inf)
        np.maximum.at(flat, iv * nu + iu, val)
        img = np.where(np.isfinite(flat), flat, np.nan).reshape(nv, nu)
    return img, [lo_u, lo_u + nu * cell, lo_v, lo_v + nv * cell]


def write_overview(
    path: str | os.PathLike[str],
    map_points: np.ndarray,
    positions: np.ndarray,
    title: str = "luojia map",
    grid: Densifiable | None = None,
) -> Path:
    """Render the map and the path in plan (x-y, colour = height) and side (x-z) view.

    With an occupancy ``grid`` (anything with ``to_dense()``), a third panel shows its
    horizontal slice at the flight's median height, the path over it.
    """
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    pts = np.asarray(map_points, dtype=float).reshape(-1, 3)
    traj = np.asarray(positions, dtype=float).reshape(-1, 3)
    fig = Figure(figsize=(18 if grid is not None else 12, 6), dpi=100)
    axes = fig.subplots(1, 3 if grid is not None else 2)
    views = (((0, 1), "top (x-y), colour = height", True), ((0, 2), "side (x-z)", False))
    for ax, ((i, j), name, by_height) in zip(axes, views, strict=False):
        if len(pts):
            img, ext = _binned(pts[:, i], pts[:, j], pts[:, 2] if by_height else None)
            ax.imshow(img, origin="lower", extent=ext, cmap="viridis", interpolation="nearest")
        if len(traj):
            ax.plot(traj[:, i], traj[:, j], color="crimson", lw=1.2, label="trajectory")
            ax.plot(traj[:1, i], traj[:1, j], "o", color="black", ms=4, label="start")
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]" if j == 1 else "z [m]")
        ax.set_title(name)
        ax.grid(alpha=0.3)
    if grid is not None:
        _draw_occupancy_slice(axes[2], grid, traj)
    if len(traj):
        axes[0].legend(loc="upper right", fontsize=8)
    fig.suptitle(f"{title}: {len(pts)} map points, {len(traj)} poses")
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    return Path(path)


def _draw_occupancy_slice(ax: Axes, grid: Densifiable, traj: np.ndarray) -> None:
    """The occupancy slice at the path's median height (or the grid's middle), path on top."""
    from luojia_map.export.slices import draw_slice

    dense = grid.to_dense()
    lo = dense.origin[2]
    hi = lo + dense.shape[2] * dense.resolution
    height = float(np.median(traj[:, 2])) if len(traj) else None
    if height is not None and not lo <= height < hi:
        height = None
    img = draw_slice(ax, dense, height, title=False)
    if len(traj):
        ax.plot(traj[:, 0], traj[:, 1], color="crimson", lw=1.0)
    ax.set_title(f"occupancy at z = {img.height:.2f} m (black occupied, white free)")
