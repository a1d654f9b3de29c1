"""The ``luojia info`` summary of a recording, as typed records with the JSON keys it prints.

Counts and the time span come from the container's index (or counting pass); points per scan,
per-point times, the clock offset and each sensor's own rate come from decoding the first
:data:`INFO_SCANS` scans and the IMU samples between them.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from luojia_map.io.source import TopicInfo
from luojia_map.types import ImuSample, LidarScan

#: Scans decoded for the statistics.
INFO_SCANS = 50


@dataclass
class TopicSummary:
    """One row of the topic table; ``rate_hz`` from the sensor's own stamps where decoded."""

    name: str
    type: str
    count: int
    rate_hz: float


@dataclass
class RecordingInfo:
    """What ``luojia info --json`` prints; :meth:`to_dict` gives its keys in this order."""

    path: str
    container: str
    duration_s: float
    topics: list[TopicSummary]
    lidar_topic: str
    imu_topic: str | None
    num_scans: int
    points_per_scan_median: float
    has_point_times: bool
    imu_units: str | None
    clock_offset_s: float | None
    warnings: list[str]

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass
class StampSample:
    """Point counts and stamps of the first scans and the IMU samples read alongside them."""

    points: list[int] = field(default_factory=list)
    lidar: list[float] = field(default_factory=list)
    imu: list[float] = field(default_factory=list)
    #: Whether the first scan carries per-point times (None: no scan read).
    has_point_times: bool | None = None

    @classmethod
    def read(cls, messages: Iterable[LidarScan | ImuSample]) -> StampSample:
        """Sample ``messages`` up to the :data:`INFO_SCANS`-th scan."""
        s = cls()
        for m in messages:
            if isinstance(m, LidarScan):
                s.points.append(m.num_points)
                s.lidar.append(m.t0)
                if s.has_point_times is None:
                    s.has_point_times = m.has_point_times
                if len(s.points) >= INFO_SCANS:
                    break
            else:
                s.imu.append(m.t)
        return s

    @property
    def points_median(self) -> float:
        return float(np.median(self.points)) if self.points else 0.0

    @property
    def clock_offset_s(self) -> float | None:
        """First IMU stamp minus first LiDAR stamp (None without both)."""
        return round(self.imu[0] - self.lidar[0], 6) if self.imu and self.lidar else None


def topic_rows(
    topics: list[TopicInfo],
    duration_s: float,
    sample: StampSample,
    lidar_topic: str,
    imu_topic: str | None,
) -> list[TopicSummary]:
    """The topic table, by name; the LiDAR and IMU rates from their own sampled stamps."""
    own = {lidar_topic: sample.lidar, imu_topic: sample.imu}
    rows = []
    for t in sorted(topics, key=lambda t: t.name):
        rate = (t.count - 1) / duration_s if duration_s > 0 and t.count > 1 else 0.0
        stamps = own.get(t.name)
        if stamps is not None and len(stamps) > 1:  # the sensor's clock, not the file's span
            span = max(stamps) - min(stamps)
            rate = (len(stamps) - 1) / span if span > 0 else rate
        rows.append(TopicSummary(t.name, t.msgtype, t.count, round(rate, 3)))
    return rows
