"""The suite's tables as data (accuracy, speed), ``results.md`` and ``report.html``.

A :class:`Table` holds the text of every cell and which cell of a row is best, so the CLI can
show the same table (with the best cell marked) without reading back the markdown.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from luojia_map.evaluation.manifest import Suite
from luojia_map.evaluation.results import EvalCell, SuiteResults

RESULTS_MD = "results.md"
SUITE_PAGE = "report.html"

#: A failure's message is cut to this many characters in results.md (the full text and
#: the traceback stay in results.json).
MAX_ERROR_CHARS = 300


@dataclass(frozen=True)
class TableRow:
    """One sequence: a cell text per method, and the index of the best one (None: no contest)."""

    label: str
    cells: list[str]
    best: int | None = None


@dataclass(frozen=True)
class Table:
    """Sequences × methods; ``columns`` starts with the row labels' heading."""

    columns: list[str]
    rows: list[TableRow]


def _fmt(v: float | int | None, spec: str) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "–"
    return format(v, spec)


def _accuracy_text(c: EvalCell) -> str:
    sc = c.scores
    if sc is None:
        return "ok (no GT)"
    return (
        f"{_fmt(sc.ate_rmse_m, '.3f')} / {_fmt(sc.rpe_trans_pct, '.2f')} / "
        f"{_fmt(sc.rpe_rot_deg_per_m, '.3f')}"
    )


def _ate(c: EvalCell) -> float | None:
    return c.scores.ate_rmse_m if c.scores else None


def _speed_text(c: EvalCell) -> str:
    s = c.speed
    return (
        f"{_fmt(s.scans_per_s, '.1f')} / {_fmt(s.realtime_factor, '.2f')}× / "
        f"{_fmt(s.peak_memory_mb, '.0f')} MB"
    )


def _negated_rate(c: EvalCell) -> float | None:
    rate = c.speed.scans_per_s
    return None if rate is None else -rate


def _table(
    results: SuiteResults,
    text: Callable[[EvalCell], str],
    rank: Callable[[EvalCell], float | None],
) -> Table:
    """``text(c)`` for a finished cell, else its status; the best cell has the lowest rank."""
    by = results.cell_map()
    rows = []
    for s in results.sequences:
        texts: list[str] = []
        ranks: list[tuple[float, int]] = []
        for i, m in enumerate(results.methods):
            c = by.get((s, m))
            if c is None:
                texts.append("not run")
            elif not c.ok:
                texts.append(c.status)
            else:
                texts.append(text(c))
                r = rank(c)
                if r is not None and math.isfinite(r):
                    ranks.append((r, i))
        best = min(ranks)[1] if len(ranks) > 1 else None
        rows.append(TableRow(s, texts, best))
    return Table(["sequence", *results.methods], rows)


def accuracy_table(results: SuiteResults) -> Table:
    """Each cell "ATE m / RPE % / RPE deg/m" or its status; best: the lowest ATE."""
    return _table(results, _accuracy_text, _ate)


def speed_table(results: SuiteResults) -> Table:
    """Each cell scans/s, realtime factor and peak memory; best: the most scans/s."""
    return _table(results, _speed_text, _negated_rate)


def markdown_table(table: Table) -> str:
    """The table in GitHub markdown (no cell marked: results.md keeps its plain format)."""
    lines = ["| " + " | ".join(table.columns) + " |", "|---" * len(table.columns) + "|"]
    lines += [f"| {row.label} | " + " | ".join(row.cells) + " |" for row in table.rows]
    return "\n".join(lines) + "\n"


def results_markdown(results: SuiteResults) -> str:
    """The human-readable report of a suite run (``results.md``)."""
    st = results.settings
    failures = [c for c in results.cells if not c.ok]
    parts = [
        f"# luojia eval: {results.suite}\n",
        f"Cells: ATE RMSE [m] / RPE translation [%] / RPE rotation [deg/m] over "
        f"{st.rpe_delta_m:g} m segments. SE(3) Umeyama alignment, nearest-stamp association "
        f"within {st.max_diff:g} s, segments on the reference path (evo_ape -a, evo_rpe "
        f"--delta {st.rpe_delta_m:g} --delta_unit m --pairs_from_reference).\n",
        "<!-- accuracy -->",
        markdown_table(accuracy_table(results)),
        "<!-- /accuracy -->\n",
        "## Speed\n",
        "scans/s / realtime factor (recording duration ÷ wall time) / peak memory (VmHWM of the "
        "method's own process).\n",
        markdown_table(speed_table(results)),
    ]
    setups = results.method_setup
    if setups:
        parts.append("## Methods\n")
        parts += [f"- **{m}**: {setups[m]}" for m in results.methods if setups.get(m)]
        parts.append(
            "\nAll read the recording through luojia's reader (peers with the shared scan "
            "filter: blind 0.5 m, Livox noise tags dropped); LiDAR-only peers' poses are "
            "converted to the IMU body frame with the LiDAR-IMU extrinsic.\n"
        )
    if failures:
        parts.append("## Failures\n")
        for c in failures:
            err = str(c.error or "").replace("\n", " ")[:MAX_ERROR_CHARS]
            parts.append(f"- **{c.sequence} × {c.method}** ({c.status}): {err}")
        parts.append("")
    return "\n".join(parts) + "\n"


def write_suite_page(suite: Suite, out: Path, results: SuiteResults) -> Path:
    """``report.html`` in the suite's output folder: the tables, then per sequence its
    trajectories against ground truth and APE/RPE plots (written atomically)."""
    from luojia_map.evaluation.plots import sequence_view
    from luojia_map.evaluation.scoring import Scorer
    from luojia_map.outputs import write_text_atomic
    from luojia_map.report.eval_page import suite_page_html

    st = results.settings
    scorer = Scorer(max_diff=st.max_diff, delta_m=st.rpe_delta_m)
    seqs = {s.name: s for s in suite.sequences}
    views = [
        v
        for v in (
            sequence_view(scorer, seqs[name], results.cells, out)
            for name in results.sequences
            if name in seqs
        )
        if v is not None
    ]
    tables = (accuracy_table(results), speed_table(results))
    return write_text_atomic(out / SUITE_PAGE, suite_page_html(results, tables, views))
