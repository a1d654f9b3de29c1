"""`luojia export`: write a map as PLY/PCD/LAS/LAZ, OctoMap, or a 2-D slice (PGM+YAML, PNG)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from luojia_cli.app import app
from luojia_cli.common import console, err_console


@app.command("export")
def export_command(
    map_path: Annotated[
        Path,
        typer.Argument(
            metavar="MAP",
            help="A `luojia map` output folder, a .bt/.ot, or a PLY/PCD/LAS/LAZ cloud.",
        ),
    ],
    to: Annotated[
        Path,
        typer.Option(
            "--to",
            help="Output file; its suffix picks the format "
            "(.ply .pcd .las .laz .bt .ot .pgm+.yaml .png).",
        ),
    ],
    fmt: Annotated[
        str | None, typer.Option("--format", help="Format, if not the suffix's.")
    ] = None,
    ascii_ply: Annotated[
        bool, typer.Option("--ascii", help="ASCII instead of binary PLY.")
    ] = False,
    height: Annotated[
        float | None,
        typer.Option(
            "--height",
            help="Slice height in metres for .pgm/.png (default: the layer the most rays "
            "crossed, as in overview.png and report.html).",
        ),
    ] = None,
    resolution: Annotated[
        float | None,
        typer.Option(
            "--resolution",
            help="Cell size for grid outputs (default: the OctoMap file's, or 0.1 m).",
        ),
    ] = None,
    transform: Annotated[
        Path | None,
        typer.Option(
            "--transform",
            help="4×4 matrix (text or .npy), or a control-point CSV "
            "(map_x,map_y,map_z,survey_x,survey_y,survey_z) fitted as a similarity.",
        ),
    ] = None,
    cloud: Annotated[
        str | None,
        typer.Option(
            "--cloud",
            help="Which cloud of a map folder: survey (survey.ply, the default when present) "
            "or thinned (map.ply).",
        ),
    ] = None,
    crs: Annotated[
        str | None,
        typer.Option("--crs", help="Coordinate system for .las/.laz headers, as EPSG:NNNN."),
    ] = None,
    force: Annotated[bool, typer.Option("--force", help="Overwrite existing outputs.")] = False,
) -> None:
    """Export a map in the format of the output file's suffix."""
    from luojia_map.export import POINT_FORMATS, export_map, load_transform

    tr = None
    if transform is not None:
        tr = load_transform(transform)
        if tr.residuals is not None:
            console.print(
                f"control-point fit: scale {tr.scale:.6f}, RMS residual {tr.rms:.4f} m",
                highlight=False,
                soft_wrap=True,
            )
            for name, r in zip(tr.names, tr.residuals, strict=True):
                console.print(f"  {name}: residual {r:.4f} m", highlight=False, soft_wrap=True)
    result = export_map(
        map_path,
        to,
        fmt=fmt,
        ascii=ascii_ply,
        height=height,
        resolution=resolution,
        transform=tr,
        force=force,
        cloud=cloud,
        crs=crs,
    )
    for w in result.warnings:
        err_console.print(f"[yellow]warning:[/yellow] {w}", highlight=False, soft_wrap=True)
    what = "points" if result.format in POINT_FORMATS else "known cells"
    extra = f" (slice at z = {result.slice.height:.2f} m)" if result.slice is not None else ""
    console.print(
        f"wrote {', '.join(str(p) for p in result.paths)}: {result.count} {what}{extra}",
        highlight=False,
        soft_wrap=True,
    )
