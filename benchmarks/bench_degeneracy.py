"""Issue 12's measurements: accuracy, stretch coverage and cost per scan on mine flights.

Every luojia figure is that of ``luojia map`` run as a user runs it (the CLI, in a fresh
interpreter of this checkout's environment), so its speed and peak memory (VmHWM of that
process, read at its end) are what a user sees. Flights are named by their bag's path below
``--data`` without ``.bag`` (``mine-s0``, ``syn/lab-gentle``); the ground truth is the
``.gt.tum`` beside it. Results go to ``--out`` as JSON; ``report`` prints them again.

    .venv/bin/python benchmarks/bench_degeneracy.py accuracy [--flights mine-s0 mine-s1]
        [--peers-python /work/peers-venv/bin/python]     # peers optional
    .venv/bin/python benchmarks/bench_degeneracy.py cost [--repeats 3] [--parts]
    .venv/bin/python benchmarks/bench_degeneracy.py report

accuracy: ATE after SE(3) alignment (luojia's evo-equal ``luojia evaluate`` metric) of luojia
with the degeneracy guard and without it (``estimator.degeneracy_guard = false``), and of the
peers KISS-ICP, GenZ-ICP and RKO-LIO through ``luojia eval`` in another environment (rko_lio
pins an older typer, so the peers live in a virtualenv of their own with luojia installed
beside them); the ratio of each peer's ATE to luojia's. Then the coverage of each stretch of
``report.json["degeneracy"]["stretches"]``: the true drift along its direction from the pose
before the stretch to its end against 3·std_m.

cost: scans/s, p95 per-scan time and peak memory of ``luojia map`` against flight length,
medians of interleaved repeats (the load average before each run is recorded: the machine is
shared), and KISS-ICP's peak memory on the same flights measured the same way (its own
process's VmHWM). With ``--parts``, the longest flight is also mapped without the occupancy
grid and without overview.png, and an interpreter that only imports the pipeline is
measured, so what grows can be named.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

MINE_FLIGHTS = (
    "mine-s0", "mine-s1", "mine-s5", "mine-s12", "mine-s9", "mine-s3", "mine-s4",
    "mine-aggr-s2", "mine-aggr-s6",
)  # fmt: skip
COST_FLIGHTS = ("syn/lab-gentle", "mine-s0", "mine-s4")
PEERS = ("kiss-icp", "genz-icp", "rko-lio")
#: luojia variants: their config overrides as TOML text (None: the defaults, no --config).
VARIANTS: dict[str, str | None] = {
    "luojia": None,
    "luojia-noguard": "[estimator]\ndegeneracy_guard = false\n",
    "luojia-nooccupancy": "[occupancy]\nenabled = false\n",
    "luojia-nooverview": "[output]\noverview = false\n",
    "luojia-bare": "[occupancy]\nenabled = false\n\n[output]\noverview = false\n",
    "luojia-noloop": "[loop_closure]\nenabled = false\n",
    "luojia-nosurvey": "[survey]\nenabled = false\n",
    "luojia-odometry": "[loop_closure]\nenabled = false\n\n[survey]\nenabled = false\n",
}
#: what --parts maps the longest flight with, to name the parts that cost
PART_VARIANTS = (
    "luojia-nooccupancy", "luojia-nooverview", "luojia-bare", "luojia-noloop", "luojia-nosurvey",
    "luojia-odometry",
)  # fmt: skip
#: How often (s) the resident memory of a running child is sampled (its growth over the run).
RSS_PERIOD_S = 0.25

# The CLI in this interpreter, then the process's own peak memory, written to argv[1].
_MAP_CHILD = r"""
import json, sys
from luojia_cli.main import run
code = run(sys.argv[2:])
from luojia_map.evaluation.methods import peak_memory_mb
with open(sys.argv[1], "w") as fh:
    json.dump({"exit_code": code, "peak_mb": peak_memory_mb()}, fh)
"""

# One eval method (as a luojia eval cell runs it) on one bag; its stats to argv[1].
_METHOD_CHILD = r"""
import json, sys
from pathlib import Path
from luojia_map.evaluation.manifest import Sequence
from luojia_map.evaluation.methods import resolve_method
stats = resolve_method(sys.argv[2]).run(Sequence(name="x", path=Path(sys.argv[3]))).stats
with open(sys.argv[1], "w") as fh:
    json.dump(stats, fh)
"""

# What the interpreter holds before the first scan: the CLI and the pipeline imported.
_IMPORT_CHILD = r"""
import json, sys
import luojia_cli.main, luojia_cli.app, luojia_map.pipeline, luojia_map.figures
from luojia_map.evaluation.methods import peak_memory_mb
with open(sys.argv[1], "w") as fh:
    json.dump({"exit_code": 0, "peak_mb": peak_memory_mb()}, fh)
"""


# ---------------------------------------------------------------------------------------------
# running children


def _rss_mb(pid: int) -> float | None:
    try:
        with open(f"/proc/{pid}/status") as fh:
            for line in fh:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return None


def run_child(code: str, args: list[str], python: str = sys.executable) -> dict[str, Any]:
    """Run ``code`` in a fresh ``python`` with ``args`` (a result file first); its JSON result.

    The child's resident memory is sampled while it runs (``rss_mb``: [s, MiB] pairs) to show
    how it grows; the peak is the child's own VmHWM, which the child reads at its end.
    """
    with tempfile.TemporaryDirectory(prefix="bench_deg_") as tmp:
        result = Path(tmp) / "result.json"
        log = Path(tmp) / "log.txt"
        load = os.getloadavg()[0]
        t0 = time.perf_counter()
        with log.open("w") as fh:
            proc = subprocess.Popen(
                [python, "-c", code, str(result), *args], stdout=fh, stderr=subprocess.STDOUT
            )
            samples: list[list[float]] = []

            def sample() -> None:
                while proc.poll() is None:
                    rss = _rss_mb(proc.pid)
                    if rss is not None:
                        samples.append([round(time.perf_counter() - t0, 2), round(rss, 1)])
                    time.sleep(RSS_PERIOD_S)

            sampler = threading.Thread(target=sample, daemon=True)
            sampler.start()
            proc.wait()
            sampler.join()
        wall = time.perf_counter() - t0
        if proc.returncode != 0 or not result.exists():
            raise RuntimeError(f"child failed ({proc.returncode}): {log.read_text()[-2000:]}")
        out: dict[str, Any] = json.loads(result.read_text())
    out.update(load_before=load, load_after=os.getloadavg()[0], child_wall_s=wall, rss_mb=samples)
    return out


def bag_of(data: Path, flight: str) -> Path:
    bag = data / f"{flight}.bag"
    if not bag.exists():
        raise SystemExit(f"{bag}: no such recording (make it with `luojia simulate`)")
    return bag


def gt_of(bag: Path) -> Path:
    return bag.with_name(bag.name[: -len(".bag")] + ".gt.tum")


def config_file(out: Path, variant: str) -> Path | None:
    text = VARIANTS[variant]
    if text is None:
        return None
    path = out / "configs" / f"{variant}.toml"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return path


def map_flight(data: Path, flight: str, variant: str, out: Path, keep: bool) -> dict[str, Any]:
    """``luojia map`` on a flight in a fresh process: report figures, peak memory, ATE.

    With ``keep`` the map folder stays under ``out/maps`` (the accuracy runs, for coverage);
    otherwise it goes to a temporary folder (the timing repeats).
    """
    bag = bag_of(data, flight)
    cfg = config_file(out, variant)
    with tempfile.TemporaryDirectory(prefix="bench_deg_map_") as tmp:
        folder = out / "maps" / flight / variant if keep else Path(tmp) / "map"
        folder.parent.mkdir(parents=True, exist_ok=True)
        argv = ["map", str(bag), "--out", str(folder), "--force"]
        if cfg is not None:
            argv += ["--config", str(cfg)]
        child = run_child(_MAP_CHILD, argv)
        if child["exit_code"] != 0:
            raise RuntimeError(f"luojia map exited {child['exit_code']} on {flight}")
        report = json.loads((folder / "report.json").read_text())
        row = map_row(flight, variant, report, child)
        row.update(score(folder / "trajectory.tum", gt_of(bag)))
        # the filter's own trajectory (loop closure writes the optimised one as trajectory.tum):
        # its ATE is the run's without closures, and its stretches are the filter's claims
        filtered = folder / "odometry.tum"
        if not filtered.exists():
            filtered = folder / "trajectory.tum"
        row["ate_filter_m"] = score(filtered, gt_of(bag))["ate_m"]
        if keep:
            row["coverage"] = stretch_coverage(
                filtered, gt_of(bag), report["degeneracy"].get("stretches", [])
            )
            row["closure_errors"] = closure_errors(report.get("loop_closure"), gt_of(bag))
    return row


def map_row(flight: str, variant: str, report: dict[str, Any], child: dict[str, Any]) -> dict:
    """The figures of one ``luojia map`` run that the tables show."""
    deg = report.get("degeneracy", {})
    return {
        "flight": flight,
        "method": variant,
        "scans": report["scans"],
        "scans_per_s": report["scans_per_s"],
        "p95_ms": report["timings_ms"]["total"]["p95"],
        "median_ms": report["timings_ms"]["total"]["median"],
        "peak_mb": child["peak_mb"],
        "rss_mb": child["rss_mb"],
        "load_before": child["load_before"],
        "load_after": child["load_after"],
        "map_local_points": report.get("map", {}).get("local_points"),
        "map_archived_points": report.get("map", {}).get("archived_points"),
        "map_points": report.get("map_points"),
        "degenerate_scans": deg.get("degenerate_scans"),
        "carried_scans": deg.get("carried_scans"),
        "stretches": len(deg.get("stretches", [])),
        **loop_row(report.get("loop_closure")),
        "final_pass_s": (report.get("cleaning") or {}).get("final_pass_s"),
    }


def loop_row(loop: dict[str, Any] | None) -> dict[str, Any]:
    """The loop closure's figures of a run (None where it was off)."""
    if not loop or not loop.get("enabled"):
        return {"closures": None}
    accepted = [c for c in loop.get("closures", []) if c.get("accepted")]
    return {
        "closures": len(accepted),
        "closures_rejected": loop.get("rejected"),
        "submaps": loop.get("submaps"),
        "max_correction_m": loop.get("max_correction_m"),
        "optimisation_s": loop.get("optimisation_s"),
        "search_s": loop.get("search_s"),
        "submap_mb": loop.get("submap_mb"),
    }


def score(trajectory: Path, gt: Path) -> dict[str, float]:
    """ATE after SE(3) alignment and RPE, as ``luojia evaluate`` (evo's APE -a) computes them."""
    from luojia_map.evaluation.single import evaluate_files

    s = evaluate_files(trajectory, gt)
    return {"ate_m": float(s["ate_rmse_m"]), "path_m": float(s["path_length_m"])}


def closure_errors(loop: dict[str, Any] | None, gt: Path) -> list[dict[str, float]]:
    """Each accepted closure's relative pose (query in match) against the ground truth's at
    the same two times: translation error (m) and rotation error (deg). Issue 13 calls a
    closure wrong beyond 0.3 m or 3 degrees."""
    from luojia_map.geometry import quat_to_matrix

    if not loop or not loop.get("enabled"):
        return []
    ref = np.loadtxt(gt, ndmin=2)
    rows = []
    for c in loop.get("closures", []):
        if not c.get("accepted") or c.get("relative_pose") is None:
            continue
        q, m = nearest(ref[:, 0], np.array([c["t_query"], c["t_match"]]))
        R_m, R_q = quat_to_matrix(ref[m, 4:8]), quat_to_matrix(ref[q, 4:8])
        t_true = R_m.T @ (ref[q, 1:4] - ref[m, 1:4])
        est = np.asarray(c["relative_pose"], float)
        R_err = quat_to_matrix(est[3:7]).T @ (R_m.T @ R_q)
        angle = np.degrees(np.arccos(np.clip((np.trace(R_err) - 1) / 2, -1.0, 1.0)))
        rows.append(
            {
                "t_query": c["t_query"],
                "t_match": c["t_match"],
                "translation_err_m": float(np.linalg.norm(est[:3] - t_true)),
                "rotation_err_deg": float(angle),
            }
        )
    return rows


# ---------------------------------------------------------------------------------------------
# coverage of the stretches


def nearest(stamps: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Index of the stamp nearest each time (``stamps`` sorted)."""
    hi = np.clip(np.searchsorted(stamps, t), 1, len(stamps) - 1)
    lo = hi - 1
    return np.where(np.abs(stamps[hi] - t) < np.abs(stamps[lo] - t), hi, lo)


def stretch_coverage(traj: Path, gt: Path, stretches: list[dict]) -> list[dict[str, Any]]:
    """Each stretch's true drift along its direction against its reported 3·std_m.

    The drift is the relative-pose error from the estimate's pose before the stretch (the last
    one stamped before t_start) to its pose at t_end, expressed in the estimate's world (where
    the direction is given): e = (pₑ₁ − pₑ₀) − Rₑ₀R_g₀ᵀ(p_g₁ − p_g₀). It does not depend on how
    the two worlds are aligned, and counts only what went wrong during the stretch. Ground
    truth poses are matched to the estimate's by nearest stamp.
    """
    from luojia_map.geometry import quat_to_matrix

    est, ref = np.loadtxt(traj, ndmin=2), np.loadtxt(gt, ndmin=2)
    rows = []
    for s in stretches:
        i0 = max(int(np.searchsorted(est[:, 0], s["t_start"], side="left")) - 1, 0)
        i1 = int(nearest(est[:, 0], np.array([s["t_end"]]))[0])
        g0, g1 = nearest(ref[:, 0], est[[i0, i1], 0])
        R_e0 = quat_to_matrix(est[i0, 4:8])
        R_g0 = quat_to_matrix(ref[g0, 4:8])
        d_true = R_e0 @ R_g0.T @ (ref[g1, 1:4] - ref[g0, 1:4])
        err = (est[i1, 1:4] - est[i0, 1:4]) - d_true
        u = np.asarray(s["direction"], float)
        along = float(err @ u / np.linalg.norm(u))
        rows.append(
            {
                "t_start": s["t_start"],
                "t_end": s["t_end"],
                "length_m": s["length_m"],
                "std_m": s["std_m"],
                "drift_m": along,
                "drift_3d_m": float(np.linalg.norm(err)),
                "covered": abs(along) <= 3.0 * s["std_m"],
            }
        )
    return rows


# ---------------------------------------------------------------------------------------------
# the peers, through luojia eval in their own environment


def manifest_text(data: Path, flights: list[str]) -> str:
    lines = ['[suite]\nname = "mine-degeneracy"\nrpe_delta_m = 1.0\n']
    for f in flights:
        bag = bag_of(data, f)
        lines.append(
            f'[[sequence]]\nname = "{f.replace("/", "-")}"\npath = "{bag}"\n'
            f'ground_truth = "{gt_of(bag)}"\ngt_format = "tum"\n'
            'lidar_topic = "/livox/lidar"\nimu_topic = "/livox/imu"\n'
        )
    return "\n".join(lines)


def run_peers(args: argparse.Namespace) -> list[dict[str, Any]]:
    """``luojia eval`` of the peers in ``--peers-python``'s environment into
    ``out/peers/<--peers-eval>`` (kept cells are resumed: a re-run only collects them)."""
    flights = args.flights
    folder = args.out / "peers" / args.peers_eval
    folder.mkdir(parents=True, exist_ok=True)
    manifest = folder / "mine.toml"
    manifest.write_text(manifest_text(args.data, flights))
    cmd = [args.peers_python, "-c", "from luojia_cli.main import main; main()", "eval"]
    cmd += [str(manifest), "--methods", ",".join(args.peers), "--out", str(folder)]
    cmd += ["--workers", str(args.workers), "--no-plots", "--resume", "--retry-failed"]
    subprocess.run(cmd, check=False)
    results = json.loads((folder / "results.json").read_text())
    rows = []
    for cell in results["cells"]:
        rows.append(
            {
                "flight": next(f for f in flights if f.replace("/", "-") == cell["sequence"]),
                "method": cell["method"],
                "status": cell["status"],
                "ate_m": cell.get("ate_rmse_m"),
                "scans_per_s": cell.get("scans_per_s"),
                "peak_mb": cell.get("peak_memory_mb"),
                "error": (cell.get("error") or "")[:200],
            }
        )
    return rows


# ---------------------------------------------------------------------------------------------
# subcommands


def accuracy(args: argparse.Namespace) -> dict[str, Any]:
    rows = []
    for flight in args.flights:
        for variant in args.variants:
            t0 = time.perf_counter()
            row = map_flight(args.data, flight, variant, args.out, keep=True)
            rows.append(row)
            print(
                f"{flight:14s} {variant:16s} ATE {row['ate_m']:8.3f} m  "
                f"{row['scans_per_s']:6.1f} scans/s  ({time.perf_counter() - t0:.0f} s)",
                flush=True,
            )
    peers: list[dict[str, Any]] = []
    if args.peers_python:
        peers = run_peers(args)
    result: dict[str, Any] = _merged(args.out / "accuracy.json", {"luojia": rows, "peers": peers})
    result["code"] = code_version()
    _save(args.out / "accuracy.json", result)
    print_accuracy(result)
    return result


def _merged(path: Path, new: dict[str, list[dict[str, Any]]]) -> dict[str, list[dict]]:
    """``new`` over the rows already saved at ``path``: a run of some flights or methods (the
    peers alone, say, beside a luojia run) replaces only its own (flight, method) rows."""
    old = json.loads(path.read_text()) if path.exists() else {}
    merged = {}
    for part, rows in new.items():
        keys = {(r["flight"], r["method"]) for r in rows}
        kept = [r for r in old.get(part, []) if (r["flight"], r["method"]) not in keys]
        merged[part] = kept + rows
    return merged


def cost(args: argparse.Namespace) -> dict[str, Any]:
    runs: dict[str, list[dict[str, Any]]] = {f: [] for f in args.flights}
    for r in range(args.repeats):  # interleaved: load from other jobs falls on every flight
        for flight in args.flights:
            row = map_flight(args.data, flight, args.variant, args.out, keep=False)
            runs[flight].append(row)
            print(
                f"repeat {r + 1} {flight:16s} {row['scans']:5d} scans {row['scans_per_s']:6.1f}/s"
                f" p95 {row['p95_ms']:5.2f} ms peak {row['peak_mb']:6.0f} MB"
                f" load {row['load_before']:.2f}",
                flush=True,
            )
    kiss = {}
    if not args.no_kiss:
        for flight in args.kiss_flights or args.flights:
            stats = run_child(_METHOD_CHILD, ["kiss-icp", str(bag_of(args.data, flight))])
            kiss[flight] = {
                "peak_mb": stats["peak_memory_mb"],
                "scans_per_s": stats["scans_per_s"],
                "load_before": stats["load_before"],
            }
            print(f"kiss-icp {flight:16s} peak {stats['peak_memory_mb']:6.0f} MB", flush=True)
    parts: dict[str, Any] = {}
    if args.parts:
        flight = args.flights[-1]
        for variant in PART_VARIANTS:
            parts[variant] = map_flight(args.data, flight, variant, args.out, keep=False)
            print(f"{variant} {flight}: peak {parts[variant]['peak_mb']:.0f} MB", flush=True)
        parts["imports-only"] = run_child(_IMPORT_CHILD, [])
        parts["flight"] = flight
    result = {
        "runs": runs, "kiss": kiss, "parts": parts, "repeats": args.repeats, "code": code_version(),
        "variant": args.variant,
    }  # fmt: skip
    _save(
        args.out / f"cost-{args.variant}.json"
        if args.variant != "luojia"
        else args.out / "cost.json",
        result,
    )
    print_cost(result)
    return result


def code_version() -> str:
    """The commit the luojia runs used, ``+dirty`` when the library had uncommitted edits."""

    def git(*cmd: str) -> str:
        return subprocess.run(
            ["git", "-C", str(REPO), *cmd], capture_output=True, text=True, check=False
        ).stdout.strip()

    dirty = git("status", "--porcelain", "--", "luojia_map", "cli")
    return git("rev-parse", "--short", "HEAD") + ("+dirty" if dirty else "")


def _save(path: Path, obj: dict[str, Any]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(obj, indent=1))


# ---------------------------------------------------------------------------------------------
# tables


def print_accuracy(result: dict[str, Any]) -> None:
    ate: dict[tuple[str, str], float | None] = {}
    for r in result["luojia"]:
        ate[(r["flight"], r["method"])] = r["ate_m"]
    for r in result["peers"]:
        ate[(r["flight"], r["method"])] = r["ate_m"] if r["status"] == "ok" else None
    flights = list(dict.fromkeys(f for f, _ in ate))
    methods = list(dict.fromkeys(m for _, m in ate))
    peers = [m for m in methods if not m.startswith("luojia")]
    print("\nATE after SE(3) alignment (m); ratio = method's ATE / luojia's")
    print(f"{'flight':14s} " + " ".join(f"{m:>14s}" for m in methods)
          + "".join(f" {m + '/lj':>12s}" for m in peers))  # fmt: skip
    for f in flights:
        lj = ate.get((f, "luojia"))
        cells = [_fmt(ate.get((f, m)), "14.3f") for m in methods]
        ratios = [
            _fmt(None if ate.get((f, m)) is None or not lj else ate[(f, m)] / lj, "12.1f")
            for m in peers
        ]
        print(f"{f:14s} " + " ".join(cells) + "".join(f" {x}" for x in ratios))
    print_closures([r for r in result["luojia"] if r["method"] == "luojia"])
    cov = [(r["flight"], c) for r in result["luojia"] if r["method"] == "luojia"
           for c in r.get("coverage", [])]  # fmt: skip
    if not cov:
        return
    print("\nstretch coverage (luojia): |drift along the direction| <= 3 std_m")
    print(f"{'flight':14s} {'stretches':>9s} {'covered':>8s} {'share':>6s} "
          f"{'max |drift| m':>13s} {'max |drift|/std':>15s}")  # fmt: skip
    for f in flights:
        cs = [c for g, c in cov if g == f]
        if cs:
            _coverage_line(f, cs)
    _coverage_line("all", [c for _, c in cov])
    print(f"\n{'flight':14s} {'t0 (s)':>7s} {'dur s':>6s} {'len m':>6s} {'std m':>7s} "
          f"{'drift m':>8s} {'|d|/std':>7s}  covered")  # fmt: skip
    t_first = {f: min(c["t_start"] for g, c in cov if g == f) for f in flights
               if any(g == f for g, _ in cov)}  # fmt: skip
    for f, c in cov:
        print(
            f"{f:14s} {c['t_start'] - t_first[f] + 0:7.1f} {c['t_end'] - c['t_start']:6.1f} "
            f"{c['length_m']:6.1f} {c['std_m']:7.3f} {c['drift_m']:8.3f} "
            f"{abs(c['drift_m']) / max(c['std_m'], 1e-9):7.2f}  {'yes' if c['covered'] else 'NO'}"
        )


def print_closures(rows: list[dict[str, Any]]) -> None:
    """With and without closures (trajectory.tum against the filter's odometry.tum), and
    whether any accepted closure is wrong (beyond 0.3 m or 3 degrees of the ground truth)."""
    if not any(r.get("closures") is not None for r in rows):
        return
    print("\nloop closure: ATE (m) with / without closures (the filter's odometry.tum)")
    print(f"{'flight':14s} {'with':>7s} {'without':>8s} {'ratio':>6s} {'closures':>8s} "
          f"{'wrong':>5s} {'worst m':>7s} {'worst deg':>9s} {'max corr m':>10s} "
          f"{'graph s':>7s} {'submap MB':>9s}")  # fmt: skip
    for r in rows:
        errs = r.get("closure_errors") or []
        wrong = sum(e["translation_err_m"] > 0.3 or e["rotation_err_deg"] > 3 for e in errs)
        worst_m = max((e["translation_err_m"] for e in errs), default=None)
        worst_deg = max((e["rotation_err_deg"] for e in errs), default=None)
        without = r.get("ate_filter_m")
        print(
            f"{r['flight']:14s} {r['ate_m']:7.3f} {_fmt(without, '8.3f')} "
            f"{_fmt(r['ate_m'] / without if without else None, '6.2f')} "
            f"{_fmt(r.get('closures'), '8d')} {wrong:5d} {_fmt(worst_m, '7.3f')} "
            f"{_fmt(worst_deg, '9.2f')} {_fmt(r.get('max_correction_m'), '10.2f')} "
            f"{_fmt(r.get('optimisation_s'), '7.2f')} {_fmt(r.get('submap_mb'), '9.1f')}"
        )


def _coverage_line(name: str, cs: list[dict[str, Any]]) -> None:
    n, k = len(cs), sum(c["covered"] for c in cs)
    worst = max(abs(c["drift_m"]) for c in cs)
    ratio = max(abs(c["drift_m"]) / max(c["std_m"], 1e-9) for c in cs)
    print(f"{name:14s} {n:9d} {k:8d} {100 * k / n:5.0f}% {worst:13.3f} {ratio:15.2f}")


def _fmt(v: float | None, spec: str) -> str:
    width = int(spec.split(".")[0].rstrip("dfs"))
    return f"{v:{spec}}" if v is not None else f"{'-':>{width}s}"


def print_cost(result: dict[str, Any]) -> None:
    runs, kiss = result["runs"], result["kiss"]
    print(f"\ncost of `luojia map` ({result.get('variant', 'luojia')}), medians of "
          f"{result['repeats']} interleaved repeats")  # fmt: skip
    print(f"{'flight':16s} {'scans':>6s} {'scans/s':>8s} {'[min-max]':>13s} {'p95 ms':>7s} "
          f"{'peak MB':>8s} {'kiss MB':>8s} {'mem/kiss':>8s} {'load':>10s}")  # fmt: skip
    med = {}
    for f, rs in runs.items():
        sps = [r["scans_per_s"] for r in rs]
        med[f] = float(np.median(sps))
        peak = float(np.median([r["peak_mb"] for r in rs]))
        k = kiss.get(f, {}).get("peak_mb")
        loads = [r["load_before"] for r in rs]
        print(
            f"{f:16s} {rs[0]['scans']:6d} {med[f]:8.1f} {min(sps):6.1f}-{max(sps):6.1f} "
            f"{float(np.median([r['p95_ms'] for r in rs])):7.2f} {peak:8.0f} "
            f"{_fmt(k, '8.0f')} {_fmt(peak / k if k else None, '8.2f')} "
            f"{min(loads):4.2f}-{max(loads):4.2f}"
        )
    first = next(iter(med))
    for f in list(med)[1:]:
        print(f"{f} / {first} scans/s: {med[f] / med[first]:.2f}")
    parts = result.get("parts") or {}
    if parts:
        print(f"\npeak memory by part on {parts['flight']} (MB)")
        for name, p in parts.items():
            if isinstance(p, dict):
                print(f"  {name:20s} {p['peak_mb']:7.0f}")
    print("\nresident memory over the run (MB at 25/50/75/100 % of the run, first repeat)")
    for f, rs in runs.items():
        rss = np.array(rs[0]["rss_mb"]) if rs[0]["rss_mb"] else np.zeros((1, 2))
        at = [rss[min(int(q * (len(rss) - 1)), len(rss) - 1), 1] for q in (0.25, 0.5, 0.75, 1.0)]
        print(f"  {f:16s} " + " ".join(f"{a:7.0f}" for a in at))


def report(args: argparse.Namespace) -> None:
    for path in [args.out / "accuracy.json"] + sorted(args.out.glob("cost*.json")):
        if path.exists():
            printer = print_accuracy if path.name == "accuracy.json" else print_cost
            printer(json.loads(path.read_text()))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=Path("/work/data"), help="where the bags are")
    ap.add_argument("--out", type=Path, default=REPO / "benchmarks" / "results" / "degeneracy")
    sub = ap.add_subparsers(dest="command", required=True)
    acc = sub.add_parser("accuracy", help="ATE of luojia (guard on/off) and peers, coverage")
    acc.add_argument("--flights", nargs="+", default=list(MINE_FLIGHTS))
    acc.add_argument("--variants", nargs="*", default=["luojia", "luojia-noguard"],
                     choices=list(VARIANTS), help="none: the peers only")  # fmt: skip
    acc.add_argument("--peers-python", help="python of an environment with the peers and luojia")
    acc.add_argument("--peers", nargs="+", default=list(PEERS))
    acc.add_argument("--workers", type=int, default=1, help="peer cells at the same time")
    acc.add_argument("--peers-eval", default="eval",
                     help="eval folder under OUT/peers, one per concurrent run")  # fmt: skip
    cst = sub.add_parser("cost", help="scans/s, p95, peak memory against flight length")
    cst.add_argument("--flights", nargs="+", default=list(COST_FLIGHTS),
                     help="the first is the reference of the scans/s ratios")  # fmt: skip
    cst.add_argument("--repeats", type=int, default=3)
    cst.add_argument("--variant", default="luojia", choices=list(VARIANTS),
                     help="what is timed (luojia-odometry: no loops, no survey)")  # fmt: skip
    cst.add_argument("--no-kiss", action="store_true", help="skip KISS-ICP's peak memory")
    cst.add_argument("--kiss-flights", nargs="+", help="KISS-ICP on these (default: --flights)")
    cst.add_argument("--parts", action="store_true",
                     help="memory without occupancy / overview on the last flight")  # fmt: skip
    sub.add_parser("report", help="print the tables of the saved results")
    args = ap.parse_args(argv)
    {"accuracy": accuracy, "cost": cost, "report": report}[args.command](args)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
