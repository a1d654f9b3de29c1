"""The ROS1 bag source: topics from the bag's index, or from one pass when it has none."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

from luojia_map.io.msgdefs import message_kind
from luojia_map.io.ros1bag import REPAIR_HINT, Connection, Ros1Bag
from luojia_map.io.source import Raw, StreamedSource, StreamStatus, TopicTally


class Ros1BagSource(StreamedSource):
    """A ROS1 bag (v2.0), indexed or not (a recorder killed before it closed the bag)."""

    container = "ros1-bag"
    fmt = "ROS1 bag"
    topic_record = "connection"
    empty_reason = "empty data section"
    repair_hint = REPAIR_HINT

    def __init__(self, path: Path) -> None:
        super().__init__(path)
        self.bag = Ros1Bag(path)
        self.size = self.bag.size
        idx = self.bag.index
        if idx is not None:
            tally = TopicTally(start_ns=idx.start_ns, end_ns=idx.end_ns)
            for cid, c in idx.connections.items():
                tally.topic(c.topic, c.msgtype).count += idx.counts.get(cid, 0)
            self.take_tally(tally)
        else:
            self.warn(
                f"{path.name} has no index (the recorder was stopped before closing the bag); "
                f"reading its records in order, {REPAIR_HINT} to index it"
            )
            self._count_pass()

    def _count_pass(self) -> None:
        topic_of: dict[int, str] = {}
        tally = TopicTally()
        status = StreamStatus()
        for rec in self.bag.records(status):
            if isinstance(rec, Connection):
                topic_of[rec.conn] = rec.topic
                tally.topic(rec.topic, rec.msgtype)
            elif rec.conn in topic_of:
                tally.message(tally.topics[topic_of[rec.conn]], rec.time_ns)
        self.finish_count(tally, status)

    def raw(self, topics: set[str]) -> Iterator[Raw]:
        wanted: dict[int, tuple[str, str]] = {}  # connection id -> (topic, kind)
        status = StreamStatus()
        n = 0
        for rec in self.bag.records(status):
            if isinstance(rec, Connection):
                kind = message_kind(rec.msgtype)
                if rec.topic in topics and kind:
                    wanted[rec.conn] = (rec.topic, kind)
            else:
                hit = wanted.get(rec.conn)
                if hit:
                    n += 1
                    yield Raw(hit[0], hit[1], False, rec.data, rec.time_ns)
        self.report(status, n)
