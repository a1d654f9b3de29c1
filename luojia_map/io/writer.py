"""Write scans and IMU samples as the MID-360 driver would record them.

``.bag`` gives a ROS1 bag with ``livox_ros_driver2/CustomMsg`` (the driver's default
xfer_format 1) and ``sensor_msgs/Imu``; ``.mcap`` gives a ROS2 MCAP file with
``sensor_msgs/msg/PointCloud2`` in the driver's xfer_format 0 layout (x, y, z, intensity
float32, tag, line uint8, timestamp float64 absolute ns, 26 bytes/point); ``.db3`` or a bare
folder gives a ROS2 sqlite3 bag folder with the same PointCloud2 messages. Acceleration is
divided by g when ``accel_in_g``, as the driver does (it violates REP-145). Every container is
written under a temporary name and renamed into place, message by message (bounded memory).
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path

import numpy as np
from rosbags.typesys.store import Typestore

from luojia_map.errors import OutputError
from luojia_map.io.codec import LIVOX_CLOUD, encode_custom_ros1, livox_cloud_points, split_stamp
from luojia_map.io.msgdefs import (
    CUSTOM_MSG_TYPE,
    IMU_TYPE,
    POINTCLOUD2_TYPE,
    ros1_store,
    ros2_store,
)
from luojia_map.outputs import atomic_path
from luojia_map.sensors import IMU_TOPIC, LIDAR_TOPIC
from luojia_map.types import STANDARD_GRAVITY, ImuSample, LidarScan

LIDAR_FRAME = "livox_frame"
IMU_FRAME = "livox_frame"

_Serializer = Callable[[LidarScan | ImuSample, int], tuple[str, int, bytes]]
#: Topic names by stream: ``{"lidar": ..., "imu": ...}``.
Topics = dict[str, str]


def _field_offsets(dt: np.dtype) -> dict[str, int]:
    fields = dt.fields
    assert fields is not None  # a structured dtype
    return {name: int(f[1]) for name, f in fields.items()}


#: Byte offset of each field of the xfer-0 point, for the PointField list.
_LIVOX_OFFSETS = _field_offsets(LIVOX_CLOUD)


def _stamp_ns(t: float) -> int:
    sec, nsec = split_stamp(t)
    return sec * 1_000_000_000 + nsec


def _imu_msg(store: Typestore, s: ImuSample, accel_in_g: bool, seq: int) -> object:
    T = store.types
    sec, nsec = split_stamp(s.t)
    acc = np.asarray(s.accel, np.float64) / (STANDARD_GRAVITY if accel_in_g else 1.0)
    gyr = np.asarray(s.gyro, np.float64)
    Header = T["std_msgs/msg/Header"]
    stamp = T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec)
    header = (
        Header(seq=seq, stamp=stamp, frame_id=IMU_FRAME)
        if _header_has_seq(store)
        else Header(stamp=stamp, frame_id=IMU_FRAME)
    )
    cov = np.zeros(9, np.float64)
    ocov = cov.copy()
    ocov[0] = -1.0  # REP-145: orientation not provided
    V = T["geometry_msgs/msg/Vector3"]
    return T["sensor_msgs/msg/Imu"](
        header=header,
        orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
        orientation_covariance=ocov,
        angular_velocity=V(x=float(gyr[0]), y=float(gyr[1]), z=float(gyr[2])),
        angular_velocity_covariance=cov,
        linear_acceleration=V(x=float(acc[0]), y=float(acc[1]), z=float(acc[2])),
        linear_acceleration_covariance=cov,
    )


def _header_has_seq(store: Typestore) -> bool:
    """ROS1 headers carry a sequence number, ROS2 headers do not."""
    return any(name == "seq" for name, _ in store.fielddefs["std_msgs/msg/Header"][1])


def _cloud2_msg(scan: LidarScan) -> object:
    """A rosbags PointCloud2 object in the livox xfer-0 layout; data is one numpy buffer."""
    T = ros2_store().types
    sec, nsec = split_stamp(scan.t0)
    PF = T["sensor_msgs/msg/PointField"]
    fields = [
        PF(name=name, offset=_LIVOX_OFFSETS[name], datatype=dt, count=1)
        for name, dt in (
            ("x", 7),
            ("y", 7),
            ("z", 7),
            ("intensity", 7),
            ("tag", 2),
            ("line", 2),
            ("timestamp", 8),
        )
    ]
    data = livox_cloud_points(scan).view(np.uint8).reshape(-1)
    n = scan.num_points
    return T["sensor_msgs/msg/PointCloud2"](
        header=T["std_msgs/msg/Header"](
            stamp=T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec),
            frame_id=scan.frame_id or LIDAR_FRAME,
        ),
        height=1,
        width=n,
        fields=fields,
        is_bigendian=False,
        point_step=LIVOX_CLOUD.itemsize,
        row_step=LIVOX_CLOUD.itemsize * n,
        data=data,
        is_dense=True,
    )


def _ros1_serializer(accel_in_g: bool) -> _Serializer:
    store = ros1_store()

    def ser(m: LidarScan | ImuSample, seq: int) -> tuple[str, int, bytes]:
        if isinstance(m, LidarScan):
            return "lidar", _stamp_ns(m.t0), encode_custom_ros1(m, seq)
        msg = _imu_msg(store, m, accel_in_g, seq)
        return "imu", _stamp_ns(m.t), bytes(store.serialize_ros1(msg, IMU_TYPE))

    return ser


def _ros2_serializer(accel_in_g: bool) -> _Serializer:
    store = ros2_store()

    def ser(m: LidarScan | ImuSample, seq: int) -> tuple[str, int, bytes]:
        if isinstance(m, LidarScan):
            data = store.serialize_cdr(_cloud2_msg(m), POINTCLOUD2_TYPE)
            return "lidar", _stamp_ns(m.t0), bytes(data)
        msg = _imu_msg(store, m, accel_in_g, seq)
        return "imu", _stamp_ns(m.t), bytes(store.serialize_cdr(msg, IMU_TYPE))

    return ser


def _serialized(
    messages: Iterable[object], ser: _Serializer
) -> Iterator[tuple[int, str, int, bytes]]:
    """``(seq, "lidar" | "imu", stamp ns, bytes)`` per message; anything else is refused."""
    for seq, m in enumerate(messages):
        if not isinstance(m, LidarScan | ImuSample):
            raise OutputError(
                f"write_recording got a {type(m).__name__}, not a LidarScan/ImuSample"
            )
        kind, t_ns, data = ser(m, seq)
        yield seq, kind, t_ns, data


def _write_bag(tmp: Path, messages: Iterable[object], topics: Topics, accel_in_g: bool) -> None:
    from rosbags.rosbag1 import Writer

    store = ros1_store()
    with Writer(tmp) as w:
        conns = {
            "lidar": w.add_connection(topics["lidar"], CUSTOM_MSG_TYPE, typestore=store),
            "imu": w.add_connection(topics["imu"], IMU_TYPE, typestore=store),
        }
        for _, kind, t_ns, data in _serialized(messages, _ros1_serializer(accel_in_g)):
            w.write(conns[kind], t_ns, data)


def _write_mcap(tmp: Path, messages: Iterable[object], topics: Topics, accel_in_g: bool) -> None:
    from mcap.writer import CompressionType, Writer

    store = ros2_store()
    with tmp.open("wb") as fh:
        # No chunk compression (rosbag2's MCAP default): LiDAR floats barely compress, and
        # decompressing them would dominate reading
        w = Writer(fh, compression=CompressionType.NONE)
        w.start(profile="ros2", library="luojia-map")
        chans = {}
        for kind, msgtype in (("lidar", POINTCLOUD2_TYPE), ("imu", IMU_TYPE)):
            text, _ = store.generate_msgdef(msgtype, ros_version=2)
            sid = w.register_schema(name=msgtype, encoding="ros2msg", data=text.encode())
            chans[kind] = w.register_channel(topics[kind], message_encoding="cdr", schema_id=sid)
        for seq, kind, t_ns, data in _serialized(messages, _ros2_serializer(accel_in_g)):
            w.add_message(chans[kind], log_time=t_ns, data=data, publish_time=t_ns, sequence=seq)
        w.finish()


def _write_rosbag2(
    folder: Path, messages: Iterable[object], topics: Topics, accel_in_g: bool
) -> None:
    from rosbags.rosbag2 import StoragePlugin, Writer

    store = ros2_store()
    with Writer(folder, version=8, storage_plugin=StoragePlugin.SQLITE3) as w:
        conns = {
            "lidar": w.add_connection(topics["lidar"], POINTCLOUD2_TYPE, typestore=store),
            "imu": w.add_connection(topics["imu"], IMU_TYPE, typestore=store),
        }
        for _, kind, t_ns, data in _serialized(messages, _ros2_serializer(accel_in_g)):
            w.write(conns[kind], t_ns, data)


def write_recording(
    path: str | os.PathLike[str],
    messages: Iterable[LidarScan | ImuSample],
    *,
    lidar_topic: str = LIDAR_TOPIC,
    imu_topic: str = IMU_TOPIC,
    accel_in_g: bool = True,
) -> Path:
    """Write ``messages`` (in time order, accel in m/s²) to a recording chosen by suffix.

    Returns the path written: the file for ``.bag``/``.mcap``; for ``.db3`` the bag folder
    ``<parent>/<stem>/`` (holding ``<stem>.db3`` and ``metadata.yaml``); for a suffix-less
    path that folder itself. An existing file or folder at the target is replaced.
    """
    path = Path(path)
    topics = {"lidar": lidar_topic, "imu": imu_topic}
    suffix = path.suffix.lower()
    try:
        if suffix in (".bag", ".mcap"):
            with atomic_path(path) as tmp:
                if suffix == ".bag":
                    tmp.unlink()  # rosbags refuses to open an existing file
                    _write_bag(tmp, messages, topics, accel_in_g)
                else:
                    _write_mcap(tmp, messages, topics, accel_in_g)
                    _default_mode(tmp)
            return path
        if suffix in (".db3", ""):
            folder = path.with_suffix("") if suffix else path
            _write_folder_atomic(folder, messages, topics, accel_in_g)
            return folder
    except OutputError:
        raise
    except OSError as exc:
        raise OutputError(f"{path}: cannot write recording: {exc}") from exc
    raise OutputError(f"{path}: unknown recording suffix {path.suffix!r} (use .bag, .mcap or .db3)")


def _default_mode(path: Path) -> None:
    """Give a mkstemp file (0600) the mode a plain ``open`` would have (0666 & ~umask)."""
    mask = os.umask(0)
    os.umask(mask)
    os.chmod(path, 0o666 & ~mask)


def _write_folder_atomic(
    folder: Path, messages: Iterable[object], topics: Topics, accel_in_g: bool
) -> None:
    """Build the bag folder in a hidden temporary parent, then rename it into place."""
    folder.parent.mkdir(parents=True, exist_ok=True)
    if folder.exists() and not folder.is_dir():
        raise OutputError(f"{folder} exists and is not a folder")
    tmp_parent = Path(tempfile.mkdtemp(prefix=f".{folder.name}.", dir=folder.parent))
    old: Path | None = None
    try:
        built = tmp_parent / folder.name
        _write_rosbag2(built, messages, topics, accel_in_g)
        if folder.exists():
            old = tmp_parent / (folder.name + ".old")
            os.replace(folder, old)
        os.replace(built, folder)
    finally:
        with contextlib.suppress(OSError):
            shutil.rmtree(tmp_parent)
