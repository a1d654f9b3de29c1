"""2-D slices of the occupancy: ROS map_server PGM + YAML, and pictures.

map_server convention (``map_server/image_loader``, ``map_saver``): trinary image, 0 occupied,
254 free, 205 unknown; with ``negate 0`` a pixel's occupancy is (255 − v)/255, so 0 → 1 (>
``occupied_thresh`` 0.65), 254 → 0.004 (< ``free_thresh`` 0.196), 205 → 0.196 (unknown).
Row 0 of the image is the top, i.e. the largest y; ``origin`` is the (x, y, yaw) of the
lower-left pixel's corner.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from luojia_map.errors import InputError
from luojia_map.grid.dense import FREE, OCCUPIED, DenseGrid
from luojia_map.outputs import atomic_path, write_text_atomic

if TYPE_CHECKING:
    from matplotlib.axes import Axes

PGM_OCCUPIED, PGM_FREE, PGM_UNKNOWN = 0, 254, 205


@dataclass
class SliceImage:
    """One z layer: ``pixels`` (ny, nx) uint8 in PGM values, row 0 = max y."""

    pixels: np.ndarray
    extent: tuple[float, float, float, float]  # xmin, xmax, ymin, ymax (metres)
    height: float  # the requested height (metres)
    z_index: int
    resolution: float
    origin_xy: tuple[float, float]


def z_range(dense: DenseGrid) -> tuple[float, float]:
    return float(dense.origin[2]), float(dense.origin[2] + dense.shape[2] * dense.resolution)


def default_height(dense: DenseGrid) -> float:
    """The one default slice height of every picture (overview.png, export, report.html).

    The centre of the z layer that the most rays crossed (the most free cells): the band of
    the sensor's own height, where walls, trunks and vehicles cut the scan lines and the
    free space the run saw is widest. It needs no trajectory, so a bare ``.bt`` gets the
    same slice as its map folder. The middle of the occupied cells' z extent (the earlier
    export rule) slices an outdoor map through the ground rings; the median path height
    falls on a cell boundary a LiDAR-only run's scan plane hardly leaves. A grid without
    free cells (from a bare cloud) falls back to the middle of its occupied extent.
    """
    free = (dense.states == FREE).sum(axis=(0, 1))
    if free.any():
        k = int(np.argmax(free)) + 0.5
    else:
        occ = np.flatnonzero(dense.occupied.any(axis=(0, 1)))
        if len(occ) == 0:
            lo, hi = z_range(dense)
            return 0.5 * (lo + hi)
        k = 0.5 * (occ[0] + occ[-1] + 1)
    return float(dense.origin[2] + k * dense.resolution)


def slice_image(dense: DenseGrid, height: float | None = None) -> SliceImage:
    """The layer of cells containing z = ``height`` (default :func:`default_height`)."""
    h = default_height(dense) if height is None else float(height)
    k = int(np.floor((h - dense.origin[2]) / dense.resolution))
    if not 0 <= k < dense.shape[2]:
        lo, hi = z_range(dense)
        raise InputError(f"slice height {h:g} m is outside the map (z from {lo:.2f} to {hi:.2f} m)")
    layer = dense.states[:, :, k]  # (nx, ny)
    pix = np.full(layer.shape, PGM_UNKNOWN, np.uint8)
    pix[layer == FREE] = PGM_FREE
    pix[layer == OCCUPIED] = PGM_OCCUPIED
    pix = np.ascontiguousarray(pix.T[::-1])  # rows = y, top row = max y
    x0, y0 = float(dense.origin[0]), float(dense.origin[1])
    nx, ny = layer.shape
    r = dense.resolution
    return SliceImage(pix, (x0, x0 + nx * r, y0, y0 + ny * r), h, k, r, (x0, y0))


def pgm_bytes(img: SliceImage) -> bytes:
    ny, nx = img.pixels.shape
    return f"P5\n{nx} {ny}\n255\n".encode() + img.pixels.tobytes()


def map_yaml(img: SliceImage, image_name: str) -> str:
    ox, oy = img.origin_xy
    return (
        f"image: {image_name}\n"
        f"resolution: {img.resolution:.6g}\n"
        f"origin: [{ox:.6f}, {oy:.6f}, 0.0]\n"
        "negate: 0\n"
        "occupied_thresh: 0.65\n"
        "free_thresh: 0.196\n"
        f"# slice of the 3-D occupancy at z = {img.height:.3f} m (cell layer {img.z_index})\n"
    )


def pgm_yaml_paths(path: str | os.PathLike[str]) -> tuple[Path, Path]:
    p = Path(path)
    return p, p.with_suffix(".yaml")


def write_pgm_yaml(
    dense: DenseGrid, path: str | os.PathLike[str], height: float | None
) -> SliceImage:
    """Write ``X.pgm`` and ``X.yaml`` (the YAML names the PGM by its file name)."""
    img = slice_image(dense, height)
    pgm, yaml = pgm_yaml_paths(path)
    with atomic_path(pgm) as tmp:
        tmp.write_bytes(pgm_bytes(img))
    write_text_atomic(yaml, map_yaml(img, pgm.name))
    return img


#: How each cell state is drawn: (PGM value, legend label); unknown is explained, not guessed.
SLICE_LEGEND = (
    (PGM_OCCUPIED, "occupied"),
    (PGM_FREE, "free (a ray passed)"),
    (PGM_UNKNOWN, "unknown (no ray reached it)"),
)


def draw_slice(
    ax: Axes, dense: DenseGrid, height: float | None = None, title: bool = True
) -> SliceImage:
    """Draw a slice on a matplotlib Axes (occupied black, free white, unknown grey), metres.

    A legend names the three shades, so the grey of cells no ray reached is not taken for
    "free" or "wall".
    """
    from matplotlib.patches import Patch

    img = slice_image(dense, height)
    ax.imshow(img.pixels, cmap="gray", vmin=0, vmax=255, extent=img.extent, interpolation="nearest")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_aspect("equal")
    shades = [
        Patch(facecolor=str(v / 255), edgecolor="0.4", label=name) for v, name in SLICE_LEGEND
    ]
    ax.legend(handles=shades, loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=3, fontsize=8)
    if title:
        ax.set_title(f"occupancy at z = {img.height:.2f} m")
    return img


def write_slice_png(
    dense: DenseGrid, path: str | os.PathLike[str], height: float | None
) -> SliceImage:
    """A picture of the slice with axes in metres (no pyplot global state)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    img = slice_image(dense, height)
    w = img.extent[1] - img.extent[0]
    h = img.extent[3] - img.extent[2]
    fig = Figure(figsize=(min(12.0, 3 + 6 * w / max(w, h)), min(12.0, 2.5 + 6 * h / max(w, h))))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    draw_slice(ax, dense, img.height)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=120, format="png")
    return img
