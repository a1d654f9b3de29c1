"""`luojia simulate SCENE --out FILE`: a simulated MID-360 flight with ground truth."""

from __future__ import annotations

import enum
import time
from pathlib import Path
from typing import Annotated, Any

import typer

from luojia_cli.app import command
from luojia_cli.common import MAX_SIMULATED_S, LiveProgress, flag, positive, say


class Scene(str, enum.Enum):
    """The simulator's scenes (luojia_map.sim.SCENES; not imported here: it loads open3d)."""

    lab = "lab"
    corridor = "corridor"
    cave = "cave"
    mine = "mine"


class Profile(str, enum.Enum):
    """The simulator's flight profiles (luojia_map.sim.PROFILES)."""

    gentle = "gentle"
    aggressive = "aggressive"


@command(
    "simulate",
    help="Simulate a MID-360 flight with ground truth: writes FILE, FILE.gt.tum (the IMU's "
    "true pose at every IMU stamp) and FILE.scene.ply (the scene mesh).",
    examples=[
        "luojia simulate lab --out lab.bag",
        "luojia simulate cave --out cave.mcap --profile aggressive --duration 60 --seed 1",
        "luojia simulate mine --out mine.bag --laps 2 --seed 3",
    ],
)
def simulate_command(
    ctx: typer.Context,
    scene: Annotated[
        Scene,
        typer.Argument(
            metavar="SCENE",
            help="The scene to fly in (the mine's layout follows --seed).",
            show_default=False,
        ),
    ],
    out: Annotated[
        Path,
        typer.Option(
            "--out",
            help="Recording to write: .bag (ROS1, CustomMsg) or .mcap (ROS2, PointCloud2).",
        ),
    ],
    profile: Annotated[Profile, typer.Option("--profile", help="Flight profile.")] = Profile.gentle,
    duration: Annotated[
        float,
        typer.Option(
            "--duration",
            callback=positive,
            max=MAX_SIMULATED_S,
            help="Seconds, including the 2 s at rest.",
        ),
    ] = 30.0,
    seed: Annotated[
        int,
        typer.Option(
            "--seed", min=0, help="Seed of the noise, biases, dropouts (and the mine's layout)."
        ),
    ] = 0,
    laps: Annotated[
        float | None,
        typer.Option(
            "--laps",
            callback=positive,
            help="Mine only: fly this many laps of its ring (sets the duration; not with "
            "--duration).",
        ),
    ] = None,
    force: Annotated[bool, flag("force", "Overwrite existing outputs.")] = False,
) -> None:
    from luojia_map.sim import check_request, simulate_to_file

    if laps is not None:
        duration = _laps_duration(ctx, scene, profile, seed, laps)
    check_request(scene.value, out, profile.value, duration, force)  # before any work
    start = time.perf_counter()
    with LiveProgress("scans") as bar:
        task = bar.add_task(f"simulating {scene.value}/{profile.value}")

        def progress(done: int, total: int, info: dict[str, Any]) -> None:
            rate = done / max(time.perf_counter() - start, 1e-9)
            bar.update(task, completed=done, total=total, rate=f"{rate:.0f} scans/s")

        paths = simulate_to_file(
            scene.value,
            out,
            profile=profile.value,
            duration=duration,
            seed=seed,
            force=force,
            progress=progress,
        )
    wall = time.perf_counter() - start
    say(
        f"wrote {paths['recording']} ({duration:g} s simulated in {wall:.1f} s), "
        f"{paths['ground_truth']}, {paths['scene']}"
    )


def _laps_duration(
    ctx: typer.Context, scene: Scene, profile: Profile, seed: int, laps: float
) -> float:
    """The seconds ``--laps`` asks for, refused with --duration or beyond the longest flight."""
    from luojia_map.errors import InputError
    from luojia_map.sim import laps_duration

    source = ctx.get_parameter_source("duration")  # typer vendors click: matched by name
    if source is not None and source.name == "COMMANDLINE":
        raise InputError("--laps sets the duration: give --laps or --duration, not both")
    if scene is not Scene.mine:
        raise InputError(f"--laps is a mine flight's measure, not the {scene.value}'s")
    duration = laps_duration(scene.value, profile.value, seed, laps)
    if duration > MAX_SIMULATED_S:
        raise InputError(
            f"--laps {laps:g} is {duration:.0f} s of flight, more than the "
            f"{MAX_SIMULATED_S:.0f} s one run simulates"
        )
    return duration
