"""Merge decoded scans and IMU samples into stamp order, within a bounded reorder window.

Items arrive in file order, which is receive order: a LiDAR scan is published after the IMU
samples of its own sweep, and two sensors' clocks may disagree. Each item is held until the
newest stamp seen is :data:`REORDER_WINDOW_S` ahead of it, so memory stays bounded by the
window, not by the recording. What had to be dropped or could not be ordered is counted in a
:class:`StreamCounts`, whose :meth:`~StreamCounts.warnings` tell the user.
"""

from __future__ import annotations

import heapq
import itertools
import math
from collections.abc import Iterable, Iterator
from dataclasses import dataclass

from luojia_map.types import ImuSample, LidarScan

#: Items are held this long (in stamp time) so LiDAR published after its IMU sorts in.
REORDER_WINDOW_S = 2.0
#: A first-IMU-to-first-LiDAR stamp gap beyond this means the clocks are not synchronised.
CLOCK_GAP_S = 1.0

Message = LidarScan | ImuSample


@dataclass
class StreamCounts:
    """What one pass over a recording skipped, dropped or could not order."""

    bad: int = 0
    #: The first undecodable message's topic and reason.
    bad_reason: str | None = None
    empty: int = 0
    filtered_empty: int = 0
    backwards: int = 0
    late: int = 0
    first_lidar: float | None = None
    first_imu: float | None = None
    scans_out: int = 0

    def undecodable(self, reason: str) -> None:
        self.bad += 1
        if self.bad_reason is None:
            self.bad_reason = reason

    def warnings(self) -> list[str]:
        """One warning per kind of trouble seen, in a fixed order."""
        out: list[str] = []
        if self.first_lidar is not None and self.first_imu is not None:
            off = self.first_imu - self.first_lidar
            if abs(off) > CLOCK_GAP_S:
                out.append(
                    f"the first IMU stamp is {off:+.3f} s from the first LiDAR stamp: the two "
                    "clocks are not synchronised"
                )
        counted = (
            (self.bad, f"skipped {self.bad} undecodable message(s) (first: {self.bad_reason})"),
            (self.empty, f"skipped {self.empty} LiDAR scan(s) with no valid points"),
            (
                self.filtered_empty,
                f"skipped {self.filtered_empty} scan(s) left empty by the scan filter",
            ),
            (
                self.backwards,
                f"time went backwards: dropped {self.backwards} message(s) older than their "
                "predecessor",
            ),
            (
                self.late,
                f"{self.late} message(s) are stamped more than {REORDER_WINDOW_S} s before the "
                "other sensor's: LiDAR and IMU clocks disagree, so they are not in time order",
            ),
        )
        out += [text for n, text in counted if n]
        return out


def in_time_order(items: Iterable[Message], counts: StreamCounts) -> Iterator[Message]:
    """``items`` merged by stamp (LiDAR by ``t0``, IMU by ``t``).

    An item older than its own stream's predecessor is dropped (``counts.backwards``); one
    older than an item already emitted is emitted anyway and counted (``counts.late``).
    """
    last: dict[str, float] = {}
    heap: list[tuple[float, int, Message]] = []
    newest = -math.inf
    emitted = -math.inf
    # a None after the last item flushes the heap (one loop, so one place that emits)
    for seq, item in enumerate(itertools.chain(items, (None,))):
        if item is not None:
            if isinstance(item, LidarScan):
                key, stream = item.t0, "lidar"
            else:
                key, stream = item.t, "imu"
            if key < last.get(stream, -math.inf):
                counts.backwards += 1
                continue
            last[stream] = key
            if stream == "lidar" and counts.first_lidar is None:
                counts.first_lidar = key
            elif stream == "imu" and counts.first_imu is None:
                counts.first_imu = key
            heapq.heappush(heap, (key, seq, item))
            newest = max(newest, key)
        while heap and (item is None or newest - heap[0][0] > REORDER_WINDOW_S):
            k, _, out = heapq.heappop(heap)
            if k < emitted:  # the other sensor's clock is far ahead: keep, but say so
                counts.late += 1
            emitted = max(emitted, k)
            counts.scans_out += isinstance(out, LidarScan)
            yield out
