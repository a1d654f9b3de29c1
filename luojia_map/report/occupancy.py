"""The occupancy slice of a page: precomputed horizontal slices behind a height slider.

The slices are the same as ``luojia export --to x.png`` draws (:func:`slice_image`), the
one shown first at the default height of every picture (:func:`default_height`). At most
:data:`MAX_SLICES` heights are kept, evenly over the layers holding known cells, each
reduced to at most :data:`MAX_SLICE_PX` pixels a side by keeping, per block, its most
telling state (occupied over free over unknown), so a thin wall survives the reduction.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from luojia_map.export.slices import PGM_FREE, PGM_OCCUPIED, default_height, slice_image
from luojia_map.grid.dense import UNKNOWN, DenseGrid
from luojia_map.report.page import FigureSpec, axis, layout

MAX_SLICES = 15
MAX_SLICE_PX = 400
#: Cell codes in the page: the order is the priority of a reduced block.
UNKNOWN_CODE, FREE_CODE, OCCUPIED_CODE = 0, 1, 2
_SHADES: tuple[tuple[int, str, str], ...] = (
    (UNKNOWN_CODE, "#c8c8c8", "unknown (no ray)"),
    (FREE_CODE, "#ffffff", "free"),
    (OCCUPIED_CODE, "#111111", "occupied"),
)


def slice_heights(dense: DenseGrid, count: int = MAX_SLICES) -> tuple[list[float], int]:
    """The heights offered (layer centres, ascending) and the index of the default one."""
    known = np.flatnonzero((dense.states != UNKNOWN).any(axis=(0, 1)))
    first = default_height(dense)
    k0 = int(np.floor((first - dense.origin[2]) / dense.resolution))
    if len(known) == 0:
        return [first], 0
    spread = np.linspace(known[0], known[-1], count - 1).round().astype(np.int64)
    layers = np.union1d(spread, [k0])  # sorted, unique: at most ``count``
    heights = [float(dense.origin[2] + (k + 0.5) * dense.resolution) for k in layers]
    return heights, int(np.flatnonzero(layers == k0)[0])


def reduced_codes(pixels: np.ndarray, max_px: int = MAX_SLICE_PX) -> tuple[np.ndarray, int]:
    """PGM pixels (row 0 = max y) as codes with row 0 = min y, reduced by a block factor."""
    codes = np.full(pixels.shape, UNKNOWN_CODE, np.uint8)
    codes[pixels == PGM_FREE] = FREE_CODE
    codes[pixels == PGM_OCCUPIED] = OCCUPIED_CODE
    codes = codes[::-1]
    f = max(1, int(np.ceil(max(codes.shape) / max_px)))
    if f > 1:
        rows, cols = (int(n) for n in np.shape(codes))
        ny, nx = -(-rows // f) * f, -(-cols // f) * f
        padded = np.zeros((ny, nx), np.uint8)
        padded[:rows, :cols] = codes
        codes = padded.reshape(ny // f, f, nx // f, f).max(axis=(1, 3))
    return np.ascontiguousarray(codes), f


def slice_figure(dense: DenseGrid, path_xy: np.ndarray | None) -> FigureSpec:
    """Heatmaps of the slices, one visible at a time by a slider, the path drawn over them."""
    heights, first = slice_heights(dense)
    traces: list[dict[str, Any]] = []
    scale = [[i / 3, c] for code, c, _ in _SHADES for i in (code, code + 1)]
    for i, h in enumerate(heights):
        img = slice_image(dense, h)
        codes, f = reduced_codes(img.pixels)
        cell = img.resolution * f
        traces.append(
            {
                "type": "heatmap",
                "name": f"occupancy at z = {h:.2f} m",
                "z": codes,
                "x0": img.extent[0] + cell / 2,
                "dx": cell,
                "y0": img.extent[2] + cell / 2,
                "dy": cell,
                "zmin": -0.5,
                "zmax": 2.5,
                "colorscale": scale,
                "visible": i == first,
                "showscale": True,
                "colorbar": {
                    "title": {"text": "cell state"},
                    "tickvals": [code for code, _, _ in _SHADES],
                    "ticktext": [name for _, _, name in _SHADES],
                    "len": 0.6,
                },
                "hovertemplate": "x %{x:.2f} m, y %{y:.2f} m<extra></extra>",
                "showlegend": False,
            }
        )
    if path_xy is not None and len(path_xy):
        traces.append(
            {
                "type": "scatter",
                "mode": "lines",
                "name": "trajectory (x-y)",
                "x": path_xy[:, 0],
                "y": path_xy[:, 1],
                "line": {"color": "crimson", "width": 1.5},
            }
        )
    n = len(heights)
    steps = [
        {
            "label": f"{h:.2f}",
            "method": "restyle",
            "args": [{"visible": [j == i for j in range(n)] + [True] * (len(traces) - n)}],
        }
        for i, h in enumerate(heights)
    ]
    slider = {
        "active": first,
        "steps": steps,
        "currentvalue": {"prefix": "slice height z [m] = "},
        "pad": {"t": 50},
    }
    return {
        "data": traces,
        "layout": layout(
            f"Occupancy slice (first shown: z = {heights[first]:.2f} m, the layer the most "
            "rays crossed)",
            xaxis=axis("x [m]", constrain="domain"),
            yaxis=axis("y [m]", scaleanchor="x", scaleratio=1),
            sliders=[slider],
            legend={"orientation": "h", "y": 1.02, "yanchor": "bottom"},
        ),
    }
