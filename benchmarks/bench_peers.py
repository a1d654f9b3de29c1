"""The README's peer table and speed ratio: the synthetic suite × luojia, its ablation, peers.

One command, equivalent to

    luojia datasets make synthetic --out datasets --duration 30
    luojia eval datasets/synthetic.toml --methods luojia,luojia-lo,kiss-icp[,genz-icp,rko-lio] \\
        --out benchmarks/results/synthetic --workers 2

followed by a speed comparison in this one process: luojia and kiss-icp run in turn on one
sequence, ``--repeats`` times, interleaved so that load from other jobs on the machine falls
on both alike; it prints the median scans/s of each (with the range) and their ratio.

Run ``.venv/bin/python benchmarks/bench_peers.py`` (paths default to this checkout). Peers that are
not installed are left out (and named). ``--resume`` continues an interrupted run,
``--speed-only`` skips the suite. Calls the library directly (no CLI), prints ``results.md``.
"""

from __future__ import annotations

import os

# Same conditions as the eval's cells: one BLAS/OpenMP thread (set before numpy loads).
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

from luojia_map.evaluation.manifest import load_manifest  # noqa: E402
from luojia_map.evaluation.methods import METHODS, resolve_method  # noqa: E402
from luojia_map.evaluation.reporting import results_markdown  # noqa: E402
from luojia_map.evaluation.results import EvalCell  # noqa: E402
from luojia_map.evaluation.runner import EvalOptions, SuiteEvent, run_suite  # noqa: E402
from luojia_map.evaluation.synthetic import make_synthetic  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
CORE = ("luojia", "luojia-lo", "kiss-icp")
OPTIONAL = ("genz-icp", "rko-lio")
SPEED_METHODS = ("luojia", "kiss-icp")


def speed_ratio(manifest: Path, sequence: str, repeats: int) -> str:
    """Median scans/s of luojia and kiss-icp on ``sequence``, interleaved in this process."""
    seq = load_manifest(manifest).sequence(sequence)
    rates: dict[str, list[float]] = {m: [] for m in SPEED_METHODS}
    for _ in range(repeats):
        for name in SPEED_METHODS:
            rates[name].append(float(resolve_method(name).run(seq).stats["scans_per_s"]))
    med = {m: statistics.median(r) for m, r in rates.items()}
    lines = [
        f"speed on {sequence}, one process, {repeats} interleaved repeats "
        "(median [min-max] scans/s):"
    ]
    lines += [f"  {m:<9} {med[m]:6.1f} [{min(r):.1f}-{max(r):.1f}]" for m, r in rates.items()]
    a, b = SPEED_METHODS
    lines.append(f"  {a} / {b}: {med[a] / med[b]:.2f}x")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=REPO / "datasets", help="where the suite lives")
    ap.add_argument("--out", type=Path, default=REPO / "benchmarks" / "results" / "synthetic")
    ap.add_argument("--duration", type=float, default=30.0, help="seconds per sequence")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--methods", default=None, help="comma-separated (default: all available)")
    ap.add_argument("--scenes", default=None, help="comma-separated subset of scenes")
    ap.add_argument("--profiles", default=None, help="comma-separated subset of profiles")
    ap.add_argument("--resume", action="store_true")
    ap.add_argument("--speed-only", action="store_true", help="skip the suite, time only")
    ap.add_argument("--speed-sequence", default="lab-gentle-s0", help="sequence to time on")
    ap.add_argument("--repeats", type=int, default=5, help="timing repeats (0: no timing)")
    args = ap.parse_args(argv)

    if args.methods:
        methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    else:
        methods = list(CORE)
        for name in OPTIONAL:
            ok, why = METHODS[name].available()
            if ok:
                methods.append(name)
            else:
                print(f"skipping {name}: {why}", file=sys.stderr)

    def split(text: str | None) -> tuple[str, ...] | None:
        return tuple(s.strip() for s in text.split(",")) if text else None

    t0 = time.perf_counter()
    manifest = make_synthetic(
        args.data,
        duration=args.duration,
        scenes=split(args.scenes),
        profiles=split(args.profiles),
        progress=lambda d, n, info: print(f"[{d}/{n}] {info['sequence']}: {info['status']}"),
    )
    print(f"suite ready in {time.perf_counter() - t0:.0f} s: {manifest}")

    if not args.speed_only:

        def progress(done: int, total: int, event: SuiteEvent) -> None:
            if isinstance(event, EvalCell):
                sc = event.scores
                shown = f"ATE {sc.ate_rmse_m:.3f} m" if sc else event.status
                print(f"[{done}/{total}] {event.sequence} x {event.method}: {shown}", flush=True)

        opts = EvalOptions(
            methods=methods, workers=args.workers, resume=args.resume, force=not args.resume
        )
        t1 = time.perf_counter()
        results = run_suite(load_manifest(manifest), args.out, opts, progress=progress)
        print(f"evaluated in {time.perf_counter() - t1:.0f} s\n")
        print(results_markdown(results))
    if args.repeats > 0:
        print(speed_ratio(manifest, args.speed_sequence, args.repeats), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
