"""``report.html`` of a suite run: the tables with the methods side by side, then per
sequence the trajectories against ground truth and evo-style APE and RPE plots.

Pure: the suite's results and each sequence's evaluations in, HTML text out.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from luojia_map.report.page import (
    Figure,
    Section,
    axis,
    esc,
    grid_table,
    layout,
    render_page,
)

if TYPE_CHECKING:
    from luojia_map.evaluation.plots import SequenceView
    from luojia_map.evaluation.reporting import Table
    from luojia_map.evaluation.results import SuiteResults


def _colour(k: int) -> str:
    """The method's colour on every figure of a suite (its PNGs too)."""
    from luojia_map.evaluation.plots import METHOD_COLORS

    return METHOD_COLORS[k % len(METHOD_COLORS)]


def table_html(table: Table, table_id: str) -> str:
    """A reporting Table with each row's best cell in bold."""
    rows = [[row.label, *row.cells] for row in table.rows]
    return grid_table(table.columns, rows, table_id, [row.best for row in table.rows])


def summary_figure(results: SuiteResults) -> Figure:
    """ATE RMSE and RPE translation per sequence, one bar per method (failures have none)."""
    by = results.cell_map()
    traces = []
    for k, m in enumerate(results.methods):
        for key, yaxis, unit in (("ate_rmse_m", "y", "ATE"), ("rpe_trans_pct", "y2", "RPE")):
            values = []
            for s in results.sequences:
                c = by.get((s, m))
                sc = c.scores if c is not None and c.ok else None
                values.append(getattr(sc, key) if sc is not None else None)
            traces.append(
                {
                    "type": "bar",
                    "name": m,
                    "legendgroup": m,
                    "showlegend": unit == "ATE",
                    "x": list(results.sequences),
                    "y": values,
                    "yaxis": yaxis,
                    "xaxis": "x" if yaxis == "y" else "x2",
                    "marker": {"color": _colour(k)},
                }
            )
    lay = layout(
        "Trajectory error per sequence (lower is better)",
        barmode="group",
        xaxis=axis("sequence", anchor="y"),
        yaxis=axis("ATE RMSE [m]", domain=[0.56, 1.0]),
        xaxis2=axis("sequence", anchor="y2", matches="x"),
        yaxis2=axis("RPE translation [%]", domain=[0.0, 0.42], anchor="x2"),
    )
    return Figure("fig-eval-summary", {"data": traces, "layout": lay}, 560)


def _line(x: Any, y: Any, name: str, colour: str, **more: Any) -> dict[str, Any]:
    return {
        "type": "scatter",
        "mode": "lines",
        "name": name,
        "x": x,
        "y": y,
        "line": {"color": colour, "width": 1.6},
        **more,
    }


def trajectories_figure(view: SequenceView, fid: str) -> Figure:
    """Top view and height over time of the ground truth and each SE(3)-aligned estimate."""
    gt = view.ground_truth
    t0 = float(gt.stamps[0]) if len(gt) else 0.0
    traces = [
        _line(gt.positions[:, 0], gt.positions[:, 1], "ground truth", "black", legendgroup="gt"),
        _line(
            gt.stamps - t0,
            gt.positions[:, 2],
            "ground truth",
            "black",
            legendgroup="gt",
            showlegend=False,
            xaxis="x2",
            yaxis="y2",
        ),
    ]
    for k, (m, ev) in enumerate(view.evaluations.items()):
        p = ev.ate.aligned_positions
        traces.append(
            _line(p[:, 0], p[:, 1], f"{m} (ATE {ev.ate.rmse:.3f} m)", _colour(k), legendgroup=m)
        )
        traces.append(
            _line(
                ev.ate.stamps - t0,
                p[:, 2],
                m,
                _colour(k),
                legendgroup=m,
                showlegend=False,
                xaxis="x2",
                yaxis="y2",
            )
        )
    lay = layout(
        f"{view.name}: trajectories against ground truth (SE(3)-aligned)",
        xaxis=axis("x [m]", domain=[0, 0.5]),
        yaxis=axis("y [m]", scaleanchor="x", scaleratio=1),
        xaxis2=axis("time [s]", domain=[0.6, 1.0], anchor="y2"),
        yaxis2=axis("z [m]", anchor="x2"),
    )
    return Figure(fid, {"data": traces, "layout": lay}, 480)


def ape_figure(view: SequenceView, fid: str) -> Figure:
    """APE over time per method with its RMSE, mean ± std band (evo_ape's plot)."""
    t0 = float(view.ground_truth.stamps[0]) if len(view.ground_truth) else 0.0
    traces: list[dict[str, Any]] = []
    for k, (m, ev) in enumerate(view.evaluations.items()):
        t, e, c = ev.ate.stamps - t0, ev.ate.errors, _colour(k)
        span = [float(t.min()), float(t.max())] if len(t) else [0.0, 1.0]
        mean, std = float(e.mean()), float(e.std())
        traces.append(
            {
                "type": "scatter",
                "mode": "lines",
                "x": [*span, *span[::-1]],
                "y": [mean - std, mean - std, mean + std, mean + std],
                "fill": "toself",
                "fillcolor": "rgba(128,128,128,0.15)",
                "line": {"width": 0},
                "name": f"{m}: mean ± std",
                "legendgroup": m,
                "hoverinfo": "skip",
            }
        )
        traces.append(_line(t, e, f"{m}: APE", c, legendgroup=m))
        traces.append(
            _line(
                span,
                [ev.ate.rmse] * 2,
                f"{m}: RMSE {ev.ate.rmse:.3f} m",
                c,
                legendgroup=m,
                line={"color": c, "dash": "dash", "width": 1.4},
            )
        )
        traces.append(
            _line(
                span,
                [float(np.median(e))] * 2,
                f"{m}: median",
                c,
                legendgroup=m,
                line={"color": c, "dash": "dot", "width": 1.2},
            )
        )
    lay = layout(
        f"{view.name}: APE (translation) over time",
        xaxis=axis("time [s]"),
        yaxis=axis("APE [m]", rangemode="tozero"),
    )
    return Figure(fid, {"data": traces, "layout": lay}, 440)


def ape_map_figure(view: SequenceView, fid: str) -> Figure:
    """Each aligned estimate coloured by its APE over the ground truth (evo_ape's map view)."""
    gt = view.ground_truth
    traces: list[dict[str, Any]] = [
        _line(
            gt.positions[:, 0],
            gt.positions[:, 1],
            "ground truth",
            "#999",
            line={"color": "#999", "dash": "dash", "width": 1.2},
        )
    ]
    vmax = max((float(ev.ate.errors.max()) for ev in view.evaluations.values()), default=1.0)
    names = list(view.evaluations)
    for k, (m, ev) in enumerate(view.evaluations.items()):
        p = ev.ate.aligned_positions
        traces.append(
            {
                "type": "scatter",
                "mode": "markers",
                "name": f"{m}: APE",
                "x": p[:, 0],
                "y": p[:, 1],
                "visible": k == 0,
                "marker": {
                    "color": ev.ate.errors,
                    "colorscale": "Jet",
                    "cmin": 0.0,
                    "cmax": vmax,
                    "size": 4,
                    "showscale": True,
                    "colorbar": {"title": {"text": "APE [m]"}},
                },
            }
        )
    buttons = [
        {
            "label": m,
            "method": "restyle",
            "args": [{"visible": [True] + [j == k for j in range(len(names))]}],
        }
        for k, m in enumerate(names)
    ]
    lay = layout(
        f"{view.name}: APE along the path (one method at a time)",
        xaxis=axis("x [m]"),
        yaxis=axis("y [m]", scaleanchor="x", scaleratio=1),
        updatemenus=[
            {
                "type": "dropdown",
                "buttons": buttons,
                "x": 1.0,
                "xanchor": "right",
                "y": 1.02,
                "yanchor": "bottom",
            }
        ],
    )
    return Figure(fid, {"data": traces, "layout": lay}, 480)


def rpe_figure(view: SequenceView, fid: str) -> Figure:
    """RPE per segment over time, and the APE/RPE distributions per method (evo_res boxes)."""
    t0 = float(view.ground_truth.stamps[0]) if len(view.ground_truth) else 0.0
    traces: list[dict[str, Any]] = []
    delta = 1.0
    for k, (m, ev) in enumerate(view.evaluations.items()):
        r, c = ev.rpe, _colour(k)
        delta = r.delta_m
        traces.append(
            {
                "type": "scatter",
                "mode": "lines+markers",
                "name": f"{m}: RPE",
                "legendgroup": m,
                "x": r.stamps - t0,
                "y": r.trans_errors_m,
                "line": {"color": c, "width": 1.2},
                "marker": {"size": 4, "color": c},
            }
        )
        for what, values in (("APE", ev.ate.errors), ("RPE", r.trans_errors_m)):
            traces.append(
                {
                    "type": "box",
                    "name": m,
                    "legendgroup": m,
                    "showlegend": False,
                    "x": [f"{what} [m]"] * len(values),
                    "y": values,
                    "marker": {"color": c},
                    "xaxis": "x2",
                    "yaxis": "y2",
                    "boxmean": True,
                    "offsetgroup": m,
                }
            )
    lay = layout(
        f"{view.name}: RPE per {delta:g} m segment, and the error distributions",
        boxmode="group",
        xaxis=axis("time [s] (segment end)", domain=[0, 0.58]),
        yaxis=axis("RPE translation [m]", rangemode="tozero"),
        xaxis2=axis("figure", domain=[0.68, 1.0], anchor="y2"),
        yaxis2=axis("error [m]", anchor="x2", rangemode="tozero"),
    )
    return Figure(fid, {"data": traces, "layout": lay}, 460)


def sequence_section(i: int, view: SequenceView) -> Section:
    figs = (
        trajectories_figure(view, f"fig-traj-{i}"),
        ape_figure(view, f"fig-ape-{i}"),
        ape_map_figure(view, f"fig-apemap-{i}"),
        rpe_figure(view, f"fig-rpe-{i}"),
    )
    return Section(f"seq-{i}", f"Sequence {view.name}", "", figs)


def suite_page_html(
    results: SuiteResults, tables: tuple[Table, Table], views: Sequence[SequenceView]
) -> str:
    """The suite's page: settings and tables, the summary bars, one section per sequence."""
    st = results.settings
    how = (
        f"Cells: ATE RMSE [m] / RPE translation [%] / RPE rotation [deg/m] over "
        f"{st.rpe_delta_m:g} m segments; SE(3) Umeyama alignment, nearest-stamp association "
        f"within {st.max_diff:g} s, segments on the reference path. Bold: the row's best."
    )
    accuracy, speed = tables
    body = (
        f"<p>{esc(how)}</p>{table_html(accuracy, 'accuracy-table')}"
        "<h3>Speed</h3><p>scans/s / realtime factor / peak memory</p>"
        f"{table_html(speed, 'speed-table')}"
    )
    sections = [Section("suite", "Suite", body, (summary_figure(results),))]
    sections += [sequence_section(i, v) for i, v in enumerate(views)]
    failures = [c for c in results.cells if not c.ok]
    if failures:
        items = "".join(
            f"<li><b>{esc(c.sequence)} × {esc(c.method)}</b> ({esc(c.status)}): "
            f"{esc(str(c.error or '')[:300])}</li>"
            for c in failures
        )
        sections.append(Section("failures", "Failures", f"<ul>{items}</ul>"))
    sub = f"{len(results.sequences)} sequences × {len(results.methods)} methods"
    return render_page(f"luojia eval: {results.suite}", sub, sections)
