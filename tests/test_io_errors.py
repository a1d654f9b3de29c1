"""Bad input gives our own one-line error; truncated recordings give their prefix + a warning."""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pytest
from rosbags.rosbag1 import Writer as Ros1Writer

from luojia_cli.main import run
from luojia_map.errors import InputError, RecordingError
from luojia_map.io import open_recording, write_recording
from luojia_map.io.codec import DecodeError, decode_cloud
from luojia_map.io.msgdefs import ros1_store
from luojia_map.types import ImuSample, LidarScan

from support.io_streams import random_mid360_messages


def _scans(path: Path, **kw) -> tuple[list[LidarScan], list[ImuSample], list[str]]:
    with open_recording(path, **kw) as rec:
        msgs = list(rec.messages())
    return (
        [m for m in msgs if isinstance(m, LidarScan)],
        [m for m in msgs if isinstance(m, ImuSample)],
        rec.warnings,
    )


def test_missing_file_and_unknown_container(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(RecordingError, match="no such file"):
        open_recording(tmp_path / "nope.bag")
    (tmp_path / "notes.txt").write_text("hello")
    with pytest.raises(RecordingError, match=r"unknown container '\.txt'"):
        open_recording(tmp_path / "notes.txt")
    (tmp_path / "empty").mkdir()
    with pytest.raises(RecordingError, match="neither a ROS2 bag"):
        open_recording(tmp_path / "empty")
    with pytest.raises(InputError, match="imu_units"):
        open_recording(tmp_path / "notes.txt", imu_units="furlongs")
    assert run(["info", str(tmp_path / "nope.bag")]) == 2
    err = capsys.readouterr().err.strip()
    assert "nope.bag" in err and "no such file" in err and "Traceback" not in err


def test_corrupt_bag_and_mcap(tmp_path: Path) -> None:
    good = write_recording(tmp_path / "g.bag", random_mid360_messages(0.3, 200))
    data = bytearray(good.read_bytes())
    bad = tmp_path / "bad.bag"
    bad.write_bytes(b"#ROSBAG V1.2\n" + bytes(data[13:]))
    with pytest.raises(RecordingError, match=r"not a ROS1 bag v2\.0"):
        open_recording(bad)
    bad.write_bytes(b"garbage that is not a bag at all")
    with pytest.raises(RecordingError, match=r"bad\.bag: corrupt ROS1 bag.*rosbag reindex"):
        open_recording(bad)
    data[13:17] = struct.pack("<I", 0x7FFFFFFF)  # bag header record claims a 2 GB header
    bad.write_bytes(bytes(data))
    with pytest.raises(RecordingError, match="corrupt ROS1 bag: no bag header record"):
        open_recording(bad)
    m = write_recording(tmp_path / "g.mcap", random_mid360_messages(0.3, 200)).read_bytes()
    badm = tmp_path / "bad.mcap"
    badm.write_bytes(b"\x00" * 8 + m[8:])
    with pytest.raises(RecordingError, match=r"bad\.mcap: corrupt MCAP: bad magic.*mcap recover"):
        open_recording(badm)
    badm.write_bytes(b"")
    with pytest.raises(RecordingError, match="empty file"):
        open_recording(badm)


def _only_imu_bag(path: Path) -> None:
    store = ros1_store()
    T = store.types
    with Ros1Writer(path) as w:
        c = w.add_connection("/imu", "sensor_msgs/msg/Imu", typestore=store)
        V = T["geometry_msgs/msg/Vector3"]
        for k in range(5):
            msg = T["sensor_msgs/msg/Imu"](
                header=T["std_msgs/msg/Header"](
                    seq=k, stamp=T["builtin_interfaces/msg/Time"](sec=1, nanosec=k), frame_id=""
                ),
                orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
                orientation_covariance=np.zeros(9),
                angular_velocity=V(x=0.0, y=0.0, z=0.0),
                angular_velocity_covariance=np.zeros(9),
                linear_acceleration=V(x=0.0, y=0.0, z=9.8),
                linear_acceleration_covariance=np.zeros(9),
            )
            w.write(c, 1_000_000_000 + k, store.serialize_ros1(msg, "sensor_msgs/msg/Imu"))


def test_no_lidar_topic(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    p = tmp_path / "imu_only.bag"
    _only_imu_bag(p)
    with pytest.raises(RecordingError, match=r"no LiDAR topic .*topics: /imu \(sensor_msgs/Imu\)"):
        open_recording(p)
    assert run(["info", str(p)]) == 2
    assert "no LiDAR topic" in capsys.readouterr().err
    # written by us with IMU only: the LiDAR connection exists but is empty
    q = write_recording(
        tmp_path / "imu_only2.bag",
        (m for m in random_mid360_messages(0.3, 10) if isinstance(m, ImuSample)),
    )
    with pytest.raises(RecordingError, match="holds no messages"):
        open_recording(q)
    good = write_recording(tmp_path / "g.bag", random_mid360_messages(0.2, 100))
    with pytest.raises(RecordingError, match="no LiDAR topic '/velodyne'"):
        open_recording(good, lidar_topic="/velodyne")
    with pytest.raises(RecordingError, match="no IMU topic '/livox/lidar'"):
        open_recording(good, imu_topic="/livox/lidar")


def test_empty_scans(tmp_path: Path) -> None:
    def stream(empty_every: int):
        for k, m in enumerate(m for m in random_mid360_messages(0.5, 300) if True):
            if isinstance(m, LidarScan) and (empty_every == 1 or k % empty_every == 0):
                m = LidarScan.from_points(m.t0, np.zeros((0, 3)), offsets=np.zeros(0))
            yield m

    for suffix in (".bag", ".mcap"):
        p = write_recording(tmp_path / f"empty{suffix}", stream(1))
        with pytest.raises(RecordingError, match="all 5 LiDAR scans on /livox/lidar are empty"):
            _scans(p)
    # all-zero points (missing returns only) count as empty too
    zeros = (
        LidarScan.from_points(m.t0, np.zeros((50, 3)), offsets=np.zeros(50))
        if isinstance(m, LidarScan)
        else m
        for m in random_mid360_messages(0.3, 50)
    )
    p = write_recording(tmp_path / "zeros.bag", zeros)
    with pytest.raises(RecordingError, match="are empty"):
        _scans(p)
    with pytest.raises(RecordingError, match="are empty"):
        open_recording(p).info()
    assert run(["info", str(p)]) == 2


def test_some_empty_scans_are_skipped_with_a_warning(tmp_path: Path) -> None:
    src = list(random_mid360_messages(0.5, 300))
    idx = [i for i, m in enumerate(src) if isinstance(m, LidarScan)]
    src[idx[1]] = LidarScan.from_points(src[idx[1]].t0, np.zeros((0, 3)), offsets=np.zeros(0))
    p = write_recording(tmp_path / "some.mcap", iter(src))
    scans, _, warns = _scans(p)
    assert len(scans) == 4
    assert any("skipped 1 LiDAR scan(s) with no valid points" in w for w in warns)


def test_time_going_backwards_is_dropped_with_warning(tmp_path: Path) -> None:
    src = list(random_mid360_messages(1.0, 100))
    scans_in = [m for m in src if isinstance(m, LidarScan)]
    # the 6th scan and one IMU sample jump back in time (a clock reset)
    scans_in[5].t0 = scans_in[2].t0 - 0.05
    imus_in = [m for m in src if isinstance(m, ImuSample)]
    imus_in[50].t = imus_in[10].t
    p = write_recording(tmp_path / "back.bag", iter(src))
    scans, imus, warns = _scans(p)
    assert len(scans) == 9 and len(imus) == len(imus_in) - 1
    assert all(s.t0 != scans_in[5].t0 for s in scans)
    stamps = [m.t0 if isinstance(m, LidarScan) else m.t for m in scans + imus]
    assert len(stamps) == 9 + len(imus_in) - 1
    assert any("time went backwards: dropped 2 message(s)" in w for w in warns)


def _ros1_cloud_bytes(width: int, data: bytes, point_step: int = 16) -> bytes:
    """A ROS1 PointCloud2 built by hand (any claimed size), x/y/z/intensity float32."""
    out = struct.pack("<III", 0, 100, 0) + struct.pack("<I", 2) + b"os"
    out += struct.pack("<III", 1, width, 4)
    for i, n in enumerate("xyz"):
        out += struct.pack("<I", 1) + n.encode() + struct.pack("<IBI", 4 * i, 7, 1)
    out += struct.pack("<I", 9) + b"intensity" + struct.pack("<IBI", 12, 7, 1)
    out += struct.pack("<BII", 0, point_step, (point_step * width) & 0xFFFFFFFF)
    return out + struct.pack("<I", len(data)) + data + b"\x01"


def test_absurd_cloud_refused_before_allocating(tmp_path: Path) -> None:
    with pytest.raises(DecodeError, match="2147483648 points"):
        decode_cloud(_ros1_cloud_bytes(2**31, b"\x00" * 64), cdr=False)
    with pytest.raises(DecodeError, match="holds 64 bytes"):
        decode_cloud(_ros1_cloud_bytes(1000, b"\x00" * 64), cdr=False)
    with pytest.raises(DecodeError, match="truncated"):
        decode_cloud(_ros1_cloud_bytes(4, bytes(64))[:40], cdr=False)
    s = decode_cloud(_ros1_cloud_bytes(1, np.array([1, 2, 3, 4], "<f4").tobytes()), cdr=False)
    assert s.num_points == 1 and s.points.tolist() == [[1, 2, 3]] and not s.has_point_times
    # in a bag: the absurd message is skipped with a warning, the others read
    store = ros1_store()
    p = tmp_path / "absurd.bag"
    with Ros1Writer(p) as w:
        c = w.add_connection("/pts", "sensor_msgs/msg/PointCloud2", typestore=store)
        good = np.array([[1, 2, 3, 0], [4, 5, 6, 0]], "<f4").tobytes()
        w.write(c, 1, _ros1_cloud_bytes(2, good))
        w.write(c, 2, _ros1_cloud_bytes(2**31, good))
        w.write(c, 3, _ros1_cloud_bytes(2, good))
    scans, _, warns = _scans(p)
    assert len(scans) == 2
    assert any("skipped 1 undecodable message(s)" in w and "2147483648" in w for w in warns)


def _unindexed(bag: bytes) -> bytes:
    """What a killed recorder leaves: index_pos = 0 in the header and no index section."""
    i = bag.index(b"index_pos=") + len(b"index_pos=")
    (index_pos,) = struct.unpack_from("<Q", bag, i)
    return bag[:i] + b"\x00" * 8 + bag[i + 8 : index_pos]


def test_unindexed_bag_reads_everything_with_warning(tmp_path: Path) -> None:
    src = list(random_mid360_messages(1.0, 3000))
    p = write_recording(tmp_path / "full.bag", iter(src))
    cut = tmp_path / "killed.bag"
    cut.write_bytes(_unindexed(p.read_bytes()))
    with open_recording(cut) as rec:
        assert rec.num_scans == 10  # counted by a pass over the chunks
        scans, imus, warns = _scans(cut)
    assert len(scans) == 10 and len(imus) == 200
    assert any("has no index" in w and "rosbag reindex" in w for w in warns)
    ref = [m for m in src if isinstance(m, LidarScan)]
    np.testing.assert_array_equal(scans[-1].points, ref[-1].points)
    # the rosbags reader refuses the same file: ours is what makes it usable
    from rosbags.rosbag1 import Reader

    with pytest.raises(Exception, match=r"(?i)index"), Reader(cut):
        pass


@pytest.mark.parametrize("suffix", [".bag", ".mcap"])
def test_truncated_recording_reads_prefix(tmp_path: Path, suffix: str) -> None:
    src = list(random_mid360_messages(2.0, 3000))
    ref = [m for m in src if isinstance(m, LidarScan)]
    data = write_recording(tmp_path / f"full{suffix}", iter(src)).read_bytes()
    cut = tmp_path / f"cut{suffix}"
    cut.write_bytes(data[: int(len(data) * 0.6)])
    scans, _, warns = _scans(cut)
    assert 9 <= len(scans) < 20  # the scans before the cut, not a few chunks less
    for a, b in zip(ref, scans, strict=False):
        np.testing.assert_array_equal(a.points, b.points)
    assert any("cut short" in w and "complete messages before the cut" in w for w in warns)
    assert run(["info", str(cut)]) == 0


def _chunk_positions(bag: bytes) -> list[tuple[int, int, int]]:
    """(record start, header length, data length) of every chunk record, walking the file."""
    out, pos = [], 13
    while pos + 8 <= len(bag):
        (hlen,) = struct.unpack_from("<I", bag, pos)
        header = bag[pos + 4 : pos + 4 + hlen]
        (dlen,) = struct.unpack_from("<I", bag, pos + 4 + hlen)
        if b"op=\x05" in header:
            out.append((pos, hlen, dlen))
        pos += 8 + hlen + dlen
    return out


def test_killed_rosbag_record_with_open_chunk(tmp_path: Path) -> None:
    """rosbag record writes a chunk's size fields when the chunk closes; killed, they stay 0.

    The messages of that open chunk then follow its empty chunk record directly: they must
    still be read, up to the last complete one.
    """
    src = list(random_mid360_messages(2.0, 3000))
    bag = bytearray(_unindexed(write_recording(tmp_path / "full.bag", iter(src)).read_bytes()))
    pos, hlen, dlen = _chunk_positions(bytes(bag))[-1]
    header = bag[pos + 4 : pos + 4 + hlen]
    i = header.index(b"size=") + 5
    header[i : i + 4] = b"\x00\x00\x00\x00"
    bag[pos + 4 : pos + 4 + hlen] = header
    bag[pos + 4 + hlen : pos + 8 + hlen] = b"\x00\x00\x00\x00"
    cut = tmp_path / "killed.bag"
    cut.write_bytes(bytes(bag[: pos + 8 + hlen + dlen // 2]))
    scans, imus, warns = _scans(cut)
    ref = [m for m in src if isinstance(m, LidarScan)]
    n_chunks_before = len(_chunk_positions(bytes(bag))) - 1
    assert n_chunks_before >= 1
    assert 12 <= len(scans) < 20, len(scans)  # earlier chunks + half of the open one
    for a, b in zip(ref, scans, strict=False):
        np.testing.assert_array_equal(a.points, b.points)
    assert any("cut short" in w for w in warns) and any("no index" in w for w in warns)
    assert len(imus) >= 20 * len(scans) - 20
