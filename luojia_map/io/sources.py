"""Pick the container reader for a path: by magic bytes, suffix or folder contents.

The readers themselves live one family per module: :mod:`~luojia_map.io.ros1_source`,
:mod:`~luojia_map.io.mcap_source`, :mod:`~luojia_map.io.rosbag2_source` and
:mod:`~luojia_map.io.cloud_source`, all on the :class:`~luojia_map.io.source.Source` base.
"""

from __future__ import annotations

from pathlib import Path

from luojia_map.errors import RecordingError
from luojia_map.io.cloud_source import CloudFolderSource
from luojia_map.io.mcap_source import MCAP_HINT, MCAP_MAGIC, McapSource
from luojia_map.io.ros1_source import Ros1BagSource
from luojia_map.io.ros1bag import REPAIR_HINT
from luojia_map.io.rosbag2_source import Db3Source, rosbag2_folder
from luojia_map.io.source import Source

CLOUD_SUFFIXES = (".pcd", ".ply")
#: The files of a ``luojia map`` output folder (as luojia_map.pipeline writes them).
MAP_FOLDER_FILES = (
    "trajectory.tum",
    "odometry.tum",
    "map.ply",
    "survey.ply",
    "occupancy.bt",
    "report.json",
    "config.toml",
    "overview.png",
    "scans.csv",
    "report.html",
)


def is_map_folder(path: Path) -> bool:
    """Whether ``path`` is a folder ``luojia map`` wrote (its report.json beside its
    trajectory or map), which holds results, not a recording."""
    return (
        path.is_dir()
        and (path / "report.json").is_file()
        and ((path / "trajectory.tum").is_file() or (path / "map.ply").is_file())
    )


def open_source(path: Path) -> Source:
    """Choose the source for ``path`` by what it is (suffix, magic, folder contents)."""
    if not path.exists():
        raise RecordingError(f"{path}: no such file or folder")
    if path.is_dir():
        return _folder_source(path)
    try:
        with path.open("rb") as f:
            head = f.read(16)
    except OSError as exc:
        raise RecordingError(f"{path}: cannot read: {exc}") from exc
    if not head:
        raise RecordingError(f"{path}: empty file (0 bytes)")
    if head.startswith(b"#ROSBAG"):
        return Ros1BagSource(path)
    if head.startswith(MCAP_MAGIC):
        return McapSource(path)
    if head.startswith(b"SQLite format 3"):
        return (
            rosbag2_folder(path.parent)
            if (path.parent / "metadata.yaml").is_file()
            else Db3Source(path, [path])
        )
    return _unrecognised_file(path, head)


def _folder_source(path: Path) -> Source:
    """A ROS2 bag folder, or a folder of .pcd/.ply scans (not a map folder's map.ply)."""
    if is_map_folder(path):
        raise RecordingError(
            f"{path}: a luojia map folder (the results of `luojia map`), not a recording; "
            f"`luojia info {path}` summarises it, and its recording is what `luojia map` reads"
        )
    if (path / "metadata.yaml").is_file() or any(path.glob("*.db3")) or any(path.glob("*.mcap")):
        return rosbag2_folder(path)
    clouds = sorted(p for p in path.iterdir() if p.suffix.lower() in CLOUD_SUFFIXES)
    if clouds:
        if len({p.suffix.lower() for p in clouds}) > 1:
            raise RecordingError(f"{path}: folder mixes .pcd and .ply scans")
        return CloudFolderSource(path, clouds)
    raise RecordingError(
        f"{path}: folder is neither a ROS2 bag (metadata.yaml, .db3, .mcap) nor a folder "
        "of .pcd/.ply scans"
    )


def _unrecognised_file(path: Path, head: bytes) -> Source:
    """A file whose first bytes name no container: a single scan, or an error by suffix."""
    suffix = path.suffix.lower()
    if suffix == ".bag":
        raise RecordingError(
            f"{path}: corrupt ROS1 bag: it does not start with '#ROSBAG V2.0'; {REPAIR_HINT}"
        )
    if suffix == ".mcap":
        raise RecordingError(f"{path}: corrupt MCAP: bad magic {head[:8]!r}; {MCAP_HINT}")
    if suffix == ".db3":
        raise RecordingError(f"{path}: not an sqlite3 database (corrupt ROS2 bag?)")
    if suffix in CLOUD_SUFFIXES:
        return CloudFolderSource(path.parent, [path])
    raise RecordingError(
        f"{path}: unknown container {suffix or '(no suffix)'!r}; expected a ROS1 .bag, an .mcap, "
        "a ROS2 bag folder or a folder of .pcd/.ply scans"
    )
