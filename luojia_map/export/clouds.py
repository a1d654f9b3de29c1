"""Point cloud writers: PLY (binary or ASCII), PCD (binary), LAS/LAZ.

xyz are float32 while every coordinate is below 8192 m in magnitude (float32 then keeps
< 1 mm); clouds in a survey frame (UTM, national grids) get float64 so nothing is rounded to
centimetres or worse. LAS stores integers with a scale of 1 mm and an offset at the cloud's
minimum, so mm precision holds everywhere.
"""

from __future__ import annotations

import io
import os
from pathlib import Path

import numpy as np

from luojia_map.errors import InputError
from luojia_map.outputs import atomic_path

FLOAT32_LIMIT = 8192.0  # float32 spacing at 8192 is 0.98 mm
LAS_SCALE = 0.001


def _columns(
    points: np.ndarray, intensity: np.ndarray | None, allow_empty: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    pts = np.asarray(points, np.float64).reshape(-1, 3)
    if len(pts) == 0 and not allow_empty:
        raise InputError("the map is empty: no points to write")
    inten = np.zeros(len(pts), np.float32) if intensity is None else np.asarray(intensity)
    if len(inten) != len(pts):
        raise ValueError("intensity must have one value per point")
    return pts, inten.astype(np.float32)


def _xyz_type(pts: np.ndarray) -> str:
    return "f4" if len(pts) == 0 or np.abs(pts).max() < FLOAT32_LIMIT else "f8"


def _records(pts: np.ndarray, inten: np.ndarray) -> np.ndarray:
    t = "<" + _xyz_type(pts)
    rec = np.empty(len(pts), dtype=[("x", t), ("y", t), ("z", t), ("intensity", "<f4")])
    rec["x"], rec["y"], rec["z"], rec["intensity"] = pts[:, 0], pts[:, 1], pts[:, 2], inten
    return rec


def ply_bytes(
    points: np.ndarray,
    intensity: np.ndarray | None = None,
    ascii: bool = False,
    allow_empty: bool = False,
) -> bytes:
    """PLY with ``x y z intensity`` (binary little-endian unless ``ascii``).

    ``allow_empty`` writes a valid zero-vertex file (a run interrupted early) instead of
    refusing an empty map.
    """
    pts, inten = _columns(points, intensity, allow_empty)
    ptype = "float" if _xyz_type(pts) == "f4" else "double"
    header = (
        "ply\n"
        f"format {'ascii' if ascii else 'binary_little_endian'} 1.0\n"
        "comment written by luojia-map\n"
        f"element vertex {len(pts)}\n"
        f"property {ptype} x\nproperty {ptype} y\nproperty {ptype} z\n"
        "property float intensity\n"
        "end_header\n"
    ).encode()
    if not ascii:
        return header + _records(pts, inten).tobytes()
    buf = io.StringIO()
    # 9 significant digits round-trip float32; 17 do for float64.
    fmt = "%.9g" if ptype == "float" else "%.17g"
    xyz = pts.astype(np.float32) if ptype == "float" else pts
    np.savetxt(buf, np.column_stack([xyz, inten]), fmt=[fmt, fmt, fmt, "%.9g"])
    return header + buf.getvalue().encode()


def pcd_bytes(points: np.ndarray, intensity: np.ndarray | None = None) -> bytes:
    """PCD v0.7, binary, fields ``x y z intensity``."""
    pts, inten = _columns(points, intensity)
    size = 4 if _xyz_type(pts) == "f4" else 8
    header = (
        "# .PCD v0.7 - Point Cloud Data file format\n"
        "VERSION 0.7\n"
        "FIELDS x y z intensity\n"
        f"SIZE {size} {size} {size} 4\n"
        "TYPE F F F F\n"
        "COUNT 1 1 1 1\n"
        f"WIDTH {len(pts)}\n"
        "HEIGHT 1\n"
        "VIEWPOINT 0 0 0 1 0 0 0\n"
        f"POINTS {len(pts)}\n"
        "DATA binary\n"
    ).encode()
    return header + _records(pts, inten).tobytes()


def write_ply(
    path: str | os.PathLike[str],
    points: np.ndarray,
    intensity: np.ndarray | None = None,
    ascii: bool = False,
    allow_empty: bool = False,
) -> Path:
    """Write a PLY atomically (see :func:`ply_bytes`)."""
    data = ply_bytes(points, intensity, ascii, allow_empty)
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
    return Path(path)


def write_pcd(
    path: str | os.PathLike[str], points: np.ndarray, intensity: np.ndarray | None = None
) -> Path:
    data = pcd_bytes(points, intensity)
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
    return Path(path)


def write_las(
    path: str | os.PathLike[str],
    points: np.ndarray,
    intensity: np.ndarray | None = None,
    compress: bool | None = None,
) -> Path:
    """LAS 1.2 point format 1 (``.laz`` compressed with the lazrs backend).

    Intensity goes in as uint16 (rounded and clipped to 0..65535; Livox reflectivity 0..255
    is kept as is). ``compress`` defaults to the suffix being ``.laz``.
    """
    import laspy

    pts, inten = _columns(points, intensity)
    header = laspy.LasHeader(point_format=1, version="1.2")
    header.scales = np.full(3, LAS_SCALE)
    header.offsets = np.floor(pts.min(axis=0))
    span = (pts.max(axis=0) - header.offsets) / LAS_SCALE
    if span.max() >= 2**31 - 1:
        raise InputError("the cloud spans more than 2147 km: too large for LAS at 1 mm")
    las = laspy.LasData(header)
    las.x, las.y, las.z = pts[:, 0], pts[:, 1], pts[:, 2]
    las.intensity = np.clip(np.rint(inten), 0, 65535).astype(np.uint16)
    p = Path(path)
    laz = p.suffix.lower() == ".laz" if compress is None else compress
    with atomic_path(p) as tmp:
        if laz:
            las.write(str(tmp), do_compress=True, laz_backend=laspy.LazBackend.Lazrs)
        else:
            las.write(str(tmp), do_compress=False)
    return p
