"""`luojia info INPUT [--json]`: what a recording holds, before mapping it (or a map folder)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer
from rich.console import JustifyMethod
from rich.table import Table

from luojia_cli.app import command
from luojia_cli.common import ImuTopic, ImuUnits, LidarTopic, console, flag, print_warning, say

if TYPE_CHECKING:
    from luojia_map.map_folder import Box, MapFolderSummary

_COLUMNS: tuple[tuple[str, JustifyMethod], ...] = (
    ("topic", "left"),
    ("type", "left"),
    ("count", "right"),
    ("rate Hz", "right"),
)


@command(
    "info",
    help="Show what a recording holds: container, duration, topics with counts and rates, the "
    "LiDAR/IMU topics and IMU units luojia map would use.\n\n"
    "Given a folder luojia map wrote, summarise it instead: scans, duration, extent, the "
    "free space to pick plan start and goal points in, and the files present.",
    examples=[
        "luojia info flight.bag",
        "luojia info flight.bag --json",
        "luojia info drive.mcap --lidar-topic /points --imu-units mps2",
        "luojia info flight.luojia",
    ],
)
def info(
    input: Annotated[
        Path,
        typer.Argument(
            metavar="INPUT",
            help="Recording (.bag, .mcap, ROS2 bag folder, folder of .pcd/.ply scans) or a "
            "`luojia map` folder.",
            show_default=False,
        ),
    ],
    as_json: Annotated[bool, flag("json", "Print one JSON object (for scripts).")] = False,
    lidar_topic: LidarTopic = None,
    imu_topic: ImuTopic = None,
    imu_units: Annotated[
        ImuUnits,
        typer.Option(
            "--imu-units", help="IMU acceleration units (auto: detected from the rest norm)."
        ),
    ] = ImuUnits.auto,
) -> None:
    from luojia_map.io import open_recording
    from luojia_map.io.sources import is_map_folder

    if is_map_folder(input):
        from luojia_map.map_folder import summarise_map_folder

        summary = summarise_map_folder(input)
        if as_json:
            typer.echo(json.dumps(summary.to_dict()))
        else:
            _print_map_folder(summary)
        return
    with open_recording(
        input, lidar_topic=lidar_topic, imu_topic=imu_topic, imu_units=imu_units.value
    ) as rec:
        data = rec.info()
    if as_json:
        typer.echo(json.dumps(data.to_dict()))
        return
    console.print(f"[bold]{_escape(data.path)}[/bold]  ({data.container}, {data.duration_s:.3f} s)")
    table = Table(show_header=True, header_style="bold")
    for col, just in _COLUMNS:
        table.add_column(col, justify=just)
    role = {
        data.lidar_topic: " [green](LiDAR)[/green]",
        data.imu_topic: " [green](IMU)[/green]",
    }
    for t in data.topics:
        table.add_row(
            _escape(t.name) + role.get(t.name, ""),
            _escape(t.type),
            str(t.count),
            f"{t.rate_hz:.2f}",
        )
    console.print(table)
    say(
        f"LiDAR topic: {data.lidar_topic}  points/scan (median): "
        f"{data.points_per_scan_median:.0f}  per-point times: "
        f"{'yes' if data.has_point_times else 'no (deskew off)'}"
    )
    units = {"g": "g (scaled by 9.80665)", "mps2": "m/s²", None: "-"}[data.imu_units]
    say(f"IMU topic: {data.imu_topic or 'none'}  acceleration units: {units}")
    for w in data.warnings:
        print_warning(w)


def _escape(text: str) -> str:
    from rich.markup import escape

    return escape(text)


def _box(box: Box | None) -> str:
    if box is None:
        return "-"
    return (
        ", ".join(
            f"{axis} {lo:.2f} .. {hi:.2f}"
            for axis, lo, hi in zip("xyz", box.lo, box.hi, strict=True)
        )
        + " m"
    )


def _pose(p: tuple[float, float, float] | None) -> str:
    return "-" if p is None else "(" + ", ".join(f"{v:.2f}" for v in p) + ")"


def _print_map_folder(s: MapFolderSummary) -> None:
    """The summary of a map folder, one fact per line."""
    scans = "?" if s.scans is None else str(s.scans)
    duration = "?" if s.duration_s is None else f"{s.duration_s:.3f} s"
    mode = " LiDAR-only" if s.lidar_only else ""
    cut = " (interrupted)" if s.interrupted else ""
    lines = [
        f"{s.path}  (a luojia map folder: {scans} scans, {duration}{mode}{cut})",
        f"mapped from: {s.recording or '-'}",
        f"trajectory: {s.poses} poses, first {_pose(s.first_pose)}, last {_pose(s.last_pose)}",
        f"extent (known cells): {_box(s.extent)}",
        f"free space (plan start/goal inside): {_box(s.free_space)}"
        + (f"  at {s.resolution_m:g} m" if s.resolution_m else ""),
        f"files: {', '.join(s.files)}",
        f"plan across it: luojia plan --map {s.path} --start first-pose --goal last-pose",
    ]
    for line in lines:
        say(line)
    for w in s.warnings:
        print_warning(w)
