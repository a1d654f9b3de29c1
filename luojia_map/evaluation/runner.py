"""Running a suite: which cells are left, persisting each as it finishes, progress, the report.

Each cell runs in its own process (:mod:`~luojia_map.evaluation.cell`) on the chosen executor
(:mod:`~luojia_map.evaluation.executors`); its trajectory comes back here and is scored
(:mod:`~luojia_map.evaluation.scoring`). Every finished cell is persisted at once
(``results.json`` rewritten atomically), so Ctrl-C, SIGTERM or a crash keeps what is done and
``resume`` recomputes nothing finished.

Output folder::

    results.json   {"suite", "settings", "methods", "sequences", "cells": [...]}
    results.md     accuracy table (sequences × methods) and speed table
    summary.png    ATE / RPE bars for the whole suite
    trajectories/<sequence>/<method>.tum
    plots/<sequence>_overlay.png, plots/<sequence>_errors.png
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from luojia_map import __version__
from luojia_map.errors import InputError, Interrupted, OutputError
from luojia_map.evaluation.cell import CellOutcome
from luojia_map.evaluation.executors import (
    CellTask,
    DaskExecutor,
    Executor,
    LiveCells,
    LocalExecutor,
    dask_client,
)
from luojia_map.evaluation.manifest import Sequence, Suite
from luojia_map.evaluation.methods import DEFAULT_METHODS, check_available, method_label, setup_of
from luojia_map.evaluation.reporting import RESULTS_MD, results_markdown
from luojia_map.evaluation.results import (
    RESULTS_JSON,
    CellKey,
    CellSpeed,
    EvalCell,
    SuiteResults,
    SuiteSettings,
    read_previous,
)
from luojia_map.evaluation.scoring import Scorer, cell_scores
from luojia_map.evaluation.trajectory_io import read_tum
from luojia_map.outputs import OutputDir, write_json_atomic, write_text_atomic

__all__ = [
    "RESULTS_JSON",
    "RESULTS_MD",
    "CellsRunning",
    "EvalOptions",
    "ProgressFn",
    "SuiteEvent",
    "SuiteStarted",
    "run_suite",
]

SUMMARY_PNG = "summary.png"


@dataclass
class EvalOptions:
    """How to run a suite (the ``luojia eval`` options)."""

    methods: list[str] = field(default_factory=lambda: list(DEFAULT_METHODS))
    workers: int = 1
    resume: bool = False
    force: bool = False
    executor: str = "local"  # local | dask
    scheduler: str | None = None  # dask scheduler address; None starts a LocalCluster
    timeout_s: float | None = 3600.0
    retry_failed: bool = False
    sequences: list[str] | None = None  # subset of the suite, by name
    rpe_delta_m: float | None = None  # None: the suite's setting
    max_diff: float | None = None
    plots: bool = True


@dataclass(frozen=True)
class SuiteStarted:
    """Progress: validation passed, ``todo`` cells are about to run."""

    todo: int


@dataclass(frozen=True)
class CellsRunning:
    """Progress: the running cells' (scans done, scans in the recording)."""

    running: LiveCells


#: What a progress report carries: the start, the running cells, or a finished cell.
SuiteEvent = SuiteStarted | CellsRunning | EvalCell
#: progress(cells done, cells in the table, event)
ProgressFn = Callable[[int, int, SuiteEvent], None]


def _check_inputs(seqs: list[Sequence]) -> None:
    missing = [str(s.path) for s in seqs if not s.path.exists()]
    missing += [str(s.ground_truth) for s in seqs if s.ground_truth and not s.ground_truth.exists()]
    if missing:
        hint = ""
        if any(s.sim for s in seqs):
            hint = " (a generated suite: run `luojia datasets make synthetic` first)"
        shown = ", ".join(missing[:3]) + (
            f" and {len(missing) - 3} more" if len(missing) > 3 else ""
        )
        raise InputError(f"missing input file(s): {shown}{hint}")


class _SuiteRun:
    """One suite run: its results document, the output folder and the scorer."""

    def __init__(self, suite: Suite, out: Path, opts: EvalOptions, seqs: list[Sequence]):
        self.out = out
        self.opts = opts
        self.seqs = {s.name: s for s in seqs}
        labels = [method_label(m) for m in opts.methods]
        self.spec_of = dict(zip(labels, opts.methods, strict=True))
        settings = SuiteSettings(
            rpe_delta_m=opts.rpe_delta_m or suite.rpe_delta_m,
            max_diff=opts.max_diff or suite.max_diff,
            timeout_s=opts.timeout_s,
            executor=opts.executor,
        )
        self.scorer = Scorer(max_diff=settings.max_diff, delta_m=settings.rpe_delta_m)
        self.results = SuiteResults(
            suite=suite.name,
            manifest=str(suite.path) if suite.path else None,
            luojia_version=__version__,
            settings=settings,
            methods=labels,
            method_setup={m: setup_of(spec) for m, spec in self.spec_of.items()},
            sequences=[s.name for s in seqs],
        )

    # -- resume and persistence --------------------------------------------------------------
    def resume(self) -> None:
        """Take over the finished cells of the folder's results.json (re-scored if need be)."""
        path = self.out / RESULTS_JSON
        if not path.exists():
            return
        prev = read_previous(path)
        res = self.results
        # Keep what the earlier run tabulated (methods or sequences not asked for now too).
        res.methods = list(dict.fromkeys(prev.methods + res.methods))
        res.sequences = list(dict.fromkeys(prev.sequences + res.sequences))
        res.method_setup = {**prev.method_setup, **res.method_setup}
        st = res.settings
        rescore = (prev.rpe_delta_m or st.rpe_delta_m, prev.max_diff or st.max_diff) != (
            st.rpe_delta_m,
            st.max_diff,
        )
        for cell in self._kept(prev.cells):
            res.put(self._rescored(cell) if rescore else cell)

    def _kept(self, cells: list[EvalCell]) -> list[EvalCell]:
        """The previous cells a resumed run keeps (the last of any key given twice)."""
        keep: dict[CellKey, EvalCell] = {}
        for c in cells:
            if self.opts.retry_failed and not c.ok:
                continue
            if c.ok and c.trajectory and not (self.out / c.trajectory).exists():
                continue  # its trajectory is gone: recompute
            keep[c.key] = c
        return list(keep.values())

    def persist(self) -> None:
        write_json_atomic(self.out / RESULTS_JSON, self.results.to_json())

    def add(self, cell: EvalCell) -> None:
        self.results.put(cell)
        self.persist()

    # -- cells -------------------------------------------------------------------------------
    def todo(self) -> list[CellTask]:
        """The cells still to compute, in table order of the sequences and methods asked for."""
        done = self.results.cell_map()
        return [
            CellTask(seq, label, spec)
            for seq in self.seqs.values()
            for label, spec in self.spec_of.items()
            if (seq.name, label) not in done
        ]

    def _rescored(self, cell: EvalCell) -> EvalCell:
        """A kept cell scored again from its trajectory file (after a change of settings)."""
        seq = self.seqs.get(cell.sequence)
        if not cell.ok or seq is None or cell.trajectory is None:
            return cell
        return self._scored(seq, cell.method, cell.speed, cell.trajectory)

    def finish(self, task: CellTask, outcome: CellOutcome) -> EvalCell:
        """The results.json cell of an outcome (its trajectory written into the folder)."""
        seq, label = task.sequence, task.label
        speed = CellSpeed.from_stats(outcome.stats)
        if outcome.status != "ok":
            error = outcome.error or "unknown failure"
            return EvalCell(
                seq.name, label, outcome.status, speed, error=error, traceback=outcome.traceback
            )
        rel = (Path("trajectories") / seq.name / f"{label}.tum").as_posix()
        write_text_atomic(self.out / rel, outcome.tum or "")
        return self._scored(seq, label, speed, rel)

    def _scored(self, seq: Sequence, label: str, speed: CellSpeed, trajectory: str) -> EvalCell:
        """An ok cell with the figures of its trajectory file (failed if it cannot be scored)."""
        try:
            ev = self.scorer.evaluate(seq, read_tum(self.out / trajectory))
        except InputError as exc:
            return EvalCell(
                seq.name, label, "failed", speed, trajectory=trajectory, error=f"scoring: {exc}"
            )
        scores = cell_scores(ev) if ev is not None else None
        return EvalCell(seq.name, label, "ok", speed, scores, trajectory)

    # -- figures and report ------------------------------------------------------------------
    def plot_sequence(self, seq: Sequence) -> None:
        """Overlay and error plots of every scored cell of ``seq``."""
        from luojia_map.evaluation.plots import plot_errors, plot_overlay, sequence_view

        view = sequence_view(self.scorer, seq, self.results.cells, self.out)
        if view is None:
            return
        gt, evals = view.ground_truth, view.evaluations
        plot_overlay(seq.name, gt, evals, self.out / "plots" / f"{seq.name}_overlay.png")
        plot_errors(seq.name, evals, self.out / "plots" / f"{seq.name}_errors.png")

    def write_report(self, plots: bool) -> None:
        res = self.results
        write_text_atomic(self.out / RESULTS_MD, results_markdown(res))
        if plots and res.cells:
            from luojia_map.evaluation.plots import plot_summary

            plot_summary(res.cells, res.sequences, res.methods, self.out / SUMMARY_PNG)


def _check_options(opts: EvalOptions) -> None:
    if not opts.methods:
        raise InputError("no methods to run")
    if opts.executor not in ("local", "dask"):
        raise InputError(f"executor must be 'local' or 'dask', got {opts.executor!r}")
    if opts.workers < 1:
        raise InputError("--workers must be at least 1")


def run_suite(
    suite: Suite,
    out_dir: str | Path,
    options: EvalOptions | None = None,
    progress: ProgressFn | None = None,
) -> SuiteResults:
    """Run every missing cell of ``suite`` and write the outputs; return the results.

    Raises :class:`Interrupted` on SIGINT/SIGTERM (finished cells stay in results.json),
    :class:`InputError` for a bad suite/method, :class:`OutputError` for a folder in use or
    existing results without ``resume``/``force``.
    """
    opts = options or EvalOptions()
    _check_options(opts)
    seqs = [suite.sequence(n) for n in opts.sequences] if opts.sequences else suite.sequences
    check_available(opts.methods)
    _check_inputs(seqs)
    labels = [method_label(m) for m in opts.methods]
    if len(set(labels)) != len(labels):
        raise InputError(f"methods listed twice: {', '.join(opts.methods)}")
    out = Path(out_dir)
    run = _SuiteRun(suite, out, opts, seqs)
    run.scorer.check_ground_truth(seqs)  # a bad GT file fails now, not after hours of odometry
    with OutputDir(out, force=True), contextlib.ExitStack() as stack:
        if (out / RESULTS_JSON).exists() and not (opts.resume or opts.force):
            raise OutputError(
                f"{out / RESULTS_JSON} already exists; use --resume to continue it or --force "
                "to start over"
            )
        if opts.resume:
            run.resume()
        todo = run.todo()
        executor: Executor = LocalExecutor(opts.workers, opts.timeout_s)
        if opts.executor == "dask" and todo:
            # Connect before results.json is replaced: an unreachable scheduler changes nothing.
            client = stack.enter_context(dask_client(opts.scheduler, opts.workers))
            executor = DaskExecutor(client, opts.timeout_s)
        run.persist()  # from now on results.json is this run's (an old one is replaced)
        _run_cells(run, todo, executor, progress)
        if opts.plots and not todo:
            for seq in seqs:  # a resumed run that had nothing left still gets its figures
                if not (out / "plots" / f"{seq.name}_overlay.png").exists():
                    run.plot_sequence(seq)
        run.write_report(plots=opts.plots)
        return run.results


def _run_cells(
    run: _SuiteRun, todo: list[CellTask], executor: Executor, progress: ProgressFn | None
) -> None:
    """Run the cells, persisting and reporting each as it finishes; plots per sequence."""
    total = len(todo) + len(run.results.cells)
    n_done = total - len(todo)
    if progress:
        progress(n_done, total, SuiteStarted(todo=len(todo)))
    remaining = {name: sum(1 for t in todo if t.sequence.name == name) for name in run.seqs}
    live: LiveCells = {}

    def tick() -> None:
        if progress:
            progress(n_done, total, CellsRunning(dict(live)))

    try:
        with contextlib.closing(executor.run(todo, live, tick)) as finished:
            for task, outcome in finished:
                cell = run.finish(task, outcome)
                run.add(cell)
                n_done += 1
                live.pop(task.key, None)
                remaining[task.sequence.name] -= 1
                if remaining[task.sequence.name] == 0 and run.opts.plots:
                    run.plot_sequence(task.sequence)
                if progress:
                    progress(n_done, total, cell)
    except KeyboardInterrupt:
        run.write_report(plots=False)
        raise Interrupted(
            f"interrupted; {len(run.results.cells)} finished cell(s) kept in "
            f"{run.out / RESULTS_JSON} (rerun with --resume to continue)"
        ) from None
