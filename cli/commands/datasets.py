"""`luojia datasets make synthetic` and `luojia datasets list`: the evaluation suites."""

from __future__ import annotations

import enum
from pathlib import Path
from typing import Annotated, Any

import typer

from luojia_cli.app import app, command, new_app
from luojia_cli.common import MAX_SIMULATED_S, LiveProgress, flag, positive, say

datasets_app = new_app(
    "datasets", "Evaluation suites: generate the synthetic one, list the manifests."
)
app.add_typer(datasets_app, name="datasets")


class SuiteName(str, enum.Enum):
    """The suites that can be generated."""

    synthetic = "synthetic"


class RecordingFormat(str, enum.Enum):
    """The container of a generated recording."""

    bag = "bag"
    mcap = "mcap"


@command(
    "make",
    on=datasets_app,
    help="Generate a suite's recordings, ground truth and manifest (only 'synthetic': the "
    "simulator's scenes × profiles × seeds), into --out (default: datasets in the working "
    "folder).",
    examples=[
        "luojia datasets make synthetic",
        "luojia datasets make synthetic --scenes lab --profiles gentle --duration 10",
    ],
)
def make_command(
    name: Annotated[
        SuiteName, typer.Argument(metavar="NAME", help="Suite to generate.", show_default=False)
    ],
    out: Annotated[
        Path, typer.Option("--out", help="Folder for synthetic.toml + recordings.")
    ] = Path("datasets"),
    duration: Annotated[
        float,
        typer.Option(
            "--duration", callback=positive, max=MAX_SIMULATED_S, help="Seconds per sequence."
        ),
    ] = 30.0,
    scenes: Annotated[
        str | None, typer.Option("--scenes", help="Comma-separated scenes (default: all).")
    ] = None,
    profiles: Annotated[
        str | None, typer.Option("--profiles", help="Comma-separated profiles (default: all).")
    ] = None,
    seeds: Annotated[str, typer.Option("--seeds", help="Comma-separated seeds.")] = "0",
    fmt: Annotated[
        RecordingFormat,
        typer.Option("--format", help="bag (ROS1 CustomMsg) or mcap (ROS2 PointCloud2)."),
    ] = RecordingFormat.bag,
    force: Annotated[bool, flag("force", "Regenerate sequences already on disk.")] = False,
) -> None:
    from luojia_map.errors import InputError
    from luojia_map.evaluation.synthetic import make_synthetic

    def split(text: str | None) -> tuple[str, ...] | None:
        return tuple(s.strip() for s in text.split(",") if s.strip()) if text else None

    try:
        seed_list = tuple(int(s) for s in split(seeds) or ("0",))
    except ValueError:
        raise InputError(f"--seeds must be integers, got {seeds!r}") from None
    if any(s < 0 for s in seed_list):
        raise InputError(f"--seeds must be integers >= 0, got {seeds!r}")
    with LiveProgress("sequences") as bar:  # drawn on the first report, after validation
        task = bar.add_task("simulating")

        def progress(done: int, total: int, info: dict[str, Any]) -> None:
            bar.update(
                task, completed=done, total=total, rate=f"{info['sequence']} {info['status']}"
            )

        manifest = make_synthetic(
            out,
            duration=duration,
            scenes=split(scenes),
            profiles=split(profiles),
            seeds=seed_list,
            suffix=f".{fmt.value}",
            force=force,
            progress=progress,
        )
    say(f"wrote {manifest}; run: luojia eval {manifest}")


@command(
    "list",
    on=datasets_app,
    help="List the suite manifests in a folder, their sequences and which files are present.",
    examples=["luojia datasets list", "luojia datasets list my_suites"],
)
def list_command(
    folder: Annotated[
        Path,
        typer.Argument(metavar="FOLDER", help="Folder of manifests (default: datasets)."),
    ] = Path("datasets"),
) -> None:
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
        say(f"{path}: suite {suite.name!r}, {len(suite.sequences)} sequences, {present} on disk")
