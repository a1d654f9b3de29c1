"""`luojia plan`: what-if trajectory planning on a built map (one query or N random ones)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from luojia_cli.app import app
from luojia_cli.common import console, make_progress, parse_xyz

if TYPE_CHECKING:
    from luojia_map.evaluation.results import JsonValue
    from luojia_map.plan import QueryRow


# The help is given here, not as the docstring: rich shows a docstring's line breaks as they
# are, and this text must stay on the lines it has (wrapped by the terminal).
@app.command(
    "plan",
    help="Plan a collision-free, dynamically feasible trajectory (A* + B-spline, ESDF-free).\n\n"
    "Writes plan.csv (50 Hz setpoints), plan.json, plan.png and plan.html; with --pairs, "
    "pairs.csv, pairs.json and plan.html. Exit code 3 when the query has no answer "
    "(start/goal outside the map, in an obstacle, or unreachable).\n\n"
    "On a bare point cloud, unknown space inside the map's box counts as free (a cloud carries "
    "no free-space information); on an OctoMap with free cells, unknown stays blocked.",
)
def plan_command(
    map_path: Annotated[
        Path, typer.Option("--map", help="PLY/PCD cloud, OctoMap .bt, or a `luojia map` folder.")
    ],
    start: Annotated[str | None, typer.Option("--start", help="Start X,Y,Z (m).")] = None,
    goal: Annotated[str | None, typer.Option("--goal", help="Goal X,Y,Z (m).")] = None,
    max_vel: Annotated[float, typer.Option("--max-vel", help="Speed limit (m/s).")] = 2.0,
    max_acc: Annotated[float, typer.Option("--max-acc", help="Acceleration limit (m/s²).")] = 3.0,
    max_jerk: Annotated[float, typer.Option("--max-jerk", help="Jerk limit (m/s³).")] = 4.0,
    resolution: Annotated[
        float, typer.Option("--resolution", help="Occupancy cell size (m).")
    ] = 0.1,
    inflate: Annotated[
        float, typer.Option("--inflate", help="Vehicle radius + margin added to obstacles (m).")
    ] = 0.3,
    out: Annotated[Path, typer.Option("--out", help="Output folder.")] = Path("plan_out"),
    force: Annotated[bool, typer.Option("--force", help="Overwrite existing outputs.")] = False,
    pairs: Annotated[
        int | None,
        typer.Option("--pairs", help="Run N random what-if queries between free cells instead."),
    ] = None,
    seed: Annotated[int, typer.Option("--seed", help="Random seed for --pairs.")] = 0,
) -> None:
    """Plan a trajectory between two points of a map (the help is above)."""
    import numpy as np

    from luojia_map.errors import InputError, Interrupted, PlanningError
    from luojia_map.grid.load import load_grid_info
    from luojia_map.outputs import OutputDir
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
    if not resolution > 0:
        raise InputError(f"--resolution must be > 0, got {resolution}")
    cfg = PlanConfig(max_vel=max_vel, max_acc=max_acc, max_jerk=max_jerk, inflate=inflate)
    cfg.validate()
    p0 = parse_xyz(start, "--start") if start is not None else None
    p1 = parse_xyz(goal, "--goal") if goal is not None else None
    names = QUERY_FILES if pairs is not None else PLAN_FILES
    # Refuse an overwrite before loading the map (which can take a while).
    with OutputDir(out, names, force=force):
        pass
    grid, kind = load_grid_info(map_path, resolution)
    pmap = PlanningMap(grid, cfg)
    extra: dict[str, JsonValue] = {"map_path": str(map_path), "map_kind": kind}

    if pairs is None:
        assert p0 is not None and p1 is not None  # both given: checked above
        result = plan_path(pmap, p0, p1, cfg)
        write_plan_outputs(result, out, pmap, force=force, extra=extra)
        ms = result.planning_ms
        if not result.success:
            raise PlanningError(f"{result.message} (see {out / 'plan.json'})")
        console.print(
            f"planned {result.length_m:.2f} m in {result.duration_s:.2f} s "
            f"(max {result.max_speed:.2f} m/s, {result.max_acc:.2f} m/s², clearance "
            f"{result.min_clearance_m:.2f} m); planning {ms['total']:.0f} ms "
            f"(search {ms['search']:.0f}, optimisation {ms['optimisation']:.0f}, "
            f"reallocation {ms['reallocation']:.1f}) -> {out}",
            highlight=False,
            markup=False,
        )
        return

    queries = random_queries(pmap, pairs, np.random.default_rng(seed), cfg.pairs_min_distance)
    with OutputDir(out, QUERY_FILES, force=force) as od, make_progress("queries") as bar:
        task = bar.add_task("planning", total=len(queries), rate="")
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
    console.print(
        f"{len(good)}/{len(rows)} queries succeeded; median planning {med} -> {out}",
        highlight=False,
    )
