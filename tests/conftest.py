"""Fixtures shared by the test modules: simulated recordings, made once per test session.

Helpers that are plain functions (the CLI subprocess, map-folder checks, stream edits, the
memory probe, the analytic box world, the numpy oracles) live in ``tests/support`` and
``tests/reference``; pytest puts this folder on ``sys.path``, so tests import them as
``support.x`` and ``reference.x``.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest

#: ``sim_bags(scene, duration, profile="gentle")``: the path of a simulated ROS1 bag.
SimBags = Callable[..., Path]


@pytest.fixture(scope="session")
def sim_bags(tmp_path_factory: pytest.TempPathFactory) -> SimBags:
    """Simulated recordings ``<scene>-<profile>-<duration>/<scene>.bag``, each made once.

    Every module of the session shares one folder, so a recording (with its ``.gt.tum`` and
    ``.scene.ply``) is simulated once however many modules ask for it. Seed 0.
    """
    from luojia_map.sim import simulate_to_file  # open3d: only for the sessions that need it

    root = tmp_path_factory.getbasetemp() / "sim-bags"

    def bag_of(scene: str, duration: float, profile: str = "gentle") -> Path:
        folder = root / f"{scene}-{profile}-{duration:g}"
        bag = folder / f"{scene}.bag"
        if not (bag.exists() and bag.with_name(f"{scene}.gt.tum").exists()):
            folder.mkdir(parents=True, exist_ok=True)
            simulate_to_file(scene, bag, profile, duration, 0, force=True)
        return bag

    return bag_of


@pytest.fixture(scope="session")
def lab_bag(sim_bags: SimBags) -> Path:
    """A 25 s gentle flight in the lab (250 scans), the recording the reliability tests run."""
    return sim_bags("lab", 25.0)


@pytest.fixture(scope="session")
def lab_map(sim_bags: SimBags, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A ``luojia map`` folder of an 8 s gentle lab flight (80 scans), made once; the CLI
    tests read it (never write into it)."""
    from luojia_map.pipeline import run_mapping

    out = tmp_path_factory.mktemp("lab-map") / "lab.luojia"
    run_mapping(sim_bags("lab", 8.0), out)
    return out
