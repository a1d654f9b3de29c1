"""`luojia report MAPDIR`: (re)write a map folder's report.html from its files."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from luojia_cli.app import app
from luojia_cli.common import console


@app.command("report")
def report_command(
    map_dir: Annotated[
        Path, typer.Argument(metavar="MAPDIR", help="A `luojia map` output folder.")
    ],
    out: Annotated[
        Path | None,
        typer.Option("--out", help="Page to write (default: MAPDIR/report.html, rewritten)."),
    ] = None,
    force: Annotated[
        bool, typer.Option("--force", help="Overwrite an existing --out file.")
    ] = False,
) -> None:
    """Write the map's self-contained HTML page (3-D view, occupancy slices, timings, ...)."""
    from luojia_map.report import write_map_page

    path = write_map_page(map_dir, out, force=force)
    size_mb = path.stat().st_size / 1e6
    console.print(f"wrote {path} ({size_mb:.1f} MB)", highlight=False, soft_wrap=True)
