"""A ROS1 bag (format 2.0) record parser that also reads bags without their index.

When a recorder is killed (the battery died) the bag has no index section and rosbags refuses
it; field users bring exactly those. The format is a sequence of op-coded records
(``header_len, header fields 'name=value', data_len, data``); chunks (op 5) hold connection
(op 7) and message (op 2) records, optionally bz2/lz4 compressed. We read the index when it is
there (topic counts, times) and otherwise walk the chunks from the start, reading every
complete message, including those of a chunk the file ends inside.
Reference: http://wiki.ros.org/Bags/Format/2.0
"""

from __future__ import annotations

import bz2
import struct
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO

from luojia_map.errors import RecordingError
from luojia_map.io.source import StreamStatus

MAGIC = b"#ROSBAG V2.0\n"
OP_MSG, OP_BAGHEADER, OP_INDEX, OP_CHUNK, OP_CHUNKINFO, OP_CONN = 2, 3, 4, 5, 6, 7
MAX_HEADER = 1 << 20  # a record header (op, conn, time, topic...) is never this large
MAX_CHUNK = 1 << 31
MAX_RECORD_DATA = 1 << 30  # one chunk or message this large is corruption, not data
REPAIR_HINT = "repair it with `rosbag reindex` (ROS1) or re-record"

#: A record header: field name -> raw value bytes.
Header = dict[str, bytes]


class BagFormatError(RecordingError):
    """The bag's record structure is broken at some byte position."""


@dataclass
class Connection:
    """A connection record: which topic and message type a connection id stands for."""

    conn: int
    topic: str
    msgtype: str


@dataclass(slots=True)  # one per message
class BagMessage:
    """A message record: its connection id, receive time and serialized bytes (a view)."""

    conn: int
    time_ns: int
    data: memoryview


@dataclass
class BagIndex:
    """What the index section says (None fields: no usable index)."""

    connections: dict[int, Connection] = field(default_factory=dict)
    counts: dict[int, int] = field(default_factory=dict)
    start_ns: int | None = None
    end_ns: int | None = None


def parse_header(buf: bytes | memoryview, off: int = 0, length: int | None = None) -> Header:
    """Record header bytes -> {name: value bytes}."""
    end = len(buf) if length is None else off + length
    if end > len(buf):
        raise BagFormatError("record header runs past the data")
    out: Header = {}
    while off < end:
        if off + 4 > end:
            raise BagFormatError("record header field length is cut")
        (n,) = struct.unpack_from("<I", buf, off)
        off += 4
        if n > end - off:
            raise BagFormatError("record header field runs past the header")
        item = bytes(buf[off : off + n])
        off += n
        eq = item.find(b"=")
        if eq <= 0:
            raise BagFormatError("record header field has no name=value")
        out[item[:eq].decode("latin-1")] = item[eq + 1 :]
    return out


def _u32(h: Header, key: str) -> int:
    v = h.get(key)
    if v is None or len(v) != 4:
        raise BagFormatError(f"record header lacks a 4-byte {key!r}")
    value: int = struct.unpack("<I", v)[0]
    return value


def _time(h: Header, key: str = "time") -> int:
    v = h.get(key)
    if v is None or len(v) != 8:
        raise BagFormatError(f"record header lacks an 8-byte {key!r}")
    sec, nsec = struct.unpack("<II", v)
    t_ns: int = sec * 1_000_000_000 + nsec
    return t_ns


def _op(h: Header) -> int:
    v = h.get("op")
    if v is None or len(v) != 1:
        raise BagFormatError("record header has no op code")
    return v[0]


def _connection(h: Header, data: bytes | memoryview) -> Connection:
    conn = _u32(h, "conn")
    topic = h.get("topic", b"").decode("utf-8", "replace")
    ch = parse_header(data)
    msgtype = ch.get("type", b"").decode("utf-8", "replace")
    return Connection(conn, topic or ch.get("topic", b"").decode("utf-8", "replace"), msgtype)


class Ros1Bag:
    """Sequential access to a ROS1 bag's records, robust to a missing index and a cut end."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.size = path.stat().st_size
        if self.size == 0:
            raise RecordingError(f"{path}: empty file (0 bytes), not a ROS1 bag")
        with path.open("rb") as f:
            magic = f.read(len(MAGIC))
            if magic != MAGIC:
                raise RecordingError(f"{path}: not a ROS1 bag v2.0 (bad magic {magic[:13]!r})")
            try:
                h, _, end = self._record_at(f, len(MAGIC))
                ok = h is not None and _op(h) == OP_BAGHEADER
            except BagFormatError as exc:
                if self.size < len(MAGIC) + 4096:  # the header record is padded to 4 kB
                    raise RecordingError(
                        f"{path}: ROS1 bag is cut short inside its 4 kB header record "
                        f"({self.size} bytes); nothing can be read"
                    ) from None
                raise RecordingError(
                    f"{path}: corrupt ROS1 bag: no bag header record ({exc}); {REPAIR_HINT}"
                ) from None
            if not ok or h is None:
                raise RecordingError(
                    f"{path}: corrupt ROS1 bag: no bag header record; {REPAIR_HINT}"
                )
            self.data_start = end
            raw_pos = h.get("index_pos", b"")
            self.index_pos = struct.unpack("<Q", raw_pos)[0] if len(raw_pos) == 8 else 0
            self.index = self._read_index(f)

    # -- low level -------------------------------------------------------------------------

    def _record_at(
        self, f: BinaryIO, pos: int, partial_data: bool = False
    ) -> tuple[Header | None, bytes, int]:
        """Record at ``pos`` -> (header, data, end). Header None at a clean end of file.

        With ``partial_data`` a record whose data runs past the end of the file returns what
        is there (end = file size) instead of raising, so a cut chunk can still be read.
        """
        if pos >= self.size:
            return None, b"", pos
        f.seek(pos)
        raw = f.read(4)
        if len(raw) < 4:
            raise BagFormatError(f"file ends inside a record length at byte {pos}")
        (hlen,) = struct.unpack("<I", raw)
        if hlen > MAX_HEADER or pos + 4 + hlen + 4 > self.size:
            if pos + 4 + hlen + 4 > self.size and hlen <= MAX_HEADER:
                raise BagFormatError(f"file ends inside a record header at byte {pos}")
            raise BagFormatError(f"record at byte {pos} claims a {hlen}-byte header")
        hbuf = f.read(hlen)
        h = parse_header(hbuf)
        (dlen,) = struct.unpack("<I", f.read(4))
        start = pos + 8 + hlen
        if dlen > MAX_RECORD_DATA:
            raise BagFormatError(f"record at byte {pos} claims {dlen} data bytes (corrupt length)")
        avail = self.size - start
        if dlen > avail:
            if not partial_data:
                raise BagFormatError(
                    f"record at byte {pos} claims {dlen} data bytes, {avail} remain"
                )
            return h, f.read(avail), self.size
        return h, f.read(dlen), start + dlen

    def _read_index(self, f: BinaryIO) -> BagIndex | None:
        if not (self.data_start <= self.index_pos < self.size):
            return None
        idx = BagIndex()
        pos = self.index_pos
        try:
            while True:
                h, data, pos = self._record_at(f, pos)
                if h is None:
                    break
                op = _op(h)
                if op == OP_CONN:
                    c = _connection(h, data)
                    idx.connections[c.conn] = c
                elif op == OP_CHUNKINFO:
                    t0, t1 = _time(h, "start_time"), _time(h, "end_time")
                    idx.start_ns = t0 if idx.start_ns is None else min(idx.start_ns, t0)
                    idx.end_ns = t1 if idx.end_ns is None else max(idx.end_ns, t1)
                    for k in range(len(data) // 8):
                        cid, cnt = struct.unpack_from("<II", data, 8 * k)
                        idx.counts[cid] = idx.counts.get(cid, 0) + cnt
                else:
                    return None
        except BagFormatError:
            return None
        if not idx.connections:
            return None
        return idx

    # -- chunk walking ---------------------------------------------------------------------

    def records(self, status: StreamStatus) -> Iterator[Connection | BagMessage]:
        """Connection and message records in file order, parsed.

        Records with a broken header are counted in ``status.bad_records`` and skipped, broken
        chunks in ``status.skipped_chunks``; ``status.stop_reason`` stays None when the data
        section was read to its end.
        """
        status.bytes_read = self.data_start
        end = self.index_pos if self.index is not None else self.size
        pos = self.data_start
        with self.path.open("rb") as f:
            while pos < end:
                try:
                    h, data, nxt = self._record_at(f, pos, partial_data=True)
                    if h is None:
                        break
                    op = _op(h)
                except BagFormatError as exc:
                    status.stop_reason = str(exc)
                    return
                at_end = nxt >= self.size  # this record reaches the end of the file
                if op == OP_CHUNK:
                    try:
                        inner, complete = self._chunk_data(h, data)
                    except BagFormatError as exc:
                        if at_end:
                            status.stop_reason = f"file ends inside the chunk at byte {pos}"
                            return
                        status.skip_chunk(f"chunk at byte {pos}: {exc}")
                        pos = nxt
                        continue
                    yield from _chunk_records(inner, complete, pos, status)
                    if not complete and at_end:
                        status.stop_reason = f"file ends inside the chunk at byte {pos}"
                        status.bytes_read = self.size
                        return
                    if not complete:  # shorter than its header says, yet not at the end
                        status.skip_chunk(f"chunk at byte {pos} is short")
                elif op in (OP_CONN, OP_MSG):
                    if at_end and len(data) < _claimed(f, pos, self.size):
                        status.stop_reason = f"file ends inside a record at byte {pos}"
                        return
                    item = _parsed(op, h, memoryview(data), status)
                    if item is not None:
                        yield item
                pos = nxt
                status.bytes_read = pos

    def _chunk_data(self, h: Header, data: bytes) -> tuple[bytes, bool]:
        """Decompressed chunk payload and whether it is complete."""
        comp = h.get("compression", b"none")
        size = _u32(h, "size")
        if size > MAX_CHUNK:
            raise BagFormatError(f"chunk claims {size} uncompressed bytes")
        if comp == b"none":
            return data, len(data) >= size
        try:
            if comp == b"bz2":
                d = bz2.BZ2Decompressor()
                out = d.decompress(data, max_length=size)
                return out, d.eof and len(out) == size
            if comp == b"lz4":
                import lz4.frame

                d4 = lz4.frame.LZ4FrameDecompressor()
                out = d4.decompress(data, max_length=size)
                return out, d4.eof and len(out) == size
        except (OSError, ValueError, RuntimeError, EOFError) as exc:
            raise BagFormatError(f"chunk does not decompress ({comp.decode()}): {exc}") from exc
        raise BagFormatError(f"unknown chunk compression {comp!r}")


def _chunk_records(
    inner: bytes, complete: bool, pos: int, status: StreamStatus
) -> list[Connection | BagMessage]:
    """The records of the decompressed chunk at byte ``pos``, up to the first broken one.

    A broken record in a complete chunk is damage (a skipped chunk); in a chunk the file ends
    inside it is just where the data stops. A list, not a generator: the messages are views
    of the chunk already in memory, and one Python frame less per message is read faster.
    """
    mv = memoryview(inner)
    ipos = 0
    out: list[Connection | BagMessage] = []
    while ipos < len(mv):
        try:
            op, h, data, ipos = _inner_record(mv, ipos)
        except BagFormatError as exc:
            if complete:
                status.skip_chunk(f"chunk at byte {pos}: {exc}")
            break
        item = _parsed(op, h, data, status)
        if item is not None:
            out.append(item)
    return out


def _inner_record(mv: memoryview, ipos: int) -> tuple[int, Header, memoryview, int]:
    """Record at ``ipos`` of a chunk -> (op, header, data view, next position)."""
    if ipos + 4 > len(mv):
        raise BagFormatError("chunk ends inside a record length")
    (hlen,) = struct.unpack_from("<I", mv, ipos)
    if hlen > MAX_HEADER or ipos + 8 + hlen > len(mv):
        raise BagFormatError(f"chunk record at {ipos} claims a {hlen}-byte header")
    ih = parse_header(mv, ipos + 4, hlen)
    (dlen,) = struct.unpack_from("<I", mv, ipos + 4 + hlen)
    dstart = ipos + 8 + hlen
    if dlen > len(mv) - dstart:
        raise BagFormatError(f"chunk record at {ipos} claims {dlen} data bytes")
    return _op(ih), ih, mv[dstart : dstart + dlen], dstart + dlen


def _parsed(
    op: int, h: Header, data: memoryview, status: StreamStatus
) -> Connection | BagMessage | None:
    """The connection or message a record holds (None for other records and broken ones)."""
    try:
        if op == OP_CONN:
            return _connection(h, data)
        if op == OP_MSG:
            return BagMessage(_u32(h, "conn"), _time(h), data)
    except BagFormatError:
        status.bad_records += 1
    return None


def _claimed(f: BinaryIO, pos: int, size: int) -> int:
    """Data length a record claims (used to tell a cut record from a complete last one)."""
    f.seek(pos)
    (hlen,) = struct.unpack("<I", f.read(4))
    f.seek(pos + 4 + hlen)
    raw = f.read(4)
    return struct.unpack("<I", raw)[0] if len(raw) == 4 else size
