"""`luojia grid`: an OctoMap file from a luojia map folder, a .bt or a bare point cloud."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from luojia_cli.app import command
from luojia_cli.common import check_grid_cells, flag, positive, print_warning, say, writing

if TYPE_CHECKING:
    from luojia_map.grid.dense import DenseGrid


@command(
    "grid",
    help="Build a 3-D occupancy grid and write it as an OctoMap file.\n\n"
    "A map folder gives its ray-cast occupancy.bt (resampled if --resolution differs: the scans "
    "are not kept, so free space cannot be cast again, and a finer grid adds no detail), else "
    "its map.ply. A bare cloud has no rays, so only its occupied cells are known. The "
    "exploration figures printed are the source's, at its own resolution.",
    examples=[
        "luojia grid flight.luojia --out flight.bt",
        "luojia grid room.ply --resolution 0.2 --out room.ot",
    ],
)
def grid_command(
    map_path: Annotated[
        Path,
        typer.Argument(
            metavar="MAP",
            help="A `luojia map` output folder, a .bt/.ot, or a PLY/PCD/LAS/LAZ cloud.",
            show_default=False,
        ),
    ],
    out: Annotated[
        Path, typer.Option("--out", help="Output file: .bt (binary) or .ot (with log-odds).")
    ],
    resolution: Annotated[
        float, typer.Option("--resolution", callback=positive, help="Cell size in metres.")
    ] = 0.1,
    force: Annotated[bool, flag("force", "Overwrite an existing output.")] = False,
) -> None:
    from luojia_map.errors import InputError
    from luojia_map.export import BARE_CLOUD_WARNING, export_map
    from luojia_map.grid.load import load_grid_info, resolve_map_source

    if out.suffix.lower() not in (".bt", ".ot"):
        raise InputError(
            f"unknown grid output type {out.suffix or '(no suffix)'}: use .bt or .ot "
            "(other formats: luojia export)"
        )
    src = resolve_map_source(map_path)
    check_grid_cells(src, resolution)
    source: DenseGrid | None = None
    warnings: list[str] = []
    if src.suffix.lower() in (".bt", ".ot"):
        source = load_grid_info(src, None)[0]
        warnings += _check_resolution(source, resolution)
    with writing(out):
        result = export_map(map_path, out, resolution=resolution, force=force)
    for w in warnings + result.warnings:  # after the work: a failed run prints its error only
        print_warning(w)
    kind = "cloud" if BARE_CLOUD_WARNING in result.warnings else "occupancy"
    say(
        f"wrote {result.paths[0]}: {result.count} known cells at {resolution:g} m "
        f"(from {kind} {src})"
    )
    figures = source if source is not None else result.grid
    if figures is not None:
        _print_exploration(figures)


def _check_resolution(source: DenseGrid, resolution: float) -> list[str]:
    """Refuse a cell larger than the whole map; the warning that a finer one adds nothing."""
    import numpy as np

    from luojia_map.errors import InputError

    size = np.array(source.shape) * source.resolution
    if resolution > size.max():
        raise InputError(
            f"--resolution {resolution:g} m is larger than the whole map "
            f"({' × '.join(f'{v:.2f}' for v in size)} m): the grid would be one cell"
        )
    if resolution < source.resolution * (1 - 1e-6):
        return [
            f"--resolution {resolution:g} m is finer than the map's {source.resolution:g} m "
            "grid: each cell is split, no detail is added (the scans are not kept); for a "
            "finer grid, map again with occupancy.resolution set in --config"
        ]
    return []


def _print_exploration(grid: DenseGrid) -> None:
    from luojia_map.grid.exploration import exploration_stats
    from luojia_map.grid.occupancy import OccupancyGrid

    s = exploration_stats(OccupancyGrid.from_dense(grid), float("nan"), float("nan"))
    size = " × ".join(f"{v:.2f}" for v in s["bbox_size_m"])
    say(
        f"occupied {s['occupied_cells']}, free {s['free_cells']}; explored volume "
        f"{s['explored_volume_m3']:.2f} m³; site box {size} m = {s['bbox_volume_m3']:.2f} m³ "
        f"(at the map's {grid.resolution:g} m)"
    )
