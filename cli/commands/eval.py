"""`luojia eval MANIFEST`: run a suite of sequences × methods and tabulate ATE/RPE/speed."""

from __future__ import annotations

import enum
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer
from rich.markup import escape
from rich.progress import TaskID
from rich.text import Text

from luojia_cli.app import command
from luojia_cli.common import LiveProgress, console, err_console, finite, flag, positive, say

if TYPE_CHECKING:
    from luojia_map.evaluation.reporting import Table
    from luojia_map.evaluation.results import CellKey, EvalCell
    from luojia_map.evaluation.runner import SuiteEvent


class Executor(str, enum.Enum):
    """Where the cells run."""

    local = "local"
    dask = "dask"


#: More workers than this is a typo, not a machine (each is a process mapping a recording).
MAX_WORKERS = 1024


@command(
    "eval",
    help="Evaluate a SUITE: every sequence of a manifest × every method, scored against "
    "ground truth (results.json/.md, report.html, plots in --out; default: eval-<suite name> "
    "in the working folder).\n\n"
    "Resumable (--resume), locally or on a Dask cluster. To score ONE trajectory file "
    "against its ground truth, use `luojia evaluate`.",
    examples=[
        "luojia eval datasets/synthetic.toml",
        "luojia eval datasets/synthetic.toml --methods luojia,kiss-icp --out eval --workers 2",
        "luojia eval datasets/synthetic.toml --out eval --resume --executor dask "
        "--scheduler tcp://host:8786",
    ],
)
def eval_command(
    manifest: Annotated[
        Path,
        typer.Argument(
            metavar="MANIFEST",
            help="Suite manifest (TOML), e.g. datasets/synthetic.toml.",
            show_default=False,
        ),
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
        Path | None,
        typer.Option("--out", help="Output folder (default: eval-<suite name>)."),
    ] = None,
    workers: Annotated[
        int, typer.Option("--workers", min=1, max=MAX_WORKERS, help="Cells run at the same time.")
    ] = 1,
    resume: Annotated[bool, flag("resume", "Keep finished cells of --out, run the rest.")] = False,
    retry_failed: Annotated[
        bool, flag("retry-failed", "With --resume: run failed and timed-out cells again.")
    ] = False,
    executor: Annotated[
        Executor, typer.Option("--executor", help="Where the cells run.")
    ] = Executor.local,
    scheduler: Annotated[
        str | None,
        typer.Option("--scheduler", help="Dask scheduler address (default: start a LocalCluster)."),
    ] = None,
    timeout: Annotated[
        float,
        typer.Option(
            "--timeout", callback=finite, help="Seconds before a cell is killed (0: no limit)."
        ),
    ] = 3600.0,
    sequences: Annotated[
        str | None, typer.Option("--sequences", help="Only these sequences (comma-separated).")
    ] = None,
    rpe_delta: Annotated[
        float | None,
        typer.Option(
            "--rpe-delta",
            callback=positive,
            help="RPE segment length in m (default: the manifest's, else 1).",
        ),
    ] = None,
    plots: Annotated[bool, flag("plots", "Draw the PNG figures (--no-plots: skip them).")] = True,
    force: Annotated[bool, flag("force", "Discard the results already in --out.")] = False,
) -> None:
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
        executor=executor.value,
        scheduler=scheduler,
        timeout_s=timeout if timeout > 0 else None,
        retry_failed=retry_failed,
        sequences=[s.strip() for s in sequences.split(",")] if sequences else None,
        rpe_delta_m=rpe_delta,
        plots=plots,
    )
    with LiveProgress("cells") as bar:  # drawn on the first report, after validation passed
        results = run_suite(suite, out, opts, progress=_CellsProgress(bar, suite.name))
    page = write_suite_page(suite, out, results)
    say(f"ATE [m] / RPE [%] / RPE [deg/m] per cell; full report in {out / RESULTS_MD} and {page}")
    console.print(render_table(accuracy_table(results)), highlight=False, soft_wrap=True)


class _CellsProgress:
    """The bar of the whole suite, one bar per running cell, a line per failed cell."""

    def __init__(self, bar: LiveProgress, suite: str) -> None:
        self.bar = bar
        self.task = bar.add_task(f"eval {suite}")
        self.cell_tasks: dict[CellKey, TaskID] = {}

    def __call__(self, done: int, total: int, event: SuiteEvent) -> None:
        from luojia_map.evaluation.results import EvalCell
        from luojia_map.evaluation.runner import CellsRunning

        bar = self.bar
        bar.update(self.task, completed=done, total=total)
        if isinstance(event, CellsRunning):
            for key, (scans, n) in event.running.items():
                if key not in self.cell_tasks:
                    self.cell_tasks[key] = bar.add_task(f"  {key[0]} × {key[1]}", total=n or None)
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
                f"{escape(str(cell.error or '')[:200])}",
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
