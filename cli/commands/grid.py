"""`luojia grid`: an OctoMap file from a luojia map folder, a .bt or a bare point cloud."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from luojia_cli.app import app
from luojia_cli.common import console, err_console
from luojia_map.errors import InputError


# The help is given here, not as the docstring: rich shows a docstring's line breaks as they
# are, and this text must stay on the lines it has (wrapped by the terminal).
@app.command(
    "grid",
    help="Build a 3-D occupancy grid and write it as an OctoMap file.\n\n"
    "A map folder gives its ray-cast occupancy.bt (resampled if --resolution differs: the scans "
    "are not kept, so free space cannot be cast again), else its map.ply. A bare cloud has no "
    "rays, so only its occupied cells are known.",
)
def grid_command(
    map_path: Annotated[
        Path,
        typer.Argument(
            metavar="MAP",
            help="A `luojia map` output folder, a .bt/.ot, or a PLY/PCD/LAS/LAZ cloud.",
        ),
    ],
    out: Annotated[
        Path, typer.Option("--out", help="Output file: .bt (binary) or .ot (with log-odds).")
    ],
    resolution: Annotated[float, typer.Option("--resolution", help="Cell size in metres.")] = 0.1,
    force: Annotated[bool, typer.Option("--force", help="Overwrite an existing output.")] = False,
) -> None:
    """Build a 3-D occupancy grid and write it as an OctoMap file (the help is above)."""
    from luojia_map.export import BARE_CLOUD_WARNING, export_map
    from luojia_map.grid.exploration import exploration_stats
    from luojia_map.grid.load import resolve_map_source
    from luojia_map.grid.occupancy import OccupancyGrid

    if out.suffix.lower() not in (".bt", ".ot"):
        raise InputError(
            f"unknown grid output type {out.suffix or '(no suffix)'}: use .bt or .ot "
            "(other formats: luojia export)"
        )
    if not resolution > 0:
        raise InputError(f"--resolution must be positive, got {resolution}")
    src = resolve_map_source(map_path)
    result = export_map(map_path, out, resolution=resolution, force=force)
    for w in result.warnings:
        err_console.print(f"[yellow]warning:[/yellow] {w}", highlight=False, soft_wrap=True)
    kind = "cloud" if BARE_CLOUD_WARNING in result.warnings else "occupancy"
    console.print(
        f"wrote {result.paths[0]}: {result.count} known cells at {resolution:g} m "
        f"(from {kind} {src})",
        highlight=False,
        soft_wrap=True,
    )
    if result.grid is not None:
        s = exploration_stats(OccupancyGrid.from_dense(result.grid), float("nan"), float("nan"))
        size = " × ".join(f"{v:.2f}" for v in s["bbox_size_m"])
        console.print(
            f"occupied {s['occupied_cells']}, free {s['free_cells']}; explored volume "
            f"{s['explored_volume_m3']:.2f} m³; site box {size} m = {s['bbox_volume_m3']:.2f} m³",
            highlight=False,
            soft_wrap=True,
        )
