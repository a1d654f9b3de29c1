"""Figures of an evaluation: trajectory overlays, error over time, a suite summary.

:func:`sequence_view` gathers what a sequence's figures show (its ground truth and every
scored method's evaluation); the PNGs here and the suite's report.html draw from it.

Built on ``matplotlib.figure.Figure`` (Agg canvas) rather than pyplot, so nothing global is
touched and it works headless in worker processes. Files are written atomically.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from luojia_map.errors import InputError
from luojia_map.evaluation.manifest import Sequence
from luojia_map.evaluation.metrics import Evaluation
from luojia_map.evaluation.results import EvalCell
from luojia_map.evaluation.scoring import Scorer
from luojia_map.evaluation.trajectory_io import read_tum
from luojia_map.outputs import atomic_path
from luojia_map.types import Trajectory

if TYPE_CHECKING:
    from matplotlib.figure import Figure

#: One colour per method, in table order, on every figure (PNGs and report.html).
METHOD_COLORS = ("#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2")


@dataclass(frozen=True)
class SequenceView:
    """A sequence's ground truth and each scored method's evaluation, in table order."""

    name: str
    ground_truth: Trajectory
    evaluations: dict[str, Evaluation]


def sequence_view(
    scorer: Scorer, seq: Sequence, cells: list[EvalCell], out: Path
) -> SequenceView | None:
    """The evaluations of ``seq``'s scored cells (trajectories under ``out``); None if there is
    no ground truth or no cell could be scored."""
    gt = scorer.ground_truth(seq)
    if gt is None:
        return None
    evals: dict[str, Evaluation] = {}
    for c in cells:
        if c.sequence != seq.name or not c.ok or not c.trajectory:
            continue
        try:
            ev = scorer.evaluate(seq, read_tum(out / c.trajectory))
        except InputError:
            continue
        if ev is not None:
            evals[c.method] = ev
    return SequenceView(seq.name, gt, evals) if evals else None


def _figure(w: float, h: float) -> Figure:
    from matplotlib.figure import Figure

    return Figure(figsize=(w, h), dpi=110, layout="constrained")


def _save(fig: Figure, path: Path) -> Path:
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    return path


def plot_overlay(title: str, gt: Trajectory, evals: Mapping[str, Evaluation], path: Path) -> Path:
    """Top view (x-y) and height over time of the ground truth and each aligned estimate."""
    fig = _figure(11, 4.6)
    ax_xy, ax_z = fig.subplots(1, 2, width_ratios=[1.2, 1])
    t0 = float(gt.stamps[0]) if len(gt) else 0.0
    ax_xy.plot(gt.positions[:, 0], gt.positions[:, 1], color="k", lw=2.2, label="ground truth")
    ax_z.plot(gt.stamps - t0, gt.positions[:, 2], color="k", lw=2.2, label="ground truth")
    for k, (name, ev) in enumerate(evals.items()):
        c = METHOD_COLORS[k % len(METHOD_COLORS)]
        p = ev.ate.aligned_positions
        label = f"{name} (ATE {ev.ate.rmse:.3f} m)"
        ax_xy.plot(p[:, 0], p[:, 1], color=c, lw=1.2, label=label)
        ax_z.plot(ev.ate.stamps - t0, p[:, 2], color=c, lw=1.2, label=name)
    ax_xy.set_aspect("equal", adjustable="datalim")
    ax_xy.set(xlabel="x [m]", ylabel="y [m]", title=f"{title}: top view (SE(3)-aligned)")
    ax_z.set(xlabel="time [s]", ylabel="z [m]", title="height")
    ax_xy.grid(alpha=0.3)
    ax_z.grid(alpha=0.3)
    ax_xy.legend(fontsize=8, loc="best")
    return _save(fig, path)


def plot_errors(title: str, evals: Mapping[str, Evaluation], path: Path) -> Path:
    """ATE over time and per-segment RPE translation for each method."""
    fig = _figure(11, 4.6)
    ax_ate, ax_rpe = fig.subplots(1, 2)
    t0 = min((float(ev.ate.stamps[0]) for ev in evals.values()), default=0.0)
    for k, (name, ev) in enumerate(evals.items()):
        c = METHOD_COLORS[k % len(METHOD_COLORS)]
        ax_ate.plot(ev.ate.stamps - t0, ev.ate.errors, color=c, lw=1.2, label=name)
        if len(ev.rpe.pairs):
            pct = ev.rpe.trans_errors_m / ev.rpe.delta_m * 100.0
            ax_rpe.plot(ev.rpe.stamps - t0, pct, color=c, lw=1.0, marker=".", ms=4, label=name)
    ax_ate.set(
        xlabel="time [s]", ylabel="position error [m]", title=f"{title}: ATE after alignment"
    )
    delta = next(iter(evals.values())).rpe.delta_m if evals else 1.0
    ax_rpe.set(
        xlabel="time [s] (segment end)",
        ylabel="translation error [%]",
        title=f"RPE per {delta:g} m segment",
    )
    for ax in (ax_ate, ax_rpe):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    return _save(fig, path)


def _figure_of(cell: EvalCell | None, key: str) -> float:
    """ATE RMSE or RPE translation of a scored cell, NaN for anything else (no bar)."""
    if cell is None or not cell.ok or cell.scores is None:
        return np.nan
    v = cell.scores.ate_rmse_m if key == "ate_rmse_m" else cell.scores.rpe_trans_pct
    return float(v) if math.isfinite(v) else np.nan


def plot_summary(
    cells: list[EvalCell], sequences: list[str], methods: list[str], path: Path
) -> Path:
    """Grouped bars: ATE RMSE and RPE translation per sequence and method (failures marked)."""
    fig = _figure(max(7.0, 1.2 * len(sequences) + 3), 6.5)
    ax_ate, ax_rpe = fig.subplots(2, 1, sharex=True)
    by = {c.key: c for c in cells}
    x = np.arange(len(sequences))
    width = 0.8 / max(1, len(methods))
    figures = (ax_ate, "ate_rmse_m"), (ax_rpe, "rpe_trans_pct")
    for k, m in enumerate(methods):
        c = METHOD_COLORS[k % len(METHOD_COLORS)]
        xs = x - 0.4 + width * (k + 0.5)
        for ax, key in figures:
            vals = [_figure_of(by.get((s, m)), key) for s in sequences]
            ax.bar(xs, vals, width, color=c, label=m)
            for xi, s in zip(xs, sequences, strict=True):
                cell = by.get((s, m))
                if cell is not None and cell.status in ("failed", "timeout"):
                    ax.text(  # at the axis bottom in axes units, so a log scale keeps it
                        xi,
                        0.02,
                        "x" if cell.status == "failed" else "T",
                        ha="center",
                        va="bottom",
                        color=c,
                        transform=ax.get_xaxis_transform(),
                    )
    for ax, key in figures:
        vals = [v for v in (_figure_of(cell, key) for cell in cells) if v > 0]
        if vals and max(vals) / min(vals) > 30:  # one diverged method would flatten the rest
            ax.set_yscale("log")
    ax_ate.set(ylabel="ATE RMSE [m]", title="Trajectory error per sequence (lower is better)")
    ax_rpe.set(ylabel="RPE translation [%]")
    ax_rpe.set_xticks(x, sequences, rotation=30, ha="right")
    for ax in (ax_ate, ax_rpe):
        ax.grid(axis="y", alpha=0.3)
    ax_ate.legend(fontsize=8)
    return _save(fig, path)
