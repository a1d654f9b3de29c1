"""The 3-D view of a page: a decimated cloud and paths, each with switchable colourings.

How a cloud is decimated: a map keeps every point it thinned to (``map.voxel``), up to
millions on a long flight; a page gets at most :data:`MAX_CLOUD_POINTS`, one per cubic voxel
of a size grown from the map's extent until the cloud fits (the surfaces keep their shape,
dense patches lose the most). A path gets at most :data:`MAX_PATH_POINTS` poses, evenly
strided. With coordinates as float32 typed arrays that is at most ~6 MB of page per cloud
colouring plus the coordinates.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from luojia_map.report.page import FigureSpec, axis, layout, typed_array

#: The most map points a page's 3-D view holds (WebGL in a browser draws these smoothly).
MAX_CLOUD_POINTS = 250_000
#: The most poses a page draws of one path.
MAX_PATH_POINTS = 20_000


def thin_cloud(points: np.ndarray, cap: int = MAX_CLOUD_POINTS) -> tuple[np.ndarray, float]:
    """Indices (sorted) of at most ``cap`` points, one per voxel, and the voxel size used.

    The voxel starts at the size that would hold the cloud's bounding box in ``cap`` cubes
    and grows by the square root of the overshoot (a surface's voxel count falls with the
    voxel's area), so a few passes suffice. The voxel is 0 when no thinning was needed.
    """
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    n = len(pts)
    if n <= cap:
        return np.arange(n), 0.0
    lo = pts.min(axis=0)
    extent = np.maximum(pts.max(axis=0) - lo, 1e-3)
    voxel = float(np.cbrt(np.prod(extent) / cap))
    while True:
        cells = np.floor((pts - lo) / voxel).astype(np.int64)
        dims = cells.max(axis=0) + 1
        keys = (cells[:, 0] * dims[1] + cells[:, 1]) * dims[2] + cells[:, 2]
        _, first = np.unique(keys, return_index=True)
        if len(first) <= cap:
            return np.sort(first), voxel
        voxel *= max(1.1, float(np.sqrt(len(first) / cap)))


def stride(n: int, cap: int = MAX_PATH_POINTS) -> np.ndarray:
    """At most ``cap`` indices evenly spread over ``range(n)``, the first and last kept."""
    if n <= cap:
        return np.arange(n)
    return np.unique(np.linspace(0, n - 1, cap).round().astype(np.int64))


@dataclass(frozen=True)
class Colouring:
    """One way to colour a trace: the menu label, the colour bar title, the values."""

    label: str
    title: str  # the colour bar's title, with its unit
    values: np.ndarray
    colorscale: str = "Viridis"  # a plotly.js colour scale name


def _colour(c: Colouring, x: float, extra: dict[str, Any] | None = None) -> dict[str, Any]:
    finite = c.values[np.isfinite(c.values)]
    lo, hi = (float(finite.min()), float(finite.max())) if len(finite) else (0.0, 1.0)
    return {
        "color": c.values,
        "colorscale": c.colorscale,
        "cmin": lo,
        "cmax": hi if hi > lo else lo + 1e-6,
        "showscale": True,
        "colorbar": {"title": {"text": c.title, "side": "right"}, "x": x, "len": 0.75},
        **(extra or {}),
    }


def points_trace(points: np.ndarray, name: str, mode: str, **more: Any) -> dict[str, Any]:
    """A scatter3d of (N, 3) points (``mode``: "markers", "lines", "lines+markers")."""
    p = np.asarray(points, dtype=float).reshape(-1, 3)
    return {
        "type": "scatter3d",
        "mode": mode,
        "name": name,
        "x": p[:, 0],
        "y": p[:, 1],
        "z": p[:, 2],
        **more,
    }


def cloud_trace(
    points: np.ndarray, colourings: Sequence[Colouring], name: str, size: float = 1.6
) -> dict[str, Any]:
    """Points coloured by the first colouring (colour bar on the right)."""
    marker = _colour(colourings[0], 1.0, {"size": size, "opacity": 0.85})
    return points_trace(points, name, "markers", marker=marker, hoverinfo="x+y+z")


def path_trace(points: np.ndarray, colourings: Sequence[Colouring], name: str) -> dict[str, Any]:
    """A line coloured by the first colouring (its colour bar beside the cloud's)."""
    line = _colour(colourings[0], 1.12, {"width": 6})
    return points_trace(points, name, "lines", line=line, hoverinfo="x+y+z")


def marker_trace(point: np.ndarray, name: str, symbol: str, color: str) -> dict[str, Any]:
    """One marked position (start, end, goal) with its legend entry."""
    marker = {"size": 6, "symbol": symbol, "color": color}
    return points_trace(point, name, "markers", marker=marker)


def colour_menu(
    trace: int, part: str, colourings: Sequence[Colouring], x: float, label: str
) -> dict[str, Any]:
    """A dropdown that recolours trace ``trace`` (its ``part``: "marker" or "line")."""
    buttons = [
        {
            "label": f"{label}: {c.label}",
            "method": "restyle",
            "args": [
                {
                    f"{part}.color": [typed_array(c.values)],
                    f"{part}.colorscale": c.colorscale,
                    f"{part}.cmin": _colour(c, 0)["cmin"],
                    f"{part}.cmax": _colour(c, 0)["cmax"],
                    f"{part}.colorbar.title.text": c.title,
                },
                [trace],
            ],
        }
        for c in colourings
    ]
    return {
        "type": "dropdown",
        "buttons": buttons,
        "active": 0,
        "showactive": True,
        "x": x,
        "xanchor": "left",
        "y": 1.0,
        "yanchor": "bottom",
    }


def scene_figure(
    title: str, traces: list[dict[str, Any]], menus: list[dict[str, Any]] | None = None
) -> FigureSpec:
    """A 3-D figure with metric axes at true scale (``aspectmode: data``)."""
    scene = {
        "xaxis": axis("x [m]"),
        "yaxis": axis("y [m]"),
        "zaxis": axis("z [m]"),
        "aspectmode": "data",
        "camera": {"eye": {"x": -1.1, "y": -1.5, "z": 1.1}},
    }
    return {
        "data": traces,
        "layout": layout(
            title,
            scene=scene,
            updatemenus=menus or [],
            margin={"l": 10, "r": 10, "t": 90, "b": 40},
            legend={"orientation": "h", "y": -0.02},
        ),
    }
