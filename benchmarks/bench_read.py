"""Read benchmark: points decoded per second, our reader against plain rosbags deserialization.

    .venv/bin/python benchmarks/bench_read.py [--duration 20] [--points 20000] [--repeats 5]

Generates a MID-360-like recording (10 Hz scans of ``--points`` points, 200 Hz IMU) with our
writer, as a ROS1 bag (CustomMsg) and a ROS2 MCAP (PointCloud2, livox xfer 0), then times, on
one core, the full read of each file: ours (``open_recording(...).messages()``: decode, drop
zero points, merge with IMU) against rosbags deserializing every message of the same file
(CustomMsg into per-point objects, which is what rosbags gives you; PointCloud2 with its numpy
``data`` field). Median of the repeats. Target (issue 2): ours ≥ 20 × a MID-360's real-time
rate of 200k points/s, i.e. ≥ 4 million points/s.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

import argparse
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))  # the test helpers

from luojia_map.io import open_recording, write_recording
from luojia_map.io.msgdefs import ros1_store, ros2_store
from luojia_map.sensors import MID360_POINT_RATE
from luojia_map.types import LidarScan

from support.io_streams import random_mid360_messages


def ours(path: Path) -> int:
    with open_recording(path) as rec:
        return sum(m.num_points for m in rec.messages() if isinstance(m, LidarScan))


def rosbags_bag(path: Path) -> int:
    from rosbags.rosbag1 import Reader

    store = ros1_store()
    n = 0
    with Reader(path) as r:
        for conn, _, raw in r.messages():
            msg = store.deserialize_ros1(raw, conn.msgtype)
            if hasattr(msg, "points"):
                n += len(msg.points)
    return n


def rosbags_mcap(path: Path) -> int:
    from mcap.reader import make_reader

    store = ros2_store()
    n = 0
    with path.open("rb") as f:
        for schema, _, m in make_reader(f).iter_messages():
            msg = store.deserialize_cdr(m.data, schema.name)
            if hasattr(msg, "point_step"):
                n += msg.width * msg.height
    return n


def timed(fn: Callable[[Path], int], path: Path, repeats: int) -> tuple[float, int]:
    """Median wall time over ``repeats`` full reads, and the points each read returned."""
    times, pts = [], 0
    for _ in range(repeats):
        t = time.perf_counter()
        pts = fn(path)
        times.append(time.perf_counter() - t)
    return statistics.median(times), pts


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=20.0, help="seconds of recording")
    ap.add_argument("--points", type=int, default=20_000, help="points per scan")
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})  # one core
    with tempfile.TemporaryDirectory(prefix="luojia-bench-") as tmp:
        rows = []
        for suffix, baseline in ((".bag", rosbags_bag), (".mcap", rosbags_mcap)):
            path = write_recording(
                Path(tmp) / f"mid360{suffix}",
                random_mid360_messages(args.duration, args.points, seed=0),
            )
            t_ours, n_ours = timed(ours, path, args.repeats)
            t_base, n_base = timed(baseline, path, args.repeats)
            assert n_ours == n_base, (n_ours, n_base)
            rows.append((path.name, path.stat().st_size, n_ours, t_ours, t_base))
    print(
        f"{args.duration:.0f} s MID-360-like recording, {args.points} points/scan, "
        f"median of {args.repeats}, one core"
    )
    print(
        f"{'file':12s} {'MB':>7s} {'points':>10s} {'ours s':>8s} {'ours Mpts/s':>12s} "
        f"{'rosbags s':>10s} {'rosbags Mpts/s':>15s} {'ratio':>7s} {'x real time':>12s}"
    )
    for name, size, n, t_o, t_b in rows:
        print(
            f"{name:12s} {size / 1e6:7.1f} {n:10d} {t_o:8.3f} {n / t_o / 1e6:12.1f} "
            f"{t_b:10.3f} {n / t_b / 1e6:15.2f} {t_b / t_o:7.1f} "
            f"{n / t_o / MID360_POINT_RATE:12.0f}"
        )
    worst = min(n / t_o for _, _, n, t_o, _ in rows)
    verdict = "meets" if worst >= 20 * MID360_POINT_RATE else "MISSES"
    print(
        f"target ≥ {20 * MID360_POINT_RATE / 1e6:.0f} M points/s (20 × real time): {verdict} "
        f"(slowest container {worst / 1e6:.1f} M points/s)"
    )


if __name__ == "__main__":
    main()
