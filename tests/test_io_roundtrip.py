"""Write -> read round trips, wire formats checked against rosbags' own serializers."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from rosbags.rosbag1 import Writer as Ros1Writer
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Ros2Writer

from luojia_map.io import ScanFilter, open_recording, write_recording
from luojia_map.io.codec import decode_cloud, decode_custom, decode_imu, encode_custom_ros1
from luojia_map.io.msgdefs import ros1_store, ros2_store
from luojia_map.types import STANDARD_GRAVITY, ImuSample, LidarScan

from reference.core import use_reference_core
from support.io_streams import random_mid360_messages


def _split(msgs):
    scans = [m for m in msgs if isinstance(m, LidarScan)]
    imus = [m for m in msgs if isinstance(m, ImuSample)]
    return scans, imus


@pytest.mark.parametrize("suffix", [".bag", ".mcap", ".db3"])
@pytest.mark.parametrize("accel_in_g", [True, False])
def test_round_trip_points_times_imu(tmp_path: Path, suffix: str, accel_in_g: bool) -> None:
    src = list(random_mid360_messages(duration=1.0, points_per_scan=1500, seed=3))
    out = write_recording(tmp_path / f"rec{suffix}", iter(src), accel_in_g=accel_in_g)
    assert out.exists()
    with open_recording(out) as rec:
        assert rec.lidar_topic == "/livox/lidar" and rec.imu_topic == "/livox/imu"
        assert rec.imu_units == ("g" if accel_in_g else "mps2")
        assert rec.num_scans == 10
        got = list(rec.messages())
        info = rec.info()
    assert rec.warnings == []
    s_in, i_in = _split(src)
    s_out, i_out = _split(got)
    assert len(s_out) == len(s_in) and len(i_out) == len(i_in)
    keys = [m.t0 if isinstance(m, LidarScan) else m.t for m in got]
    assert keys == sorted(keys)
    for a, b in zip(s_in, s_out, strict=True):
        assert b.num_points == a.num_points
        np.testing.assert_array_equal(b.points, a.points)  # float32 exact
        np.testing.assert_array_equal(b.intensity, a.intensity)
        np.testing.assert_array_equal(b.tag, a.tag)
        np.testing.assert_array_equal(b.line, a.line)
        assert b.has_point_times
        assert abs(b.t0 - a.t0) < 1e-6
        abs_in = a.t0 + a.offsets.astype(np.float64)
        abs_out = b.t0 + b.offsets.astype(np.float64)
        assert np.abs(abs_out - abs_in).max() < 2e-6
    for a, b in zip(i_in, i_out, strict=True):
        assert abs(a.t - b.t) < 1e-6
        np.testing.assert_allclose(b.accel, a.accel, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(b.gyro, a.gyro, rtol=0, atol=0)
    assert (
        info.container in {".bag": "ros1-bag", ".mcap": "mcap-ros2", ".db3": "ros2-bag-db3"}[suffix]
    )
    assert info.points_per_scan_median == 1500
    assert abs(info.duration_s - 0.995) < 1e-6
    rates = {t.name: t.rate_hz for t in info.topics}
    assert abs(rates["/livox/lidar"] - 10.0) < 1e-3 and abs(rates["/livox/imu"] - 200.0) < 1e-3


def test_zero_points_are_missing_returns(tmp_path: Path) -> None:
    src = list(
        random_mid360_messages(duration=0.3, points_per_scan=1000, zero_fraction=0.3, seed=1)
    )
    for suffix in (".bag", ".mcap"):
        p = write_recording(tmp_path / f"z{suffix}", iter(src))
        scans, _ = _split(list(open_recording(p).messages()))
        for a, b in zip(_split(src)[0], scans, strict=True):
            nz = (a.points != 0).any(axis=1)
            np.testing.assert_array_equal(b.points, a.points[nz])
            np.testing.assert_array_equal(b.line, a.line[nz])


@pytest.mark.parametrize("kernels", ["compiled", "reference"])
def test_custom_msg_matches_rosbags_serializers(
    kernels: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Our ROS1 bytes equal rosbags'; our CDR decoder reads rosbags' CDR (20-byte stride, both
    byte orders); the compiled decoder and its numpy reference drop the same non-returns and
    decode the same values, exactly (they copy fields; only the offsets are scaled)."""
    if kernels == "reference":
        use_reference_core(monkeypatch)
    src = random_mid360_messages(0.1, 40, zero_fraction=0.2, seed=5)
    scan = next(m for m in src if isinstance(m, LidarScan))
    scan.points[3] = (np.nan, 1.0, 2.0)  # a NaN return and an overflowing one
    scan.points[4] = (3e38, 3e38, 0.0)
    valid = ~(scan.points == 0).all(axis=1) & np.isfinite(scan.points).all(axis=1)
    valid[4] = False
    assert (~valid).sum() >= 4

    cases = ((ros1_store(), True, True), (ros2_store(), False, True), (ros2_store(), False, False))
    for store, ros1, little in cases:
        T = store.types
        pkg = "livox_ros_driver2/msg/"
        sec, nsec = divmod(round(scan.t0 * 1e9), 10**9)
        hdr = {
            "stamp": T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec),
            "frame_id": "livox_frame",
        }
        if ros1:
            hdr = {"seq": 0, **hdr}
        pts = [
            T[pkg + "CustomPoint"](
                offset_time=round(float(o) * 1e9),
                x=float(p[0]),
                y=float(p[1]),
                z=float(p[2]),
                reflectivity=int(i),
                tag=int(g),
                line=int(ln),
            )
            for o, p, i, g, ln in zip(
                scan.offsets, scan.points, scan.intensity, scan.tag, scan.line, strict=True
            )
        ]
        msg = T[pkg + "CustomMsg"](
            header=T["std_msgs/msg/Header"](**hdr),
            timebase=sec * 10**9 + nsec,
            point_num=len(pts),
            lidar_id=0,
            rsvd=np.zeros(3, np.uint8),
            points=pts,
        )
        if ros1:
            theirs = bytes(store.serialize_ros1(msg, pkg + "CustomMsg"))
            assert encode_custom_ros1(scan) == theirs
        else:
            theirs = bytes(store.serialize_cdr(msg, pkg + "CustomMsg", little_endian=little))
        got = decode_custom(theirs, cdr=not ros1)
        np.testing.assert_array_equal(got.points, scan.points[valid])
        np.testing.assert_array_equal(got.tag, scan.tag[valid])
        np.testing.assert_array_equal(got.line, scan.line[valid])
        np.testing.assert_array_equal(got.intensity, scan.intensity[valid])
        np.testing.assert_allclose(got.offsets, scan.offsets[valid], atol=1e-9)
        assert got.t0 == (sec * 10**9 + nsec) * 1e-9


def _header(store, t: float, frame_id: str, seq: int, ros1: bool):
    """A std_msgs Header stamped ``t`` (ROS1's carries ``seq``)."""
    T = store.types
    sec, nsec = divmod(round(t * 1e9), 10**9)
    hdr = {"stamp": T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec), "frame_id": frame_id}
    if ros1:
        hdr = {"seq": seq, **hdr}
    return T["std_msgs/msg/Header"](**hdr)


def _imu_msg(store, t: float, acc, ros1: bool):
    T = store.types
    V = T["geometry_msgs/msg/Vector3"]
    z = np.zeros(9)
    return T["sensor_msgs/msg/Imu"](
        header=_header(store, t, "imu", 1, ros1),
        orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
        orientation_covariance=z,
        angular_velocity=V(x=0.1, y=-0.2, z=0.3),
        angular_velocity_covariance=z,
        linear_acceleration=V(x=acc[0], y=acc[1], z=acc[2]),
        linear_acceleration_covariance=z,
    )


def _cloud_msg(store, t: float, arr: np.ndarray, fields: list[tuple[str, int]], ros1: bool):
    T = store.types
    PF = T["sensor_msgs/msg/PointField"]
    return T["sensor_msgs/msg/PointCloud2"](
        header=_header(store, t, "os", 0, ros1),
        height=1,
        width=len(arr),
        fields=[PF(name=n, offset=arr.dtype.fields[n][1], datatype=d, count=1) for n, d in fields],
        is_bigendian=False,
        point_step=arr.dtype.itemsize,
        row_step=arr.nbytes,
        data=arr.view(np.uint8).reshape(-1),
        is_dense=True,
    )


_OUSTER = np.dtype(
    {
        "names": ["x", "y", "z", "intensity", "t", "ring"],
        "formats": ["<f4", "<f4", "<f4", "<f4", "<u4", "<u2"],
        "offsets": [0, 4, 8, 16, 20, 24],
        "itemsize": 32,
    }
)
_OUSTER_FIELDS = [("x", 7), ("y", 7), ("z", 7), ("intensity", 7), ("t", 6), ("ring", 4)]


def _ouster_cloud(rng: np.random.Generator, n: int) -> np.ndarray:
    arr = np.zeros(n, _OUSTER)
    for k in "xyz":
        arr[k] = rng.normal(0, 5, n)
    arr["t"] = np.sort(rng.integers(0, 100_000_000, n))
    arr["ring"] = rng.integers(0, 64, n)
    return arr


@pytest.mark.parametrize("compression", [None, "bz2", "lz4"])
def test_bag_from_rosbags_writer(tmp_path: Path, compression: str | None) -> None:
    """A ROS1 bag written entirely by rosbags (its serializer, its chunks) reads back."""
    store = ros1_store()
    rng = np.random.default_rng(0)
    path = tmp_path / "theirs.bag"
    w = Ros1Writer(path)
    if compression:
        w.set_compression(getattr(Ros1Writer.CompressionFormat, compression.upper()))
    clouds = []
    with w:
        c_pts = w.add_connection("/os/points", "sensor_msgs/msg/PointCloud2", typestore=store)
        c_imu = w.add_connection("/os/imu", "sensor_msgs/msg/Imu", typestore=store)
        t_start = 1_600_000_000.25
        for k in range(6):
            t = t_start + 0.1 * k
            for j in range(10):
                ti = t + 0.01 * j
                m = _imu_msg(store, ti, (0.1, 0.0, 9.81), ros1=True)
                w.write(c_imu, round(ti * 1e9), store.serialize_ros1(m, "sensor_msgs/msg/Imu"))
            arr = _ouster_cloud(rng, 3000)
            clouds.append((t, arr))
            m = _cloud_msg(store, t, arr, _OUSTER_FIELDS, ros1=True)
            w.write(
                c_pts,
                round((t + 0.1) * 1e9),
                store.serialize_ros1(m, "sensor_msgs/msg/PointCloud2"),
            )
    with open_recording(path) as rec:
        assert rec.num_scans == 6 and rec.imu_units == "mps2"
        scans, imus = _split(list(rec.messages()))
        info = rec.info()
    assert len(scans) == 6 and len(imus) == 60
    assert info.to_dict()["topics"] == [
        {
            "name": "/os/imu",
            "type": "sensor_msgs/Imu",
            "count": 60,
            "rate_hz": pytest.approx(100.0, abs=1e-3),
        },
        {
            "name": "/os/points",
            "type": "sensor_msgs/PointCloud2",
            "count": 6,
            "rate_hz": pytest.approx(10.0, abs=1e-3),
        },
    ]
    for (t, arr), s in zip(clouds, scans, strict=True):
        assert abs(s.t0 - t) < 1e-6
        np.testing.assert_array_equal(s.points[:, 0], arr["x"])
        np.testing.assert_array_equal(s.line, arr["ring"].astype(np.uint8))
        np.testing.assert_allclose(s.offsets, arr["t"] * 1e-9, atol=1e-7)  # uint32 ns, relative
    np.testing.assert_allclose(imus[0].accel, [0.1, 0.0, 9.81])
    np.testing.assert_allclose(imus[0].gyro, [0.1, -0.2, 0.3])


def test_rosbag2_mcap_folder_with_custom_msg_cdr(tmp_path: Path) -> None:
    """rosbags' ROS2 writer (MCAP storage, CDR CustomMsg from its serializer) reads back."""
    store = ros2_store()
    T = store.types
    pkg = "livox_ros_driver2/msg/"
    folder = tmp_path / "ros2bag"
    rng = np.random.default_rng(2)
    written = []
    with Ros2Writer(folder, version=8, storage_plugin=StoragePlugin.MCAP) as w:
        c = w.add_connection("/livox/lidar", pkg + "CustomMsg", typestore=store)
        ci = w.add_connection("/livox/imu", "sensor_msgs/msg/Imu", typestore=store)
        for k in range(4):
            t_ns = 1_700_000_000_000_000_000 + k * 100_000_000
            for j in range(20):
                ti = t_ns * 1e-9 + 0.005 * j
                m = _imu_msg(store, ti, (0.0, 0.0, 1.0), ros1=False)
                w.write(ci, round(ti * 1e9), store.serialize_cdr(m, "sensor_msgs/msg/Imu"))
            n = 50
            xyz = rng.normal(0, 3, (n, 3)).astype(np.float32)
            off = np.sort(rng.integers(0, 100_000_000, n))
            pts = [
                T[pkg + "CustomPoint"](
                    offset_time=int(o),
                    x=float(p[0]),
                    y=float(p[1]),
                    z=float(p[2]),
                    reflectivity=7,
                    tag=0,
                    line=k,
                )
                for o, p in zip(off, xyz, strict=True)
            ]
            msg = T[pkg + "CustomMsg"](
                header=T["std_msgs/msg/Header"](
                    stamp=T["builtin_interfaces/msg/Time"](sec=t_ns // 10**9, nanosec=t_ns % 10**9),
                    frame_id="livox_frame",
                ),
                timebase=t_ns,
                point_num=n,
                lidar_id=0,
                rsvd=np.zeros(3, np.uint8),
                points=pts,
            )
            w.write(c, t_ns, store.serialize_cdr(msg, pkg + "CustomMsg"))
            written.append((t_ns, xyz, off))
    with open_recording(folder) as rec:
        assert rec.container == "ros2-bag-mcap"
        assert rec.imu_units == "g"
        scans, imus = _split(list(rec.messages()))
    assert len(scans) == 4 and len(imus) == 80
    np.testing.assert_allclose(imus[0].accel, [0, 0, STANDARD_GRAVITY])
    for (t_ns, xyz, off), s in zip(written, scans, strict=True):
        assert s.t0 == t_ns * 1e-9
        np.testing.assert_array_equal(s.points, xyz)
        np.testing.assert_allclose(s.offsets, off * 1e-9, atol=1e-9)


def test_imu_decoder_matches_rosbags_both_formats() -> None:
    for store, ros1 in ((ros1_store(), True), (ros2_store(), False)):
        m = _imu_msg(store, 12.5, (1.0, 2.0, 3.0), ros1)
        raw = (store.serialize_ros1 if ros1 else store.serialize_cdr)(m, "sensor_msgs/msg/Imu")
        t, gyro, acc = decode_imu(bytes(raw), cdr=not ros1)
        assert t == 12.5
        np.testing.assert_array_equal(gyro, [0.1, -0.2, 0.3])
        np.testing.assert_array_equal(acc, [1.0, 2.0, 3.0])


def test_cloud_time_field_detection() -> None:
    """Seconds vs ns, absolute vs relative, split sec+nsec, and no time field at all."""
    store = ros2_store()
    rng = np.random.default_rng(4)
    t_h = 1_650_000_000.5
    n = 100
    rel_s = np.sort(rng.uniform(0, 0.1, n))

    def cloud(names_formats: list[tuple[str, str, int]], values: dict) -> LidarScan:
        dt = np.dtype([(nm, f) for nm, f, _ in names_formats])
        arr = np.zeros(n, dt)
        arr["x"] = rng.uniform(1, 2, n)
        for k, v in values.items():
            arr[k] = v
        fields = [(nm, d) for nm, _, d in names_formats]
        raw = store.serialize_cdr(
            _cloud_msg(store, t_h, arr, fields, False), "sensor_msgs/msg/PointCloud2"
        )
        return decode_cloud(bytes(raw), cdr=True)

    xyz = [("x", "<f4", 7), ("y", "<f4", 7), ("z", "<f4", 7)]
    cases = {
        "rel_s": (xyz + [("time", "<f4", 7)], {"time": rel_s}),
        "abs_ns_f64": (xyz + [("timestamp", "<f8", 8)], {"timestamp": (t_h + rel_s) * 1e9}),
        "abs_s_f64": (xyz + [("time_stamp", "<f8", 8)], {"time_stamp": t_h + rel_s}),
        "rel_ns_u32": (xyz + [("t", "<u4", 6)], {"t": np.round(rel_s * 1e9)}),
        "rel_us_u32": (xyz + [("offset_time", "<u4", 6)], {"offset_time": np.round(rel_s * 1e6)}),
        "split": (
            xyz + [("time_sec", "<u4", 6), ("time_nsec", "<u4", 6)],
            {"time_sec": np.floor(t_h + rel_s), "time_nsec": np.round(((t_h + rel_s) % 1) * 1e9)},
        ),
    }
    for name, (nf, vals) in cases.items():
        s = cloud(nf, vals)
        assert s.has_point_times, name
        assert abs(s.t0 - t_h) < 1e-6, name
        np.testing.assert_allclose(s.offsets, rel_s, atol=2e-6, err_msg=name)
    s = cloud(xyz, {})
    assert not s.has_point_times and s.t0 == t_h and (s.offsets == 0).all()


def test_scan_filter() -> None:
    pts = np.array(
        [[0.1, 0, 0], [1, 0, 0], [5, 0, 0], [50, 0, 0], [np.nan, 0, 0], [0, 0, 0], [2, 0, 0]]
    )
    tags = np.array([0, 0, 0x01, 0, 0, 0, 0x10], np.uint8)
    s = LidarScan.from_points(0.0, pts, tag=tags)
    out = ScanFilter(blind=0.5, max_range=40).apply(s)
    np.testing.assert_array_equal(out.points[:, 0], [1, 2])  # noise tag 0x01 and 50 m gone
    out = ScanFilter(blind=0.5, drop_noise_tags=False).apply(s)
    np.testing.assert_array_equal(out.points[:, 0], [1, 5, 50, 2])
    out = ScanFilter(blind=0.0, drop_noise_tags=False, every_nth=2).apply(s)
    np.testing.assert_array_equal(out.points[:, 0], np.float32([0.1, 5, 2]))


def test_scan_filter_in_reader_and_topic_override(tmp_path: Path) -> None:
    p = write_recording(tmp_path / "f.bag", random_mid360_messages(0.2, 500, seed=9))
    with open_recording(
        p, scan_filter=ScanFilter(blind=0.0, every_nth=5, drop_noise_tags=False)
    ) as rec:
        scans, _ = _split(list(rec.messages()))
    assert [s.num_points for s in scans] == [100, 100]
    with open_recording(p, imu_units="mps2") as rec:
        _, imus = _split(list(rec.messages()))
    assert rec.imu_units == "mps2" and abs(np.linalg.norm(imus[0].accel) - 1.0) < 0.05


def test_write_recording_is_atomic_and_streams(tmp_path: Path) -> None:
    target = tmp_path / "a.bag"
    write_recording(target, random_mid360_messages(0.2, 100))
    before = target.read_bytes()

    def broken():
        yield from random_mid360_messages(0.1, 100)
        raise RuntimeError("simulator died")

    with pytest.raises(RuntimeError):
        write_recording(target, broken())
    assert target.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.bag"]


def test_ply_and_ascii_pcd_folders(tmp_path: Path) -> None:
    """PLY scans with a relative time field; ascii PCD scans without one (stamps from names)."""
    rng = np.random.default_rng(8)
    ply_dir, pcd_dir = tmp_path / "ply", tmp_path / "pcd"
    ply_dir.mkdir()
    pcd_dir.mkdir()
    truth = []
    for k in range(3):
        n = 200 + k
        xyz = rng.normal(0, 4, (n, 3)).astype(np.float32)
        t = np.sort(rng.uniform(0, 0.1, n)).astype(np.float32)
        stamp_ns = 1_700_000_000_000_000_000 + k * 100_000_000
        arr = np.zeros(
            n, [("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("intensity", "<f4"), ("t", "<f4")]
        )
        arr["x"], arr["y"], arr["z"], arr["t"] = xyz[:, 0], xyz[:, 1], xyz[:, 2], t
        head = (
            f"ply\nformat binary_little_endian 1.0\nelement vertex {n}\nproperty float x\n"
            "property float y\nproperty float z\nproperty float intensity\nproperty float t\n"
            "end_header\n"
        )
        (ply_dir / f"{stamp_ns}.ply").write_bytes(head.encode() + arr.tobytes())
        rows = "\n".join(f"{a:.6f} {b:.6f} {c:.6f}" for a, b, c in xyz.tolist())
        (pcd_dir / f"{stamp_ns // 1000}.pcd").write_text(
            "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\n"
            f"WIDTH {n}\nHEIGHT 1\nPOINTS {n}\nDATA ascii\n{rows}\n"
        )
        truth.append((stamp_ns * 1e-9, xyz, t))
    with open_recording(ply_dir) as rec:
        assert rec.container == "ply-folder" and rec.num_scans == 3 and rec.imu_topic is None
        scans, _ = _split(list(rec.messages()))
    for (t0, xyz, t), s in zip(truth, scans, strict=True):
        assert s.t0 == pytest.approx(t0, abs=1e-6) and s.has_point_times
        np.testing.assert_array_equal(s.points, xyz)
        np.testing.assert_allclose(s.offsets, t, atol=1e-6)
    with open_recording(pcd_dir) as rec:
        assert rec.container == "pcd-folder"
        scans, _ = _split(list(rec.messages()))
    for (t0, xyz, _), s in zip(truth, scans, strict=True):
        assert s.t0 == pytest.approx(t0, abs=1e-6) and not s.has_point_times  # µs file names
        np.testing.assert_allclose(s.points, xyz, atol=1e-6)


def test_written_files_have_normal_permissions(tmp_path: Path) -> None:
    import os
    import stat

    mask = os.umask(0)
    os.umask(mask)
    for suffix in (".bag", ".mcap"):
        p = write_recording(tmp_path / f"perm{suffix}", random_mid360_messages(0.1, 10))
        assert stat.S_IMODE(p.stat().st_mode) == 0o666 & ~mask


def test_ros1_livox_ros_driver_custom_msg_and_reordering(tmp_path: Path) -> None:
    """The old ROS1 driver's type name reads too; scans recorded after their IMU sort in."""
    store = ros1_store()
    src = list(random_mid360_messages(0.5, 400, seed=12))
    p = tmp_path / "old_driver.bag"
    with Ros1Writer(p) as w:
        c = w.add_connection("/livox/lidar", "livox_ros_driver/msg/CustomMsg", typestore=store)
        ci = w.add_connection("/livox/imu", "sensor_msgs/msg/Imu", typestore=store)
        pending: list[LidarScan] = []
        for m in src:  # publish each scan when its sweep ends, as the driver does
            if isinstance(m, LidarScan):
                pending.append(m)
                continue
            while pending and pending[0].t0 + 0.1 <= m.t:
                s = pending.pop(0)
                w.write(c, round((s.t0 + 0.1) * 1e9), encode_custom_ros1(s))
            raw = store.serialize_ros1(
                _imu_msg(store, m.t, m.accel / STANDARD_GRAVITY, True), "sensor_msgs/msg/Imu"
            )
            w.write(ci, round(m.t * 1e9), raw)
        for s in pending:
            w.write(c, round((s.t0 + 0.1) * 1e9), encode_custom_ros1(s))
    with open_recording(p) as rec:
        assert rec.info().topics[1].type == "livox_ros_driver/CustomMsg"
        got = list(rec.messages())
    assert rec.warnings == []
    keys = [m.t0 if isinstance(m, LidarScan) else m.t for m in got]
    assert keys == sorted(keys)
    scans, imus = _split(got)
    assert len(scans) == 5 and len(imus) == 100
    for a, b in zip(_split(src)[0], scans, strict=True):
        np.testing.assert_array_equal(a.points, b.points)


def test_info_cli_options(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    import json

    from luojia_cli.main import run

    p = write_recording(tmp_path / "c.mcap", random_mid360_messages(0.5, 200))
    assert (
        run(["info", str(p), "--json", "--imu-units", "mps2", "--lidar-topic", "/livox/lidar"]) == 0
    )
    data = json.loads(capsys.readouterr().out)
    # the keys and their order are a contract (RecordingInfo's fields)
    assert list(data) == [
        "path",
        "container",
        "duration_s",
        "topics",
        "lidar_topic",
        "imu_topic",
        "num_scans",
        "points_per_scan_median",
        "has_point_times",
        "imu_units",
        "clock_offset_s",
        "warnings",
    ]
    assert [list(t) for t in data["topics"]] == [["name", "type", "count", "rate_hz"]] * 2
    assert data["imu_units"] == "mps2" and data["container"] == "mcap-ros2"
    assert data["points_per_scan_median"] == 200 and data["duration_s"] == pytest.approx(0.495)
    assert run(["info", str(p)]) == 0
    out = capsys.readouterr().out
    assert "/livox/lidar (LiDAR)" in out and "200.00" in out and "g (scaled by 9.80665)" in out
    assert run(["info", str(p), "--imu-units", "furlongs"]) == 2
    assert run(["info", str(p), "--imu-topic", "/nope"]) == 2
    assert "no IMU topic '/nope'" in capsys.readouterr().err


def test_pcd_folder_without_stamped_names(tmp_path: Path) -> None:
    """Names that are not stamps: absolute point times place the scans (no spacing warning)."""
    from support.io_streams import write_scan_pcd

    scans_in = [m for m in random_mid360_messages(0.3, 100, seed=4) if isinstance(m, LidarScan)]
    for k, s in enumerate(scans_in):
        write_scan_pcd(tmp_path / f"scan_{k:03d}.pcd", s)
    with open_recording(tmp_path) as rec:
        scans, _ = _split(list(rec.messages()))
    assert rec.warnings == []
    for a, b in zip(scans_in, scans, strict=True):
        assert b.t0 == pytest.approx(a.t0 + float(a.offsets.min()), abs=1e-6)
        np.testing.assert_allclose(b.t0 + b.offsets, a.t0 + a.offsets.astype(np.float64), atol=2e-6)


def test_binary_compressed_pcd_folder(tmp_path: Path) -> None:
    """PCL's LZF-compressed PCD (written here by open3d, as pcl_io does) with a time field."""
    import open3d as o3d

    rng = np.random.default_rng(11)
    truth = []
    for k in range(3):
        n = 300 + k
        xyz = rng.normal(0, 5, (n, 3)).astype(np.float32)
        t = np.sort(rng.uniform(0, 0.1, n)).astype(np.float32)
        inten = rng.uniform(0, 255, n).astype(np.float32)
        pc = o3d.t.geometry.PointCloud()
        pc.point.positions = o3d.core.Tensor(xyz)
        pc.point.intensity = o3d.core.Tensor(inten[:, None])
        pc.point.t = o3d.core.Tensor(t[:, None])
        stamp_ns = 1_700_000_000_000_000_000 + k * 100_000_000
        path = tmp_path / f"{stamp_ns}.pcd"
        assert o3d.t.io.write_point_cloud(str(path), pc, write_ascii=False, compressed=True)
        assert b"DATA binary_compressed" in path.read_bytes()[:400]
        truth.append((stamp_ns * 1e-9, xyz, t, inten))
    with open_recording(tmp_path) as rec:
        assert rec.container == "pcd-folder"
        scans, _ = _split(list(rec.messages()))
    assert len(scans) == 3
    for (t0, xyz, t, inten), s in zip(truth, scans, strict=True):
        assert s.t0 == pytest.approx(t0, abs=1e-6) and s.has_point_times
        np.testing.assert_array_equal(s.points, xyz)
        np.testing.assert_allclose(s.offsets, t, atol=1e-6)
        np.testing.assert_allclose(s.intensity, inten, atol=1e-3)


def test_corrupt_binary_compressed_pcd_is_a_one_line_error(tmp_path: Path) -> None:
    head = (
        b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\n"
        b"WIDTH 10\nHEIGHT 1\nPOINTS 10\nDATA binary_compressed\n"
    )
    (tmp_path / "1700000000000000000.pcd").write_bytes(
        head + np.array([1000, 120], "<u4").tobytes() + b"\x00" * 16
    )
    from luojia_map.errors import RecordingError

    with pytest.raises(RecordingError, match="sizes do not match"):
        with open_recording(tmp_path) as rec:
            list(rec.messages())
