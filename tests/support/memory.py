"""Peak resident memory of one mapping run, measured in a fresh interpreter per run.

The memory test and ``benchmarks/bench_memory.py`` need a peak-RSS figure that no earlier
run in the same process inflates, so each measurement is a child process whose own VmHWM
is the figure. The child imports this module by its place in ``tests/`` (see
:func:`measure_peak_rss`).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

#: The folder holding the ``support`` package, put on the child's ``sys.path``.
_TESTS_DIR = Path(__file__).resolve().parents[1]


def vm_hwm_mb() -> float:
    """This process's peak resident set (VmHWM) in MiB."""
    from luojia_map.evaluation.methods import peak_memory_mb

    return peak_memory_mb()


def vm_rss_mb() -> float:
    """This process's current resident set (VmRSS) in MiB."""
    from luojia_map.evaluation.methods import process_memory_mb

    return process_memory_mb("VmRSS")


def reset_peak_rss() -> bool:
    """Start this process's VmHWM afresh from its current resident set (Linux ≥ 4.0).

    Returns False where ``/proc/self/clear_refs`` cannot be written (the peak then stays the
    whole process's).
    """
    try:
        with open("/proc/self/clear_refs", "w") as fh:
            fh.write("5")
        return True
    except OSError:
        return False


def memory_child(spec: dict[str, Any]) -> dict[str, Any]:
    """Run one memory measurement in this (fresh) process and return its figures.

    Besides the end-of-run peak, the resident set is sampled every ``trace_every`` scans,
    so a flat curve can be told apart from a slow leak that a peak alone would hide.
    ``spec["config"]`` (a TOML path) replaces the defaults. With ``spec["occupancy"]`` a
    "stream" run also ray-casts its scans into the occupancy grid ``luojia map`` builds
    (unless the configuration turns ``occupancy.enabled`` off), so it holds what ``luojia
    map`` holds; a "file" run is ``luojia map`` and follows the configuration alone.
    """
    from luojia_map.config import MapConfig
    from luojia_map.pipeline import MessageStream, _occupancy_builder, run_mapping, run_odometry
    from luojia_map.sim import simulate

    base = vm_hwm_mb()  # after the imports: the floor every run pays
    t0 = time.perf_counter()
    cfg = MapConfig.from_toml(spec["config"]) if spec.get("config") else MapConfig()
    every = int(spec.get("trace_every", 300))
    trace: list[tuple[int, float]] = []

    def sample(done: int, total: int, info: dict[str, Any]) -> None:
        if done % every == 0:
            trace.append((done, round(vm_rss_mb(), 1)))

    occupancy = None
    if spec["mode"] == "stream":
        if spec.get("occupancy"):
            occupancy = _occupancy_builder(cfg)
        sim = simulate(spec["scene"], spec.get("profile", "gentle"), spec["duration"], 0)
        sim.imu_arrays()  # made (and cached) up front by messages() anyway: its cost apart
        input_mb = vm_hwm_mb()
        # The simulator's one-off IMU arrays (~35 MiB of temporaries for 10 min) are the
        # input's cost, not the pipeline's: the mapping peak starts after them.
        reset = reset_peak_rss()
        res = run_odometry(
            MessageStream.of(sim.messages()), cfg, grid_builder=occupancy, progress=sample
        )
        rep = res.report.to_dict()
        occ = occupancy.grid if occupancy is not None else None
        cells = occ.num_known if occ is not None else None
        blocks = occ._nblocks if occ is not None else None
        pool_mb = occ._pool.nbytes / 2**20 if occ is not None else None
    else:
        mapped = run_mapping(spec["input"], spec["out"], cfg, force=True, progress=sample)
        rep = mapped.report.to_dict()
        ex = rep.get("exploration")
        cells = ex["occupied_cells"] + ex["free_cells"] if ex else None
        blocks = pool_mb = input_mb = None
        reset = False
    return {
        **spec,
        "occupancy": occupancy is not None or (spec["mode"] == "file" and cfg.occupancy.enabled),
        "scans": rep["scans"],
        "map_points": rep["map_points"],
        "local_points": rep["map"]["local_points"],
        "archived_points": rep["map"]["archived_points"],
        "occupancy_cells": cells,
        "occupancy_blocks": blocks,
        "occupancy_pool_mb": pool_mb,
        "wall_s": time.perf_counter() - t0,
        "baseline_mb": base,
        "input_peak_mb": input_mb,  # stream: VmHWM once the simulator's IMU arrays exist
        # the mapping's own peak (from the input built on; the whole run's for "file")
        "mapping_peak_mb": vm_hwm_mb() if reset or spec["mode"] == "file" else None,
        "peak_rss_mb": max(vm_hwm_mb(), input_mb or 0.0),  # the whole process's
        "rss_trace": trace,
    }


def measure_peak_rss(spec: dict[str, Any], timeout: float = 3600.0) -> dict[str, Any]:
    """Run ``memory_child(spec)`` in a fresh interpreter; its VmHWM is the run's own peak.

    ``spec``: {"mode": "stream", "scene", "profile", "duration"} feeds the simulator's
    generator straight into ``run_odometry`` (no file; ``"occupancy": True`` adds the
    occupancy grid); {"mode": "file", "input", "out"} runs ``run_mapping`` on a recording.
    Either may name a ``"config"`` TOML.
    """
    code = (
        "import json, sys\n"
        f"sys.path.insert(0, {str(_TESTS_DIR)!r})\n"
        "from support.memory import memory_child\n"
        "print('RESULT ' + json.dumps(memory_child(json.loads(sys.argv[1]))))\n"
    )
    env = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
    out = subprocess.run(
        [sys.executable, "-c", code, json.dumps(spec)],
        capture_output=True,
        text=True,
        timeout=timeout,
        env=env,
        check=False,
    )
    for line in out.stdout.splitlines():
        if line.startswith("RESULT "):
            return json.loads(line[7:])
    raise RuntimeError(f"memory child failed ({out.returncode}): {out.stderr[-2000:]}")
