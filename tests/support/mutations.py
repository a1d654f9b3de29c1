"""Byte-level damage to a recording: the mutations the reader and CLI fuzz tests apply.

Each op is ``(kind, where, arg)``: ``where`` a relative position in the file (0..1), ``arg``
a seed-like integer. Kinds: ``flip`` (one bit), ``cut`` (truncate there), ``insert`` (1-64
random bytes), ``word`` (a 4-byte length field set to 0, 2^32-1, 2^31-1 or ``arg``),
``zero`` (a block of up to 4 kB zeroed, as a bad sector reads) and ``dup`` (a span of up to
4 kB copied again further on, as a recorder that wrote a buffer twice).
"""

from __future__ import annotations

import struct

import numpy as np

KINDS = ("flip", "cut", "insert", "word", "zero", "dup")


def mutate(data: bytes, ops: list[tuple[str, float, int]]) -> bytes:
    """``data`` with ``ops`` applied in turn (see the module doc)."""
    buf = bytearray(data)
    rng = np.random.default_rng(len(ops))
    for kind, where, arg in ops:
        if not buf:
            break
        pos = min(int(where * len(buf)), len(buf) - 1)
        if kind == "flip":
            buf[pos] ^= 1 << (arg % 8)
        elif kind == "cut":
            del buf[pos:]
        elif kind == "insert":
            buf[pos:pos] = rng.integers(0, 256, arg % 64 + 1, dtype=np.uint8).tobytes()
        elif kind == "word":  # a length field set to something absurd
            buf[pos : pos + 4] = struct.pack("<I", [0, 0xFFFFFFFF, 0x7FFFFFFF, arg][arg % 4])
        elif kind == "zero":
            n = arg % 4096 + 1
            buf[pos : pos + n] = bytes(len(buf[pos : pos + n]))
        elif kind == "dup":
            span = bytes(buf[pos : pos + arg % 4096 + 1])
            at = min(pos + len(span) + (arg >> 12) % 65536, len(buf))
            buf[at:at] = span
    return bytes(buf)
