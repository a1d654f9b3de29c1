"""ESDF-free ({p, v} pairs) versus ESDF collision cost, same pairs, same optimiser, one run.

    .venv/bin/python benchmarks/bench_plan.py [--pairs 100] [--scenes lab,cave] [--seed 2]
                                              [--out results.json]

For each simulator scene: a bare-cloud map sampled on the mesh, N feasible start/goal pairs
(tests/support/plan_scenes.py), then every pair planned twice on the same PlanningMap (shared
inflation, components and A* graph, built before timing; the two variants alternate query
by query so both see the same load on a shared machine):
- ``pairs``: the paper's ESDF-free collision term, {p, v} pairs from A* guide paths;
- ``esdf``: j_c of a trilinearly interpolated signed distance from two
  ``scipy.ndimage.distance_transform_edt`` calls over the A* path's box plus 1 m (a local
  ESDF, as a local planner keeps), computed for every plan and counted in its time.
Everything else (A*, initial spline, smoothness, feasibility, L-BFGS, rebound check,
λ doubling, time reallocation, fallbacks) is the same code. Success = the planner returns
a trajectory and the true mesh's signed distance stays > 0 along it.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))  # the test helpers

from luojia_map.outputs import write_json_atomic
from luojia_map.plan import PlanConfig, PlanningMap
from luojia_map.sim import get_scene

from support.plan_scenes import evaluate_queries, feasible_queries, scene_grid, summarise


def run(scenes: list[str], n: int, seed: int) -> dict:
    report: dict = {"pairs": n, "seed": seed, "scenes": {}}
    for name in scenes:
        scene = get_scene(name)
        t0 = time.perf_counter()
        grid = scene_grid(scene, 0.1, seed=seed)
        pmap = PlanningMap(grid, PlanConfig())
        _ = pmap.components
        prep_ms = (time.perf_counter() - t0) * 1e3
        queries = feasible_queries(scene, pmap, n + 1, np.random.default_rng(seed))
        warm, queries = queries[:1], queries[1:]
        t0 = time.perf_counter()
        pmap.lattice.prepare(pmap.index_of(warm[0][0]))  # the per-map A* graph
        graph_ms = (time.perf_counter() - t0) * 1e3
        out: dict = {
            "grid_shape": list(grid.shape),
            "map_prep_ms": prep_ms,
            "graph_prep_ms": graph_ms,
            "variants": {},
        }
        variants = ("pairs", "esdf")
        cfgs = {v: PlanConfig(collision=v) for v in variants}
        rows_by: dict[str, list] = {v: [] for v in variants}
        for v in variants:
            evaluate_queries(scene, pmap, warm, cfgs[v])  # imports and caches warm
        # Interleave the variants query by query (alternating order) so both see the same
        # machine load; the machine is shared.
        for i, q in enumerate(queries):
            for v in variants if i % 2 == 0 else variants[::-1]:
                rows_by[v].extend(evaluate_queries(scene, pmap, [q], cfgs[v]))
        for variant in variants:
            rows = rows_by[variant]
            s = summarise(rows)
            ok = [r for r in rows if r.get("success")]
            s["optimisation_ms_median"] = float(np.median([r["optimisation_ms"] for r in ok]))
            s["esdf_ms_median"] = float(np.median([r["esdf_ms"] for r in ok]))
            s["search_ms_median"] = float(np.median([r["search_ms"] for r in ok]))
            s["planning_ms_mean"] = float(np.mean([r["planning_ms"] for r in ok]))
            out["variants"][variant] = s
        # per-pair time ratio on pairs both variants solved
        both = [
            (a, b)
            for a, b in zip(rows_by["esdf"], rows_by["pairs"], strict=True)
            if a.get("success") and b.get("success")
        ]
        ratio = np.array([a["planning_ms"] / b["planning_ms"] for a, b in both])
        opt_ratio = np.array(
            [(a["optimisation_ms"]) / max(b["optimisation_ms"], 1e-9) for a, b in both]
        )
        no_edt = np.array([(a["planning_ms"] - a["esdf_ms"]) / b["planning_ms"] for a, b in both])
        out["esdf_over_pairs_time_ratio"] = {
            "median": float(np.median(ratio)),
            "median_without_edt": float(np.median(no_edt)),
            "mean_of_totals": float(
                sum(a["planning_ms"] for a, _ in both) / sum(b["planning_ms"] for _, b in both)
            ),
            "optimisation_median": float(np.median(opt_ratio)),
            "pairs_compared": len(both),
        }
        report["scenes"][name] = out
    return report


def table(report: dict) -> str:
    lines = [
        "| scene | variant | success | median ms | p95 ms | optim. ms (incl. EDT) | EDT ms | "
        "length m | true clearance min / median m | max v,a,j ratio |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, out in report["scenes"].items():
        for v, s in out["variants"].items():
            lines.append(
                f"| {name} | {v} | {s['safe']}/{s['queries']} | {s['planning_ms_median']:.1f} | "
                f"{s['planning_ms_p95']:.1f} | {s['optimisation_ms_median']:.1f} | "
                f"{s['esdf_ms_median']:.1f} | {s['length_m_median']:.2f} | "
                f"{s['min_true_clearance_m']:.3f} / {s['clearance_true_median_m']:.3f} | "
                f"{s['max_speed_ratio']:.3f}, {s['max_acc_ratio']:.3f}, {s['max_jerk_ratio']:.3f} |"
            )
        r = out["esdf_over_pairs_time_ratio"]
        lines.append(
            f"| {name} | esdf/pairs time | median {r['median']:.2f}x, totals "
            f"{r['mean_of_totals']:.2f}x, optimisation {r['optimisation_median']:.2f}x, "
            f"without the EDT {r['median_without_edt']:.2f}x "
            f"({r['pairs_compared']} pairs) | | | | | | | |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pairs", type=int, default=100)
    ap.add_argument("--scenes", default="lab,cave")
    ap.add_argument("--seed", type=int, default=2)
    ap.add_argument("--out", type=Path, default=None, help="also write the report as JSON")
    args = ap.parse_args(argv)
    report = run([s for s in args.scenes.split(",") if s], args.pairs, args.seed)
    sys.stdout.write(table(report) + "\n")
    if args.out:
        write_json_atomic(args.out, report)
    else:
        sys.stdout.write(json.dumps(report, indent=1, default=float) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
