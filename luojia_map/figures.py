"""``overview.png``: top and side views of the thinned map with the trajectory on top.

The map is drawn as a binned image (height in the top view, point density in the side
view) rather than a scatter plot: rendering stays ~0.1 s however big the map is. Each view
has a colour bar, a legend and limits taken from the data (a few far outliers do not shrink
the map to a corner), and the side view looks along the map's longer horizontal axis with
its height stretched when the map is flat, so it is not a thin line in an empty panel.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Protocol

import numpy as np

from luojia_map.outputs import atomic_path

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure
    from matplotlib.image import AxesImage

    from luojia_map.grid.dense import DenseGrid


class Densifiable(Protocol):
    """An occupancy grid that can be drawn: anything with ``to_dense()``."""

    def to_dense(self) -> DenseGrid: ...


_MAX_BINS = 900
#: Share of the points left outside the view at each end of an axis (far stray returns).
_OUTLIER_PCT = 0.5
#: The side view's height fills at least this share of its panel (flat maps are stretched).
_SIDE_FILL = 0.45
_MAX_EXAGGERATION = 20.0


Extent = tuple[float, float, float, float]  # imshow's (left, right, bottom, top), metres


def _binned(u: np.ndarray, v: np.ndarray, val: np.ndarray | None) -> tuple[np.ndarray, Extent]:
    """A (rows, cols) image over the u-v extent: max of ``val`` per cell, or the point count."""
    lo_u, hi_u, lo_v, hi_v = u.min(), u.max(), v.min(), v.max()
    span = max(hi_u - lo_u, hi_v - lo_v, 1e-6)
    cell = max(span / _MAX_BINS, 0.05)
    nu = int((hi_u - lo_u) / cell) + 1
    nv = int((hi_v - lo_v) / cell) + 1
    iu = ((u - lo_u) / cell).astype(np.int64)
    iv = ((v - lo_v) / cell).astype(np.int64)
    if val is None:
        cnt = np.zeros((nv, nu))
        np.add.at(cnt, (iv, iu), 1.0)
        img = np.where(cnt > 0, cnt, np.nan)
    else:
        flat = np.full(nv * nu, -np.inf)
        np.maximum.at(flat, iv * nu + iu, val)
        img = np.where(np.isfinite(flat), flat, np.nan).reshape(nv, nu)
    return img, (float(lo_u), float(lo_u + nu * cell), float(lo_v), float(lo_v + nv * cell))


def view_limits(values: np.ndarray, always: np.ndarray) -> tuple[float, float]:
    """Axis limits holding all but the outer 0.5 % of ``values`` and all of ``always``."""
    parts = []
    if len(values):
        parts.append(np.percentile(values, [_OUTLIER_PCT, 100.0 - _OUTLIER_PCT]))
    if len(always):
        parts.append(np.array([always.min(), always.max()]))
    if not parts:
        return (-1.0, 1.0)
    lo, hi = float(min(p[0] for p in parts)), float(max(p[1] for p in parts))
    pad = max(0.03 * (hi - lo), 0.25)
    return lo - pad, hi + pad


def side_axis(points: np.ndarray, traj: np.ndarray) -> int:
    """The horizontal axis (0 = x, 1 = y) the side view runs along: the map's longer one."""
    spans = [np.subtract(*_axis_limits(points, traj, i)[::-1]) for i in (0, 1)]
    return int(np.argmax(spans))


def _axis_limits(points: np.ndarray, traj: np.ndarray, i: int) -> tuple[float, float]:
    """:func:`view_limits` of coordinate ``i`` of the points and the path."""
    empty = np.zeros(0)
    return view_limits(points[:, i] if len(points) else empty, traj[:, i] if len(traj) else empty)


def write_overview(
    path: str | os.PathLike[str],
    map_points: np.ndarray,
    positions: np.ndarray,
    title: str = "luojia map",
    grid: Densifiable | None = None,
    carried: np.ndarray | None = None,
) -> Path:
    """Render the map and the path in plan (x-y, colour = height) and side view.

    With an occupancy ``grid`` (anything with ``to_dense()``), a third panel shows its
    horizontal slice at the default height of every picture
    (:func:`luojia_map.export.slices.default_height`), the path over it. ``carried`` marks
    the poses of the stretches the IMU carried (report.json degeneracy.stretches): the
    stretches are drawn over the path, where a surveyor should expect drift.
    """
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    pts = np.asarray(map_points, dtype=float).reshape(-1, 3)
    traj = np.asarray(positions, dtype=float).reshape(-1, 3)
    fig = Figure(figsize=(20 if grid is not None else 14, 6.5), dpi=100, layout="constrained")
    axes = fig.subplots(1, 3 if grid is not None else 2)
    drawn = _Path(traj, None if carried is None else np.asarray(carried, dtype=bool))
    _draw_top(fig, axes[0], pts, drawn)
    _draw_side(fig, axes[1], pts, drawn)
    if grid is not None:
        _draw_occupancy_slice(axes[2], grid, drawn)
    if len(traj):  # one legend for the path drawn the same way in every view
        fig.legend(*axes[0].get_legend_handles_labels(), loc="outside lower left", ncol=3)
    fig.suptitle(f"{title}: {len(pts)} map points, {len(traj)} poses")
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    return Path(path)


def _colorbar(fig: Figure, image: AxesImage, ax: Axes, label: str) -> None:
    """A colour bar under ``ax``, as long as the view is wide whatever its height."""
    fig.colorbar(image, ax=ax, label=label, location="bottom", shrink=0.8, aspect=35)


@dataclass(frozen=True)
class _Path:
    """The trajectory to draw, and which of its poses the IMU carried (or None)."""

    xyz: np.ndarray  # (N, 3)
    carried: np.ndarray | None  # (N,) bool


def _draw_path(ax: Axes, path: _Path, i: int, j: int) -> None:
    """The trajectory with its start and end marked (labels for the legend), the stretches
    the IMU carried over it."""
    traj = path.xyz
    if not len(traj):
        return
    ax.plot(traj[:, i], traj[:, j], color="crimson", lw=1.2, label="trajectory")
    if path.carried is not None and path.carried.any():
        # NaN breaks the line between stretches
        masked = np.where(path.carried[:, None], traj, np.nan)
        ax.plot(masked[:, i], masked[:, j], color="orange", lw=3.0, alpha=0.8,
                label="IMU carried it (the LiDAR could not fix it along the path)")  # fmt: skip
    ax.plot(traj[:1, i], traj[:1, j], "o", color="black", ms=5, label="start")
    ax.plot(traj[-1:, i], traj[-1:, j], "s", color="black", mfc="white", ms=5, label="end")


def _draw_top(fig: Figure, ax: Axes, pts: np.ndarray, path: _Path) -> None:
    """Plan view coloured by the highest point of each bin, with its colour bar."""
    if len(pts):
        img, ext = _binned(pts[:, 0], pts[:, 1], pts[:, 2])
        im = ax.imshow(img, origin="lower", extent=ext, cmap="viridis", interpolation="nearest")
        _colorbar(fig, im, ax, "height of the highest point, z [m]")
    _draw_path(ax, path, 0, 1)
    _limit(ax, pts, path.xyz, 0, 1)
    ax.set_aspect("equal", adjustable="box")
    ax.set(xlabel="x [m]", ylabel="y [m]", title="top view (x-y), colour = height")
    ax.grid(alpha=0.3)


def _draw_side(fig: Figure, ax: Axes, pts: np.ndarray, path: _Path) -> None:
    """Side view along the map's longer horizontal axis, height stretched if the map is flat."""
    from matplotlib.colors import LogNorm

    traj = path.xyz
    a = side_axis(pts, traj)
    name = "xy"[a]
    if len(pts):
        img, ext = _binned(pts[:, a], pts[:, 2], None)
        im = ax.imshow(
            img, origin="lower", extent=ext, cmap="magma_r", norm=LogNorm(), interpolation="nearest"
        )
        _colorbar(fig, im, ax, "map points per bin (log scale)")
    _draw_path(ax, path, a, 2)
    (u0, u1), (z0, z1) = _limit(ax, pts, traj, a, 2)
    stretch = min(_MAX_EXAGGERATION, _SIDE_FILL * (u1 - u0) / max(z1 - z0, 1e-6))
    stretch = stretch if stretch >= 1.1 else 1.0  # a stretch too small to see is not made
    ax.set_aspect(stretch, adjustable="box")
    how = f", height ×{stretch:.1f}" if stretch > 1.0 else ""
    ax.set(xlabel=f"{name} [m]", ylabel="z [m]", title=f"side view ({name}-z{how})")
    ax.grid(alpha=0.3)


def _limit(
    ax: Axes, pts: np.ndarray, traj: np.ndarray, i: int, j: int
) -> tuple[tuple[float, float], tuple[float, float]]:
    """Set and return the view's limits from the data (see :func:`view_limits`)."""
    lim_i, lim_j = _axis_limits(pts, traj, i), _axis_limits(pts, traj, j)
    ax.set_xlim(*lim_i)
    ax.set_ylim(*lim_j)
    return lim_i, lim_j


def _draw_occupancy_slice(ax: Axes, grid: Densifiable, path: _Path) -> None:
    """The occupancy slice at the default height of every picture, the path on top."""
    from luojia_map.export.slices import draw_slice

    img = draw_slice(ax, grid.to_dense(), None, title=False)
    _draw_path(ax, path, 0, 1)
    ax.set_title(f"occupancy at z = {img.height:.2f} m (the layer the most rays crossed)")
