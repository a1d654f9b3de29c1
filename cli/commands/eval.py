"""`luojia eval MANIFEST`: run a suite of sequences × methods and tabulate ATE/RPE/speed."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer
from rich.progress import Progress, TaskID
from rich.text import Text

from luojia_cli.app import app
from luojia_cli.common import console, err_console, make_progress

if TYPE_CHECKING:
    from luojia_map.evaluation.reporting import Table
    from luojia_map.evaluation.results import CellKey, EvalCell
    from luojia_map.evaluation.runner import SuiteEvent


@app.command("eval")
def eval_command(
    manifest: Annotated[
        Path, typer.Argument(help="Suite manifest (TOML), e.g. datasets/synthetic.toml.")
    ],
    methods: Annotated[
        str,
        typer.Option(
            "--methods",
            help="Comma-separated: luojia, luojia-lo, kiss-icp, genz-icp, rko-lio, kiss-slam "
            "(or module:Class).",
        ),
    ] = "luojia,luojia-lo,kiss-icp",
    out: Annotated[
        Path | None, typer.Option("--out", help="Output folder (default: eval-<suite name>).")
    ] = None,
    workers: Annotated[int, typer.Option("--workers", help="Cells run at the same time.")] = 1,
    resume: Annotated[
        bool, typer.Option("--resume", help="Keep finished cells of --out, run the rest.")
    ] = False,
    retry_failed: Annotated[
        bool,
        typer.Option("--retry-failed", help="With --resume: run failed and timed-out cells again."),
    ] = False,
    executor: Annotated[str, typer.Option("--executor", help="local | dask.")] = "local",
    scheduler: Annotated[
        str | None,
        typer.Option("--scheduler", help="Dask scheduler address (default: start a LocalCluster)."),
    ] = None,
    timeout: Annotated[
        float, typer.Option("--timeout", help="Seconds before a cell is killed.")
    ] = 3600.0,
    sequences: Annotated[
        str | None, typer.Option("--sequences", help="Only these sequences (comma-separated).")
    ] = None,
    rpe_delta: Annotated[
        float | None,
        typer.Option(
            "--rpe-delta", help="RPE segment length in m (default: the manifest's, else 1)."
        ),
    ] = None,
    no_plots: Annotated[bool, typer.Option("--no-plots", help="Skip the PNG figures.")] = False,
    force: Annotated[
        bool, typer.Option("--force", help="Discard the results already in --out.")
    ] = False,
) -> None:
    """Evaluate methods on every sequence of a suite (results.json/.md, report.html, plots)."""
    from luojia_map.evaluation.manifest import load_manifest
    from luojia_map.evaluation.reporting import RESULTS_MD, accuracy_table, write_suite_page
    from luojia_map.evaluation.runner import EvalOptions, run_suite

    suite = load_manifest(manifest)
    out = out or Path(f"eval-{suite.name}")
    opts = EvalOptions(
        methods=[m.strip() for m in methods.split(",") if m.strip()],
        workers=workers,
        resume=resume,
        force=force,
        executor=executor,
        scheduler=scheduler,
        timeout_s=timeout if timeout > 0 else None,
        retry_failed=retry_failed,
        sequences=[s.strip() for s in sequences.split(",")] if sequences else None,
        rpe_delta_m=rpe_delta,
        plots=not no_plots,
    )
    bar = make_progress("cells")  # started on the first report, after validation passed
    try:
        results = run_suite(suite, out, opts, progress=_CellsProgress(bar, suite.name))
    finally:
        if bar.live.is_started:  # stopping a bar never shown would print a blank line
            bar.stop()
    page = write_suite_page(suite, out, results)
    console.print(
        f"ATE [m] / RPE [%] / RPE [deg/m] per cell; full report in {out / RESULTS_MD} and {page}",
        markup=False,
        highlight=False,
    )
    console.print(render_table(accuracy_table(results)), highlight=False, soft_wrap=True)


class _CellsProgress:
    """The bar of the whole suite, one bar per running cell, a line per failed cell."""

    def __init__(self, bar: Progress, suite: str) -> None:
        self.bar = bar
        self.task = bar.add_task(f"eval {suite}", total=None, rate="")
        self.cell_tasks: dict[CellKey, TaskID] = {}

    def __call__(self, done: int, total: int, event: SuiteEvent) -> None:
        from luojia_map.evaluation.results import EvalCell
        from luojia_map.evaluation.runner import CellsRunning

        bar = self.bar
        if not bar.live.is_started:
            bar.start()
        bar.update(self.task, completed=done, total=total)
        if isinstance(event, CellsRunning):
            for key, (scans, n) in event.running.items():
                if key not in self.cell_tasks:
                    self.cell_tasks[key] = bar.add_task(
                        f"  {key[0]} × {key[1]}", total=n or None, rate=""
                    )
                bar.update(self.cell_tasks[key], completed=scans, total=n or None, rate="scans")
        elif isinstance(event, EvalCell):
            self.finished(event)

    def finished(self, cell: EvalCell) -> None:
        bar, key = self.bar, cell.key
        if key in self.cell_tasks:
            bar.remove_task(self.cell_tasks.pop(key))
        what = f"ATE {cell.scores.ate_rmse_m:.3f} m" if cell.scores else cell.status
        bar.update(self.task, rate=f"{key[0]} × {key[1]}: {what}")
        if not cell.ok:
            err_console.print(
                f"[yellow]{key[0]} × {key[1]}: {cell.status}[/yellow] "
                f"{str(cell.error or '')[:200]}",
                highlight=False,
            )


def render_table(table: Table) -> Text:
    """The table as results.md writes it, with each row's best cell in bold."""
    header = [Text(c) for c in table.columns]
    lines = [_markdown_row(header), Text("|---" * len(table.columns) + "|")]
    for row in table.rows:
        cells = [Text(c, style="bold" if i == row.best else "") for i, c in enumerate(row.cells)]
        lines.append(_markdown_row([Text(row.label), *cells]))
    return Text("\n").join(lines)


def _markdown_row(cells: list[Text]) -> Text:
    return Text.assemble("| ", Text(" | ").join(cells), " |")
