"""`luojia evaluate TRAJ GT`: ATE/RPE of one trajectory against ground truth (evo conventions)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

from luojia_cli.app import app
from luojia_cli.common import console


@app.command("evaluate")
def evaluate_command(
    trajectory: Annotated[Path, typer.Argument(help="Estimated trajectory (TUM, KITTI or CSV).")],
    ground_truth: Annotated[Path, typer.Argument(help="Ground truth (TUM, KITTI or CSV).")],
    fmt: Annotated[
        str, typer.Option("--format", help="Format of TRAJ: auto | tum | kitti | csv.")
    ] = "auto",
    gt_format: Annotated[
        str, typer.Option("--gt-format", help="Format of GT: auto | tum | kitti | csv.")
    ] = "auto",
    stamps: Annotated[
        Path | None, typer.Option("--stamps", help="Times file for a KITTI TRAJ.")
    ] = None,
    gt_stamps: Annotated[
        Path | None, typer.Option("--gt-stamps", help="Times file for a KITTI GT.")
    ] = None,
    out: Annotated[
        Path | None, typer.Option("--out", help="Folder for evaluation.json and the plots.")
    ] = None,
    delta: Annotated[float, typer.Option("--delta", help="RPE segment length in metres.")] = 1.0,
    max_diff: Annotated[
        float, typer.Option("--max-diff", help="Association tolerance in seconds.")
    ] = 0.01,
    pairs_from: Annotated[
        str, typer.Option("--pairs-from", help="RPE segments on the reference | estimate path.")
    ] = "reference",
    offset: Annotated[
        float, typer.Option("--t-offset", help="Seconds added to TRAJ's stamps.")
    ] = 0.0,
    as_json: Annotated[bool, typer.Option("--json", help="Print the result as JSON.")] = False,
    force: Annotated[bool, typer.Option("--force", help="Overwrite files in --out.")] = False,
) -> None:
    """Score one trajectory: ATE RMSE (SE(3) Umeyama), RPE %/deg per m, as evo_ape/evo_rpe."""
    from luojia_map.evaluation.single import evaluate_files

    res = evaluate_files(
        trajectory,
        ground_truth,
        fmt=fmt,
        gt_format=gt_format,
        stamps=stamps,
        gt_stamps=gt_stamps,
        out_dir=out,
        delta_m=delta,
        max_diff=max_diff,
        pairs_from=pairs_from,
        offset=offset,
        force=force,
    )
    if as_json:
        console.print_json(json.dumps(res, default=float))
        return
    rpe = (
        f"RPE {res['rpe_trans_pct']:.3f} % / {res['rpe_rot_deg_per_m']:.4f} deg/m over "
        f"{res['rpe_pairs']} segments of {res['rpe_delta_m']:g} m"
        if res["rpe_trans_pct"] is not None
        else f"RPE: no segment of {res['rpe_delta_m']:g} m on this path (use a smaller --delta)"
    )
    console.print(
        f"ATE RMSE {res['ate_rmse_m']:.4f} m (max {res['ate_max_m']:.4f} m, "
        f"{res['matched_poses']} matched of {res['estimate_poses']} poses)\n"
        f"{rpe} (path {res['path_length_m']:.1f} m)",
        highlight=False,
    )
    if out is not None:
        console.print(f"wrote {out / 'evaluation.json'}, overlay.png, errors.png", highlight=False)
