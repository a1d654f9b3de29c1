"""What every container reader provides: its topics, its raw messages and its warnings.

A source knows its topics (name, type, count) from the index or metadata when there is one,
and otherwise by one counting pass; ``raw(topics)`` streams message bytes in file order with
their wire format (ROS1 or CDR). Truncation and corruption found while streaming become
warnings on the source (how much was read); anything that makes reading impossible becomes a
:class:`RecordingError` naming the file, with a repair hint where one exists. The container
families live in their own modules (``ros1_source``, ``mcap_source``, ``rosbag2_source``,
``cloud_source``); :func:`luojia_map.io.sources.open_source` picks one.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

from luojia_map.errors import RecordingError
from luojia_map.io.msgdefs import message_kind
from luojia_map.types import LidarScan


@dataclass
class TopicInfo:
    """One topic: its name, message type, message count and kind (None: not ours to read)."""

    name: str
    msgtype: str
    count: int
    kind: str | None  # "custom" | "cloud" | "imu" | None


@dataclass(slots=True)  # one per message
class Raw:
    """One serialized message of a wanted topic, with its wire format (CDR or ROS1)."""

    topic: str
    kind: str
    cdr: bool
    data: bytes | memoryview
    log_ns: int


@dataclass
class StreamStatus:
    """How far one pass over a file got and what it had to skip, filled while streaming."""

    bytes_read: int = 0
    #: Why the pass stopped before the end of the data (None: it read to the end).
    stop_reason: str | None = None
    skipped_chunks: int = 0
    #: The first skipped chunk's reason (the others are usually the same damage).
    skip_reason: str | None = None
    crc_errors: int = 0
    bad_records: int = 0

    def skip_chunk(self, reason: str) -> None:
        self.skipped_chunks += 1
        if self.skip_reason is None:
            self.skip_reason = reason

    def warnings(self, name: str, n_messages: int, size: int, hint: str) -> list[str]:
        """One warning per kind of damage, saying how much of file ``name`` was read."""
        out: list[str] = []
        reason = self.stop_reason
        if reason:
            read = self.bytes_read
            if read >= size or reason.startswith("file ends"):
                out.append(
                    f"{name} is cut short ({reason}): read the {_messages(n_messages)} "
                    "before the cut"
                )
            else:
                out.append(
                    f"{name}: reading stopped at byte {read} of {size} ({_pct(read, size)}): "
                    f"{reason}; read {n_messages} message{'' if n_messages == 1 else 's'}; {hint}"
                )
        if self.crc_errors:
            out.append(
                f"{name}: {self.crc_errors} chunk(s) fail their CRC check (the file is "
                "damaged); their messages were read but may hold corrupt values"
            )
        if self.bad_records:
            out.append(f"{name}: skipped {self.bad_records} record(s) with a corrupt header")
        if self.skipped_chunks:
            out.append(
                f"{name}: skipped {self.skipped_chunks} corrupt chunk(s) ({self.skip_reason})"
            )
        return out


def _messages(n: int) -> str:
    """ "1 complete message", "2 complete messages" (and "0 complete messages")."""
    return f"{n} complete message{'' if n == 1 else 's'}"


def _pct(done: int, total: int) -> str:
    return f"{100.0 * done / total:.0f} %" if total else "0 %"


@dataclass
class TopicTally:
    """Topics, counts and time span gathered by a counting pass (a file without an index)."""

    topics: dict[str, TopicInfo] = field(default_factory=dict)
    start_ns: int | None = None
    end_ns: int | None = None

    def topic(self, name: str, msgtype: str) -> TopicInfo:
        """The topic ``name``, registered with no messages the first time it is seen."""
        return self.topics.setdefault(name, TopicInfo(name, msgtype, 0, message_kind(msgtype)))

    def message(self, topic: TopicInfo, t_ns: int) -> None:
        topic.count += 1
        self.start_ns = t_ns if self.start_ns is None else min(self.start_ns, t_ns)
        self.end_ns = t_ns if self.end_ns is None else max(self.end_ns, t_ns)

    @property
    def num_messages(self) -> int:
        return sum(t.count for t in self.topics.values())


class Source:
    """Base: subclasses fill ``container``, ``topics``, ``start_ns``/``end_ns``."""

    container = ""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.topics: list[TopicInfo] = []
        self.start_ns: int | None = None
        self.end_ns: int | None = None
        self.warnings: list[str] = []

    def warn(self, text: str) -> None:
        if text not in self.warnings:
            self.warnings.append(text)

    def take_tally(self, tally: TopicTally) -> None:
        """Adopt what a counting pass found as this source's topics and time span."""
        self.topics = list(tally.topics.values())
        self.start_ns, self.end_ns = tally.start_ns, tally.end_ns

    def raw(self, topics: set[str]) -> Iterator[Raw]:
        raise NotImplementedError

    def scans(self) -> Iterator[LidarScan] | None:
        """Sources of ready-made scans (point-cloud folders) override this."""
        return None

    def close(self) -> None:
        pass


class StreamedSource(Source):
    """A file read in linear passes (ROS1 bag, MCAP): damage found on the way is reported.

    Subclasses set ``size`` and the words of their messages: the format's name, what its
    topic records are called, what an empty pass says and how to repair the file.
    """

    fmt = ""
    topic_record = ""
    empty_reason = "empty"
    repair_hint = ""

    def __init__(self, path: Path) -> None:
        super().__init__(path)
        self.size = 0

    def report(self, status: StreamStatus, n_messages: int) -> None:
        """Turn a pass's stop/skip status into warnings saying how much was read."""
        for text in status.warnings(self.path.name, n_messages, self.size, self.repair_hint):
            self.warn(text)

    def finish_count(self, tally: TopicTally, status: StreamStatus) -> None:
        """Adopt a counting pass's topics; a pass that found none is an error: cut or corrupt."""
        self.take_tally(tally)
        self.report(status, tally.num_messages)
        if self.topics:
            return
        reason = status.stop_reason or self.empty_reason
        if reason.startswith("file ends"):
            raise RecordingError(
                f"{self.path}: {self.fmt} is cut short before its first complete message "
                f"({reason}); nothing can be read"
            )
        raise RecordingError(
            f"{self.path}: corrupt {self.fmt}: no readable {self.topic_record} or message "
            f"({reason}); {self.repair_hint}"
        )
