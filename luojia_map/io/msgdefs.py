"""Message definitions and typestores: the Livox CustomMsg types rosbags does not ship.

The Livox drivers publish ``CustomMsg`` (ROS1 ``livox_ros_driver`` / ``livox_ros_driver2``,
ROS2 ``livox_ros_driver2/msg``); rosbags needs their definitions registered to write them
with the right md5sum / schema text, so every writer and test uses the stores built here.
"""

from __future__ import annotations

from functools import lru_cache

from rosbags.interfaces.typing import Typesdict
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

CUSTOM_POINT_MSG = """\
uint32 offset_time
float32 x
float32 y
float32 z
uint8 reflectivity
uint8 tag
uint8 line
"""

CUSTOM_MSG = """\
std_msgs/Header header
uint64 timebase
uint32 point_num
uint8 lidar_id
uint8[3] rsvd
{pkg}/CustomPoint[] points
"""

#: Packages whose CustomMsg/CustomPoint we register (same layout in all of them).
LIVOX_PACKAGES = ("livox_ros_driver", "livox_ros_driver2")

CUSTOM_MSG_TYPE = "livox_ros_driver2/msg/CustomMsg"
POINTCLOUD2_TYPE = "sensor_msgs/msg/PointCloud2"
IMU_TYPE = "sensor_msgs/msg/Imu"


def _register_livox(store: Typestore) -> Typestore:
    types: Typesdict = {}
    for pkg in LIVOX_PACKAGES:
        types.update(get_types_from_msg(CUSTOM_POINT_MSG, f"{pkg}/msg/CustomPoint"))
        types.update(get_types_from_msg(CUSTOM_MSG.format(pkg=pkg), f"{pkg}/msg/CustomMsg"))
    store.register(types)
    return store


@lru_cache(maxsize=1)
def ros1_store() -> Typestore:
    """ROS1 Noetic typestore with the Livox messages registered."""
    return _register_livox(get_typestore(Stores.ROS1_NOETIC))


@lru_cache(maxsize=1)
def ros2_store() -> Typestore:
    """ROS2 Humble typestore with the Livox messages registered."""
    return _register_livox(get_typestore(Stores.ROS2_HUMBLE))


def normalize_type(msgtype: str) -> str:
    """``pkg/Name`` for both ROS1 (``pkg/Name``) and ROS2 (``pkg/msg/Name``) spellings."""
    parts = [p for p in msgtype.strip().split("/") if p]
    if len(parts) == 3 and parts[1] == "msg":
        parts = [parts[0], parts[2]]
    return "/".join(parts)


@lru_cache(maxsize=256)
def message_kind(msgtype: str) -> str | None:
    """``"custom"``, ``"cloud"``, ``"imu"`` or None for a message type name."""
    t = normalize_type(msgtype)
    if t in ("livox_ros_driver/CustomMsg", "livox_ros_driver2/CustomMsg"):
        return "custom"
    if t == "sensor_msgs/PointCloud2":
        return "cloud"
    if t == "sensor_msgs/Imu":
        return "imu"
    return None
