"""``report.html`` of a map folder: every section a small function of the folder's data.

:func:`map_page_html` is pure (data in, HTML text out); :func:`write_map_page` reads a folder
and writes its page atomically. Each section renders what its data has and says "not in
this report" for what it lacks, so a folder of an earlier version still gets a page, and a
series or list another release adds (per-scan records, degeneracy stretches, loop closures)
is one more function in :data:`SECTIONS` or one more branch of the section that shows it.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from luojia_map.errors import InputError
from luojia_map.outputs import OutputDir, refuse_overwrite, write_text_atomic
from luojia_map.report.map_data import MapData, load_map_data
from luojia_map.report.occupancy import slice_figure
from luojia_map.report.page import (
    Figure,
    Section,
    absent,
    axis,
    esc,
    fmt,
    key_value_table,
    layout,
    page_parts,
    records_table,
    stacked,
)
from luojia_map.report.scene import (
    Colouring,
    cloud_trace,
    colour_menu,
    marker_trace,
    path_trace,
    scene_figure,
    stride,
    thin_cloud,
)

MAP_PAGE = "report.html"
_OLDER = "a folder written before luojia wrote scans.csv"


# ------------------------------------------------------------------------------ the series


def _t0(data: MapData) -> float:
    """The time origin of every time axis: the first pose (or scan)."""
    if data.trajectory is not None and len(data.trajectory):
        return float(data.trajectory.stamps[0])
    if data.scans is not None and len(data.scans):
        return float(data.scans.t[0])
    return 0.0


def path_speed(stamps: np.ndarray, positions: np.ndarray) -> np.ndarray:
    """Speed (m/s) at every pose from the positions (central differences)."""
    if len(stamps) < 2:
        return np.zeros(len(stamps))
    t = np.asarray(stamps, dtype=float)
    p = np.asarray(positions, dtype=float)
    if np.any(np.diff(t) <= 0):  # repeated stamps: per-step speed, not a division by zero
        steps = np.linalg.norm(np.diff(p, axis=0), axis=1)
        dt = np.maximum(np.diff(t), 1e-9)
        v = steps / dt
        return np.concatenate([v[:1], v])
    return np.linalg.norm(np.gradient(p, t, axis=0), axis=1)


def _line(x: np.ndarray, y: np.ndarray, name: str, **more: Any) -> dict[str, Any]:
    return {"type": "scatter", "mode": "lines", "name": name, "x": x, "y": y, **more}


def _hline(
    y: float, name: str, t: np.ndarray, xaxis: str = "x", yaxis: str = "y"
) -> dict[str, Any]:
    """A dashed horizontal reference line over the time span ``t``, with a legend entry."""
    lo, hi = (float(np.min(t)), float(np.max(t))) if len(t) else (0.0, 1.0)
    return {
        "type": "scatter",
        "mode": "lines",
        "name": name,
        "x": [lo, hi],
        "y": [y, y],
        "xaxis": xaxis,
        "yaxis": yaxis,
        "line": {"dash": "dash", "color": "#444", "width": 1.5},
        "hoverinfo": "name+y",
    }


# -------------------------------------------------------------------------------- sections


def summary_section(data: MapData) -> Section:
    r = data.report
    inp = r.get("input") or {}
    rows: list[tuple[str, object]] = [
        ("recording", inp.get("path", "–")),
        ("container", inp.get("container")),
        ("LiDAR topic", inp.get("lidar_topic")),
        ("IMU topic", inp.get("imu_topic") or "none (LiDAR-only)"),
        ("scans", r.get("scans")),
        ("recording duration [s]", r.get("duration_s")),
        ("wall time [s]", r.get("wall_s")),
        ("scans per second", r.get("scans_per_s")),
        ("real-time factor", r.get("realtime_factor")),
        ("map points", r.get("map_points")),
        ("LiDAR-only", r.get("lidar_only")),
        ("interrupted", r.get("interrupted")),
    ]
    body = key_value_table(rows, "summary-table")
    if data.missing:
        body += (
            '<p class="note">Files not in the folder (their sections say so): '
            f"{esc(', '.join(data.missing))}.</p>"
        )
    return Section("summary", "Run", body)


def view_section(data: MapData) -> Section:
    """The cloud (height or intensity) and the path (time or speed) in 3-D."""
    traces: list[dict[str, Any]] = []
    menus: list[dict[str, Any]] = []
    notes = []
    pts = data.points
    if pts is not None and len(pts):
        keep, voxel = thin_cloud(pts)
        shown = pts[keep]
        colours = [Colouring("height", "point height z [m]", shown[:, 2], "Viridis")]
        if data.intensity is not None and np.ptp(data.intensity[keep]) > 0:
            colours.append(
                Colouring("intensity", "intensity", data.intensity[keep].astype(float), "Cividis")
            )
        traces.append(cloud_trace(shown, colours, f"map points ({len(keep):,} of {len(pts):,})"))
        menus.append(colour_menu(0, "marker", colours, 0.4, "cloud"))
        how = f"one point per {voxel:.2f} m voxel" if voxel else "every point of map.ply"
        notes.append(f"Map: {len(keep):,} of {len(pts):,} points shown ({how}).")
    else:
        notes.append("Map points: " + ("map.ply is empty" if pts is not None else "no map.ply"))
    traj = data.trajectory
    if traj is not None and len(traj):
        idx = stride(len(traj))
        t = traj.stamps[idx] - _t0(data)
        speed = path_speed(traj.stamps, traj.positions)[idx]
        path = traj.positions[idx]
        colours = [
            Colouring("time", "time [s]", t, "Bluered"),
            Colouring("speed", "speed [m/s]", speed, "Portland"),
        ]
        menus.append(colour_menu(len(traces), "line", colours, 0.65, "path"))
        traces.append(path_trace(path, colours, f"trajectory ({len(traj):,} poses)"))
        traces.append(marker_trace(path[0], "start", "diamond", "black"))
        traces.append(marker_trace(path[-1], "end", "square", "#555"))
    if not traces:
        return Section("view", "3-D view", absent("map points and trajectory", "no map.ply"))
    notes.append("Drag to turn, scroll to zoom; the menus switch the colourings.")
    fig = scene_figure("Map and trajectory", traces, menus)
    return Section(
        "view",
        "3-D view",
        f'<p class="note">{esc(" ".join(notes))}</p>',
        (Figure("fig-3d", fig, 680),),
    )


def slice_section(data: MapData) -> Section:
    if data.grid is None:
        return Section("slice", "Occupancy slice", absent("occupancy grid", "no occupancy.bt"))
    traj = data.trajectory
    xy = traj.positions[stride(len(traj)), :2] if traj is not None and len(traj) else None
    body = (
        '<p class="note">Slice of occupancy.bt; the slider picks the height. Grey cells no ray '
        "reached are unknown, not free.</p>"
    )
    return Section(
        "slice", "Occupancy slice", body, (Figure("fig-slice", slice_figure(data.grid, xy), 720),)
    )


def timing_section(data: MapData) -> Section:
    timings = data.report.get("timings_ms") or {}
    stages = [
        k for k, v in timings.items() if isinstance(v, Mapping) and v.get("median") is not None
    ]
    if not stages:
        return Section("timings", "Per-stage timings", absent("stage timings"))
    traces = [
        {
            "type": "bar",
            "name": stat,
            "x": stages,
            "y": [timings[k].get(key) for k in stages],
        }
        for stat, key in (("median", "median"), ("95th percentile", "p95"))
    ]
    fig = {
        "data": traces,
        "layout": layout(
            "Time per scan and stage",
            barmode="group",
            xaxis=axis("stage"),
            yaxis=axis("time per scan [ms]"),
        ),
    }
    return Section("timings", "Per-stage timings", "", (Figure("fig-timings", fig, 420),))


def speed_section(data: MapData) -> Section:
    """How fast the vehicle moved and how long each scan took, over the run."""
    traces: list[dict[str, Any]] = []
    titles = []
    t0 = _t0(data)
    traj = data.trajectory
    if traj is not None and len(traj) > 1:
        t = traj.stamps - t0
        traces.append(_line(t, path_speed(traj.stamps, traj.positions), "vehicle speed"))
        titles.append("speed [m/s]")
    notes = ""
    scans = data.scans
    if scans is not None and len(scans):
        t = scans.t - t0
        ax = f"{len(titles) + 1}" if titles else ""
        traces.append(
            _line(t, scans.wall_ms, "estimator time per scan", xaxis=f"x{ax}", yaxis=f"y{ax}")
        )
        if len(scans) > 1:
            budget = float(np.median(np.diff(scans.t))) * 1e3
            name = f"scan period {budget:.0f} ms (the real-time budget)"
            traces.append(_hline(budget, name, t, f"x{ax}", f"y{ax}"))
        titles.append("time per scan [ms]")
    else:
        notes = absent("per-scan processing time", f"no scans.csv: {_OLDER}")
    if not traces:
        return Section("speed", "Speed over the run", absent("trajectory and per-scan series"))
    domains = stacked(len(titles))
    lay = layout("Speed over the run")
    for i, (title, dom) in enumerate(zip(titles, domains, strict=True)):
        sfx = "" if i == 0 else str(i + 1)
        lay[f"xaxis{sfx}"] = axis(
            "time since the first scan [s]", anchor=f"y{sfx}", **({"matches": "x"} if i else {})
        )
        lay[f"yaxis{sfx}"] = axis(title, domain=list(dom), anchor=f"x{sfx}")
    fig = {"data": traces, "layout": lay}
    return Section(
        "speed", "Speed over the run", notes, (Figure("fig-speed", fig, 300 + 220 * len(titles)),)
    )


def imu_section(data: MapData) -> Section:
    """The rest initialisation's estimates beside the filter's at the last scan."""
    init = data.report.get("init") or {}
    final = data.report.get("final_state") or {}
    if init.get("lidar_only") or "gyro_bias" not in init:
        return Section("imu", "IMU bias and gravity", absent("IMU estimates", "a LiDAR-only run"))
    rows: list[tuple[str, object]] = [
        ("gravity at rest (world) [m/s²]", init.get("gravity")),
        ("|gravity| measured at rest [m/s²]", init.get("gravity_magnitude_measured")),
        ("gravity at the last scan [m/s²]", final.get("gravity")),
        ("accelerometer scale", init.get("accel_scale")),
        ("at rest at the start", init.get("at_rest")),
        ("rest window [s]", init.get("window_s")),
        ("IMU units found", init.get("imu_units")),
        ("velocity at the last scan [m/s]", final.get("velocity")),
    ]
    traces = []
    for col, key in enumerate(("gyro_bias", "accel_bias")):
        for name, src, colour in (("at rest", init, "#7f7f7f"), ("last scan", final, "#1f77b4")):
            if src.get(key) is None:
                continue
            traces.append(
                {
                    "type": "bar",
                    "name": f"{name}",
                    "legendgroup": name,
                    "showlegend": col == 0,
                    "x": ["x", "y", "z"],
                    "y": list(src[key]),
                    "marker": {"color": colour},
                    "xaxis": "x" if col == 0 else "x2",
                    "yaxis": "y" if col == 0 else "y2",
                }
            )
    fig = {
        "data": traces,
        "layout": layout(
            "IMU biases: at rest (initialisation) and at the last scan (filter)",
            barmode="group",
            xaxis=axis("gyroscope axis", domain=[0, 0.44]),
            yaxis=axis("gyroscope bias [rad/s]"),
            xaxis2=axis("accelerometer axis", domain=[0.56, 1], anchor="y2"),
            yaxis2=axis("accelerometer bias [m/s²]", anchor="x2"),
        ),
    }
    body = key_value_table(rows, "imu-table")
    if not final:
        body += absent("the filter's state at the last scan")
    return Section("imu", "IMU bias and gravity", body, (Figure("fig-imu", fig, 420),))


def _span(record: Mapping[str, object], t0: float) -> tuple[float, float] | None:
    """(start, end) in seconds since the first scan of a stretch record, if it has them.

    The first numeric keys starting with "start"/"t0" and "end"/"t1" are taken; stamps on
    the recording clock (after the first scan) are made relative.
    """

    def first(prefixes: tuple[str, ...]) -> float | None:
        for k, v in record.items():
            if k.startswith(prefixes) and isinstance(v, int | float) and not isinstance(v, bool):
                return float(v)
        return None

    a, b = first(("start", "t0", "t_start")), first(("end", "t1", "t_end"))
    if a is None or b is None:
        return None
    shift = t0 if t0 > 0 and a >= t0 - 1.0 else 0.0
    return a - shift, b - shift


def degeneracy_section(data: MapData) -> Section:
    """λmin per scan against the threshold, and the stretches the IMU carried."""
    deg = data.report.get("degeneracy") or {}
    rows = [
        ("threshold (λmin of the position block per residual)", deg.get("threshold")),
        ("degenerate scans", deg.get("degenerate_scans")),
        ("weak direction (world)", deg.get("degenerate_axis_world")),
    ]
    for key, name in (
        ("min_eig_pos_per_point", "λmin position/residual"),
        ("min_eig_hth", "λmin(HᵀH)"),
    ):
        summary = deg.get(key) or {}
        rows.append(
            (f"{name}: min / 5 % / median", [summary.get(s) for s in ("min", "p5", "median")])
        )
    body = key_value_table(rows, "degeneracy-table")
    stretches = deg.get("stretches")
    t0 = _t0(data)
    spans = []
    if isinstance(stretches, list) and stretches:
        records = [s for s in stretches if isinstance(s, Mapping)]
        body += "<h3>Stretches the IMU carried</h3>" + records_table(records, "stretches-table")
        spans = [s for s in (_span(r, t0) for r in records) if s is not None]
    elif isinstance(stretches, list):
        body += "<p>No stretch the IMU had to carry.</p>"
    else:
        body += absent("stretches the IMU carried")
    scans = data.scans
    if scans is None or not len(scans):
        return Section(
            "degeneracy",
            "Degeneracy",
            body + absent("per-scan degeneracy", f"no scans.csv: {_OLDER}"),
        )
    t = scans.t - t0
    lam = scans.min_eig_pos
    thr = deg.get("threshold")
    traces: list[dict[str, Any]] = [
        _line(t, lam, "λmin position block / residual", line={"color": "#1f77b4"})
    ]
    if isinstance(thr, int | float):
        weak = np.isfinite(lam) & (lam < thr)
        traces.append(
            {
                "type": "scatter",
                "mode": "markers",
                "name": f"degenerate scan ({int(weak.sum())})",
                "x": t[weak],
                "y": lam[weak],
                "marker": {"color": "crimson", "size": 5},
            }
        )
        traces.append(_hline(float(thr), f"threshold {thr:g}", t))
    shapes = [
        {
            "type": "rect",
            "xref": "x",
            "yref": "paper",
            "x0": a,
            "x1": b,
            "y0": 0,
            "y1": 1,
            "fillcolor": "rgba(255,165,0,0.25)",
            "line": {"width": 0},
            "layer": "below",
        }
        for a, b in spans
    ]
    if spans:  # a legend entry for the shading
        traces.append(
            {
                "type": "scatter",
                "mode": "markers",
                "name": "stretch the IMU carried",
                "x": [None],
                "y": [None],
                "marker": {"symbol": "square", "size": 12, "color": "rgba(255,165,0,0.5)"},
            }
        )
    fig = {
        "data": traces,
        "layout": layout(
            "Degeneracy over the run (low = the scan could not fix a direction)",
            xaxis=axis("time since the first scan [s]"),
            yaxis=axis("λmin per residual [unitless] (log scale)", type="log"),
            shapes=shapes,
        ),
    }
    return Section("degeneracy", "Degeneracy", body, (Figure("fig-degeneracy", fig, 460),))


def _records_or_fields(value: object, table_id: str) -> str:
    """A report value of unknown shape: a table of records, or of its fields and lists."""
    if isinstance(value, list):
        records = [v for v in value if isinstance(v, Mapping)]
        return records_table(records, table_id) if records else "<p>None.</p>"
    if isinstance(value, Mapping):
        scalars = [(k, v) for k, v in value.items() if not isinstance(v, list | Mapping)]
        html = key_value_table(scalars, table_id) if scalars else ""
        for k, v in value.items():
            if isinstance(v, list) and v and all(isinstance(x, Mapping) for x in v):
                html += f"<h3>{esc(k)}</h3>" + records_table(v, f"{table_id}-{k}")
        return html
    return f"<p>{esc(fmt(value))}</p>"


def loop_closure_section(data: MapData) -> Section:
    loops = data.report.get("loop_closure")
    if loops is None:
        return Section("loops", "Loop closures", absent("loop closures"))
    return Section("loops", "Loop closures", _records_or_fields(loops, "loops-table"))


def exploration_section(data: MapData) -> Section:
    figures = data.report.get("exploration")
    if not isinstance(figures, Mapping):
        return Section(
            "exploration", "Exploration", absent("exploration figures", "occupancy was off")
        )
    return Section("exploration", "Exploration", _records_or_fields(figures, "exploration-table"))


def warnings_section(data: MapData) -> Section:
    warnings = data.report.get("warnings")
    if not isinstance(warnings, list):
        return Section("warnings", "Warnings", absent("warnings"))
    if not warnings:
        return Section("warnings", "Warnings", "<p>No warnings.</p>")
    items = "".join(f"<li>{esc(w)}</li>" for w in warnings)
    return Section("warnings", f"Warnings ({len(warnings)})", f'<ul class="warnings">{items}</ul>')


def config_section(data: MapData) -> Section:
    if data.config_toml is None:
        return Section(
            "config", "Effective configuration", absent("configuration", "no config.toml")
        )
    return Section("config", "Effective configuration", f"<pre>{esc(data.config_toml)}</pre>")


#: The page, top to bottom. A new series or list is one more function here.
SECTIONS: tuple[Callable[[MapData], Section], ...] = (
    summary_section,
    view_section,
    slice_section,
    timing_section,
    speed_section,
    imu_section,
    degeneracy_section,
    loop_closure_section,
    exploration_section,
    warnings_section,
    config_section,
)


def map_sections(data: MapData) -> list[Section]:
    return [make(data) for make in SECTIONS]


def figure_ids(sections: Sequence[Section]) -> list[str]:
    """The element ids of a page's figures, in page order (what its tests look for)."""
    return [f.id for s in sections for f in s.figures]


def map_page_html(data: MapData) -> str:
    """The page of a map: pure, from the folder's data to one self-contained HTML text."""
    return "".join(map_page_parts(data))


def map_page_parts(data: MapData) -> Iterator[str]:
    """:func:`map_page_html` a part at a time, for writing without holding the whole page."""
    name = Path(data.source).name if data.source else "luojia map"
    r = data.report
    subtitle = f"{fmt(r.get('scans'))} scans, {fmt(r.get('duration_s'), 3)} s of recording"
    if r.get("lidar_only"):
        subtitle += ", LiDAR-only"
    return page_parts(f"luojia map report: {name}", subtitle, map_sections(data))


def write_map_page(
    folder: str | os.PathLike[str], out: str | os.PathLike[str] | None = None, force: bool = False
) -> Path:
    """Read a map folder and write its page atomically: ``report.html`` in it, or ``out``.

    The folder's own page is derived from its files and is rewritten; another ``out`` that
    exists is refused without ``force``. The folder is locked meanwhile, so a ``luojia map``
    writing into it is not read half-way.
    """
    if not Path(folder).is_dir():
        raise InputError(f"{folder}: no such map folder")
    with OutputDir(folder, force=True):
        data = load_map_data(folder)
        target = Path(folder) / MAP_PAGE if out is None else Path(out)
        if out is not None:
            refuse_overwrite([target], force)
        return write_text_atomic(target, map_page_parts(data))
