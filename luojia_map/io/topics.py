"""Choose a recording's LiDAR and IMU topics by message type, or check the ones given."""

from __future__ import annotations

from pathlib import Path

from luojia_map.errors import RecordingError
from luojia_map.io.source import Source, TopicInfo

LIDAR_KINDS = ("custom", "cloud")  # CustomMsg before PointCloud2
IMU_KINDS = ("imu",)


def choose_topics(
    path: Path, src: Source, lidar_topic: str | None, imu_topic: str | None
) -> tuple[str, str | None]:
    """``(lidar_topic, imu_topic or None)``: the given ones checked, the missing ones found.

    Found topics are the busiest of the best kind; a choice among several is a warning on
    ``src``. Raises :class:`RecordingError` when there is no usable LiDAR topic.
    """
    names = ", ".join(f"{t.name} ({t.msgtype})" for t in src.topics) or "none"
    if lidar_topic is not None:
        t = _named(src, lidar_topic)
        if t is None or t.kind not in LIDAR_KINDS:
            raise RecordingError(f"{path}: no LiDAR topic {lidar_topic!r} (topics: {names})")
    else:
        lidar_topic = _found_lidar(path, src, names)
    if imu_topic is not None:
        t = _named(src, imu_topic)
        if t is None or t.kind not in IMU_KINDS:
            raise RecordingError(f"{path}: no IMU topic {imu_topic!r} (topics: {names})")
    else:
        imus = [t for t in _ranked(src.topics, IMU_KINDS) if t.count > 0]
        imu_topic = imus[0].name if imus else None
        if len(imus) > 1:
            src.warn(f"several IMU topics; using {imu_topic} (choose with --imu-topic)")
    return lidar_topic, imu_topic


def _found_lidar(path: Path, src: Source, names: str) -> str:
    cands = _ranked(src.topics, LIDAR_KINDS)
    why = likely_cause(src.warnings)
    because = f" ({why})" if why else ""
    if not cands:
        raise RecordingError(
            f"{path}: no LiDAR topic (livox CustomMsg or sensor_msgs/PointCloud2); topics: "
            f"{names}{because}"
        )
    if cands[0].count == 0:
        raise RecordingError(f"{path}: LiDAR topic {cands[0].name} holds no messages{because}")
    if len(cands) > 1:
        src.warn(f"several LiDAR topics; using {cands[0].name} (choose with --lidar-topic)")
    return cands[0].name


def _named(src: Source, name: str) -> TopicInfo | None:
    return next((t for t in src.topics if t.name == name), None)


def _ranked(topics: list[TopicInfo], kinds: tuple[str, ...]) -> list[TopicInfo]:
    """Candidates of the given kinds, best first: kind order, then most messages, then name."""
    return sorted(
        (t for t in topics if t.kind in kinds),
        key=lambda t: (kinds.index(t.kind or ""), -t.count, t.name),
    )


def likely_cause(warnings: list[str]) -> str:
    """The warning that best explains missing data (a cut, then any damage), or ''."""
    for key in ("cut short", "reading stopped", "skipped", "CRC", "no index"):
        for w in warnings:
            if key in w:
                return w
    return warnings[0] if warnings else ""
