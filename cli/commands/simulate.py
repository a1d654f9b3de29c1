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
    ],
)
def simulate_command(
    scene: Annotated[
        Scene, typer.Argument(metavar="SCENE", help="The scene to fly in.", show_default=False)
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
        int, typer.Option("--seed", min=0, help="Seed of the noise, biases, dropouts.")
    ] = 0,
    force: Annotated[bool, flag("force", "Overwrite existing outputs.")] = False,
) -> None:
    from luojia_map.sim import check_request, simulate_to_file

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
