"""`luojia export`: write a map as PLY/PCD/LAS/LAZ, OctoMap, or a 2-D slice (PGM+YAML, PNG)."""

from __future__ import annotations

import enum
from pathlib import Path
from typing import Annotated

import typer

from luojia_cli.app import command
from luojia_cli.common import (
    check_grid_cells,
    finite,
    flag,
    positive,
    print_warning,
    say,
    writing,
)


class Format(str, enum.Enum):
    """The export formats (luojia_map.export.FORMATS; not imported here: it loads laspy)."""

    ply = "ply"
    pcd = "pcd"
    las = "las"
    laz = "laz"
    bt = "bt"
    ot = "ot"
    pgm = "pgm"
    png = "png"


class Cloud(str, enum.Enum):
    """The clouds of a map folder: the dense survey cloud or the thinned registration map."""

    survey = "survey"
    thinned = "thinned"


@command(
    "export",
    help="Export a map in the format of the output file's suffix: a cloud (PLY, PCD, LAS, "
    "LAZ), an OctoMap (.bt, .ot) or a 2-D slice (.pgm + .yaml for ROS map_server, .png).",
    examples=[
        "luojia export flight.luojia --to flight.laz",
        "luojia export flight.luojia --to floor.pgm --height 1.0",
        "luojia export flight.luojia --to site.ply --transform control_points.csv",
        "luojia export flight.luojia --to site.laz --crs EPSG:32650",
        "luojia export flight.luojia --to thinned.ply --cloud thinned",
    ],
)
def export_command(
    map_path: Annotated[
        Path,
        typer.Argument(
            metavar="MAP",
            help="A `luojia map` output folder, a .bt/.ot, or a PLY/PCD/LAS/LAZ cloud.",
            show_default=False,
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
        Format | None,
        typer.Option("--format", help="Format, for a --to file whose suffix names none."),
    ] = None,
    ascii_ply: Annotated[bool, flag("ascii", "ASCII instead of binary PLY.")] = False,
    height: Annotated[
        float | None,
        typer.Option(
            "--height",
            callback=finite,
            help="Slice height in metres for .pgm/.png (default: the layer the most rays "
            "crossed, as in overview.png and report.html).",
        ),
    ] = None,
    resolution: Annotated[
        float | None,
        typer.Option(
            "--resolution",
            callback=positive,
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
        Cloud | None,
        typer.Option(
            "--cloud",
            help="Which cloud of a map folder: survey (survey.ply, the default when present) "
            "or thinned (map.ply).",
        ),
    ] = None,
    crs: Annotated[
        str | None,
        typer.Option("--crs", metavar="EPSG:NNNN", help="Coordinate system for .las/.laz headers."),
    ] = None,
    force: Annotated[bool, flag("force", "Overwrite existing outputs.")] = False,
) -> None:
    from luojia_map.export import POINT_FORMATS, export_map, load_transform

    chosen = _format(to, fmt)
    if ascii_ply and chosen != Format.ply:
        raise _input_error(f"--ascii is for PLY only; {to} is written as {chosen.value.upper()}")
    if resolution is not None and chosen.value not in POINT_FORMATS:
        check_grid_cells(map_path, resolution)
    tr = None
    if transform is not None:
        tr = load_transform(transform)
        if tr.residuals is not None:
            say(f"control-point fit: scale {tr.scale:.6f}, RMS residual {tr.rms:.4f} m")
            for name, r in zip(tr.names, tr.residuals, strict=True):
                say(f"  {name}: residual {r:.4f} m")
    with writing(to):
        result = export_map(
            map_path,
            to,
            fmt=chosen.value,
            ascii=ascii_ply,
            height=height,
            resolution=resolution,
            transform=tr,
            force=force,
            cloud=cloud.value if cloud is not None else None,
            crs=crs,
        )
    for w in result.warnings:
        print_warning(w)
    what = "points" if result.format in POINT_FORMATS else "known cells"
    extra = f" (slice at z = {result.slice.height:.2f} m)" if result.slice is not None else ""
    say(f"wrote {', '.join(str(p) for p in result.paths)}: {result.count} {what}{extra}")


def _format(to: Path, fmt: Format | None) -> Format:
    """The format to write: the suffix's, or --format; refused when the two disagree."""
    from luojia_map.export import format_of

    if fmt is None:
        return Format(format_of(to))  # an unknown suffix: its one-line error
    suffix = to.suffix.lower().lstrip(".")
    named = Format(suffix) if suffix in {f.value for f in Format} else None
    if named is not None and named != fmt:
        raise _input_error(
            f"--format {fmt.value} contradicts --to {to} (a .{named.value} file): drop "
            "--format or rename the file"
        )
    return fmt


def _input_error(text: str) -> Exception:
    from luojia_map.errors import InputError

    return InputError(text)
