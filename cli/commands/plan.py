"""`luojia plan`: what-if trajectory planning on a built map (one query or N random ones)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from luojia_cli.app import command
from luojia_cli.common import LiveProgress, check_grid_cells, flag, parse_xyz, say, within

if TYPE_CHECKING:
    import numpy as np

    from luojia_map.evaluation.results import JsonValue
    from luojia_map.plan import PlanningMap, QueryRow

#: The most random queries one --pairs run draws (each is a full plan: minutes per thousand).
MAX_PAIRS = 100_000
#: The widest inflation, in cells: its ball has (2·100 + 1)³ offsets, dilated over the map.
MAX_INFLATION_CELLS = 100
_POINT_HELP = "X,Y,Z in metres, or first-pose / last-pose of a `luojia map` folder's trajectory"


@command(
    "plan",
    help="Plan a collision-free, dynamically feasible trajectory (A* + B-spline, ESDF-free).\n\n"
    "Writes plan.csv (50 Hz setpoints), plan.json, plan.png and plan.html; with --pairs, "
    "pairs.csv, pairs.json and plan.html; into --out (default: plan_out in the working "
    "folder). Exit code 3 when the query has no answer (start/goal outside the map, in an "
    "obstacle or unknown space, or unreachable); the error names the nearest free point.\n\n"
    "On a bare point cloud, unknown space inside the map's box counts as free (a cloud carries "
    "no free-space information); on an OctoMap with free cells, unknown stays blocked.",
    examples=[
        "luojia plan --map flight.luojia --start first-pose --goal last-pose",
        "luojia plan --map flight.luojia --start 0,0,1 --goal 4.5,-2,1.2 --max-vel 2 --out plan",
        "luojia plan --map room.ply --pairs 100 --seed 0 --out whatif",
    ],
)
def plan_command(
    map_path: Annotated[
        Path,
        typer.Option("--map", help="PLY/PCD/LAS cloud, OctoMap .bt/.ot, or a `luojia map` folder."),
    ],
    start: Annotated[str | None, typer.Option("--start", help=f"Start: {_POINT_HELP}.")] = None,
    goal: Annotated[str | None, typer.Option("--goal", help=f"Goal: {_POINT_HELP}.")] = None,
    max_vel: Annotated[
        float,
        typer.Option("--max-vel", callback=within(0.01, 100), help="Speed limit (m/s, ≤ 100)."),
    ] = 2.0,
    max_acc: Annotated[
        float,
        typer.Option(
            "--max-acc", callback=within(0.01, 100), help="Acceleration limit (m/s², ≤ 100)."
        ),
    ] = 3.0,
    max_jerk: Annotated[
        float,
        typer.Option("--max-jerk", callback=within(0.01, 1000), help="Jerk limit (m/s³, ≤ 1000)."),
    ] = 4.0,
    resolution: Annotated[
        float,
        typer.Option(
            "--resolution", callback=within(0.01, 10), help="Occupancy cell size (m, 0.01-10)."
        ),
    ] = 0.1,
    inflate: Annotated[
        float,
        typer.Option(
            "--inflate",
            callback=within(0, 10),
            help="Vehicle radius + margin added to obstacles (m, ≤ 10).",
        ),
    ] = 0.3,
    out: Annotated[
        Path, typer.Option("--out", help="Output folder (default: plan_out in the working folder).")
    ] = Path("plan_out"),
    force: Annotated[bool, flag("force", "Overwrite existing outputs.")] = False,
    pairs: Annotated[
        int | None,
        typer.Option(
            "--pairs",
            min=1,
            max=MAX_PAIRS,
            help="Run N random what-if queries between free cells instead.",
        ),
    ] = None,
    seed: Annotated[int, typer.Option("--seed", min=0, help="Random seed for --pairs.")] = 0,
) -> None:
    import numpy as np

    from luojia_map.errors import InputError, Interrupted, PlanningError
    from luojia_map.grid.load import load_grid_info
    from luojia_map.outputs import OutputDir, check_output_dir
    from luojia_map.plan import (
        PLAN_FILES,
        QUERY_FILES,
        PlanConfig,
        PlanningMap,
        plan_path,
        random_queries,
        run_queries,
        write_plan_outputs,
        write_query_table,
    )

    if pairs is None and (start is None or goal is None):
        raise InputError("give --start and --goal, or --pairs N")
    if pairs is not None and (start is not None or goal is not None):
        raise InputError("--pairs draws its own queries: drop --start/--goal")
    if inflate > MAX_INFLATION_CELLS * resolution:
        raise InputError(
            f"--inflate {inflate:g} m is over {MAX_INFLATION_CELLS} cells of --resolution "
            f"{resolution:g} m: use coarser cells for so wide a margin"
        )
    cfg = PlanConfig(max_vel=max_vel, max_acc=max_acc, max_jerk=max_jerk, inflate=inflate)
    ends = [_end_point(text, name, map_path) for text, name in ((start, "start"), (goal, "goal"))]
    # Refuse an overwrite before loading the map (which can take a while); nothing is made
    # on disk until there is something to write.
    check_output_dir(out, QUERY_FILES if pairs is not None else PLAN_FILES, force)
    check_grid_cells(map_path, resolution)
    grid, kind = load_grid_info(map_path, resolution)
    pmap = PlanningMap(grid, cfg)
    extra: dict[str, JsonValue] = {"map_path": str(map_path), "map_kind": kind}

    if pairs is None:
        p0, p1 = (_usable(end, pmap) for end in ends)
        result = plan_path(pmap, p0, p1, cfg)
        write_plan_outputs(result, out, pmap, force=force, extra=extra)
        ms = result.planning_ms
        if not result.success:
            raise PlanningError(f"{result.message} (see {out / 'plan.json'})")
        say(
            f"planned {result.length_m:.2f} m in {result.duration_s:.2f} s "
            f"(max {result.max_speed:.2f} m/s, {result.max_acc:.2f} m/s², clearance "
            f"{result.min_clearance_m:.2f} m); planning {ms['total']:.0f} ms "
            f"(search {ms['search']:.0f}, optimisation {ms['optimisation']:.0f}, "
            f"reallocation {ms['reallocation']:.1f}) -> {out}"
        )
        return

    queries = random_queries(pmap, pairs, np.random.default_rng(seed), cfg.pairs_min_distance)
    with OutputDir(out, QUERY_FILES, force=force) as od, LiveProgress("queries") as bar:
        task = bar.add_task("planning", total=len(queries))
        ok = [0]

        def progress(done: int, total: int, row: QueryRow) -> None:
            ok[0] += row.success
            bar.update(task, completed=done, rate=f"{ok[0]}/{done} ok")

        rows, interrupted = run_queries(pmap, queries, cfg, progress=progress)
        extra.update(seed=seed, interrupted=interrupted, region_enclosed=pmap.query_region()[1])
        write_query_table(rows, od, pairs, extra=extra, pmap=pmap)
    if interrupted:
        raise Interrupted(f"stopped after {len(rows)} of {pairs} queries; saved in {out}")
    good = [r.planning_ms for r in rows if r.success and r.planning_ms is not None]
    med = f"{float(np.median(good)):.0f} ms" if good else "n/a"
    say(f"{len(good)}/{len(rows)} queries succeeded; median planning {med} -> {out}")


@dataclass(frozen=True)
class _End:
    """A start or goal as given: a point, or a named pose of the map's trajectory."""

    role: str  # "start" or "goal"
    point: np.ndarray
    pose: str | None  # "first-pose" / "last-pose", None for X,Y,Z


def _end_point(text: str | None, role: str, map_path: Path) -> _End | None:
    """``--start``/``--goal``: X,Y,Z, or a pose of the map folder's trajectory (first/last)."""
    import numpy as np

    from luojia_map.map_folder import POSE_NAMES, trajectory_pose

    if text is None:
        return None
    name = text.strip().lower()
    for pose in POSE_NAMES:
        if name == pose:
            return _End(role, trajectory_pose(map_path, pose), pose)
    return _End(role, np.array(parse_xyz(text, f"--{role}")), None)


def _usable(end: _End | None, pmap: PlanningMap) -> np.ndarray:
    """The point to plan from or to. A trajectory pose the planner cannot use (a short
    flight leaves the floor under its take-off unknown) moves to the nearest free point,
    and says so; a point typed in is taken as it is (the planner explains a refusal)."""
    assert end is not None  # both ends given: checked before the map was loaded
    if end.pose is None or not pmap.is_blocked(end.point[None])[0]:
        return end.point
    near = pmap.nearest_free(end.point)
    if near is None:
        return end.point  # the planner's error says the map has no free space
    say(
        f"{end.role}: the {end.pose.replace('-', ' ')} ({_xyz(end.point)}) is too close to an "
        f"obstacle or unknown space; using the nearest free point ({_xyz(near)})"
    )
    return near


def _xyz(p: np.ndarray) -> str:
    return ", ".join(f"{v:.2f}" for v in p)
