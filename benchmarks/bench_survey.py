"""What the survey cloud and the cleaning cost `luojia map`, and what they deliver.

Each flight (simulated MID-360 with 0.1 % stray returns; the lab also with three walkers) is
mapped with ``survey.enabled`` on and off, interleaved, ``--repeats`` times; the table gives
the medians of scans/s, the final pass's own time and the store's size, and the accuracy
figures of issue 14 against the true scene.

    python benchmarks/bench_survey.py --repeats 3 --duration 30
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))

from luojia_map.config import MapConfig
from luojia_map.grid import read_bt
from luojia_map.grid.load import load_cloud
from luojia_map.pipeline import run_mapping
from luojia_map.sim import SimOptions, get_scene, simulate_to_file
from luojia_map.survey import read_survey

from support import survey_eval as ev

FLIGHTS = (("lab", 0), ("corridor", 0), ("cave", 0), ("lab", 3))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--duration", type=float, default=30.0)
    args = ap.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for scene, people in FLIGHTS:
            bag = Path(tmp) / f"{scene}-{people}.bag"
            opts = SimOptions(emit_missing=True, stray_rate=0.001, people=people)
            simulate_to_file(scene, bag, "gentle", args.duration, 0, force=True, options=opts)
            speed: dict[bool, list[float]] = {True: [], False: []}
            passes, store_mb, voxels_mb, tile_pts, loads = [], 0.0, 0.0, 0, []
            for _ in range(args.repeats):
                for on in (False, True):
                    loads.append(os.getloadavg()[0])
                    cfg = MapConfig().with_overrides({"survey": {"enabled": on}})
                    out = Path(tmp) / f"out-{on}"
                    res = run_mapping(bag, out, cfg, force=True)
                    speed[on].append(res.report.scans_per_s)
                    if on:
                        c = json.loads((out / "report.json").read_text())["cleaning"]
                        passes.append(c["final_pass_s"])
                        store_mb, voxels_mb = c["store_mb"], c["voxels_mb"]
                        tile_pts = c["largest_tile_points"]
            row = _figures(scene, args.duration, people, Path(tmp) / "out-True", bag)
            off, on_ = statistics.median(speed[False]), statistics.median(speed[True])
            row.update(
                flight=f"{scene} + {people} people" if people else scene,
                scans_per_s_without=off,
                scans_per_s_with=on_,
                added_share=off / on_ - 1.0,
                final_pass_s=statistics.median(passes),
                store_mb_per_min=store_mb / args.duration * 60.0,
                voxels_mb=voxels_mb,
                largest_tile_points=tile_pts,
                load=statistics.median(loads),
            )
            rows.append(row)
            print(json.dumps(row), flush=True)
    print(
        "\n| flight | scans/s without | with | wall added | final pass s | store MB/min | "
        "largest tile's voxels MB | "
        "survey p95 cm | survey ≤10 cm | coverage | map ≤10 cm | grid on surface | "
        "load |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['flight']} | {r['scans_per_s_without']:.0f} | {r['scans_per_s_with']:.0f} | "
            f"{100 * r['added_share']:.0f} % | {r['final_pass_s']:.2f} | "
            f"{r['store_mb_per_min']:.0f} | {r['voxels_mb']:.0f} | {100 * r['survey_p95']:.1f} | "
            f"{100 * r['survey_within']:.2f} % | {100 * r['coverage']:.1f} % | "
            f"{100 * r['map_within']:.2f} % | {100 * r['grid_on_surface']:.2f} % | "
            f"{r['load']:.1f} |"
        )


def _figures(scene: str, duration: float, people: int, out: Path, bag: Path) -> dict[str, float]:
    """Issue 14's figures, every map in the truth's frame by the trajectory's alignment."""
    sc = get_scene(scene)
    gt = bag.with_name(bag.name.removesuffix(".bag") + ".gt.tum")

    def aligned(xyz: np.ndarray) -> np.ndarray:
        return ev.aligned_to_truth(xyz, out / "trajectory.tum", gt)

    survey = aligned(read_survey(out / "survey.ply").xyz)
    fig = ev.cloud_figures(sc, survey)
    thinned = aligned(load_cloud(out / "map.ply")[0])
    grid = read_bt(out / "occupancy.bt")
    centres = aligned(grid.center_of(np.argwhere(grid.occupied)))
    return {
        "survey_points": float(len(survey)),
        "survey_p95": fig["p95"],
        "survey_within": fig["within_10cm"],
        "coverage": ev.coverage(ev.seen_surface(scene, duration, people), survey),
        "map_within": ev.cloud_figures(sc, thinned)["within_10cm"],
        "grid_on_surface": ev.grid_on_surface(sc, centres, grid.resolution),
    }


if __name__ == "__main__":
    main()
