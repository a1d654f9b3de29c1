"""`luojia datasets make synthetic` and `luojia datasets list`: the evaluation suites."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer

from luojia_cli.app import app
from luojia_cli.common import console, make_progress

datasets_app = typer.Typer(
    help="Evaluation suites: generate the synthetic one, list the manifests.",
    no_args_is_help=True,
)
app.add_typer(datasets_app, name="datasets")


@datasets_app.command("make")
def make_command(
    name: Annotated[str, typer.Argument(help="Suite to generate (only 'synthetic').")],
    out: Annotated[
        Path, typer.Option("--out", help="Folder for synthetic.toml + recordings.")
    ] = Path("datasets"),
    duration: Annotated[float, typer.Option("--duration", help="Seconds per sequence.")] = 30.0,
    scenes: Annotated[
        str | None, typer.Option("--scenes", help="Comma-separated scenes (default: all).")
    ] = None,
    profiles: Annotated[
        str | None, typer.Option("--profiles", help="Comma-separated profiles (default: all).")
    ] = None,
    seeds: Annotated[str, typer.Option("--seeds", help="Comma-separated seeds.")] = "0",
    fmt: Annotated[
        str, typer.Option("--format", help="bag (ROS1 CustomMsg) | mcap (ROS2 PointCloud2).")
    ] = "bag",
    force: Annotated[
        bool, typer.Option("--force", help="Regenerate sequences already on disk.")
    ] = False,
) -> None:
    """Generate a suite's recordings and ground truth, and its manifest."""
    from luojia_map.errors import InputError
    from luojia_map.evaluation.synthetic import make_synthetic

    if name != "synthetic":
        raise InputError(f"only the 'synthetic' suite can be generated, not {name!r}")

    def split(text: str | None) -> tuple[str, ...] | None:
        return tuple(s.strip() for s in text.split(",") if s.strip()) if text else None

    try:
        seed_list = tuple(int(s) for s in split(seeds) or ("0",))
    except ValueError:
        raise InputError(f"--seeds must be integers, got {seeds!r}") from None
    bar = make_progress("sequences")  # shown from the first report, after validation passed
    task = bar.add_task("simulating", total=None, rate="")

    def progress(done: int, total: int, info: dict[str, Any]) -> None:
        if not bar.live.is_started:
            bar.start()
        bar.update(task, completed=done, total=total, rate=f"{info['sequence']} {info['status']}")

    try:
        manifest = make_synthetic(
            out,
            duration=duration,
            scenes=split(scenes),
            profiles=split(profiles),
            seeds=seed_list,
            suffix=f".{fmt.lstrip('.')}",
            force=force,
            progress=progress,
        )
    finally:
        if bar.live.is_started:
            bar.stop()
    console.print(f"wrote {manifest}; run: luojia eval {manifest}", highlight=False)


@datasets_app.command("list")
def list_command(
    folder: Annotated[Path, typer.Argument(help="Folder of manifests.")] = Path("datasets"),
) -> None:
    """List the suite manifests in a folder, their sequences and which files are present."""
    from luojia_map.errors import InputError
    from luojia_map.evaluation.manifest import load_manifest

    if not folder.is_dir():
        raise InputError(f"{folder}: no such folder")
    paths = sorted(folder.glob("*.toml"))
    if not paths:
        raise InputError(f"{folder}: no suite manifests (*.toml) in it")
    for path in paths:
        suite = load_manifest(path)
        present = sum(1 for s in suite.sequences if s.path.exists())
        console.print(
            f"{path}: suite {suite.name!r}, {len(suite.sequences)} sequences, {present} on disk",
            highlight=False,
        )
