"""Occupancy build cost against the mapping it rides on (issue 4: at most +50 % at 0.1 m).

Two measurements on the simulator's lab (gentle flight, 20k-point MID-360 scans):

1. **with the estimator**: ``run_odometry`` over the simulated messages with a timing
   wrapper as its ``grid_builder``; the ratio is the time spent in ``insert_scan`` over the
   rest of the mapping wall time (so the same poses and deskewed points feed the grid);
2. **from ground truth**: the same scans transformed with the true poses, grid only, to get
   ms per scan and cell updates per second without the estimator around it.

The whole-pipeline A/B runs the grid (its compiled ray caster releases the GIL) inline and
on the pipeline's background thread.

Times are wall clock (``perf_counter``) and CPU (``process_time``); the machine may be shared,
so CPU time is the steadier figure. Usage: ``python benchmarks/bench_grid.py [duration_s]``.
"""

from __future__ import annotations

import sys
import time

import numpy as np

from luojia_map.grid.exploration import TimedOccupancy, exploration_stats, get_occupancy_builder
from luojia_map.grid.occupancy import OccupancyGrid
from luojia_map.sim import simulate

MAX_RANGE = 40.0  # m, the config's occupancy.max_range


class TimedGrid(TimedOccupancy):
    """TimedOccupancy that also keeps each scan's wall time."""

    def __init__(self, grid: OccupancyGrid) -> None:
        super().__init__(grid)
        self.per_scan_ms: list[float] = []

    @property
    def wall(self) -> float:
        return self.seconds

    @property
    def cpu(self) -> float:
        return self.cpu_seconds

    def insert_scan(self, origin: np.ndarray, points: np.ndarray) -> None:
        w = time.perf_counter()
        super().insert_scan(origin, points)
        self.per_scan_ms.append(1e3 * (time.perf_counter() - w))


def with_estimator(duration: float, resolution: float) -> dict:
    from luojia_map.pipeline import MessageStream, run_odometry

    sim = simulate("lab", "gentle", duration, 0)
    msgs = list(sim.messages())  # simulate up front: its ray casting is not mapping time
    timed = TimedGrid(OccupancyGrid(resolution, max_range=MAX_RANGE))
    w, c = time.perf_counter(), time.process_time()
    res = run_odometry(MessageStream.of(msgs), grid_builder=timed)
    wall, cpu = time.perf_counter() - w, time.process_time() - c
    return {
        "scans": res.odometry.scans,
        "mapping_wall_s": wall - timed.wall,
        "mapping_cpu_s": cpu - timed.cpu,
        "grid_wall_s": timed.wall,
        "grid_cpu_s": timed.cpu,
        "ratio_wall": timed.wall / (wall - timed.wall),
        "ratio_cpu": timed.cpu / (cpu - timed.cpu),
        "grid_ms_per_scan_median": float(np.median(timed.per_scan_ms)),
        "stats": exploration_stats(timed.grid, res.odometry.duration_s, wall),
    }


def pipeline_modes(duration: float, repeats: int = 3) -> dict[str, list[float]]:
    """Wall time of ``run_odometry`` with no grid, the grid inline, and the grid on the
    pipeline's background thread (what ``luojia map`` does), interleaved, ``repeats`` each."""
    from luojia_map.config import MapConfig
    from luojia_map.pipeline import BackgroundBuilder, MessageStream, run_odometry

    msgs = list(simulate("lab", "gentle", duration, 0).messages())
    modes = ["none", "inline", "background"]
    walls: dict[str, list[float]] = {mode: [] for mode in modes}
    for _ in range(repeats):
        for mode, times in walls.items():
            cfg = MapConfig()
            builder = None
            if mode != "none":
                builder = get_occupancy_builder(cfg.occupancy)  # as luojia map builds it
                if mode == "background":
                    builder = BackgroundBuilder(builder, cfg.occupancy.queue_depth)
            w = time.perf_counter()
            run_odometry(MessageStream.of(msgs), cfg, grid_builder=builder)
            if isinstance(builder, BackgroundBuilder):
                builder.close()
            times.append(time.perf_counter() - w)
    return walls


def from_ground_truth(duration: float, resolution: float) -> dict:
    sim = simulate("lab", "gentle", duration, 0)
    scans = list(sim.world_scans())
    timed = TimedGrid(OccupancyGrid(resolution, max_range=MAX_RANGE))
    for origin, pts in scans:
        timed.insert_scan(origin, pts)
    g = timed.grid
    return {
        "scans": len(scans),
        "points_per_scan": float(np.mean([len(p) for _, p in scans])),
        "ms_per_scan_wall": 1e3 * timed.wall / len(scans),
        "ms_per_scan_cpu": 1e3 * timed.cpu / len(scans),
        "ms_per_scan_median_wall": float(np.median(timed.per_scan_ms)),
        "cell_updates_per_s_cpu": g.num_updates / timed.cpu,
        "points_per_s_cpu": g.num_points / timed.cpu,
        "known_cells": g.num_known,
        "stats": exploration_stats(g, duration, timed.cpu),
    }


def main(argv: list[str]) -> int:
    duration = float(argv[0]) if argv else 20.0
    for res in (0.1, 0.2):
        gt = from_ground_truth(duration, res)
        print(f"-- ground-truth poses, lab gentle {duration:g} s, resolution {res} m")
        print(
            f"scans {gt['scans']}, {gt['points_per_scan']:.0f} points/scan: "
            f"{gt['ms_per_scan_cpu']:.1f} ms/scan CPU ({gt['ms_per_scan_wall']:.1f} wall, "
            f"median {gt['ms_per_scan_median_wall']:.1f}); "
            f"{gt['cell_updates_per_s_cpu'] / 1e6:.2f} M cell updates/s, "
            f"{gt['points_per_s_cpu'] / 1e6:.2f} M points/s; known cells {gt['known_cells']}"
        )
        s = gt["stats"]
        print(
            f"explored {s['explored_volume_m3']:.1f} m³, bbox {s['bbox_volume_m3']:.1f} m³ "
            f"({' × '.join(f'{v:.2f}' for v in s['bbox_size_m'])} m), "
            f"occupied {s['occupied_cells']}, free {s['free_cells']}"
        )
    est = with_estimator(duration, 0.1)
    print(f"-- with the estimator (run_odometry), lab gentle {duration:g} s, 0.1 m")
    print(
        f"scans {est['scans']}: mapping {est['mapping_wall_s']:.2f} s wall / "
        f"{est['mapping_cpu_s']:.2f} s CPU, occupancy {est['grid_wall_s']:.2f} s wall / "
        f"{est['grid_cpu_s']:.2f} s CPU (median {est['grid_ms_per_scan_median']:.1f} ms/scan)"
    )
    print(
        f"occupancy adds {100 * est['ratio_wall']:.1f} % (wall) / "
        f"{100 * est['ratio_cpu']:.1f} % (CPU) to the mapping time (target <= 50 %)"
    )
    walls = pipeline_modes(duration)
    base = float(np.median(walls["none"]))
    print(f"-- whole run_odometry wall, median of {len(walls['none'])} interleaved repeats")
    for mode, times in walls.items():
        med = float(np.median(times))
        print(f"{mode:>20}: {med:.2f} s ({100 * (med / base - 1):+.1f} % against no grid)")
    s = est["stats"]
    print(
        f"explored {s['explored_volume_m3']:.1f} m³ in {s['flight_time_s']:.1f} s of flight "
        f"= {s['efficiency_flight_m3_per_s']:.2f} m³/s; bbox {s['bbox_volume_m3']:.1f} m³ / "
        f"{s['processing_time_s']:.1f} s processing = {s['efficiency_build_m3_per_s']:.2f} m³/s"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
