"""Files a plan produces: setpoints CSV, summary JSON, a top/side view PNG, plan.html; query
tables (and their plan.html)."""

from __future__ import annotations

import csv
import io
import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from luojia_map.outputs import OutputDir, atomic_path, write_json_atomic, write_text_atomic
from luojia_map.plan.gridmap import PlanningMap
from luojia_map.plan.result import PlanResult

if TYPE_CHECKING:
    from luojia_map.evaluation.results import JsonObject, JsonValue

PLAN_FILES = ("plan.csv", "plan.json", "plan.png", "plan.html")
QUERY_FILES = ("pairs.csv", "pairs.json", "plan.html")
CSV_HEADER = "t,x,y,z,vx,vy,vz,ax,ay,az,yaw"
QUERY_COLUMNS = (
    "query",
    "start_x",
    "start_y",
    "start_z",
    "goal_x",
    "goal_y",
    "goal_z",
    "success",
    "message",
    "length_m",
    "duration_s",
    "max_speed",
    "max_acc",
    "min_clearance_m",
    "planning_ms",
    "search_ms",
    "optimisation_ms",
    "reallocation_ms",
    "iterations",
    "attempt",
)


def setpoints_csv(result: PlanResult) -> str:
    """The setpoints as CSV text with the contract header."""
    s = result.samples
    table = np.column_stack([s.t, s.pos, s.vel, s.acc, s.yaw])
    buf = io.StringIO()
    buf.write(CSV_HEADER + "\n")
    np.savetxt(buf, table, delimiter=",", fmt="%.6f")
    return buf.getvalue()


def plot_plan(result: PlanResult, pmap: PlanningMap, path: str | os.PathLike[str]) -> None:
    """Top (x-y) and side (x-z) views of the map slice the plan flies through: occupied
    (dark) and inflated (light) cells, the A* path and the trajectory coloured by speed.

    The legend names both shades and the title says which cells are drawn (those within
    ±0.4 m of the path across the view), so a light cell reads as "too close to fly", not
    as a wall."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    traj = result.samples.pos
    ref = np.vstack([traj, result.path]) if len(result.path) else traj
    fig, axes = plt.subplots(1, 2, figsize=(13, 5.5))
    views = (("top view (x-y)", 0, 1, 2), ("side view (x-z)", 0, 2, 1))
    for ax, (title, a, b, c) in zip(axes, views, strict=True):
        img = _slice_image(pmap, ref, a, b, c)
        extent = (pmap.lo[a], pmap.hi[a], pmap.lo[b], pmap.hi[b])
        ax.imshow(
            img,
            origin="lower",
            extent=extent,
            cmap="Greys",
            vmin=0,
            vmax=2.5,
            interpolation="nearest",
        )
        if len(result.path):
            ax.plot(result.path[:, a], result.path[:, b], "-", c="tab:green", lw=1, label="A* path")
        speed = np.linalg.norm(result.samples.vel, axis=1)
        sc = ax.scatter(traj[:, a], traj[:, b], c=speed, s=4, cmap="viridis", label="trajectory")
        if ax is axes[1]:
            fig.colorbar(sc, ax=ax, label="speed (m/s)")
        for p, mk, name in ((result.start, "o", "start"), (result.goal, "*", "goal")):
            ax.plot(p[a], p[b], mk, c="tab:red", ms=9, label=name)
        ax.set_title(f"{title}: cells within ±0.4 m of the path")
        ax.set_xlabel("xyz"[a] + " (m)")
        ax.set_ylabel("xyz"[b] + " (m)")
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(alpha=0.3)
    from matplotlib.patches import Patch

    shades = [
        Patch(facecolor=plt.get_cmap("Greys")(2 / 2.5), label="occupied cell"),
        Patch(facecolor=plt.get_cmap("Greys")(1 / 2.5), label="inflated: within the margin"),
    ]
    handles, _ = axes[0].get_legend_handles_labels()
    axes[0].legend(handles=handles + shades, loc="best", fontsize=8)
    status = "ok" if result.success else f"FAILED: {result.message}"
    fig.suptitle(
        f"luojia plan: {result.length_m:.2f} m, {result.duration_s:.2f} s, "
        f"clearance {result.min_clearance_m:.2f} m ({status})"
    )
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)


def _slice_image(pmap: PlanningMap, ref: np.ndarray, a: int, b: int, c: int) -> np.ndarray:
    """2-D image (b, a) of the cells within ±0.4 m (hidden axis c) of the path point nearest
    in the view plane: a slice that follows the path, so floors and ceilings above and below
    it do not paint the whole view."""
    from scipy.spatial import cKDTree

    img = np.zeros((int(pmap.shape[b]), int(pmap.shape[a])), np.int8)
    tree = cKDTree(ref[:, [a, b]])
    # only the part of the map within 2 m of the path in the view plane is drawn
    lo = np.clip(pmap.index_of(ref.min(axis=0) - 2.0), 0, pmap.shape)
    hi = np.clip(pmap.index_of(ref.max(axis=0) + 2.0) + 1, 0, pmap.shape)
    lo[c], hi[c] = 0, pmap.shape[c]
    box = tuple(slice(int(i0), int(i1)) for i0, i1 in zip(lo, hi, strict=True))
    for value, volume in ((1, pmap.blocked[box] & ~pmap.occupied[box]), (2, pmap.occupied[box])):
        idx = np.argwhere(volume) + lo
        if len(idx) == 0:
            continue
        centres = pmap.center_of(idx)
        _, near = tree.query(centres[:, [a, b]])
        keep = np.abs(centres[:, c] - ref[near, c]) <= 0.4
        img[idx[keep, b], idx[keep, a]] = np.maximum(img[idx[keep, b], idx[keep, a]], value)
    return img


def plan_document(
    result: PlanResult, pmap: PlanningMap, extra: Mapping[str, JsonValue] | None = None
) -> JsonObject:
    """The plan.json object: the result, the map it was planned on, then ``extra``."""
    doc = result.to_json()
    doc["map"] = {
        "resolution": pmap.res,
        "origin": pmap.origin.tolist(),
        "shape": pmap.shape.tolist(),
        "unknown_cells": pmap.unknown_policy,
    }
    doc.update(extra or {})
    return doc


def write_plan_outputs(
    result: PlanResult,
    out_dir: str | os.PathLike[str],
    pmap: PlanningMap | None = None,
    force: bool = False,
    extra: Mapping[str, JsonValue] | None = None,
) -> dict[str, Path]:
    """Write plan.csv (only for a successful plan), plan.json, plan.png and plan.html atomically.

    ``pmap`` defaults to the map the result was planned on. Refuses to overwrite without
    ``force`` (OutputError); ``extra`` is merged into plan.json (e.g. the map's path).
    """
    pmap = pmap if pmap is not None else result.pmap
    if pmap is None:
        raise ValueError("write_plan_outputs needs the PlanningMap the result came from")
    with OutputDir(out_dir, PLAN_FILES, force=force) as out:
        paths: dict[str, Path] = {}
        if result.success:
            paths["csv"] = write_text_atomic(out.file("plan.csv"), setpoints_csv(result))
        doc = plan_document(result, pmap, extra)
        paths["json"] = write_json_atomic(out.file("plan.json"), doc)
        plot_plan(result, pmap, out.file("plan.png"))
        paths["png"] = out.file("plan.png")
        from luojia_map.report.plan_page import plan_page_html

        paths["html"] = write_text_atomic(out.file("plan.html"), plan_page_html(result, pmap))
    return paths


@dataclass(frozen=True)
class QueryRow:
    """One what-if query: where from and to, and what the planner made of it.

    A query with no answer (PlanningError) has only ``success=False`` and the message; the
    figures are None.
    """

    query: int
    start: tuple[float, float, float]  # rounded to 0.1 mm, as the table shows them
    goal: tuple[float, float, float]
    success: bool
    message: str
    length_m: float | None = None
    duration_s: float | None = None
    max_speed: float | None = None
    max_acc: float | None = None
    min_clearance_m: float | None = None
    planning_ms: float | None = None
    search_ms: float | None = None
    optimisation_ms: float | None = None
    reallocation_ms: float | None = None
    iterations: int | None = None
    attempt: str | None = None

    def csv_cells(self) -> list[str | int | bool]:
        """The row's pairs.csv cells, in QUERY_COLUMNS order ("" for no value)."""
        values: list[float | int | bool | str | None] = [
            self.query,
            *self.start,
            *self.goal,
            self.success,
            self.message,
            self.length_m,
            self.duration_s,
            self.max_speed,
            self.max_acc,
            self.min_clearance_m,
            self.planning_ms,
            self.search_ms,
            self.optimisation_ms,
            self.reallocation_ms,
            self.iterations,
            self.attempt,
        ]
        return [_cell(v) for v in values]


def _rounded(p: np.ndarray) -> tuple[float, float, float]:
    x, y, z = (round(float(v), 4) for v in p)
    return (x, y, z)


def query_row(i: int, start: np.ndarray, goal: np.ndarray, result: PlanResult | str) -> QueryRow:
    """One row of the what-if table; a string result is the PlanningError message."""
    a, b = _rounded(start), _rounded(goal)
    if isinstance(result, str):
        return QueryRow(i, a, b, success=False, message=result)
    ms = result.planning_ms
    return QueryRow(
        i,
        a,
        b,
        success=bool(result.success),
        message=result.message,
        length_m=result.length_m,
        duration_s=result.duration_s,
        max_speed=result.max_speed,
        max_acc=result.max_acc,
        min_clearance_m=result.min_clearance_m,
        planning_ms=ms.get("total"),
        search_ms=ms.get("search"),
        optimisation_ms=ms.get("optimisation"),
        reallocation_ms=ms.get("reallocation"),
        iterations=result.iterations,
        attempt=result.attempt,
    )


def _stats(values: list[float]) -> JsonObject:
    v = np.array(values, float)
    if len(v) == 0:
        return {"min": None, "median": None, "p95": None, "max": None}
    return {
        "min": float(v.min()),
        "median": float(np.median(v)),
        "p95": float(np.percentile(v, 95)),
        "max": float(v.max()),
    }


def summarise_queries(rows: list[QueryRow], requested: int) -> JsonObject:
    """pairs.json: success rate, clearance and time statistics over the table's rows."""
    ok = [r for r in rows if r.success]

    def stats(figure: Callable[[QueryRow], float | None]) -> JsonObject:
        return _stats([v for v in map(figure, ok) if v is not None])

    return {
        "requested": requested,
        "done": len(rows),
        "succeeded": len(ok),
        "success_rate": len(ok) / len(rows) if rows else None,
        "planning_ms": stats(lambda r: r.planning_ms),
        "min_clearance_m": stats(lambda r: r.min_clearance_m),
        "length_m": stats(lambda r: r.length_m),
        "duration_s": stats(lambda r: r.duration_s),
        "max_speed": stats(lambda r: r.max_speed),
        "max_acc": stats(lambda r: r.max_acc),
    }


def write_query_table(
    rows: list[QueryRow],
    out: OutputDir,
    requested: int,
    extra: Mapping[str, JsonValue] | None = None,
    pmap: PlanningMap | None = None,
) -> dict[str, Path]:
    """pairs.csv (one row a query) and pairs.json (the summary), atomically, into ``out``;
    with the ``pmap`` the queries ran on, their page plan.html too."""
    buf = io.StringIO()
    writer = csv.writer(buf)
    writer.writerow(QUERY_COLUMNS)
    writer.writerows(r.csv_cells() for r in rows)
    summary = summarise_queries(rows, requested)
    summary.update(extra or {})
    paths = {
        "csv": write_text_atomic(out.file("pairs.csv"), buf.getvalue()),
        "json": write_json_atomic(out.file("pairs.json"), summary),
    }
    if pmap is not None:
        from luojia_map.report.plan_page import pairs_page_html

        page = pairs_page_html(rows, summary, pmap)
        paths["html"] = write_text_atomic(out.file("plan.html"), page)
    return paths


def _cell(v: float | int | bool | str | None) -> str | int | bool:
    if isinstance(v, float):
        return "" if not np.isfinite(v) else f"{v:.6g}"
    return "" if v is None else v
