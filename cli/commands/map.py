"""``luojia map``: LiDAR-inertial odometry and mapping of one recording."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer

from luojia_cli.app import app
from luojia_cli.common import console, make_progress


@app.command("map")
def map_command(
    input: Annotated[
        Path,
        typer.Argument(
            help="Recording: ROS1 .bag, ROS2 bag folder (.db3/.mcap), .mcap, or a folder of "
            ".pcd/.ply scans."
        ),
    ],
    out: Annotated[
        Path | None,
        typer.Option("--out", help="Output folder (default: <input stem>.luojia/ beside it)."),
    ] = None,
    config: Annotated[
        Path | None, typer.Option("--config", help="TOML file overriding the defaults.")
    ] = None,
    lidar_topic: Annotated[str | None, typer.Option("--lidar-topic", help="LiDAR topic.")] = None,
    imu_topic: Annotated[str | None, typer.Option("--imu-topic", help="IMU topic.")] = None,
    max_scans: Annotated[
        int | None, typer.Option("--max-scans", min=1, help="Stop after N scans.")
    ] = None,
    no_imu: Annotated[
        bool, typer.Option("--no-imu", help="LiDAR-only (constant-velocity) odometry.")
    ] = False,
    force: Annotated[bool, typer.Option("--force", help="Overwrite existing outputs.")] = False,
    no_loop_closure: Annotated[
        bool,
        typer.Option(
            "--no-loop-closure",
            help="Keep the filter's trajectory: no submaps, no pose graph (on by default).",
        ),
    ] = False,
) -> None:
    """Estimate the trajectory and build the thinned map (trajectory.tum, map.ply, report.json).

    Loop closure is on by default: trajectory.tum, map.ply and occupancy.bt are then at the
    pose graph's optimised poses and odometry.tum keeps the filter's.
    """
    from luojia_map.config import MapConfig
    from luojia_map.pipeline import run_mapping

    cfg = MapConfig.from_toml(config) if config is not None else MapConfig()
    if no_loop_closure:
        cfg = cfg.with_overrides({"loop_closure": {"enabled": False}})
    with make_progress("scans") as bar:
        task = bar.add_task("mapping", total=None, rate="")

        def progress(done: int, total: int, info: dict[str, Any]) -> None:
            bar.update(
                task,
                completed=done,
                total=total or None,
                rate=f"{info.get('scans_per_s', 0.0):.1f} scans/s",
            )

        result = run_mapping(
            input,
            out,
            cfg,
            lidar_topic=lidar_topic,
            imu_topic=imu_topic,
            max_scans=max_scans,
            no_imu=no_imu,
            force=force,
            progress=progress,
        )
    rep, odo = result.report, result.report.odometry
    console.print(
        f"{odo.scans} scans in {rep.wall_s:.1f} s ({rep.scans_per_s:.1f} scans/s, "
        f"{rep.realtime_factor:.1f}x real time), {odo.map_points} map points"
        f"{' [LiDAR-only]' if odo.lidar_only else ''} -> {result.out_dir}",
        highlight=False,
        soft_wrap=True,
    )
    loops = rep.loop_closure
    if loops is not None and loops.enabled and loops.skipped is None:
        console.print(
            f"loop closure: {len(loops.accepted)} closures accepted ({loops.rejected} refused) "
            f"over {loops.submaps} submaps, largest correction {loops.max_correction_m:.2f} m",
            highlight=False,
            soft_wrap=True,
        )
    for w in odo.warnings:
        console.print(f"[yellow]warning:[/yellow] {w}", highlight=False)
