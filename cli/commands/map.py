"""``luojia map``: LiDAR-inertial odometry and mapping of one recording."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer

from luojia_cli.app import command
from luojia_cli.common import (
    ImuTopic,
    ImuUnits,
    LidarTopic,
    LiveProgress,
    console,
    flag,
    invocation,
    print_warning,
    say,
)


@command(
    "map",
    help="Estimate the trajectory of one recording and build its thinned map and occupancy "
    "grid.\n\n"
    "Writes trajectory.tum, map.ply, occupancy.bt, report.json, config.toml, overview.png, "
    "scans.csv and report.html into --out: by default <recording name>.luojia/ in the "
    "working folder (not beside the recording, which may sit on a read-only drive).",
    examples=[
        "luojia map flight.bag",
        "luojia map flight.bag --out flight.luojia --config my.toml --max-scans 3000",
        "luojia map /data/drive.mcap --imu-units g --force",
        "luojia map scans_folder --no-imu",
        "luojia map site.bag --survey",
    ],
)
def map_command(
    input: Annotated[
        Path,
        typer.Argument(
            metavar="INPUT",
            help="Recording: ROS1 .bag, ROS2 bag folder (.db3/.mcap), .mcap, or a folder of "
            ".pcd/.ply scans.",
            show_default=False,
        ),
    ],
    out: Annotated[
        Path | None,
        typer.Option(
            "--out", help="Output folder (default: <INPUT name>.luojia in the working folder)."
        ),
    ] = None,
    config: Annotated[
        Path | None,
        typer.Option("--config", help="TOML file overriding the defaults (see config.toml)."),
    ] = None,
    lidar_topic: LidarTopic = None,
    imu_topic: ImuTopic = None,
    imu_units: Annotated[
        ImuUnits | None,
        typer.Option(
            "--imu-units",
            help="IMU acceleration units (default: the config's imu.units, auto = detected "
            "from the rest norm).",
        ),
    ] = None,
    max_scans: Annotated[
        int | None, typer.Option("--max-scans", min=1, help="Stop after N scans.")
    ] = None,
    imu: Annotated[
        bool, flag("imu", "Fuse the IMU (--no-imu: LiDAR-only, constant-velocity odometry).")
    ] = True,
    force: Annotated[bool, flag("force", "Overwrite existing outputs.")] = False,
    loop_closure: Annotated[
        bool,
        flag(
            "loop-closure",
            "Close loops (on by default): trajectory.tum, map.ply and occupancy.bt at the pose "
            "graph's optimised poses, odometry.tum the filter's. --no-loop-closure keeps the "
            "filter's trajectory.",
        ),
    ] = True,
    survey: Annotated[
        bool,
        flag(
            "survey",
            "Also write survey.ply (the dense 5 cm cloud; or survey.enabled in the config) and "
            "clean map.ply and occupancy.bt of "
            "stray returns and moving people (off by default: its memory grows with the surface "
            "seen, about 110 MB a minute in a mine).",
        ),
    ] = False,
) -> None:
    from luojia_map.config import MapConfig
    from luojia_map.pipeline import run_mapping

    cfg = MapConfig.from_toml(config) if config is not None else MapConfig()
    if imu_units is not None:
        cfg = cfg.with_overrides({"imu.units": imu_units.value})
    if not loop_closure:
        cfg = cfg.with_overrides({"loop_closure": {"enabled": False}})
    if survey:
        cfg = cfg.with_overrides({"survey": {"enabled": True}})
    with LiveProgress("scans") as bar:
        task = bar.add_task("mapping")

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
            no_imu=not imu,
            force=force,
            progress=progress,
            command_line=invocation(),
        )
    rep, odo = result.report, result.report.odometry
    loops = rep.loop_closure
    if loops is not None and loops.enabled and loops.skipped is None:
        say(
            f"loop closure: {_count(len(loops.accepted), 'closure')} accepted "
            f"({loops.rejected} refused) over {_count(loops.submaps, 'submap')}, largest "
            f"correction {loops.max_correction_m:.2f} m"
        )
    say(
        f"{odo.scans} scans in {rep.wall_s:.1f} s ({rep.scans_per_s:.1f} scans/s, "
        f"{rep.realtime_factor:.1f}x real time), {odo.map_points} map points"
        f"{' [LiDAR-only]' if odo.lidar_only else ''} -> {result.out_dir}"
    )
    for w in odo.warnings:
        print_warning(w, to=console)


def _count(n: int, noun: str) -> str:
    return f"{n} {noun}{'' if n == 1 else 's'}"
