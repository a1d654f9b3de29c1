"""`luojia report MAPDIR`: (re)write a map folder's report.html from its files."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from luojia_cli.app import command
from luojia_cli.common import flag, say, writing


@command(
    "report",
    help="Write a map folder's self-contained HTML page (3-D view, occupancy slices, timings, "
    "...) from its files: MAPDIR/report.html (the folder's own page, rewritten) unless --out "
    "names another file.",
    examples=["luojia report flight.luojia", "luojia report flight.luojia --out /tmp/flight.html"],
)
def report_command(
    map_dir: Annotated[
        Path,
        typer.Argument(metavar="MAPDIR", help="A `luojia map` output folder.", show_default=False),
    ],
    out: Annotated[
        Path | None,
        typer.Option("--out", help="Page to write (default: MAPDIR/report.html, rewritten)."),
    ] = None,
    force: Annotated[bool, flag("force", "Overwrite an existing --out file.")] = False,
) -> None:
    from luojia_map.report import write_map_page

    with writing(out or map_dir / "report.html"):
        path = write_map_page(map_dir, out, force=force)
    size_mb = path.stat().st_size / 1e6
    say(f"wrote {path} ({size_mb:.1f} MB)")
