"""survey.ply: the dense survey cloud's file, binary PLY with per-point time and scan.

Columns: ``x y z`` (float32, metres, *relative to the offset stated in the header*:
``comment offset X Y Z``; the offset is 0 0 0 while every coordinate is below 8192 m, where
float32 keeps better than 1 mm, else the floor of the cloud's minimum), ``intensity``
(float32, the sensor's reflectivity), ``time`` (float64, seconds on the recording's clock:
when the voxel's first point was measured) and ``scan`` (uint32: the index of the scan that
measured it, the row of ``scans.csv``). The file is written in chunks
(:class:`SurveyWriter`, tile by tile from the final pass), so the cloud of a long flight
never sits in memory.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

import numpy as np

from luojia_map.errors import InputError

SURVEY_FILE = "survey.ply"

_VERTEX = np.dtype(
    [("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("intensity", "<f4"), ("time", "<f8"),
     ("scan", "<u4")]
)  # fmt: skip
_PROPERTIES = "float x\nfloat y\nfloat z\nfloat intensity\ndouble time\nuint scan"


@dataclass
class SurveyCloud:
    """Points with intensity, time (recording clock, s) and the scan that measured them."""

    xyz: np.ndarray  # (N, 3) float64, world
    intensity: np.ndarray  # (N,) float32
    time: np.ndarray  # (N,) float64
    scan: np.ndarray  # (N,) int64

    def __len__(self) -> int:
        return len(self.xyz)


def offset_for(low: np.ndarray, high: np.ndarray) -> np.ndarray:
    """The header's offset for a cloud spanning [low, high]: 0 near the origin."""
    from luojia_map.export.clouds import FLOAT32_LIMIT  # export imports this module

    if max(np.abs(low).max(), np.abs(high).max()) < FLOAT32_LIMIT:
        return np.zeros(3)
    return np.floor(low)


class SurveyWriter:
    """survey.ply written in chunks. The offset is known before the first; the point count
    may not be (``count`` None: the final pass writes tile by tile): the header then leaves
    room for any count in a padding comment and is written again, same length, on close."""

    _COUNT_WIDTH = 20  # digits a uint64 count can take

    def __init__(self, path: str | os.PathLike[str], count: int | None, offset: np.ndarray) -> None:
        self.path = Path(path)
        self.offset = np.asarray(offset, float).reshape(3)
        self.count = count
        self.written = 0
        self._fh: BinaryIO = self.path.open("wb")
        self._header_len = len(self._header(count or 0))
        self._fh.write(self._header(count or 0))

    def _header(self, count: int) -> bytes:
        ox, oy, oz = (f"{v:.17g}" for v in self.offset)
        props = "".join(f"property {line}\n" for line in _PROPERTIES.splitlines())
        pad = ""
        if self.count is None:  # the count's digits and this comment's spaces: a fixed width
            pad = "comment" + " " * (self._COUNT_WIDTH - len(str(count)) + 1) + "\n"
        return (
            "ply\nformat binary_little_endian 1.0\n"
            "comment written by luojia-map: survey cloud\n"
            f"comment offset {ox} {oy} {oz}\n"
            "comment x y z in metres relative to the offset; time in seconds, recording clock\n"
            f"{pad}element vertex {count}\n{props}end_header\n"
        ).encode()

    def write(self, cloud: SurveyCloud) -> None:
        if len(cloud) == 0:
            return
        rec = np.empty(len(cloud), _VERTEX)
        rel = cloud.xyz - self.offset
        rec["x"], rec["y"], rec["z"] = rel[:, 0], rel[:, 1], rel[:, 2]
        rec["intensity"], rec["time"], rec["scan"] = cloud.intensity, cloud.time, cloud.scan
        self._fh.write(rec.tobytes())
        self.written += len(rec)

    def close(self) -> None:
        if self.count is None:
            header = self._header(self.written)
            assert len(header) == self._header_len
            self._fh.seek(0)
            self._fh.write(header)
        self._fh.close()
        if self.count is not None and self.written != self.count:
            raise ValueError(f"survey.ply: {self.written} points written, {self.count} declared")

    def abandon(self) -> None:
        """Close without finishing (a failure or Ctrl-C mid-way: the caller removes it)."""
        if not self._fh.closed:
            self._fh.close()

    def __enter__(self) -> SurveyWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.abandon()


def write_survey(path: str | os.PathLike[str], cloud: SurveyCloud) -> Path:
    """Write a whole cloud as survey.ply."""
    low = cloud.xyz.min(axis=0) if len(cloud) else np.zeros(3)
    high = cloud.xyz.max(axis=0) if len(cloud) else np.zeros(3)
    with SurveyWriter(path, len(cloud), offset_for(low, high)) as w:
        w.write(cloud)
        w.close()
    return Path(path)


def is_survey_ply(path: str | os.PathLike[str]) -> bool:
    """Whether a PLY file is a survey cloud (has the ``time`` and ``scan`` columns)."""
    try:
        _header(Path(path))
    except InputError:
        return False
    return True


def read_survey(path: str | os.PathLike[str]) -> SurveyCloud:
    """Read a survey.ply (the offset added back)."""
    p = Path(path)
    count, offset, start = _header(p)
    rec = np.fromfile(p, _VERTEX, count=count, offset=start)
    if len(rec) != count:
        raise InputError(f"{p}: truncated survey cloud ({len(rec)} of {count} points)")
    xyz = np.stack([rec["x"], rec["y"], rec["z"]], axis=1).astype(np.float64) + offset
    return SurveyCloud(
        xyz, rec["intensity"].copy(), rec["time"].copy(), rec["scan"].astype(np.int64)
    )


def _header(p: Path) -> tuple[int, np.ndarray, int]:
    """Point count, offset and data start of a survey.ply; InputError if it is none."""
    try:
        with p.open("rb") as fh:
            head = fh.read(4096)
    except OSError as exc:
        raise InputError(f"{p}: cannot read ({exc.strerror or exc})") from None
    end = head.find(b"end_header\n")
    if not head.startswith(b"ply") or end < 0:
        raise InputError(f"{p}: not a PLY file")
    lines = head[:end].decode(errors="replace").splitlines()
    props = "\n".join(ln.removeprefix("property ") for ln in lines if ln.startswith("property"))
    if "format binary_little_endian" not in head[:end].decode(errors="replace") or (
        props != _PROPERTIES
    ):
        raise InputError(f"{p}: not a luojia survey cloud (x y z intensity time scan)")
    count, offset = 0, np.zeros(3)
    for ln in lines:
        if ln.startswith("element vertex"):
            count = int(ln.split()[2])
        elif ln.startswith("comment offset"):
            offset = np.array([float(v) for v in ln.split()[2:5]])
    return count, offset, end + len(b"end_header\n")
