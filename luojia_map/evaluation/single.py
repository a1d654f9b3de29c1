"""One trajectory file scored against a ground-truth file, and its figures (luojia evaluate).

Besides the scores it says how well the two files go together: the share of the estimate's
time span the ground truth covers and the share of the poses that could match that did. A
ground truth of another flight (or with the wrong clock) still matches some stamps and gives
a plausible-looking ATE; these two shares, and a warning when either is poor, tell.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np

from luojia_map.evaluation.metrics import (
    DEFAULT_MAX_DIFF,
    DEFAULT_RPE_DELTA_M,
    Evaluation,
    evaluate,
)
from luojia_map.evaluation.results import JsonObject, JsonValue
from luojia_map.evaluation.trajectory_io import read_trajectory
from luojia_map.outputs import OutputDir, check_output_dir, write_json_atomic
from luojia_map.types import Trajectory

EVALUATION_FILES = ("evaluation.json", "overlay.png", "errors.png")
#: Below this share of time overlap or of matched poses the result gets a warning.
MIN_SHARE = 0.9


def _finite(value: JsonValue) -> JsonValue:
    """NaN (no RPE segment on a short path) becomes null, so the result is valid JSON."""
    return None if isinstance(value, float) and not math.isfinite(value) else value


def coverage(gt: Trajectory, est: Trajectory, ev: Evaluation, offset: float) -> JsonObject:
    """How well the files go together: ``time_overlap`` (share of the estimate's span that
    the ground truth's span covers), ``match_share`` (matched poses over the poses that
    could match: those of the sparser file inside the common span) and warnings."""
    t_est = np.asarray(est.stamps, float) + offset
    t_ref = np.asarray(gt.stamps, float)
    lo, hi = max(t_est[0], t_ref[0]), min(t_est[-1], t_ref[-1])
    span = t_est[-1] - t_est[0]
    overlap = max(hi - lo, 0.0) / span if span > 0 else 1.0
    inside = min(
        int(np.count_nonzero((t_est >= lo) & (t_est <= hi))),
        int(np.count_nonzero((t_ref >= lo) & (t_ref <= hi))),
    )
    matched = len(ev.ref)
    share = min(matched / inside, 1.0) if inside else 0.0
    warnings: list[JsonValue] = []
    if overlap < MIN_SHARE:
        warnings.append(
            f"the ground truth covers only {overlap:.0%} of the estimate's time span "
            f"({t_est[0]:.3f}..{t_est[-1]:.3f} s against {t_ref[0]:.3f}..{t_ref[-1]:.3f} s): "
            "the wrong file, or a clock offset (--t-offset)?"
        )
    if share < MIN_SHARE:
        warnings.append(
            f"only {matched} of the {inside} poses that could match did ({share:.0%}) within "
            "--max-diff: the wrong ground truth, or stamps of another clock?"
        )
    return {"time_overlap": overlap, "match_share": share, "warnings": warnings}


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
    align: str = "se3",
    force: bool = False,
) -> JsonObject:
    """Score one trajectory file against a ground-truth file; the evaluation.json object.

    With ``out_dir``, writes evaluation.json, overlay.png and errors.png there.
    """
    if out_dir is not None:
        check_output_dir(out_dir, EVALUATION_FILES, force)  # before any work, nothing made
    est = read_trajectory(trajectory, fmt, stamps=stamps)
    gt = read_trajectory(ground_truth, gt_format, stamps=gt_stamps)
    t0 = time.perf_counter()
    ev = evaluate(
        gt,
        est,
        max_diff=max_diff,
        delta_m=delta_m,
        pairs_from=pairs_from,
        offset=offset,
        align=align,
    )
    summary: JsonObject = {
        "trajectory": str(trajectory),
        "ground_truth": str(ground_truth),
        **ev.summary(),
        "ate": dict[str, JsonValue](ev.ate.stats()),
        "settings": {
            "max_diff": max_diff,
            "pairs_from": pairs_from,
            "offset_s": offset,
            "align": align,
        },
        "eval_s": time.perf_counter() - t0,
        **coverage(gt, est, ev, offset),
        "alignment_scale": ev.ate.scale,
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
