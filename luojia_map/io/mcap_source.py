"""The MCAP source: a bare .mcap file (ros1 or ros2 profile), read linearly, cut ends salvaged.

Topics come from the summary when the file has one, otherwise from one counting pass. The
reading pass decompresses each chunk itself and slices its messages out as memoryviews (the
mcap package would copy each one through a BytesIO), and when the file ends inside a chunk it
decompresses the bytes that are there, keeping every record before the cut.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Iterator
from dataclasses import dataclass
from io import BytesIO
from pathlib import Path
from typing import IO, BinaryIO, cast

from mcap.records import Channel, Chunk, Footer, McapRecord, Message, Schema
from mcap.summary import Summary

from luojia_map.errors import RecordingError
from luojia_map.io.msgdefs import message_kind
from luojia_map.io.source import Raw, StreamedSource, StreamStatus, TopicTally

MCAP_MAGIC = b"\x89MCAP0\r\n"
MCAP_HINT = "repair it with `mcap recover FILE -o FIXED.mcap`"

_OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK = 0x03, 0x04, 0x05, 0x06
_RECORD_HEAD = 9  # opcode byte + uint64 length


@dataclass(slots=True)  # one per message
class _Msg:
    """A message inside a chunk; ``data`` is a zero-copy view of the chunk's bytes."""

    channel_id: int
    log_time: int
    data: memoryview


_ChunkRecord = Schema | Channel | _Msg


class McapSource(StreamedSource):
    """A bare MCAP file with the ros2 (CDR) or ros1 profile, read linearly."""

    fmt = "MCAP"
    topic_record = "channel"
    repair_hint = MCAP_HINT

    def __init__(self, path: Path, container: str | None = None) -> None:
        super().__init__(path)
        self.size = path.stat().st_size
        with path.open("rb") as f:
            head = f.read(8)
        if head != MCAP_MAGIC:
            raise RecordingError(f"{path}: not an MCAP file (bad magic {head!r})")
        profile, summary = _header_and_summary(path)
        self.profile = profile
        if summary is not None and summary.statistics is not None:
            counts: dict[int, int] = dict(summary.statistics.channel_message_counts)
            tally = TopicTally(
                start_ns=summary.statistics.message_start_time,
                end_ns=summary.statistics.message_end_time,
            )
            for cid, ch in summary.channels.items():
                sch = summary.schemas.get(ch.schema_id)
                tally.topic(ch.topic, sch.name if sch else "").count += counts.get(cid, 0)
            self.take_tally(tally)
        else:
            self.warn(
                f"{path.name} has no summary (the recorder was stopped before closing it); "
                f"reading it linearly, {MCAP_HINT} to restore it"
            )
            self._count_pass()
        enc = "ros1" if profile == "ros1" else "ros2"
        self.container = container or f"mcap-{enc}"

    def _stream(self, status: StreamStatus) -> Iterator[tuple[str, Channel, _Msg | Message]]:
        """(schema name, channel, message) of every message, tolerating a cut or corrupt file."""
        schemas: dict[int, str] = {}
        channels: dict[int, Channel] = {}
        for r in self._records(status):
            if isinstance(r, Schema):
                schemas[r.id] = r.name
            elif isinstance(r, Channel):
                channels[r.id] = r
            elif isinstance(r, _Msg | Message):
                ch = channels.get(r.channel_id)
                if ch is not None:
                    yield schemas.get(ch.schema_id, ""), ch, r

    def _records(self, status: StreamStatus) -> Iterator[McapRecord | _Msg]:
        """Records in file order, chunks opened, up to the footer, a cut or corruption."""
        from mcap.stream_reader import StreamReader

        with self.path.open("rb") as f:
            cf = _Clamped(f, self.size)
            # StreamReader only calls read(), which _Clamped bounds; it is not a full IO[bytes]
            reader = StreamReader(
                cast(IO[bytes], cf), emit_chunks=True, record_size_limit=min(self.size, 1 << 31)
            )
            it = reader.records
            while True:
                before = cf.tell()
                try:
                    rec = next(it)
                except StopIteration:
                    return
                except Exception as exc:  # the mcap package raises many kinds on a bad file
                    salvaged = _salvage_cut_chunk(self.path, before, self.size)
                    if salvaged is None:
                        status.stop_reason = (
                            f"file ends inside a record at byte {before}"
                            if cf.tell() >= self.size or _ends_past(f, before, self.size)
                            else f"corrupt record at byte {before}: {type(exc).__name__}: {exc}"
                        )
                        return
                    status.stop_reason = (
                        f"file ends inside the chunk at byte {before}; its "
                        f"{len(salvaged)} complete records were kept"
                    )
                    yield from salvaged
                    status.bytes_read = self.size
                    return
                status.bytes_read = cf.tell()
                if isinstance(rec, Chunk):
                    yield from _open_chunk(rec, status)
                elif isinstance(rec, Footer):
                    status.bytes_read = self.size
                    return
                else:
                    yield rec

    def _count_pass(self) -> None:
        tally = TopicTally()
        status = StreamStatus()
        for mt, ch, msg in self._stream(status):
            tally.message(tally.topic(ch.topic, mt), msg.log_time)
        self.finish_count(tally, status)

    def raw(self, topics: set[str]) -> Iterator[Raw]:
        status = StreamStatus()
        n = 0
        for mt, ch, msg in self._stream(status):
            if ch.topic not in topics:
                continue
            kind = message_kind(mt)
            if kind is None:
                continue
            n += 1
            yield Raw(ch.topic, kind, ch.message_encoding != "ros1", msg.data, msg.log_time)
        self.report(status, n)


def _header_and_summary(path: Path) -> tuple[str, Summary | None]:
    """The file's profile and summary ("", None when the end of the file is cut or corrupt)."""
    from mcap.reader import SeekingReader

    try:
        with path.open("rb") as f:
            r = SeekingReader(f, validate_crcs=False)
            return r.get_header().profile, r.get_summary()
    except Exception:  # the mcap package raises many kinds on a cut or corrupt file
        return "", None


class _Clamped:
    """File wrapper whose reads never ask for more than the file holds (no huge allocations)."""

    def __init__(self, f: BinaryIO, size: int) -> None:
        self.f = f
        self.size = size

    def read(self, n: int = -1) -> bytes:
        left = self.size - self.f.tell()
        return self.f.read(left if n < 0 else min(n, max(left, 0)))

    def tell(self) -> int:
        return self.f.tell()


def _ends_past(f: BinaryIO, pos: int, size: int) -> bool:
    """True if the record at ``pos`` claims to end beyond the file (a cut, not corruption)."""
    f.seek(pos)
    head = f.read(_RECORD_HEAD)
    if len(head) < _RECORD_HEAD:
        return True
    length: int = struct.unpack_from("<Q", head, 1)[0]
    return pos + _RECORD_HEAD + length > size


def _salvage_cut_chunk(path: Path, pos: int, size: int) -> list[_ChunkRecord] | None:
    """Complete records of an MCAP chunk the file ends inside (None if it is not one).

    A chunk is compressed as one stream, so the mcap package drops it whole; decompressing
    the bytes that are there (zstd/lz4 decoders stream) recovers every record before the cut.
    """
    with path.open("rb") as f:
        if not _ends_past(f, pos, size):
            return None
        f.seek(pos)
        buf = f.read(size - pos)
    if len(buf) < _RECORD_HEAD + 36 or buf[0] != _OP_CHUNK:
        return None
    try:
        usize, _, clen = struct.unpack_from("<QII", buf, _RECORD_HEAD + 16)
        off = _RECORD_HEAD + 16 + 16
        comp = buf[off : off + clen].decode()
        off += clen + 8
        data = buf[off:]
        if comp == "zstd":
            import zstandard

            out = zstandard.ZstdDecompressor().decompressobj().decompress(data)
        elif comp == "lz4":
            import lz4.frame

            out = lz4.frame.LZ4FrameDecompressor().decompress(data, max_length=usize)
        elif comp == "":
            out = data
        else:
            return None
    except Exception:  # whatever the decoder makes of a cut stream: nothing to salvage
        return None
    return _chunk_records(out)[0]


def _open_chunk(chunk: Chunk, status: StreamStatus) -> list[_ChunkRecord]:
    """The records of one chunk; a chunk that fails to decompress or parse is counted."""
    try:
        payload, crc_ok = _chunk_payload(chunk)
    except Exception as exc:  # zstd/lz4 errors have no common base class
        status.skip_chunk(f"{type(exc).__name__}: {exc}")
        return []
    if not crc_ok:
        # keep the data (a ROS1 bag has no CRC at all); decoders still refuse absurd
        # messages, and the user is told
        status.crc_errors += 1
    recs, whole = _chunk_records(payload)
    if not whole:
        status.skip_chunk("a record inside a chunk is corrupt")
    return recs


def _chunk_records(out: bytes) -> tuple[list[_ChunkRecord], bool]:
    """Schema, Channel and message records of a decompressed chunk, and whether all parsed.

    Replaces ``mcap.stream_reader.breakup_chunk`` on the hot path: messages are sliced out
    of the chunk as memoryviews instead of being copied one by one through a BytesIO.
    """
    from mcap.data_stream import ReadDataStream

    recs: list[_ChunkRecord] = []
    mv = memoryview(out)
    p = 0
    n = len(out)
    while p + _RECORD_HEAD <= n:
        op = out[p]
        (length,) = struct.unpack_from("<Q", out, p + 1)
        body = p + _RECORD_HEAD
        if body + length > n:
            return recs, False
        if op == _OP_MESSAGE:
            if length < 22:
                return recs, False
            cid, _, log_time = struct.unpack_from("<HIQ", out, body)
            recs.append(_Msg(cid, log_time, mv[body + 22 : body + length]))
        elif op in (_OP_SCHEMA, _OP_CHANNEL):
            st = ReadDataStream(BytesIO(out[body : body + length]))
            try:
                recs.append(Schema.read(st) if op == _OP_SCHEMA else Channel.read(st))
            except Exception:  # a corrupt schema/channel body: the rest cannot be trusted
                return recs, False
        p = body + length
    return recs, p == n


def _chunk_payload(chunk: Chunk) -> tuple[bytes, bool]:
    """Decompressed chunk bytes and whether they match the chunk's CRC (0: not recorded)."""
    if chunk.compression == "zstd":
        import zstandard

        out = zstandard.ZstdDecompressor().decompress(
            chunk.data, max_output_size=chunk.uncompressed_size
        )
    elif chunk.compression == "lz4":
        import lz4.frame

        out = lz4.frame.decompress(chunk.data)
    elif chunk.compression == "":
        out = chunk.data
    else:
        raise RecordingError(f"unknown MCAP chunk compression {chunk.compression!r}")
    crc_ok = chunk.uncompressed_crc == 0 or zlib.crc32(out) == chunk.uncompressed_crc
    return out, crc_ok
