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
#: A stream's stamp jumping ahead by more than this (s) is held until the stream's next
#: message: a real gap or clock jump is confirmed by it (stamped at or after the jump), a
#: corrupt stamp is not (the next one is back near the old time) and is dropped. Unheld, one
#: flipped bit in a stamp would make every later message of its stream look "backwards".
STAMP_JUMP_S = 1.0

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
    #: Physically impossible samples dropped: IMU readings beyond the sensor's full scale,
    #: points farther than any LiDAR sees or timed outside their sweep, stamps that cannot be.
    imu_out_of_range: int = 0
    impossible_points: int = 0
    impossible_stamps: int = 0
    first_lidar: float | None = None
    first_imu: float | None = None
    scans_out: int = 0

    def undecodable(self, reason: str) -> None:
        self.bad += 1
        if self.bad_reason is None:
            self.bad_reason = reason

    def dropped(self) -> dict[str, int]:
        """The impossible samples dropped, by kind (``report.json["counts"]``)."""
        return {
            "imu_out_of_range": self.imu_out_of_range,
            "impossible_points": self.impossible_points,
            "impossible_stamps": self.impossible_stamps,
        }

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
            (
                self.imu_out_of_range,
                f"dropped {self.imu_out_of_range} IMU sample(s) beyond the MID-360 IMU's full "
                "scale (±32 g, ±2000 °/s): corrupt readings",
            ),
            (
                self.impossible_points,
                f"dropped {self.impossible_points} point(s) no LiDAR can return (farther than "
                "1 km, or timed outside their sweep)",
            ),
            (
                self.impossible_stamps,
                f"dropped {self.impossible_stamps} message(s) with a stamp that cannot be (an "
                "invalid time, or one jump ahead that the next message contradicts)",
            ),
        )
        out += [text for n, text in counted if n]
        return out


def _stamp(item: Message) -> tuple[float, str]:
    """The sort key and stream of a message (LiDAR by ``t0``, IMU by ``t``)."""
    if isinstance(item, LidarScan):
        return item.t0, "lidar"
    return item.t, "imu"


class _StampCheck:
    """Per stream: drop messages older than their predecessor, hold big jumps ahead.

    A message stamped more than :data:`STAMP_JUMP_S` after its stream's last one (or a
    stream's first) waits for the next message of its stream: one stamped at or after it
    confirms it; an earlier one shows its stamp was corrupt, and it is dropped.
    """

    def __init__(self, counts: StreamCounts) -> None:
        self.counts = counts
        self.last: dict[str, float] = {}
        self.held: dict[str, Message] = {}

    def accept(self, item: Message) -> list[Message]:
        """The messages that may go on: none, ``item``, or a confirmed held one and it."""
        key, stream = _stamp(item)
        if key < self.last.get(stream, -math.inf):
            self.counts.backwards += 1
            return []
        out: list[Message] = []
        held = self.held.pop(stream, None)
        if held is not None:
            if key >= _stamp(held)[0]:
                out.append(self._take(held))
            else:
                self.counts.impossible_stamps += 1
        if stream not in self.last or key - self.last[stream] > STAMP_JUMP_S:
            self.held[stream] = item
            return out
        out.append(self._take(item))
        return out

    def rest(self) -> list[Message]:
        """The messages still held at the end (nothing contradicts them)."""
        out = [self._take(m) for m in self.held.values()]
        self.held.clear()
        return out

    def _take(self, item: Message) -> Message:
        key, stream = _stamp(item)
        self.last[stream] = key
        if stream == "lidar" and self.counts.first_lidar is None:
            self.counts.first_lidar = key
        elif stream == "imu" and self.counts.first_imu is None:
            self.counts.first_imu = key
        return item


def in_time_order(items: Iterable[Message], counts: StreamCounts) -> Iterator[Message]:
    """``items`` merged by stamp (LiDAR by ``t0``, IMU by ``t``).

    An item older than its own stream's predecessor is dropped (``counts.backwards``), one
    whose jump ahead the next item contradicts too (``counts.impossible_stamps``, see
    :class:`_StampCheck`); one older than an item already emitted is emitted anyway and
    counted (``counts.late``).
    """
    check = _StampCheck(counts)
    heap: list[tuple[float, int, Message]] = []
    newest = -math.inf
    emitted = -math.inf
    seq = itertools.count()
    # a None after the last item flushes the heap (one loop, so one place that emits)
    for item in itertools.chain(items, (None,)):
        for ok in check.accept(item) if item is not None else check.rest():
            key = _stamp(ok)[0]
            heapq.heappush(heap, (key, next(seq), ok))
            newest = max(newest, key)
        while heap and (item is None or newest - heap[0][0] > REORDER_WINDOW_S):
            k, _, out = heapq.heappop(heap)
            if k < emitted:  # the other sensor's clock is far ahead: keep, but say so
                counts.late += 1
            emitted = max(emitted, k)
            counts.scans_out += isinstance(out, LidarScan)
            yield out
