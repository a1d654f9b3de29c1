"""`luojia evaluate TRAJ GT`: ATE/RPE of one trajectory against ground truth (evo conventions)."""

from __future__ import annotations

import enum
import json
from pathlib import Path
from typing import Annotated

import typer

from luojia_cli.app import command
from luojia_cli.common import console, finite, flag, positive, print_warning, say


class TrajectoryFormat(str, enum.Enum):
    """A trajectory file's format (auto: from its suffix and first lines)."""

    auto = "auto"
    tum = "tum"
    kitti = "kitti"
    csv = "csv"


class PairsFrom(str, enum.Enum):
    """Where the RPE's segments are measured (reference: the same ones for every method)."""

    reference = "reference"
    estimate = "estimate"


class Align(str, enum.Enum):
    """How the estimate is aligned onto the ground truth before the ATE (evo_ape -a / -as)."""

    none = "none"
    se3 = "se3"
    sim3 = "sim3"


@command(
    "evaluate",
    help="Score ONE trajectory file against its ground truth: ATE RMSE after alignment and "
    "RPE in %/deg per m, the numbers evo_ape / evo_rpe give.\n\n"
    "Warns when the files go together poorly (little time overlap, few poses matched). "
    "For a whole suite of recordings × methods from a manifest, use `luojia eval`.",
    examples=[
        "luojia evaluate flight.luojia/trajectory.tum flight.gt.tum",
        "luojia evaluate est.txt gt.csv --format kitti --stamps times.txt --out scores",
        "luojia evaluate mono.tum gt.tum --align sim3 --json",
    ],
)
def evaluate_command(
    trajectory: Annotated[
        Path,
        typer.Argument(
            metavar="TRAJ", help="Estimated trajectory (TUM, KITTI or CSV).", show_default=False
        ),
    ],
    ground_truth: Annotated[
        Path,
        typer.Argument(metavar="GT", help="Ground truth (TUM, KITTI or CSV).", show_default=False),
    ],
    fmt: Annotated[
        TrajectoryFormat, typer.Option("--format", help="Format of TRAJ.")
    ] = TrajectoryFormat.auto,
    gt_format: Annotated[
        TrajectoryFormat, typer.Option("--gt-format", help="Format of GT.")
    ] = TrajectoryFormat.auto,
    stamps: Annotated[
        Path | None, typer.Option("--stamps", help="Times file for a KITTI TRAJ.")
    ] = None,
    gt_stamps: Annotated[
        Path | None, typer.Option("--gt-stamps", help="Times file for a KITTI GT.")
    ] = None,
    out: Annotated[
        Path | None,
        typer.Option("--out", help="Folder for evaluation.json and the plots (default: none)."),
    ] = None,
    delta: Annotated[
        float, typer.Option("--delta", callback=positive, help="RPE segment length in metres.")
    ] = 1.0,
    max_diff: Annotated[
        float,
        typer.Option("--max-diff", callback=positive, help="Association tolerance in seconds."),
    ] = 0.01,
    pairs_from: Annotated[
        PairsFrom,
        typer.Option("--pairs-from", help="RPE segments on the reference or estimate path."),
    ] = PairsFrom.reference,
    offset: Annotated[
        float, typer.Option("--t-offset", callback=finite, help="Seconds added to TRAJ's stamps.")
    ] = 0.0,
    align: Annotated[
        Align,
        typer.Option("--align", help="Alignment before the ATE: none, SE(3) or Sim(3) (scale)."),
    ] = Align.se3,
    as_json: Annotated[bool, flag("json", "Print the result as JSON.")] = False,
    force: Annotated[bool, flag("force", "Overwrite files in --out.")] = False,
) -> None:
    from luojia_map.evaluation.single import evaluate_files

    res = evaluate_files(
        trajectory,
        ground_truth,
        fmt=fmt.value,
        gt_format=gt_format.value,
        stamps=stamps,
        gt_stamps=gt_stamps,
        out_dir=out,
        delta_m=delta,
        max_diff=max_diff,
        pairs_from=pairs_from.value,
        offset=offset,
        align=align.value,
        force=force,
    )
    warnings = res.get("warnings")
    for w in warnings if isinstance(warnings, list) else []:
        print_warning(str(w))
    if as_json:
        console.print_json(json.dumps(res, default=float))
        return
    rpe = (
        f"RPE {res['rpe_trans_pct']:.3f} % / {res['rpe_rot_deg_per_m']:.4f} deg/m over "
        f"{res['rpe_pairs']} segments of {res['rpe_delta_m']:g} m"
        if res["rpe_trans_pct"] is not None
        else f"RPE: no segment of {res['rpe_delta_m']:g} m on this path (use a smaller --delta)"
    )
    scale = f", scale {res['alignment_scale']:.4f}" if align is Align.sim3 else ""
    say(
        f"ATE RMSE {res['ate_rmse_m']:.4f} m (max {res['ate_max_m']:.4f} m, "
        f"{res['matched_poses']} matched of {res['estimate_poses']} poses, "
        f"align {align.value}{scale})\n"
        f"{rpe} (path {res['path_length_m']:.1f} m)"
    )
    if out is not None:
        say(f"wrote {out / 'evaluation.json'}, overlay.png, errors.png")
