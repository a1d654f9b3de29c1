"""`luojia map` on the real (non-MID-360) recordings in ../shared/data/real."""

from __future__ import annotations

import json

import numpy as np
import open3d as o3d
import pytest

from luojia_map.config import MapConfig
from luojia_map.pipeline import run_mapping

from support.paths import REAL_DATA as REAL

pytestmark = pytest.mark.skipif(not REAL.is_dir(), reason=f"real recordings not found at {REAL}")


@pytest.mark.parametrize(
    ("name", "expect"),
    [
        ("vlp16_room", "no IMU topic"),  # PCD folder, absolute per-point times, no IMU
        ("luminar_highway.bag", "no IMU topic"),  # split time fields, 250 m ranges
        ("ouster_os1_imu.mcap", "not synchronised"),  # IMU clock ~1.6e9 s off the LiDAR's
    ],
)
def test_real_recordings_map_lidar_only_with_a_reason(name: str, expect: str, tmp_path) -> None:
    src = REAL / name
    if not src.exists():
        pytest.skip(f"{src} missing")
    res = run_mapping(src, tmp_path / "out", MapConfig())
    rep = json.loads((tmp_path / "out" / "report.json").read_text())
    assert rep["lidar_only"] and any(expect in w for w in rep["warnings"]), rep["warnings"]
    tum = np.loadtxt(tmp_path / "out" / "trajectory.tum", ndmin=2)
    assert len(tum) == rep["scans"] == len(res.trajectory) >= 2
    assert np.all(np.isfinite(tum)) and np.all(np.diff(tum[:, 0]) > 0)
    assert np.allclose(tum[0, 1:4], 0.0)
    steps = np.linalg.norm(np.diff(tum[:, 1:4], axis=0), axis=1)
    assert np.all(steps < 5.0)  # < 50 m/s between 0.1 s scans even on the highway
    pc = o3d.io.read_point_cloud(str(tmp_path / "out" / "map.ply"))
    assert len(pc.points) == rep["map_points"] > 1000
