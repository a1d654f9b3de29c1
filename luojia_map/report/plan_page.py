"""``plan.html``: a plan in 3-D in its map with its dynamics against the limits, or the
what-if table of ``--pairs`` with its histograms. Pure functions from the results to HTML.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from luojia_map.report.page import (
    Figure,
    Section,
    absent,
    axis,
    grid_table,
    key_value_table,
    layout,
    render_page,
    stacked,
)
from luojia_map.report.scene import (
    Colouring,
    cloud_trace,
    marker_trace,
    path_trace,
    points_trace,
    scene_figure,
    thin_cloud,
)

if TYPE_CHECKING:
    from luojia_map.plan.gridmap import PlanningMap
    from luojia_map.plan.outputs import QueryRow
    from luojia_map.plan.result import PlanResult

PLAN_PAGE = "plan.html"
#: Obstacle cells farther than this from every path point are left out of the 3-D view.
_NEAR_PATH_M = 4.0


def obstacle_cloud(pmap: PlanningMap, near: np.ndarray | None = None) -> np.ndarray:
    """Occupied cell centres (within :data:`_NEAR_PATH_M` of ``near`` if given), thinned."""
    idx = np.argwhere(pmap.occupied)
    pts = pmap.center_of(idx) if len(idx) else np.zeros((0, 3))
    if near is not None and len(near) and len(pts):
        lo, hi = near.min(axis=0) - _NEAR_PATH_M, near.max(axis=0) + _NEAR_PATH_M
        pts = pts[np.all((pts >= lo) & (pts <= hi), axis=1)]
    keep, _ = thin_cloud(pts)
    return pts[keep]


def _map_trace(pts: np.ndarray) -> dict[str, Any]:
    colour = Colouring("height", "obstacle height z [m]", pts[:, 2], "Viridis")
    return cloud_trace(pts, [colour], f"occupied cells ({len(pts):,})", size=2.2)


def plan_scene(result: PlanResult, pmap: PlanningMap) -> Figure:
    """The trajectory coloured by speed, the A* path, start and goal, in the map."""
    s = result.samples
    ref = np.vstack([s.pos, result.path]) if len(result.path) else s.pos
    traces = []
    pts = obstacle_cloud(pmap, ref)
    if len(pts):
        traces.append(_map_trace(pts))
    if len(result.path):
        line = {"color": "#2ca02c", "width": 3, "dash": "dash"}
        traces.append(points_trace(result.path, "A* path", "lines", line=line))
    if len(s.pos):
        speed = np.linalg.norm(s.vel, axis=1)
        traces.append(
            path_trace(s.pos, [Colouring("speed", "speed [m/s]", speed, "Portland")], "trajectory")
        )
    traces.append(marker_trace(result.start, "start", "diamond", "black"))
    traces.append(marker_trace(result.goal, "goal", "x", "crimson"))
    return Figure("fig-plan-3d", scene_figure("Plan in the map", traces), 640)


def dynamics_figure(result: PlanResult) -> Figure:
    """Speed and acceleration norms over the flight, each with its limit."""
    s, cfg = result.samples, result.config
    rows = (
        ("speed [m/s]", np.linalg.norm(s.vel, axis=1), cfg.max_vel, "speed"),
        ("acceleration [m/s²]", np.linalg.norm(s.acc, axis=1), cfg.max_acc, "acceleration"),
    )
    traces: list[dict[str, Any]] = []
    lay = layout("Speed and acceleration against their limits")
    span = [float(s.t[0]), float(s.t[-1])] if len(s.t) else [0.0, 1.0]
    for i, ((title, values, limit, name), dom) in enumerate(zip(rows, stacked(2), strict=True)):
        sfx = "" if i == 0 else "2"
        traces.append(
            {
                "type": "scatter",
                "mode": "lines",
                "name": name,
                "x": s.t,
                "y": values,
                "xaxis": f"x{sfx}",
                "yaxis": f"y{sfx}",
            }
        )
        traces.append(
            {
                "type": "scatter",
                "mode": "lines",
                "name": f"{name} limit ({limit:g})",
                "x": span,
                "y": [limit, limit],
                "xaxis": f"x{sfx}",
                "yaxis": f"y{sfx}",
                "line": {"dash": "dash", "color": "crimson"},
            }
        )
        lay[f"xaxis{sfx}"] = axis("time from the start [s]", anchor=f"y{sfx}")
        lay[f"yaxis{sfx}"] = axis(title, domain=list(dom), anchor=f"x{sfx}", rangemode="tozero")
    return Figure("fig-plan-dynamics", {"data": traces, "layout": lay}, 560)


def plan_page_html(result: PlanResult, pmap: PlanningMap) -> str:
    """The page of one plan (a failed one shows what it has: the query and the map)."""
    ms = result.planning_ms
    rows: list[tuple[str, object]] = [
        ("success", result.success),
        ("message", result.message),
        ("start [m]", result.start.tolist()),
        ("goal [m]", result.goal.tolist()),
        ("length [m]", result.length_m),
        ("duration [s]", result.duration_s),
        ("max speed [m/s] (limit)", f"{result.max_speed:.3g} ({result.config.max_vel:g})"),
        ("max acceleration [m/s²] (limit)", f"{result.max_acc:.3g} ({result.config.max_acc:g})"),
        ("max jerk [m/s³] (limit)", f"{result.max_jerk:.3g} ({result.config.max_jerk:g})"),
        (
            "min clearance [m] (inflation)",
            f"{result.min_clearance_m:.3g} ({result.config.inflate:g})",
        ),
        (
            "planning [ms]: total / search / optimisation",
            [ms.get(k) for k in ("total", "search", "optimisation")],
        ),
        ("attempt", result.attempt),
        ("iterations", result.iterations),
    ]
    figures = [plan_scene(result, pmap)]
    body = ""
    if len(result.samples.t):
        figures.append(dynamics_figure(result))
    else:
        body = absent("speed and acceleration", "the query has no trajectory")
    sections = [
        Section("plan", "Plan", key_value_table(rows, "plan-table")),
        Section("plan-view", "Plan in the map", "", (figures[0],)),
        Section("plan-dynamics", "Dynamics", body, tuple(figures[1:])),
    ]
    status = "ok" if result.success else "FAILED"
    return render_page(
        "luojia plan", f"{result.length_m:.2f} m in {result.duration_s:.2f} s ({status})", sections
    )


# ------------------------------------------------------------------------------------ pairs

_HISTOGRAMS = (
    ("planning_ms", "planning time [ms]"),
    ("min_clearance_m", "min clearance [m]"),
    ("duration_s", "flight time [s]"),
    ("length_m", "length [m]"),
)


def pairs_histograms(rows: Sequence[QueryRow]) -> Figure:
    """Histograms of the successful queries' time, clearance, duration and length (2 × 2)."""
    ok = [r for r in rows if r.success]
    traces = []
    lay = layout(f"What-if queries: {len(ok)} of {len(rows)} succeeded", showlegend=False)
    cells = ((0, 0.45, 0.55, 1), (0.55, 1, 0.55, 1), (0, 0.45, 0, 0.4), (0.55, 1, 0, 0.4))
    for i, ((key, title), (x0, x1, y0, y1)) in enumerate(zip(_HISTOGRAMS, cells, strict=True)):
        sfx = "" if i == 0 else str(i + 1)
        values = [getattr(r, key) for r in ok if getattr(r, key) is not None]
        traces.append(
            {
                "type": "histogram",
                "name": title,
                "x": np.asarray(values, float),
                "xaxis": f"x{sfx}",
                "yaxis": f"y{sfx}",
                "marker": {"color": "#1f77b4"},
            }
        )
        lay[f"xaxis{sfx}"] = axis(title, domain=[x0, x1], anchor=f"y{sfx}")
        lay[f"yaxis{sfx}"] = axis("queries", domain=[y0, y1], anchor=f"x{sfx}")
    return Figure("fig-pairs-histograms", {"data": traces, "layout": lay}, 640)


def pairs_scene(rows: Sequence[QueryRow], pmap: PlanningMap) -> Figure:
    """The map with every query's start-goal segment (green: planned, red: no answer)."""
    traces = []
    pts = obstacle_cloud(pmap)
    if len(pts):
        traces.append(_map_trace(pts))
    for ok, name, colour in ((True, "planned", "#2ca02c"), (False, "no answer", "crimson")):
        chosen = [r for r in rows if r.success == ok]
        seg = np.full((3 * len(chosen), 3), np.nan)
        for k, r in enumerate(chosen):  # per query (a few hundred), not per point
            seg[3 * k], seg[3 * k + 1] = r.start, r.goal
        style = {"line": {"color": colour, "width": 3}, "marker": {"size": 2.5, "color": colour}}
        traces.append(points_trace(seg, f"{name} ({len(chosen)})", "lines+markers", **style))
    return Figure("fig-pairs-3d", scene_figure("Queries in the map (start to goal)", traces), 600)


def pairs_page_html(rows: Sequence[QueryRow], summary: Mapping[str, Any], pmap: PlanningMap) -> str:
    """The page of a ``--pairs`` run: the summary, the table, histograms and the queries."""
    stat_rows: list[tuple[str, object]] = [
        (
            "queries requested / done / succeeded",
            [summary.get("requested"), summary.get("done"), summary.get("succeeded")],
        ),
        ("success rate", summary.get("success_rate")),
    ]
    for key, title in _HISTOGRAMS:
        st = summary.get(key) or {}
        stat_rows.append(
            (
                f"{title}: min / median / p95 / max",
                [st.get(s) for s in ("min", "median", "p95", "max")],
            )
        )
    columns = [
        "query",
        "success",
        "message",
        "length [m]",
        "duration [s]",
        "min clearance [m]",
        "planning [ms]",
        "max speed [m/s]",
        "max acc [m/s²]",
        "attempt",
    ]
    table = grid_table(
        columns,
        [
            [
                r.query,
                r.success,
                r.message,
                r.length_m,
                r.duration_s,
                r.min_clearance_m,
                r.planning_ms,
                r.max_speed,
                r.max_acc,
                r.attempt,
            ]
            for r in rows
        ],
        "pairs-table",
    )
    sections = [
        Section("pairs", "What-if queries", key_value_table(stat_rows, "pairs-summary")),
        Section("pairs-histograms", "Histograms", "", (pairs_histograms(rows),)),
        Section("pairs-view", "Queries in the map", "", (pairs_scene(rows, pmap),)),
        Section("pairs-rows", "Every query", table),
    ]
    rate = summary.get("success_rate")
    sub = f"{summary.get('succeeded')} of {summary.get('done')} queries planned"
    if isinstance(rate, float):
        sub += f" ({rate:.0%})"
    return render_page("luojia plan --pairs", sub, sections)
