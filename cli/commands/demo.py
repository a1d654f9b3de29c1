"""``luojia demo``: the whole toolkit on a generated lab flight."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.progress import TaskID
from rich.table import Table

from luojia_cli.app import command
from luojia_cli.common import LiveProgress, console, flag, print_warning, say

#: The shortest flight the demo maps and plans across: 2 s at rest, then 2 s of flight.
MIN_DURATION_S = 4.0
#: The longest (s): the demo is a tour, not a benchmark (`luojia simulate` flies longer).
MAX_DURATION_S = 600.0


def _fmt(value: object, unit: str = "", digits: int = 2) -> str:
    if value is None:
        return "n/a"
    if isinstance(value, float):
        return f"{value:.{digits}f}{unit}"
    return f"{value}{unit}"


@command(
    "demo",
    help="Simulate a MID-360 lab flight, map it, score it against ground truth and plan "
    "across it: the whole toolkit on generated data, written into --out (default: "
    "luojia-demo in the working folder).",
    examples=["luojia demo", "luojia demo --out luojia-demo --duration 15 --force"],
)
def demo_command(
    out: Annotated[
        Path,
        typer.Option("--out", help="Folder for every demo output (default: luojia-demo)."),
    ] = Path("luojia-demo"),
    duration: Annotated[
        float,
        typer.Option(
            "--duration",
            min=MIN_DURATION_S,
            max=MAX_DURATION_S,
            help="Flight length in seconds (2 s at rest).",
        ),
    ] = 15.0,
    seed: Annotated[int, typer.Option("--seed", min=0, help="Simulator seed.")] = 0,
    force: Annotated[bool, flag("force", "Overwrite an earlier demo.")] = False,
) -> None:
    from luojia_map.demo import run_demo

    with LiveProgress() as bar:
        tasks: dict[str, TaskID] = {}

        def progress(stage: str, done: int, total: int) -> None:
            if stage not in tasks:
                tasks[stage] = bar.add_task(stage, total=total or None)
            bar.update(tasks[stage], completed=done, total=total or None)

        s = run_demo(out, duration=duration, seed=seed, force=force, progress=progress)

    table = Table(title=f"luojia demo: {s['scans']} scans of a simulated lab flight")
    table.add_column("figure")
    table.add_column("value", justify="right")
    rows = [
        ("trajectory ATE RMSE (vs ground truth)", _fmt(s["ate_rmse_m"] * 100, " cm")),
        ("RPE translation (1 m segments)", _fmt(s["rpe_trans_pct"], " %")),
        ("mapping speed", _fmt(s["scans_per_s"], " scans/s", 1)),
        ("real-time factor", _fmt(s["realtime_factor"], "x", 1)),
        ("thinned map points", _fmt(s["map_points"])),
        ("explored volume", _fmt(s["explored_volume_m3"], " m³", 1)),
        ("exploration efficiency (per flight s)", _fmt(s["efficiency_flight_m3_per_s"], " m³/s")),
        ("exploration efficiency (per build s)", _fmt(s["efficiency_build_m3_per_s"], " m³/s")),
        ("plan across the lab", "success" if s["plan_success"] else "FAILED"),
        (
            "plan length / duration",
            f"{_fmt(s['plan_length_m'], ' m')} / {_fmt(s['plan_duration_s'], ' s')}",
        ),
        ("plan min clearance", _fmt(s["plan_min_clearance_m"], " m")),
        ("planning time", _fmt(s["plan_ms"], " ms", 0)),
    ]
    for name, value in rows:
        table.add_row(name, value)
    console.print(table)
    say(f"outputs: {s['recording']}, {s['map_dir']}/, {s['plan_dir']}/")
    for w in s["warnings"]:
        print_warning(w, to=console)
