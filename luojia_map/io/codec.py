"""Decode and encode the three message types straight from/to serialized bytes.

Point arrays are viewed in place with numpy structured dtypes (``np.frombuffer`` on the data
slice of the ROS1 or CDR message) instead of building one Python object per point, which is
what keeps the reader well above a MID-360's 200k points/s. Only the small fixed part of each
message (header, field list) is walked with a cursor. Both wire formats are handled:
ROS1 (packed, little-endian) and CDR (4-byte encapsulation header, fields aligned to their
size relative to the end of that header).
"""

from __future__ import annotations

import math
import struct
from typing import Any

import numpy as np

from luojia_map.errors import RecordingError
from luojia_map.native import core
from luojia_map.types import LidarScan

#: Refuse clouds claiming more points than this before allocating anything (issue 7).
MAX_POINTS = 1 << 26
#: Refuse strings (frame ids, field names) longer than this: a corrupt length field.
MAX_STRING = 1 << 16


class DecodeError(RecordingError):
    """One message could not be decoded (truncated, corrupt or absurd)."""


class ImpossibleStamp(DecodeError):
    """A message's header stamp cannot be a time: nanoseconds of a second beyond 999999999,
    or seconds before 1970 (ROS never writes either; a corrupt byte does)."""


class _Cursor:
    """Reads primitives from a ROS1 or CDR buffer, applying CDR alignment when needed."""

    __slots__ = ("base", "buf", "cdr", "end", "pos")

    def __init__(self, buf: bytes | memoryview, cdr: bool) -> None:
        self.buf = buf
        self.cdr = cdr
        self.end = "<"
        if cdr:
            if len(buf) < 4:
                raise DecodeError("CDR message shorter than its encapsulation header")
            kind = buf[1]
            if kind not in (0, 1, 2, 3):
                raise DecodeError(f"unknown CDR encapsulation kind {kind}")
            self.end = "<" if kind & 1 else ">"
            self.base = 4
        else:
            self.base = 0
        self.pos = self.base

    def align(self, n: int) -> None:
        if self.cdr:
            rem = (self.pos - self.base) % n
            if rem:
                self.pos += n - rem

    def need(self, n: int) -> None:
        if n < 0 or self.pos + n > len(self.buf):
            raise DecodeError(
                f"message truncated: needs {n} bytes at offset {self.pos} of {len(self.buf)}"
            )

    def unpack(self, fmt: str, size: int, align: int) -> tuple[Any, ...]:
        self.align(align)
        self.need(size)
        vals = struct.unpack_from(self.end + fmt, self.buf, self.pos)
        self.pos += size
        return vals

    def u8(self) -> int:
        return int(self.unpack("B", 1, 1)[0])

    def u32(self) -> int:
        return int(self.unpack("I", 4, 4)[0])

    def i32(self) -> int:
        return int(self.unpack("i", 4, 4)[0])

    def u64(self) -> int:
        return int(self.unpack("Q", 8, 8)[0])

    def f64(self, n: int) -> tuple[float, ...]:
        return self.unpack(f"{n}d", 8 * n, 8)

    def string(self) -> str:
        n = self.u32()
        if n > MAX_STRING:
            raise DecodeError(f"string length {n} at offset {self.pos - 4} is absurd")
        self.need(n)
        raw = bytes(self.buf[self.pos : self.pos + n])
        self.pos += n
        if self.cdr:
            raw = raw.rstrip(b"\x00")
        return raw.decode("utf-8", "replace")

    def header(self) -> tuple[float, str]:
        """std_msgs/Header -> (stamp seconds, frame_id)."""
        if not self.cdr:
            self.u32()  # seq
            sec, nsec = self.unpack("II", 8, 4)
        else:
            sec, nsec = self.unpack("iI", 8, 4)
        if nsec >= 1_000_000_000 or sec < 0:
            raise ImpossibleStamp(f"header stamp {sec} s + {nsec} ns is not a time")
        return sec + nsec * 1e-9, self.string()


# ---------------------------------------------------------------- Imu


def decode_imu(buf: bytes | memoryview, cdr: bool) -> tuple[float, np.ndarray, np.ndarray]:
    """sensor_msgs/Imu -> (stamp, gyro, accel as recorded)."""
    c = _Cursor(buf, cdr)
    t, _ = c.header()
    # orientation (4) + covariance (9), angular_velocity (3) + cov (9), linear_acceleration (3)
    v = c.f64(4 + 9 + 3 + 9 + 3)
    return t, np.array(v[13:16]), np.array(v[25:28])


# ---------------------------------------------------------------- CustomMsg

_CUSTOM_POINT = np.dtype(
    {
        "names": ["offset_time", "x", "y", "z", "reflectivity", "tag", "line"],
        "formats": ["<u4", "<f4", "<f4", "<f4", "u1", "u1", "u1"],
        "offsets": [0, 4, 8, 12, 16, 17, 18],
        "itemsize": 19,
    }
)
#: ROS1 packs CustomPoint in 19 bytes; CDR aligns each point's uint32 to 4, so 20 apart.
_CUSTOM_STRIDE = {False: 19, True: 20}


def decode_custom(buf: bytes | memoryview, cdr: bool) -> LidarScan:
    """livox_ros_driver(2) CustomMsg -> LidarScan (t0 = timebase, offsets from offset_time)."""
    c = _Cursor(buf, cdr)
    t_header, frame = c.header()
    timebase = c.u64()
    c.u32()  # point_num (the array length is authoritative)
    c.unpack("4B", 4, 1)  # lidar_id, rsvd[3]
    n = c.u32()
    stride = _CUSTOM_STRIDE[cdr]
    if n > MAX_POINTS:
        raise DecodeError(f"CustomMsg claims {n} points (limit {MAX_POINTS})")
    t0 = timebase * 1e-9 if timebase else t_header
    if n:
        c.align(4)
        c.need((n - 1) * stride + 19)
    # one compiled pass: decode, drop non-returns (0 < x² + y² + z² < inf in float32)
    pts, off, inten, tag, line = core.custom_points(c.buf, c.pos, n, stride, c.end == ">")
    return LidarScan(t0, pts, off, inten, tag, line, frame, has_point_times=True)


def _xyz(arr: np.ndarray) -> np.ndarray:
    """(N, 3) float32 copy of the x, y, z fields of a structured point array.

    When x, y, z are consecutive little-endian float32 (every common layout), the three
    columns are one strided (N, 3) view of the buffer, copied in a single pass.
    """
    n = len(arr)
    f = arr.dtype.fields
    assert f is not None  # a structured array: the callers checked its x, y, z
    fx, fy, fz = f["x"], f["y"], f["z"]
    f4 = np.dtype("<f4")
    if (
        n
        and fx[0] == fy[0] == fz[0] == f4
        and fy[1] == fx[1] + 4
        and fz[1] == fx[1] + 8
        and arr.flags.c_contiguous
    ):
        view = np.ndarray((n, 3), f4, buffer=arr, offset=fx[1], strides=(arr.strides[0], 4))
        return np.array(view, dtype=np.float32)
    pts = np.empty((n, 3), np.float32)
    pts[:, 0] = arr["x"]
    pts[:, 1] = arr["y"]
    pts[:, 2] = arr["z"]
    return pts


def _valid_mask(pts: np.ndarray) -> np.ndarray | None:
    """Mask of real returns (finite, not the all-zero 'no return' marker); None if all are.

    One squared norm per point instead of two reductions over a length-3 axis (which numpy
    does slowly): NaN fails both comparisons, inf (or an overflowing 1e20 m) fails the second.
    """
    r2 = np.einsum("ij,ij->i", pts, pts)
    ok = (r2 > 0) & (r2 < np.inf)
    return None if ok.all() else ok


def encode_custom_ros1(scan: LidarScan, seq: int = 0, lidar_id: int = 0) -> bytes:
    """LidarScan -> ROS1 CustomMsg bytes, packed as the livox driver publishes it."""
    sec, nsec = split_stamp(scan.t0)
    frame = scan.frame_id.encode() or b"livox_frame"
    n = scan.num_points
    arr = np.empty(n, _CUSTOM_POINT)
    arr["offset_time"] = np.clip(np.rint(scan.offsets.astype(np.float64) * 1e9), 0, 2**32 - 1)
    arr["x"] = scan.points[:, 0]
    arr["y"] = scan.points[:, 1]
    arr["z"] = scan.points[:, 2]
    arr["reflectivity"] = np.clip(np.rint(scan.intensity), 0, 255)
    arr["tag"] = scan.tag
    arr["line"] = scan.line
    head = struct.pack("<III", seq & 0xFFFFFFFF, sec, nsec)
    head += struct.pack("<I", len(frame)) + frame
    head += struct.pack("<QIB3xI", sec * 1_000_000_000 + nsec, n, lidar_id, n)
    return head + arr.tobytes()


def split_stamp(t: float) -> tuple[int, int]:
    """Float seconds -> (sec, nsec) without the precision loss of ``int(t * 1e9)``."""
    sec = math.floor(t)
    nsec = round((t - sec) * 1e9)
    if nsec >= 1_000_000_000:
        sec, nsec = sec + 1, nsec - 1_000_000_000
    return max(sec, 0), nsec if sec >= 0 else 0


# ---------------------------------------------------------------- PointCloud2

_PF_TYPES = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}

#: Per-point time fields, most specific first (livox_ros_driver2, Velodyne, Ouster, ...).
TIME_FIELDS = ("timestamp", "time_stamp", "t", "time", "offset_time", "timestamps")

#: Livox xfer_format 0 (PointXYZRTLT): what our .mcap writer produces.
LIVOX_CLOUD = np.dtype(
    {
        "names": ["x", "y", "z", "intensity", "tag", "line", "timestamp"],
        "formats": ["<f4", "<f4", "<f4", "<f4", "u1", "u1", "<f8"],
        "offsets": [0, 4, 8, 12, 16, 17, 18],
        "itemsize": 26,
    }
)


def cloud_array(buf: bytes | memoryview, cdr: bool) -> tuple[float, str, np.ndarray]:
    """sensor_msgs/PointCloud2 -> (stamp, frame_id, structured view of its points).

    The field list becomes a structured dtype honouring offsets and point_step; nothing is
    allocated until the claimed size has been checked against the bytes actually present.
    """
    c = _Cursor(buf, cdr)
    t, frame = c.header()
    height, width = c.u32(), c.u32()
    nfields = c.u32()
    if nfields > 1024:
        raise DecodeError(f"PointCloud2 claims {nfields} fields")
    names: list[str] = []
    formats: list[str] = []
    offsets: list[int] = []
    for _ in range(nfields):
        name = c.string()
        off = c.u32()
        dtype = c.u8()
        c.u32()  # count: only the first element of array fields is used
        if dtype in _PF_TYPES and name and name not in names:
            names.append(name)
            formats.append(_PF_TYPES[dtype])
            offsets.append(off)
    big = c.u8() != 0
    point_step, row_step = c.u32(), c.u32()
    ndata = c.u32()
    c.need(ndata)
    data_off = c.pos
    n = height * width
    if n > MAX_POINTS:
        raise DecodeError(f"PointCloud2 claims {height}x{width} = {n} points (limit {MAX_POINTS})")
    if n and (point_step == 0 or point_step > 4096):
        raise DecodeError(f"PointCloud2 has point_step {point_step}")
    end = ">" if big else "<"
    for o, f in zip(offsets, formats, strict=True):
        if o + int(f[1]) > point_step:
            raise DecodeError(
                f"PointCloud2 field at offset {o} lies outside point_step {point_step}"
            )
    dt = np.dtype(
        {
            "names": names,
            "formats": [end + f for f in formats],
            "offsets": offsets,
            "itemsize": max(point_step, 1),
        }
    )
    if n == 0:
        return t, frame, np.zeros(0, dt)
    rs = row_step if height > 1 else width * point_step
    if rs < width * point_step:
        rs = width * point_step
    need = (height - 1) * rs + width * point_step
    if need > ndata:
        raise DecodeError(
            f"PointCloud2 claims {height}x{width} points of {point_step} bytes but holds "
            f"{ndata} bytes"
        )
    if rs == width * point_step:
        arr = np.frombuffer(c.buf, dtype=dt, count=n, offset=data_off)
    else:
        arr = np.ndarray(
            (height, width), dtype=dt, buffer=c.buf, offset=data_off, strides=(rs, point_step)
        ).reshape(-1)
    return t, frame, arr


def decode_cloud(buf: bytes | memoryview, cdr: bool) -> LidarScan:
    """sensor_msgs/PointCloud2 (Livox xfer 0 or generic) -> LidarScan with detected times."""
    t_header, frame, arr = cloud_array(buf, cdr)
    return cloud_to_scan(arr, t_header, frame)


def cloud_to_scan(arr: np.ndarray, t_header: float, frame: str = "") -> LidarScan:
    """Structured point array (PointCloud2, PCD or PLY) -> LidarScan, dropping missing returns."""
    names = arr.dtype.names or ()
    if not {"x", "y", "z"} <= set(names):
        raise DecodeError(f"point cloud has no x, y, z fields (fields: {', '.join(names)})")
    pts = _xyz(arr)
    keep = _valid_mask(pts)
    if keep is not None:
        arr = arr[keep]
        pts = pts[keep]
    inten_name = next((k for k in ("intensity", "reflectivity", "i") if k in names), None)
    intensity = arr[inten_name].astype(np.float32) if inten_name else np.zeros(len(arr), np.float32)
    tag = arr["tag"].astype(np.uint8) if "tag" in names else np.zeros(len(arr), np.uint8)
    line_name = next((k for k in ("line", "ring", "laser_id", "channel") if k in names), None)
    line = arr[line_name].astype(np.uint8) if line_name else np.zeros(len(arr), np.uint8)
    t0, offsets, has_times = point_times(arr, t_header)
    return LidarScan(
        t0=t0,
        points=pts,
        offsets=offsets,
        intensity=intensity,
        tag=tag,
        line=line,
        frame_id=frame,
        has_point_times=has_times,
    )


def _scale_for_span(span: float, is_float: bool) -> float:
    """Unit of a time field: the coarsest of s, ms, µs, ns that makes one scan last ≤ 1.5 s."""
    if span <= 0:
        return 1.0 if is_float else 1e-9
    for s in (1.0, 1e-3, 1e-6, 1e-9):
        if span * s <= 1.5:
            return s
    return 1e-9


def point_times(arr: np.ndarray, t_header: float) -> tuple[float, np.ndarray, bool]:
    """Detect the per-point time field, its unit and whether it is absolute or relative.

    Returns ``(t0, offsets, has_point_times)`` with offsets ≥ 0 seconds after ``t0``; ``t0``
    stays the header stamp whenever the points start at or just after it.
    """
    names = arr.dtype.names or ()
    n = len(arr)
    if "time_sec" in names and "time_nsec" in names:
        if n == 0:
            return t_header, np.zeros(0, np.float32), True
        sec = arr["time_sec"].astype(np.int64)
        s0 = int(sec.min())
        rel = (sec - s0).astype(np.float64) + arr["time_nsec"].astype(np.float64) * 1e-9
        r0 = float(rel.min())
        base, rel = s0 + r0, rel - r0
    else:
        field = next((f for f in TIME_FIELDS if f in names), None)
        if field is None:
            return t_header, np.zeros(n, np.float32), False
        if n == 0:
            return t_header, np.zeros(0, np.float32), True
        v = arr[field]
        is_float = v.dtype.kind == "f"
        if not is_float:
            v = v.astype(np.int64)
        else:
            fin = np.isfinite(v)
            if not fin.all():
                v = np.where(fin, v, v[fin].min() if fin.any() else 0.0)
        vmin = v.min()
        span = float(v.max()) - float(vmin)
        s = _scale_for_span(span, is_float)
        if (is_float and math.isfinite(span)) or (not is_float and span < 9e18):
            rel = np.subtract(v, vmin, dtype=np.float64)  # no difference can overflow
        else:
            with np.errstate(over="ignore", invalid="ignore"):
                rel = v.astype(np.float64) - float(vmin)
        rel *= s
        base = float(vmin) * s
    if not math.isfinite(base):
        return t_header, np.zeros(n, np.float32), False
    # Absolute if the earliest point is nearer the header stamp than the epoch of the field.
    absolute = abs(base - t_header) < abs(base)
    shift = base - t_header if absolute else base  # earliest point after the header stamp
    if -1e-6 <= shift <= 1.0:
        t0 = t_header
        rel = rel + max(shift, 0.0)
    else:
        t0 = base if absolute else t_header + base
    # a corrupt time value must not become inf: clip to a sane range (a scan is < 1000 s)
    if not rel.max() <= 1e3:  # NaN fails this too
        rel = np.clip(np.nan_to_num(rel, nan=0.0), 0.0, 1e3)
    return t0, rel.astype(np.float32), True


def livox_cloud_points(scan: LidarScan) -> np.ndarray:
    """LidarScan -> structured array in the livox_ros_driver2 xfer-0 layout (absolute ns)."""
    sec, nsec = split_stamp(scan.t0)
    arr = np.empty(scan.num_points, LIVOX_CLOUD)
    arr["x"] = scan.points[:, 0]
    arr["y"] = scan.points[:, 1]
    arr["z"] = scan.points[:, 2]
    arr["intensity"] = scan.intensity
    arr["tag"] = scan.tag
    arr["line"] = scan.line
    arr["timestamp"] = (sec * 1e9 + nsec) + scan.offsets.astype(np.float64) * 1e9
    return arr
