"""One trajectory file scored against a ground-truth file, and its figures (luojia evaluate)."""

from __future__ import annotations

import math
import time
from pathlib import Path

from luojia_map.evaluation.metrics import (
    DEFAULT_MAX_DIFF,
    DEFAULT_RPE_DELTA_M,
    evaluate,
)
from luojia_map.evaluation.results import JsonObject, JsonValue
from luojia_map.evaluation.trajectory_io import read_trajectory
from luojia_map.outputs import OutputDir, write_json_atomic

EVALUATION_FILES = ("evaluation.json", "overlay.png", "errors.png")


def _finite(value: JsonValue) -> JsonValue:
    """NaN (no RPE segment on a short path) becomes null, so the result is valid JSON."""
    return None if isinstance(value, float) and not math.isfinite(value) else value


def evaluate_files(
    trajectory: str | Path,
    ground_truth: str | Path,
    *,
    fmt: str = "auto",
    gt_format: str = "auto",
    stamps: str | Path | None = None,
    gt_stamps: str | Path | None = None,
    out_dir: str | Path | None = None,
    delta_m: float = DEFAULT_RPE_DELTA_M,
    max_diff: float = DEFAULT_MAX_DIFF,
    pairs_from: str = "reference",
    offset: float = 0.0,
    force: bool = False,
) -> JsonObject:
    """Score one trajectory file against a ground-truth file; the evaluation.json object.

    With ``out_dir``, writes evaluation.json, overlay.png and errors.png there.
    """
    est = read_trajectory(trajectory, fmt, stamps=stamps)
    gt = read_trajectory(ground_truth, gt_format, stamps=gt_stamps)
    t0 = time.perf_counter()
    ev = evaluate(gt, est, max_diff=max_diff, delta_m=delta_m, pairs_from=pairs_from, offset=offset)
    summary: JsonObject = {
        "trajectory": str(trajectory),
        "ground_truth": str(ground_truth),
        **ev.summary(),
        "ate": dict[str, JsonValue](ev.ate.stats()),
        "settings": {"max_diff": max_diff, "pairs_from": pairs_from, "offset_s": offset},
        "eval_s": time.perf_counter() - t0,
    }
    summary = {k: _finite(v) for k, v in summary.items()}
    if out_dir is not None:
        from luojia_map.evaluation.plots import plot_errors, plot_overlay

        with OutputDir(out_dir, EVALUATION_FILES, force=force) as od:
            name = Path(trajectory).stem
            plot_overlay(name, gt, {name: ev}, od.file("overlay.png"))
            plot_errors(name, {name: ev}, od.file("errors.png"))
            write_json_atomic(od.file("evaluation.json"), summary)
    return summary
