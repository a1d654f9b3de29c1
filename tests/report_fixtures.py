"""Data the page tests share: a short mapped flight, a plan on it, a small scored suite."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from luojia_map.evaluation.metrics import evaluate
from luojia_map.evaluation.plots import SequenceView
from luojia_map.evaluation.reporting import accuracy_table, speed_table
from luojia_map.evaluation.results import (
    CellSpeed,
    EvalCell,
    SuiteResults,
    SuiteSettings,
)
from luojia_map.evaluation.scoring import cell_scores
from luojia_map.geometry import matrix_to_quat, so3_exp
from luojia_map.types import Trajectory


def mapped_flight(root: Path, seconds: float = 6.0) -> Path:
    """A gentle simulated lab flight mapped by ``run_mapping`` (every output written)."""
    from luojia_map.config import MapConfig
    from luojia_map.pipeline import run_mapping
    from luojia_map.sim import simulate_to_file

    bag = root / "lab.bag"
    simulate_to_file("lab", bag, "gentle", seconds, 0)
    out = root / "lab.luojia"
    run_mapping(bag, out, MapConfig())
    return out


def circle(n: int = 300, noise: float = 0.0, seed: int = 0) -> Trajectory:
    """A 20 s flight round a 4 m circle, climbing 1 m, with optional position noise."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 20.0, n)
    a = t / 20.0 * 2 * np.pi
    p = np.column_stack([4 * np.cos(a), 4 * np.sin(a), t / 20.0])
    p = p + rng.normal(0.0, noise, p.shape) if noise else p
    R = np.array([so3_exp(np.array([0.0, 0.0, yaw])) for yaw in a])
    return Trajectory(stamps=t + 100.0, positions=p, quaternions=matrix_to_quat(R), meta={})


def scored_suite() -> tuple[SuiteResults, tuple, list[SequenceView]]:
    """Two sequences × two methods (one failed cell), scored against their ground truth."""
    seqs, methods = ["circle-a", "circle-b"], ["luojia", "kiss-icp"]
    results = SuiteResults(
        suite="tiny",
        manifest=None,
        luojia_version="test",
        settings=SuiteSettings(rpe_delta_m=1.0, max_diff=0.01, timeout_s=None, executor="local"),
        methods=methods,
        method_setup={},
        sequences=seqs,
    )
    views = []
    for i, s in enumerate(seqs):
        gt = circle()
        evals = {}
        for k, m in enumerate(methods):
            if i == 1 and k == 1:
                results.put(EvalCell(s, m, "failed", CellSpeed(), error="RuntimeError: diverged"))
                continue
            ev = evaluate(gt, circle(noise=0.02 * (k + 1), seed=10 * i + k))
            evals[m] = ev
            speed = CellSpeed(scans_per_s=50.0 + k, realtime_factor=5.0, peak_memory_mb=200.0)
            results.put(EvalCell(s, m, "ok", speed, cell_scores(ev), f"trajectories/{s}/{m}.tum"))
        views.append(SequenceView(s, gt, evals))
    return results, (accuracy_table(results), speed_table(results)), views
