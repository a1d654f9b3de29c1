"""Benchmark `luojia map` (and optionally KISS-ICP) on simulated MID-360 flights.

For each scene × profile it writes the simulator's ROS1 bag once (cached), then runs the
whole mapping pipeline *from the bag* (decoding included) in a fresh subprocess, so the peak
memory (VmHWM of that process) and the speed are those a user sees. Prints ATE (translation
RMSE after SE(3) Umeyama alignment, as evo's APE -a), RPE (translation % and deg/m over 1 m
of path, as ``luojia eval`` and evo_rpe), drift % (relative-pose translation error over 5 m
of path), the unaligned end-point error as % of path, scans/s, real-time
factor and peak memory, with --kiss the ratios to KISS-ICP; then, per sequence, the
estimator's per-stage medians (ms per scan, p95 of the total), the occupancy grid's time on
its thread and what is left of the wall time per scan (reading, decoding, output files).

    .venv/bin/python benchmarks/bench_map.py --duration 30 [--scenes lab corridor]
        [--profiles gentle aggressive] [--set map.voxel=0.3] [--kiss] [--repeats 3]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

_CHILD = r"""
import json, sys, time
from luojia_map.config import MapConfig
from luojia_map.pipeline import run_mapping
bag, out, overrides = sys.argv[1], sys.argv[2], json.loads(sys.argv[3])
cfg = MapConfig().with_overrides(overrides)
res = run_mapping(bag, out, cfg, force=True)
from luojia_map.evaluation.methods import peak_memory_mb
hwm = peak_memory_mb()
print(json.dumps({"report": res.report.to_dict(), "peak_mb": hwm}))
"""

_KISS_CHILD = r"""
import json, sys, time
import numpy as np
from luojia_map.io import open_recording
from luojia_map.types import LidarScan
from kiss_icp.config import load_config
from kiss_icp.kiss_icp import KissICP
bag = sys.argv[1]
cfg = load_config(None)
cfg.data.max_range = 40.0
cfg.data.min_range = 0.3
cfg.data.deskew = True
cfg.mapping.voxel_size = 0.4
icp = KissICP(cfg)
T_LI = np.eye(4); T_LI[:3, 3] = [-0.011, -0.02329, 0.04412]
stamps, poses = [], []
t0 = time.perf_counter()
with open_recording(bag) as rec:
    for m in rec.messages():
        if not isinstance(m, LidarScan):
            continue
        pts = np.asarray(m.points, dtype=np.float64)
        ok = np.linalg.norm(pts, axis=1) > 0.3
        if ok.sum() < 100:
            continue
        icp.register_frame(pts[ok], np.asarray(m.offsets, dtype=np.float64)[ok])
        stamps.append(m.t_end)
        poses.append(icp.last_pose @ np.linalg.inv(T_LI))  # LiDAR pose -> IMU body pose
wall = time.perf_counter() - t0
from luojia_map.evaluation.methods import peak_memory_mb
hwm = peak_memory_mb()
P = np.array(poses)
first = np.linalg.inv(P[0])
P = first[None] @ P  # IMU body trajectory starting at the identity, like the GT
from luojia_map.geometry import matrix_to_quat
print(json.dumps({"stamps": stamps, "positions": P[:, :3, 3].tolist(),
                  "quats": matrix_to_quat(P[:, :3, :3]).tolist(), "wall": wall,
                  "peak_mb": hwm}))
"""


def ensure_bag(scene: str, profile: str, duration: float, cache: Path, seed: int = 0) -> Path:
    from luojia_map.sim import simulate_to_file

    bag = cache / f"{scene}_{profile}_{int(duration)}s_s{seed}.bag"
    if not bag.exists():
        simulate_to_file(scene, bag, profile, duration, seed, force=True)
    return bag


def load_tum(path: Path) -> np.ndarray:
    return np.loadtxt(path, ndmin=2)


def _poses(xyz: np.ndarray, quat: np.ndarray) -> np.ndarray:
    from luojia_map.geometry import make_pose, quat_to_matrix

    return make_pose(quat_to_matrix(quat), xyz)


def metrics(stamps: np.ndarray, tum_est: np.ndarray, gt_tum: np.ndarray) -> dict:
    """ATE and RPE (1 m) as ``luojia eval`` and evo compute them, drift % (5 m segments),
    end error % (unaligned). ``tum_est`` rows are x y z qx qy qz qw at ``stamps``.

    The drift is the translation error of relative poses (Gᵢ⁻¹Gⱼ)⁻¹(Eᵢ⁻¹Eⱼ) over pairs 5 m
    of travelled path apart from every pose (overlapping, unlike evo's consecutive pairs),
    divided by that distance (KITTI-style, shorter segments because the flights are 30-60 m):
    it does not depend on the world frame, so a tilt of the rest initialisation (an
    accelerometer bias looks like gravity at rest) does not count.
    """
    from luojia_map.evaluation.metrics import evaluate
    from luojia_map.geometry import invert_pose
    from luojia_map.types import Trajectory

    est = tum_est[:, :3]
    ref = Trajectory(gt_tum[:, 0], gt_tum[:, 1:4], gt_tum[:, 4:8])
    res = evaluate(ref, Trajectory(np.asarray(stamps, float), est, tum_est[:, 3:7]))
    idx = np.clip(np.searchsorted(gt_tum[:, 0], stamps - 1e-7), 0, len(gt_tum) - 1)
    gt = gt_tum[idx, 1:4]
    seg = np.linalg.norm(np.diff(gt, axis=0), axis=1)
    path = float(seg.sum())
    end = float(np.linalg.norm(est[-1] - gt[-1]))
    G = _poses(gt, gt_tum[idx, 4:8])
    E = _poses(est, tum_est[:, 3:7])
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    j = np.searchsorted(cum, cum + min(5.0, path / 4))
    ok = j < len(cum)
    i, j = np.flatnonzero(ok), j[ok]
    drift = float("nan")
    if len(i):
        err = invert_pose(invert_pose(G[i]) @ G[j]) @ (invert_pose(E[i]) @ E[j])
        drift = float(100 * np.mean(np.linalg.norm(err[:, :3, 3], axis=1) / (cum[j] - cum[i])))
    return {
        "ate_cm": 100 * res.ate.rmse,
        "rpe_pct": res.rpe.trans_pct,
        "rpe_deg_per_m": res.rpe.rot_deg_per_m,
        "drift_pct": drift,
        "end_pct": 100 * end / path if path > 0 else float("nan"),
        "path_m": path,
    }


def _run_child(code: str, *args: str) -> dict:
    """Run ``code`` in a fresh interpreter (its own peak memory); its last line is JSON."""
    proc = subprocess.run(
        [sys.executable, "-c", code, *args], capture_output=True, text=True, cwd=REPO, check=False
    )
    if proc.returncode != 0:
        raise RuntimeError(proc.stderr[-2000:])
    return json.loads(proc.stdout.strip().splitlines()[-1])


def run_luojia(bag: Path, overrides: dict) -> dict:
    with tempfile.TemporaryDirectory(prefix="bench_map_") as tmp:
        out = Path(tmp) / "out"
        child = _run_child(_CHILD, str(bag), str(out), json.dumps(overrides))
        tum = load_tum(out / "trajectory.tum")
    rep = child["report"]
    gt = load_tum(bag.with_name(bag.name.replace(".bag", ".gt.tum")))
    m = metrics(tum[:, 0], tum[:, 1:], gt)
    m.update(
        scans_per_s=rep["scans_per_s"],
        rtf=rep["realtime_factor"],
        peak_mb=child["peak_mb"],
        update_ms=rep["timings_ms"]["update"]["median"],
        total_ms=rep["timings_ms"]["total"]["median"],
        stages_ms={k: v["median"] for k, v in rep["timings_ms"].items()},
        total_p95_ms=rep["timings_ms"]["total"]["p95"],
        occupancy_ms=1000
        * rep.get("exploration", {}).get("occupancy_time_s", 0.0)
        / max(rep["scans"], 1),
        wall_ms=1000 * rep["wall_s"] / max(rep["scans"], 1),
        scans=rep["scans"],
        warnings=len(rep["warnings"]),
    )
    return m


def run_kiss(bag: Path) -> dict:
    child = _run_child(_KISS_CHILD, str(bag))
    gt = load_tum(bag.with_name(bag.name.replace(".bag", ".gt.tum")))
    est = np.hstack([np.array(child["positions"]), np.array(child["quats"])])
    m = metrics(np.array(child["stamps"]), est, gt)
    n = len(child["stamps"])
    dur = child["stamps"][-1] - child["stamps"][0] if n > 1 else 0.0
    m.update(scans_per_s=n / child["wall"], rtf=dur / child["wall"], peak_mb=child["peak_mb"])
    return m


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", nargs="+", default=["lab", "corridor", "cave"])
    ap.add_argument("--profiles", nargs="+", default=["gentle", "aggressive"])
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--cache", type=Path, default=Path(tempfile.gettempdir()) / "luojia_bench")
    ap.add_argument("--set", action="append", default=[], help="config override key=value")
    ap.add_argument("--kiss", action="store_true", help="also run KISS-ICP (python API)")
    ap.add_argument("--json", type=Path, help="write all results here")
    ap.add_argument(
        "--repeats", type=int, default=1,
        help="runs per method, interleaved: scans/s, RTF and per-scan times are medians",
    )  # fmt: skip
    args = ap.parse_args(argv)
    overrides = {}
    for kv in args.set:
        k, v = kv.split("=", 1)
        overrides[k] = json.loads(v)
    args.cache.mkdir(parents=True, exist_ok=True)
    rows = []
    head = (
        f"{'sequence':24s} {'method':8s} {'ATE cm':>7s} {'RPE%':>6s} {'RPE°/m':>7s} "
        f"{'drift%':>7s} {'end%':>7s} "
        f"{'scans/s':>8s} {'RTF':>6s} {'peak MB':>8s}"
    )
    print(head)
    for scene in args.scenes:
        for profile in args.profiles:
            bag = ensure_bag(scene, profile, args.duration, args.cache, args.seed)
            name = f"{scene}/{profile}/{int(args.duration)}s"
            methods = [("luojia", lambda b=bag: run_luojia(b, overrides))]
            if args.kiss:
                methods.append(("kiss-icp", lambda b=bag: run_kiss(b)))
            runs: dict[str, list[dict]] = {meth: [] for meth, _ in methods}
            for _ in range(max(1, args.repeats)):  # interleaved: drifts hit both alike
                for meth, fn in methods:
                    try:
                        runs[meth].append(fn())
                    except Exception as exc:  # a failing peer must not stop the table
                        print(f"{name:24s} {meth:8s} failed: {exc}")
            for meth, _ in methods:
                if not runs[meth]:
                    continue
                m = _median_run(runs[meth])
                rows.append({"sequence": name, "method": meth, **m})
                print(
                    f"{name:24s} {meth:8s} {m['ate_cm']:7.2f} {m['rpe_pct']:6.2f} "
                    f"{m['rpe_deg_per_m']:7.3f} {m['drift_pct']:7.3f} "
                    f"{m['end_pct']:7.3f} {m['scans_per_s']:8.1f} {m['rtf']:6.1f} "
                    f"{m['peak_mb']:8.0f}",
                    flush=True,
                )
    _print_ratios(rows)
    _print_stages([r for r in rows if r["method"] == "luojia"])
    if args.json:
        args.json.write_text(json.dumps(rows, indent=2))
    return 0


def _median_run(runs: list[dict]) -> dict:
    """One row from repeated runs: the run of median speed, with the median of every timing
    and the largest peak memory (accuracy is the same in every run: the runs are
    deterministic)."""
    order = sorted(runs, key=lambda r: r["scans_per_s"])
    m = dict(order[len(order) // 2])
    for key in ("scans_per_s", "rtf", "wall_ms", "occupancy_ms", "total_p95_ms"):
        if key in m:
            m[key] = float(np.median([r[key] for r in runs]))
    if "stages_ms" in m:
        m["stages_ms"] = {
            k: float(np.median([r["stages_ms"][k] for r in runs])) for k in m["stages_ms"]
        }
    m["peak_mb"] = max(r["peak_mb"] for r in runs)
    m["repeats"] = len(runs)
    m["scans_per_s_range"] = [min(r["scans_per_s"] for r in runs), order[-1]["scans_per_s"]]
    return m


def _print_ratios(rows: list[dict]) -> None:
    """KISS-ICP ÷ luojia per sequence: ATE and drift (> 1: luojia more accurate), and
    luojia ÷ KISS-ICP scans/s (> 1: luojia faster) and peak memory."""
    by = {(r["sequence"], r["method"]): r for r in rows}
    pairs = [(s, by[(s, "luojia")], by[(s, "kiss-icp")]) for s, m in by if m == "luojia"
             and (s, "kiss-icp") in by]  # fmt: skip
    if not pairs:
        return
    print(
        f"\n{'ratios':24s} {'ATE k/l':>8s} {'RPE k/l':>8s} {'drift k/l':>9s} "
        f"{'speed l/k':>9s} {'mem l/k':>8s}"
    )
    for name, lj, kc in pairs:
        print(
            f"{name:24s} {kc['ate_cm'] / lj['ate_cm']:8.1f} {kc['rpe_pct'] / lj['rpe_pct']:8.1f} "
            f"{kc['drift_pct'] / lj['drift_pct']:9.1f} "
            f"{lj['scans_per_s'] / kc['scans_per_s']:9.2f} {lj['peak_mb'] / kc['peak_mb']:8.2f}"
        )


def _print_stages(rows: list[dict]) -> None:
    """Per-stage medians (ms/scan) of the luojia runs; "other" = wall - estimator.

    The occupancy grid runs on the pipeline's background thread, overlapping the estimator,
    so its time is shown but not subtracted: "other" is what the estimator's stages do not
    explain (reading, decoding, waiting for the grid thread, output files).
    """
    if not rows:
        return
    stages = list(rows[0]["stages_ms"])
    print(
        f"\n{'luojia ms/scan':24s} "
        + " ".join(f"{k[:9]:>9s}" for k in stages)
        + f" {'total p95':>9s} {'occupancy':>9s} {'other':>9s} {'wall':>9s}"
    )
    for r in rows:
        other = r["wall_ms"] - r["stages_ms"]["total"]
        print(
            f"{r['sequence']:24s} "
            + " ".join(f"{r['stages_ms'][k]:9.2f}" for k in stages)
            + f" {r['total_p95_ms']:9.2f} {r['occupancy_ms']:9.2f} {other:9.2f}"
            f" {r['wall_ms']:9.2f}"
        )
    print(
        "(stages and total: medians; occupancy: mean insert_scan time on the grid thread, "
        "overlapping the estimator; other: mean wall per scan minus the median total — "
        "reading, decoding, waiting for the grid thread, output files)"
    )


if __name__ == "__main__":
    raise SystemExit(main())
