"""`luojia info INPUT [--json]`: what a recording holds, before mapping it."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer
from rich.console import JustifyMethod
from rich.table import Table

from luojia_cli.app import app
from luojia_cli.common import console, err_console
from luojia_map.io import open_recording

_COLUMNS: tuple[tuple[str, JustifyMethod], ...] = (
    ("topic", "left"),
    ("type", "left"),
    ("count", "right"),
    ("rate Hz", "right"),
)


@app.command(
    "info",
    help="Show container, duration, topics with counts and rates, detected LiDAR/IMU topics and "
    "units.",  # not the docstring: one line of help, longer than a line of code
)
def info(
    input: Annotated[
        Path,
        typer.Argument(
            help="Recording: .bag, .mcap, ROS2 bag folder, or folder of .pcd/.ply scans."
        ),
    ],
    as_json: Annotated[
        bool, typer.Option("--json", help="Print one JSON object (for scripts).")
    ] = False,
    lidar_topic: Annotated[
        str | None, typer.Option("--lidar-topic", help="LiDAR topic (default: found by type).")
    ] = None,
    imu_topic: Annotated[
        str | None, typer.Option("--imu-topic", help="IMU topic (default: found by type).")
    ] = None,
    imu_units: Annotated[
        str, typer.Option("--imu-units", help="IMU acceleration units: auto, g or mps2.")
    ] = "auto",
) -> None:
    """What a recording holds and which topics and units luojia map would use."""
    with open_recording(
        input, lidar_topic=lidar_topic, imu_topic=imu_topic, imu_units=imu_units
    ) as rec:
        data = rec.info()
    if as_json:
        typer.echo(json.dumps(data.to_dict()))
        return
    console.print(f"[bold]{data.path}[/bold]  ({data.container}, {data.duration_s:.3f} s)")
    table = Table(show_header=True, header_style="bold")
    for col, just in _COLUMNS:
        table.add_column(col, justify=just)
    role = {
        data.lidar_topic: " [green](LiDAR)[/green]",
        data.imu_topic: " [green](IMU)[/green]",
    }
    for t in data.topics:
        table.add_row(t.name + role.get(t.name, ""), t.type, str(t.count), f"{t.rate_hz:.2f}")
    console.print(table)
    console.print(
        f"LiDAR topic: {data.lidar_topic}  points/scan (median): "
        f"{data.points_per_scan_median:.0f}  per-point times: "
        f"{'yes' if data.has_point_times else 'no (deskew off)'}"
    )
    units = {"g": "g (scaled by 9.80665)", "mps2": "m/s²", None: "-"}[data.imu_units]
    console.print(f"IMU topic: {data.imu_topic or 'none'}  acceleration units: {units}")
    for w in data.warnings:
        err_console.print(f"[yellow]warning:[/yellow] {w}", highlight=False, soft_wrap=True)
