"""Peak memory of the mapping pipeline against flight length: it must flatten (issue 7).

Every run is a fresh Python process, and its figure is that process's own VmHWM (peak
resident set, /proc/self/status) at the end, so runs do not inherit each other's peaks.
The default ("stream") feeds the simulator's message generator straight into
``run_odometry``: no multi-GB bag is written, and the simulator itself holds nothing per
scan, so what grows is the estimator's and the map's. Like ``luojia map``, every scan is
also ray-cast into the 3-D occupancy grid (``TimedOccupancy``) unless ``--no-occupancy`` or a
``--config`` TOML with ``[occupancy] enabled = false`` turns it off, so the two runs tell the
estimator's growth from the grid's. ``--file-minutes`` adds runs of ``run_mapping``
(``luojia map``) on a written ROS1 bag, decoding and output files included.

The simulator makes all its IMU samples at once before the first message (tens of MiB of
temporaries for 10 minutes), so a stream run restarts its peak (VmHWM) after that: "mapping
peak" is the pipeline's, "peak RSS" the whole process's.

Scenes: ``corridor`` / ``cave`` (the map grows while the flight explores, then the flight
turns back over it) and ``lab`` (a room circled again and again: the map stops growing
after the first orbit, so any growth is the pipeline's own).

    .venv/bin/python benchmarks/bench_memory.py [--scenes corridor lab] [--minutes 1 3 10]
        [--jobs 2] [--no-occupancy] [--config my.toml] [--file-minutes 1] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "tests"))  # the test helpers

from support.memory import measure_peak_rss  # noqa: E402

MAP_POINT_BYTES = 16  # float32 x, y, z, intensity as stored per thinned-map point


def _mb(v: float | None) -> str:
    return "-" if v is None else f"{v:.0f}"


def _run(spec: dict) -> dict:
    res = measure_peak_rss(spec)
    print(
        f"  done: {spec['scene']:<8} {spec['label']:>10}  peak {res['peak_rss_mb']:7.1f} MiB  "
        f"{res['wall_s']:6.1f} s",
        file=sys.stderr,
        flush=True,
    )
    return res


def _file_specs(
    scenes: list[str], minutes: list[float], tmp: Path, config: str | None
) -> list[dict]:
    from luojia_map.sim import simulate_to_file

    specs = []
    for scene in scenes:
        for m in minutes:
            bag = tmp / f"{scene}-{m:g}min.bag"
            print(f"  writing {bag.name} ...", file=sys.stderr, flush=True)
            simulate_to_file(scene, bag, "gentle", 60.0 * m, 0, force=True)
            specs.append(
                {
                    "mode": "file",
                    "scene": scene,
                    "minutes": m,
                    "label": f"{m:g} min file",
                    "input": str(bag),
                    "out": str(tmp / f"{scene}-{m:g}min.luojia"),
                    "bag_mb": bag.stat().st_size / 2**20,
                    "config": config,
                }
            )
    return specs


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenes", nargs="+", default=["corridor", "lab"])
    ap.add_argument("--minutes", nargs="+", type=float, default=[1.0, 3.0, 10.0])
    ap.add_argument("--profile", default="gentle")
    ap.add_argument("--jobs", type=int, default=1, help="runs at the same time")
    ap.add_argument(
        "--file-minutes",
        nargs="*",
        type=float,
        default=[],
        help="also map written bags of these lengths (lab), decoding included",
    )
    ap.add_argument(
        "--no-occupancy",
        action="store_true",
        help="stream runs: no occupancy grid (the estimator and the point map alone)",
    )
    ap.add_argument("--config", type=Path, help="a luojia map TOML for every run")
    ap.add_argument("--json", type=Path, help="write every figure here")
    args = ap.parse_args()
    config = str(args.config.resolve()) if args.config else None

    specs = [
        {
            "mode": "stream",
            "scene": scene,
            "profile": args.profile,
            "minutes": m,
            "label": f"{m:g} min",
            "duration": 60.0 * m,
            "occupancy": not args.no_occupancy,
            "config": config,
        }
        for scene in args.scenes
        for m in args.minutes
    ]
    with tempfile.TemporaryDirectory(prefix="luojia-bench-mem-") as tmp:
        if args.file_minutes:
            specs += _file_specs(["lab"], args.file_minutes, Path(tmp), config)
        # longest first, so parallel lanes finish together
        order = sorted(specs, key=lambda s: -s["minutes"])
        with ThreadPoolExecutor(max_workers=max(1, args.jobs)) as pool:
            done = dict(zip(map(id, order), pool.map(_run, order), strict=True))
    results = [done[id(s)] for s in specs]

    print(
        "\n| scene | run | occupancy | scans | map points | archived | map MiB | occupancy cells "
        "| grid pool MiB | peak RSS MiB | after imports MiB | after sim IMU MiB | mapping peak MiB "
        "| RSS at scans (MiB) | max sampled RSS MiB | wall s "
        "| scans/s |"
    )
    print("|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|---:|---:|---:|")
    for r in results:
        trace = ", ".join(
            f"{n}: {v:.0f}" for n, v in r["rss_trace"][:: max(1, len(r["rss_trace"]) // 6)]
        )
        cells, pool, sim_mb = r["occupancy_cells"], r["occupancy_pool_mb"], r["input_peak_mb"]
        top = max((v for _, v in r["rss_trace"]), default=float("nan"))
        print(
            f"| {r['scene']} | {r['label']} | {'on' if r['occupancy'] else 'off'} | "
            f"{r['scans']} | {r['map_points']} | {r['archived_points']} | "
            f"{r['map_points'] * MAP_POINT_BYTES / 2**20:.2f} | "
            f"{'-' if cells is None else cells} | {'-' if pool is None else f'{pool:.0f}'} | "
            f"{r['peak_rss_mb']:.0f} | {r['baseline_mb']:.0f} | "
            f"{_mb(sim_mb)} | {_mb(r['mapping_peak_mb'])} | {trace} | {top:.0f} | "
            f"{r['wall_s']:.0f} | "
            f"{r['scans'] / r['wall_s']:.1f} |"
        )
    print()
    for scene in dict.fromkeys(s["scene"] for s in results):
        runs = sorted(
            (r for r in results if r["scene"] == scene and r["mode"] == "stream"),
            key=lambda r: r["minutes"],
        )
        if len(runs) >= 2:
            a, b = runs[0], runs[-1]
            key = "mapping_peak_mb" if a["mapping_peak_mb"] and b["mapping_peak_mb"] else None
            key = key or "peak_rss_mb"
            print(
                f"{scene}: {a['label']} -> {b['label']}: {key} {a[key]:.0f} -> "
                f"{b[key]:.0f} MiB ({b[key] - a[key]:+.0f} MiB; whole process "
                f"{a['peak_rss_mb']:.0f} -> {b['peak_rss_mb']:.0f}) "
                f"for {b['scans'] / a['scans']:.1f}x the scans and "
                f"{b['map_points'] / max(a['map_points'], 1):.2f}x the map points"
                + (
                    f" and {b['occupancy_cells'] / max(a['occupancy_cells'], 1):.2f}x the "
                    "occupancy cells"
                    if a["occupancy_cells"] and b["occupancy_cells"]
                    else ""
                )
            )
    if args.json:
        args.json.write_text(json.dumps(results, indent=2) + "\n")


if __name__ == "__main__":
    main()
