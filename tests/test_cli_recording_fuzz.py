"""Damaged recordings through ``luojia map`` (issue 16, item 10 and its "done when").

A recording fuzz: ROS1 bags and MCAPs of a short simulated flight with flipped bits, zeroed
blocks, cuts and duplicated spans, mapped by the console script. Every run must end with
outputs (exit 0) or one ``error:`` line (exit 2), never an internal error, and a failed run
leaves no folder. Beside it, the pieces that make that so: physically impossible samples
are dropped and counted, far points never reach the grid's keys, and a state that jumps
further than the IMU allows is re-initialised.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from conftest import SimBags

from support.cli import error_line, luojia, tree
from support.mutations import mutate

NO_OVERVIEW = "[output]\noverview = false\n"
DAMAGE = ("flip", "zero", "cut", "dup")


@pytest.fixture(scope="module")
def seeds(sim_bags: SimBags, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """A 4 s lab flight (2 s at rest, 40 scans) as a ROS1 bag (CustomMsg) and a ROS2 MCAP
    (PointCloud2), and a config without the overview figure (the runs stay short)."""
    from luojia_map.sim import simulate_to_file

    root = tmp_path_factory.mktemp("damage-seeds")
    mcap = simulate_to_file("lab", root / "lab.mcap", "gentle", 4.0, 0)["recording"]
    (root / "c.toml").write_text(NO_OVERVIEW)
    return {".bag": sim_bags("lab", 4.0), ".mcap": mcap, "config": root / "c.toml"}


def damage_ops(rng: np.random.Generator) -> list[tuple[str, float, int]]:
    """One to four kinds of damage at random places; a cut only ever in the second half."""
    ops = []
    for _ in range(int(rng.integers(1, 5))):
        kind = str(rng.choice(DAMAGE))
        where = float(rng.uniform(0.5, 1.0) if kind == "cut" else rng.uniform(0.0, 1.0))
        ops.append((kind, where, int(rng.integers(0, 2**31 - 1))))
    return ops


def check_damaged_run(data: bytes, suffix: str, config: Path, work: Path) -> int:
    """Map a damaged recording in ``work``; assert a clean outcome; return the exit code."""
    rec = work / f"damaged{suffix}"
    rec.write_bytes(data)
    proc = luojia(
        ["map", rec.name, "--out", "m", "--max-scans", "60", "--config", str(config)], cwd=work
    )
    what = f"exit {proc.returncode}\n{proc.stderr[-3000:]}"
    assert proc.returncode in (0, 2), what
    assert "Traceback" not in proc.stderr and "internal error" not in proc.stderr, what
    if proc.returncode:
        error_line(proc)
        assert tree(work) == {rec.name}, what
        return proc.returncode
    rep = json.loads((work / "m" / "report.json").read_text())
    traj = np.loadtxt(work / "m" / "trajectory.tum", ndmin=2)
    assert rep["scans"] == len(traj) and np.isfinite(traj).all()
    return 0


def _fuzz(seeds: dict[str, Path], n: int, seed: int, tmp_path: Path) -> dict[int, int]:
    rng = np.random.default_rng(seed)
    codes: dict[int, int] = {}
    data = {s: seeds[s].read_bytes() for s in (".bag", ".mcap")}
    for i in range(n):
        suffix = (".bag", ".mcap")[i % 2]
        work = tmp_path / f"case{i}"
        work.mkdir()
        ops = damage_ops(rng)
        try:
            code = check_damaged_run(mutate(data[suffix], ops), suffix, seeds["config"], work)
        except AssertionError as exc:
            raise AssertionError(f"{suffix} with {ops}: {exc}") from None
        codes[code] = codes.get(code, 0) + 1
        shutil.rmtree(work)
    return codes


def test_damaged_recordings_never_end_in_an_internal_error(
    seeds: dict[str, Path], tmp_path: Path
) -> None:
    codes = _fuzz(seeds, 16, 0, tmp_path)
    assert codes.get(0, 0) >= 8, codes  # most damage costs some data, not the run


@pytest.mark.slow
def test_many_damaged_recordings_never_end_in_an_internal_error(
    seeds: dict[str, Path], tmp_path: Path
) -> None:
    codes = _fuzz(seeds, 120, 1, tmp_path)
    assert sum(codes.values()) == 120


# ------------------------------------------------- impossible samples: dropped, counted


def test_impossible_samples_are_dropped_counted_and_named(
    seeds: dict[str, Path], tmp_path: Path
) -> None:
    """An IMU reading beyond ±32 g, an IMU stamp a day ahead, points 5 km away: each dropped,
    counted in report.json and named in a warning; the flight still maps as it should."""
    from luojia_map.io import open_recording, write_recording
    from luojia_map.types import ImuSample, LidarScan

    with open_recording(seeds[".mcap"]) as rec:
        msgs = list(rec.messages())
    imu = [i for i, m in enumerate(msgs) if isinstance(m, ImuSample)]
    scans = [i for i, m in enumerate(msgs) if isinstance(m, LidarScan)]
    msgs[imu[600]].accel = np.array([400.0, 0.0, 9.8])  # 40 g: beyond the IMU's full scale
    msgs[imu[700]].t += 86_400.0  # a stamp a day ahead, the next sample back on time
    scan = msgs[scans[30]]
    scan.points[:25] = np.array([5000.0, 0.0, 0.0], np.float32)
    bad = write_recording(tmp_path / "bad.mcap", iter(msgs))
    good = tmp_path / "good"
    for name, path in (("bad", bad), ("good", seeds[".mcap"])):
        proc = luojia(
            ["map", str(path), "--out", name, "--config", str(seeds["config"])], cwd=tmp_path
        )
        assert proc.returncode == 0, proc.stderr
    rep = json.loads((tmp_path / "bad" / "report.json").read_text())
    counts = rep["counts"]
    assert (counts["imu_out_of_range"], counts["impossible_stamps"]) == (1, 1), counts
    assert counts["impossible_points"] == 25 and counts["state_jumps"] == 0
    text = " ".join(rep["warnings"])
    assert "beyond the MID-360 IMU's full scale" in text and "stamp that cannot be" in text
    assert "no LiDAR can return" in text
    ref = np.loadtxt(good / "trajectory.tum")
    got = np.loadtxt(tmp_path / "bad" / "trajectory.tum")
    assert got.shape == ref.shape and np.abs(got[:, 1:4] - ref[:, 1:4]).max() < 0.02


def test_far_points_never_reach_the_grid_keys() -> None:
    """A diverged estimate's scan (origin or points beyond ±3277 m at 0.1 m) is left out."""
    from luojia_map.grid.occupancy import OccupancyGrid

    grid = OccupancyGrid(0.1)
    near = np.array([[1.0, 0.0, 0.0], [0.0, 2.0, 0.5]])
    grid.insert_scan(np.zeros(3), np.vstack([near, [[5000.0, 0.0, 0.0], [0.0, -1e9, 0.0]]]))
    assert grid.num_scans == 1 and grid.num_points == 2
    grid.insert_scan(np.array([4000.0, 0.0, 0.0]), near)  # the origin itself beyond the keys
    assert grid.num_scans == 1
    assert (grid.occupancy_of(near) == 1).all()


def test_a_state_jump_beyond_the_imu_is_reinitialised_and_reported() -> None:
    from luojia_map.config import MapConfig
    from luojia_map.lio.diagnostics import Diagnostics
    from luojia_map.lio.fit import Estimate, Fit
    from luojia_map.lio.imu_buffer import ImuBuffer
    from luojia_map.lio.init import InitResult
    from luojia_map.lio.motion_check import checked_fit
    from luojia_map.lio.predictor import ConstantVelocity, ImuPropagation
    from luojia_map.lio.state import NavState

    cfg = MapConfig()
    init = InitResult(
        np.eye(3), np.zeros(3), np.zeros(3), 1.0, np.array([0, 0, -9.80665]), 9.8, True, 2.0,
        400, 0.0, 0.0,
    )  # fmt: skip
    imu = ImuPropagation(ImuBuffer(cfg.imu), init, cfg)
    prev = Estimate(NavState(p=np.array([1.0, 2.0, 1.0]), v=np.array([2.0, 0, 0])), np.eye(18), 0.0)

    def fit(p: list[float]) -> Fit:
        empty = np.zeros((0, 3))
        return Fit(NavState(p=np.array(p)), np.eye(18), empty, empty, np.zeros(0), None, None)

    diag = Diagnostics(cfg)
    ok = fit([1.5, 2.0, 1.0])  # 0.5 m in 0.1 s at 2 m/s: fine
    assert checked_fit(ok, prev, 0.1, imu, diag) is ok
    # 4 m in 0.1 s from 2 m/s: 0.2 m + ½·32 g·0.01 s² = 1.77 m (+1 m margin) at most
    out = checked_fit(fit([5.0, 2.0, 1.0]), prev, 0.1, imu, diag)
    assert np.allclose(out.x.p, prev.x.p) and np.allclose(out.x.v, prev.x.v)
    assert len(out.ds) == 0 and len(out.q_end) == 0  # the scan is left out of the map
    assert np.allclose(out.P, imu.start()[1])  # a fresh, wide covariance
    nan = checked_fit(fit([np.nan, 0.0, 0.0]), prev, 0.1, imu, diag)
    assert np.isfinite(nan.x.p).all()
    assert diag.counts["state_jumps"] == 2
    notes = diag.warnings(imu.mode, [])
    assert len(notes) == 1 and "jumped 4 m in 0.100 s" in notes[0], notes
    # without an IMU the state has no velocity: only a blow-up counts
    lidar_only = ConstantVelocity(cfg)
    far = fit([50.0, 2.0, 1.0])
    far.P = np.eye(6)
    assert checked_fit(far, prev, 0.1, lidar_only, diag) is far
