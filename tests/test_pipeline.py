"""`luojia map` through files: outputs a real reader accepts, refusal, config, interruption."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import open3d as o3d
import pytest
import tomli_w

from luojia_map.config import MapConfig
from luojia_map.errors import ConfigError, InputError, OutputError
from luojia_map.geometry import umeyama
from luojia_map.lio.odometry import STAGES
from luojia_map.pipeline import default_out_dir, run_mapping

from support.cli import LUOJIA


@pytest.fixture(scope="module")
def lab_bag(sim_bags: Callable[..., Path]) -> Path:
    # one 60 s recording serves every test here (the others stop early with max_scans); the
    # interruption test needs its 600 scans to outlast a second of the compiled core
    return sim_bags("lab", 60.0)


def _read_tum(path: Path) -> np.ndarray:
    return np.loadtxt(path, ndmin=2)


def test_run_mapping_writes_every_output(lab_bag: Path, tmp_path: Path) -> None:
    out = tmp_path / "run"
    res = run_mapping(lab_bag, out, MapConfig(), max_scans=80)
    names = {p.name for p in out.iterdir()}
    assert {"trajectory.tum", "map.ply", "report.json", "config.toml", "overview.png"} <= names
    assert not [n for n in names if ".tmp" in n or n == ".luojia.lock"]
    tum = _read_tum(out / "trajectory.tum")
    assert tum.shape == (80, 8)
    assert np.allclose(tum[0, 1:4], 0.0) and np.allclose(np.linalg.norm(tum[:, 4:], axis=1), 1)
    gt = _read_tum(lab_bag.with_name("lab.gt.tum"))
    idx = np.searchsorted(gt[:, 0], tum[:, 0])
    assert np.allclose(gt[idx, 0], tum[:, 0], atol=1e-6)  # stamps associate exactly
    R, t, _ = umeyama(tum[:, 1:4], gt[idx, 1:4])
    err = np.sqrt(np.mean(np.sum((tum[:, 1:4] @ R.T + t - gt[idx, 1:4]) ** 2, axis=1)))
    assert err < 0.01
    pc = o3d.io.read_point_cloud(str(out / "map.ply"))
    rep = json.loads((out / "report.json").read_text())
    assert len(pc.points) == rep["map_points"] > 1000
    for key in (
        "scans",
        "duration_s",
        "wall_s",
        "scans_per_s",
        "realtime_factor",
        "map_points",
        "init",
        "timings_ms",
        "warnings",
        "degeneracy",
        "lidar_only",
        "interrupted",
    ):
        assert key in rep, key
    _assert_report_layout(rep)
    assert rep["scans"] == 80 and not rep["interrupted"] and not rep["lidar_only"]
    assert rep["init"]["imu_units"] == "g"  # the simulated driver writes g
    assert set(rep["timings_ms"]["update"]) == {"median", "p95"}
    assert rep["duration_s"] == pytest.approx(8.0, abs=0.15)
    assert rep["input"]["container"] and rep["input"]["imu_topic"] == "/livox/imu"
    assert rep["kernels"] == "compiled"  # the only kernels there are
    ex = rep["exploration"]  # the grid's thread overlaps: waiting for it is part of its time
    assert 0 <= ex["occupancy_wait_s"] < rep["wall_s"] and ex["occupancy_added_share"] >= 0
    assert ex["occupancy_wait_s"] <= ex["occupancy_time_s"] + 0.05
    assert (out / "overview.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # the effective config reloads to the same configuration
    assert MapConfig.from_toml(out / "config.toml") == MapConfig()
    assert list(res.report.to_dict()) == list(rep)  # what was written, key for key
    assert res.report.odometry.scans == 80
    # a second run is refused without force and leaves the outputs untouched
    before = (out / "trajectory.tum").read_bytes()
    with pytest.raises(OutputError):
        run_mapping(lab_bag, out, MapConfig())
    assert (out / "trajectory.tum").read_bytes() == before


#: report.json's layout (the contract: keys in this order, these value types).
REPORT_KEYS = {
    "scans": int,
    "duration_s": float,
    "wall_s": float,
    "scans_per_s": float,
    "realtime_factor": float,
    "map_points": int,
    "init": dict,
    "timings_ms": dict,
    "degeneracy": dict,
    "lidar_only": bool,
    "kernels": str,
    "interrupted": bool,
    "warnings": list,
    "counts": dict,
    "map": dict,
    "final_state": dict,
    "input": dict,
    "exploration": dict,
    "luojia_version": str,
    "started_utc": str,
    "command_line": list,
    "loop_closure": dict,
}
INIT_KEYS = [
    "gravity",
    "gravity_magnitude_measured",
    "gyro_bias",
    "accel_bias",
    "accel_scale",
    "at_rest",
    "window_s",
    "samples",
    "gyro_std",
    "accel_std",
    "imu_units",
    "gravity_aligned",
]


def _assert_report_layout(rep: dict) -> None:
    assert list(rep) == list(REPORT_KEYS)
    for key, kind in REPORT_KEYS.items():
        assert type(rep[key]) is kind, (key, rep[key])
    assert list(rep["init"]) == INIT_KEYS
    assert list(rep["degeneracy"]) == [
        "threshold",
        "min_eig_hth",
        "min_eig_pos_per_point",
        "degenerate_scans",
        "carried_scans",
        "stretches",
    ]
    assert list(rep["degeneracy"]["min_eig_hth"]) == ["min", "p5", "median"]
    assert list(rep["timings_ms"]) == list(STAGES)
    assert list(rep["map"]) == [
        "voxel_m",
        "window_side_m",
        "local_points",
        "archived_points",
        "tree_rebuilds",
    ]
    assert list(rep["final_state"]) == ["gyro_bias", "accel_bias", "gravity", "velocity"]
    assert list(rep["input"]) == ["path", "container", "lidar_topic", "imu_topic"]
    assert list(rep["exploration"])[-2:] == ["occupancy_wait_s", "occupancy_added_share"]


def test_cli_map_default_out_dir_and_options(
    lab_bag: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from luojia_cli.main import run

    monkeypatch.chdir(tmp_path)  # the default folder is in the working folder
    cfg = tmp_path / "c.toml"
    cfg.write_text("[map]\nvoxel = 0.3\n[preprocess]\nevery_nth = 3\n")
    assert run(["map", str(lab_bag), "--config", str(cfg), "--max-scans", "25", "--force"]) == 0
    out = default_out_dir(lab_bag)
    assert out == Path("lab.luojia") and (tmp_path / "lab.luojia" / "report.json").is_file()
    assert _read_tum(out / "trajectory.tum").shape == (25, 8)
    eff = MapConfig.from_toml(out / "config.toml")
    assert eff.map.voxel == 0.3 and eff.preprocess.every_nth == 3
    assert run(["map", str(lab_bag), "--max-scans", "5"]) == 2  # exists, no --force
    assert run(["map", str(lab_bag), "--no-imu", "--max-scans", "20", "--force"]) == 0
    rep = json.loads((out / "report.json").read_text())
    assert rep["lidar_only"] and rep["scans"] == 20
    bad = tmp_path / "bad.toml"
    bad.write_text("[map]\nvoxle = 0.3\n")
    assert run(["map", str(lab_bag), "--config", str(bad), "--force"]) == 2


def test_config_overrides_and_errors() -> None:
    cfg = MapConfig().with_overrides({"map.voxel": 0.25, "estimator": {"max_iterations": 3}})
    assert cfg.map.voxel == 0.25 and cfg.estimator.max_iterations == 3
    assert MapConfig().map.voxel != 0.25  # the original is untouched
    for bad in (
        {"map.nope": 1},
        {"nope.voxel": 1},
        {"map.voxel": "x"},
        {"estimator.max_iterations": 2.5},
        {"map.point_rule": "median"},
        {"map.voxel": 0.0},
        {"imu.units": "furlongs"},
        {"imu.extrinsic_t": [1, 2]},
        {"estimator.num_neighbors": 2},
        {"estimator.num_neighbors": 33},
    ):
        with pytest.raises(InputError):
            MapConfig().with_overrides(bad)
    text = cfg.to_toml()
    assert "voxel = 0.25" in text and "extrinsic_R" in text


def test_old_config_with_retired_map_keys_still_runs(lab_bag: Path, tmp_path: Path) -> None:
    """A config.toml written by an earlier version holds four k-d tree knobs that no longer
    exist: ``--config`` still runs it and says, in report.json's warnings, what it ignored."""
    from luojia_cli.main import run
    from luojia_map.config import RETIRED_KEYS

    retired = {"rebuild_fraction": 0.1, "min_rebuild": 500, "single_tree_max": 15000, "workers": 1}
    old = MapConfig().to_dict()
    old["map"].update(retired)
    path = tmp_path / "config.toml"
    path.write_text(tomli_w.dumps(old))
    cfg = MapConfig.from_toml(path)
    assert cfg == MapConfig()  # the retired keys change nothing ...
    assert [k in w for k, w in zip(RETIRED_KEYS, cfg.warnings, strict=True)] == [True] * 4
    assert all("retired" in w and "ignored" in w for w in cfg.warnings)
    assert "rebuild_fraction" not in cfg.to_toml()  # ... and are not written again
    with pytest.raises(InputError, match=r"unknown config key 'map\.rebuild_fractions'"):
        MapConfig().with_overrides({"map.rebuild_fractions": 0.1})  # a typo is still an error
    out = tmp_path / "out"
    assert (
        run(["map", str(lab_bag), "--config", str(path), "--max-scans", "25", "--out", str(out)])
        == 0
    )
    rep = json.loads((out / "report.json").read_text())
    assert sum("retired" in w for w in rep["warnings"]) == 4
    assert "rebuild_fraction" not in (out / "config.toml").read_text()


def test_config_stream_limits_round_trip_and_old_files_load(tmp_path: Path) -> None:
    """The estimator's former magic numbers are config keys: written, read back, defaulted."""
    cfg = MapConfig().with_overrides(
        {
            "imu": {"max_scan_lag": 7, "no_imu_after": 0.5, "min_init_samples": 20},
            "imu.gravity_tolerance": 0.1,
            "estimator": {"init_pos_std": 0.01, "init_vel_std_moving": 2.0, "time_jump": 0.3},
            "occupancy.queue_depth": 2,
        }
    )
    path = tmp_path / "c.toml"
    path.write_text(cfg.to_toml())
    assert MapConfig.from_toml(path) == cfg
    old = tmp_path / "old.toml"  # a file written before these keys existed
    old.write_text("[imu]\ngap = 0.05\n[estimator]\ninit_vel_std = 0.05\n")
    back = MapConfig.from_toml(old)
    assert (back.imu.max_scan_lag, back.estimator.init_pos_std, back.occupancy.queue_depth) == (
        20,
        0.001,
        4,
    )
    for bad in (
        {"imu.max_scan_lag": 0},
        {"imu.min_init_samples": 0},
        {"imu.no_imu_after": -1.0},
        {"estimator.init_pos_std": 0.0},
        {"estimator.time_jump": 0.0},
        {"occupancy.queue_depth": 0},
    ):
        with pytest.raises(ConfigError):
            MapConfig().with_overrides(bad)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_interrupt_keeps_what_is_done(lab_bag: Path, tmp_path: Path, sig: signal.Signals) -> None:
    bag = lab_bag
    out = tmp_path / "out"
    proc = subprocess.Popen(
        [str(LUOJIA), "map", str(bag), "--out", str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    deadline = time.time() + 60
    while not (out / ".luojia.lock").exists() and time.time() < deadline:
        time.sleep(0.05)
    # Inside the scan loop: the rest initialisation needs 20 scans (0.1-0.3 s at the 70-220
    # scans/s seen), while finishing all 600 within the second would take over 600 scans/s.
    time.sleep(1.0)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err.decode()
    rep = json.loads((out / "report.json").read_text())
    assert rep["interrupted"] is True
    tum = _read_tum(out / "trajectory.tum")
    assert 0 < len(tum) == rep["scans"] < 600
    assert len(o3d.io.read_point_cloud(str(out / "map.ply")).points) == rep["map_points"] > 0
    assert not [p for p in out.iterdir() if ".tmp" in p.name or p.name == ".luojia.lock"]
    assert sys.executable  # (subprocess ran the installed console script)


def test_reading_error_mid_stream_keeps_scans_before_it() -> None:
    from luojia_map.errors import RecordingError
    from luojia_map.pipeline import MessageStream, run_odometry
    from luojia_map.types import LidarScan

    from support.box_world import synthetic_messages

    def broken():
        for m in synthetic_messages(duration=4.0, points_per_scan=2000, seed=1):
            if (m.t0 if isinstance(m, LidarScan) else m.t) >= 103.0:
                raise RecordingError("lab.bag: chunk 7 is corrupt")
            yield m

    res = run_odometry(MessageStream.of(broken()), MapConfig())
    assert 28 <= res.odometry.scans <= 30  # the scans stamped before the cut at 3 s
    assert any("reading stopped early" in w and "chunk 7" in w for w in res.warnings)
    with pytest.raises(RecordingError):  # nothing read at all: the error stands
        run_odometry(MessageStream.of(iter_raise()), MapConfig())


def iter_raise():
    from luojia_map.errors import RecordingError

    raise RecordingError("bad file")
    yield  # pragma: no cover


def test_grid_builder_gets_deskewed_world_points_on_the_surfaces() -> None:
    from luojia_map.pipeline import MessageStream, run_odometry

    from support.box_world import BoxWorld, synthetic_messages

    class Recorder:
        def __init__(self) -> None:
            self.calls: list[tuple[np.ndarray, np.ndarray]] = []

        def insert_scan(self, origin_world: np.ndarray, points_world: np.ndarray) -> None:
            self.calls.append((np.asarray(origin_world), np.asarray(points_world)))

    world = BoxWorld()
    rec = Recorder()
    res = run_odometry(
        MessageStream.of(synthetic_messages(duration=5.0, points_per_scan=2000, seed=2)),
        MapConfig(),
        grid_builder=rec,
    )
    assert len(rec.calls) == res.odometry.scans == 50
    # axis-aligned faces of the room and the boxes: every deskewed point lies on one of them
    faces = [[] for _ in range(3)]
    for lo, hi in (world.room, *world.boxes):
        for a in range(3):
            faces[a] += [lo[a], hi[a]]
    origin, pts = rec.calls[-1]
    dist = np.min(
        [np.min(np.abs(pts[:, a : a + 1] - np.array(faces[a])[None]), axis=1) for a in range(3)],
        axis=0,
    )
    assert np.percentile(dist, 99) < 0.01  # moving sensor, deskewed: on the walls within 1 cm
    # the origin handed over is the LiDAR's (IMU pose ⊕ extrinsic)
    assert np.linalg.norm(origin - res.trajectory.positions[-1]) == pytest.approx(
        np.linalg.norm(MapConfig().imu.extrinsic_t), abs=1e-9
    )
