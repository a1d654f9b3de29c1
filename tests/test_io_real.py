"""The real recordings in ../shared/data/real read with the right scans, points, times, units.

Each is cross-checked against an independent reader of the same bytes (rosbags' own
deserializer, open3d's PCD reader), not just against numbers we printed once.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from luojia_cli.main import run
from luojia_map.io import open_recording
from luojia_map.types import ImuSample, LidarScan

from support.paths import REAL_DATA as REAL

pytestmark = pytest.mark.skipif(not REAL.is_dir(), reason=f"real recordings not found at {REAL}")


def _read(path: Path, **kw):
    with open_recording(path, **kw) as rec:
        msgs = list(rec.messages())
        info = rec.info()
    scans = [m for m in msgs if isinstance(m, LidarScan)]
    imus = [m for m in msgs if isinstance(m, ImuSample)]
    return rec, scans, imus, info


def _rosbags_clouds(msgs_raw, ros1: bool) -> list[np.ndarray]:
    """xyz of non-zero points, decoded by rosbags' deserializer (independent of ours)."""
    from luojia_map.io.msgdefs import ros1_store

    store = ros1_store()
    out = []
    for raw in msgs_raw:
        m = store.deserialize_ros1(raw, "sensor_msgs/msg/PointCloud2")
        offs = {f.name: f.offset for f in m.fields}
        data = np.asarray(m.data, np.uint8)
        n = m.width * m.height
        rows = data.reshape(n, m.point_step)
        xyz = np.stack(
            [rows[:, offs[k] : offs[k] + 4].copy().view("<f4")[:, 0] for k in "xyz"], axis=1
        )
        out.append(xyz[(xyz != 0).any(axis=1)])
    return out


def test_ouster_ros1_profile_mcap() -> None:
    path = REAL / "ouster_os1_imu.mcap"
    rec, scans, imus, info = _read(path)
    assert rec.container == "mcap-ros1"
    assert rec.lidar_topic == "/os1_cloud_node/points" and rec.imu_topic == "/os1_cloud_node/imu"
    assert len(scans) == 2 and len(imus) == 17
    assert rec.imu_units == "mps2" and info.imu_units == "mps2"
    for s in scans:
        assert 45_000 < s.num_points < 46_500  # of 131072, the rest are zero (no return)
        assert s.has_point_times
        # t is uint32 ns from the scan start: one 10 Hz sweep
        assert 0.0 <= s.offsets.min() < 0.01 and 0.09 < s.offsets.max() < 0.1
    norms = np.linalg.norm([m.accel for m in imus], axis=1)
    assert np.all(np.abs(norms - 9.8) < 0.8)
    stamps = np.array([m.t for m in imus])
    np.testing.assert_allclose(np.diff(stamps), 0.01, atol=5e-4)
    rates = {t.name: t.rate_hz for t in info.topics}
    assert rates["/os1_cloud_node/imu"] == pytest.approx(100.0, rel=0.02)
    assert info.points_per_scan_median == pytest.approx(45_762.5)
    assert any(
        "not synchronised" in w for w in rec.warnings
    )  # IMU in sensor time, LiDAR in ROS time
    # independent decoding of the same bytes via mcap + rosbags
    from mcap.reader import make_reader

    with path.open("rb") as f:
        raws = [
            m.data for _, ch, m in make_reader(f).iter_messages(topics=["/os1_cloud_node/points"])
        ]
    for ref, s in zip(_rosbags_clouds(raws, True), scans, strict=True):
        np.testing.assert_array_equal(s.points, ref)


def test_luminar_ros1_bag_split_time_fields() -> None:
    path = REAL / "luminar_highway.bag"
    rec, scans, imus, info = _read(path)
    assert rec.container == "ros1-bag" and rec.imu_topic is None and rec.imu_units is None
    assert len(scans) == 5 and imus == []
    assert info.imu_units is None
    for s in scans:
        assert 35_000 < s.num_points < 37_000
        assert s.has_point_times and s.offsets.min() == 0.0 and 0.08 < s.offsets.max() < 0.1
    np.testing.assert_allclose(np.diff([s.t0 for s in scans]), 0.1, atol=0.01)
    from rosbags.rosbag1 import Reader

    with Reader(path) as r:
        conns = [c for c in r.connections if c.topic == "/luminar_pointcloud"]
        raws = [raw for _, _, raw in r.messages(connections=conns)]
    refs = _rosbags_clouds(raws, True)
    for ref, s in zip(refs, scans, strict=True):
        np.testing.assert_array_equal(s.points, ref)


def test_vlp16_pcd_folder_absolute_seconds() -> None:
    import open3d as o3d

    path = REAL / "vlp16_room"
    rec, scans, imus, info = _read(path)
    assert rec.container == "pcd-folder" and len(scans) == 5 and imus == []
    files = sorted(path.glob("*.pcd"))
    for f, s in zip(files, scans, strict=True):
        assert 14_000 < s.num_points < 15_500 and s.has_point_times
        # time_stamp is absolute seconds; the file name (ns) is the scan's last point time
        name_t = int(f.stem) * 1e-9
        assert abs(s.t_end - name_t) < 2e-3
        assert 0.09 < s.offsets.max() < 0.11
        ref = np.asarray(o3d.io.read_point_cloud(str(f)).points, np.float32)
        ref = ref[(ref != 0).any(axis=1)]
        np.testing.assert_array_equal(s.points, ref)
        assert s.line.max() <= 15  # ring of a 16-line sensor
    assert info.points_per_scan_median == pytest.approx(np.median([s.num_points for s in scans]))


def test_info_json_on_real_file(capsys: pytest.CaptureFixture[str]) -> None:
    import json

    assert run(["info", "--json", str(REAL / "ouster_os1_imu.mcap")]) == 0
    data = json.loads(capsys.readouterr().out)
    for key in (
        "container",
        "duration_s",
        "topics",
        "lidar_topic",
        "imu_topic",
        "points_per_scan_median",
        "imu_units",
    ):
        assert key in data
    assert data["imu_units"] == "mps2" and data["lidar_topic"] == "/os1_cloud_node/points"
    assert {"name", "type", "count", "rate_hz"} <= set(data["topics"][0])
    assert run(["info", str(REAL / "luminar_highway.bag")]) == 0
    out = capsys.readouterr().out
    assert "/luminar_pointcloud" in out and "ros1-bag" in out
