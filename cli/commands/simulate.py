"""`luojia simulate SCENE --out FILE`: a simulated MID-360 flight with ground truth."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Annotated, Any

import typer

from luojia_cli.app import app
from luojia_cli.common import console, make_progress


@app.command("simulate")
def simulate_command(
    scene: Annotated[
        str, typer.Argument(help="Scene: lab, corridor, cave, or mine (its layout follows --seed).")
    ],
    out: Annotated[
        Path,
        typer.Option(
            "--out",
            help="Recording to write: .bag (ROS1, CustomMsg) or .mcap (ROS2, PointCloud2).",
        ),
    ],
    profile: Annotated[
        str, typer.Option("--profile", help="Flight profile: gentle or aggressive.")
    ] = "gentle",
    duration: Annotated[
        float, typer.Option("--duration", help="Seconds, including the 2 s at rest.")
    ] = 30.0,
    seed: Annotated[
        int,
        typer.Option("--seed", help="Seed of the noise, biases, dropouts (and the mine's layout)."),
    ] = 0,
    laps: Annotated[
        float | None,
        typer.Option(
            "--laps", help="Mine only: fly this many laps of its ring (sets the duration)."
        ),
    ] = None,
    force: Annotated[bool, typer.Option("--force", help="Overwrite existing outputs.")] = False,
) -> None:
    """Simulate a MID-360 flight; writes FILE, FILE.gt.tum (ground truth) and FILE.scene.ply."""
    from luojia_map.sim import check_request, laps_duration, simulate_to_file

    if laps is not None:
        duration = laps_duration(scene, profile, seed, laps)
    check_request(scene, out, profile, duration, force)  # fail fast, before the progress bar
    start = time.perf_counter()
    with make_progress("scans") as bar:
        task = bar.add_task(f"simulating {scene}/{profile}", total=None, rate="")

        def progress(done: int, total: int, info: dict[str, Any]) -> None:
            rate = done / max(time.perf_counter() - start, 1e-9)
            bar.update(task, completed=done, total=total, rate=f"{rate:.0f} scans/s")

        paths = simulate_to_file(
            scene,
            out,
            profile=profile,
            duration=duration,
            seed=seed,
            force=force,
            progress=progress,
        )
    wall = time.perf_counter() - start
    console.print(
        f"wrote {paths['recording']} ({duration:g} s simulated in {wall:.1f} s), "
        f"{paths['ground_truth']}, {paths['scene']}",
        highlight=False,
    )
