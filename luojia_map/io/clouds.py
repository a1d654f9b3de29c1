"""PCD and PLY scan files -> structured numpy arrays (all fields kept, for time detection)."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from luojia_map.errors import RecordingError
from luojia_map.io.codec import MAX_POINTS

_PCD_TYPES = {
    ("F", 4): "f4",
    ("F", 8): "f8",
    ("U", 1): "u1",
    ("U", 2): "u2",
    ("U", 4): "u4",
    ("U", 8): "u8",
    ("I", 1): "i1",
    ("I", 2): "i2",
    ("I", 4): "i4",
    ("I", 8): "i8",
}
_PLY_TYPES = {
    "char": "i1",
    "int8": "i1",
    "uchar": "u1",
    "uint8": "u1",
    "short": "i2",
    "int16": "i2",
    "ushort": "u2",
    "uint16": "u2",
    "int": "i4",
    "int32": "i4",
    "uint": "u4",
    "uint32": "u4",
    "float": "f4",
    "float32": "f4",
    "double": "f8",
    "float64": "f8",
}
MAX_HEADER = 1 << 16


def read_cloud_file(path: Path) -> np.ndarray:
    """Read a .pcd or .ply file into a structured array; RecordingError if malformed."""
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise RecordingError(f"{path}: cannot read: {exc}") from exc
    try:
        if path.suffix.lower() == ".ply":
            return _read_ply(data)
        return _read_pcd(data, path)
    except RecordingError as exc:
        raise RecordingError(f"{path}: {exc}") from None
    except (ValueError, TypeError, IndexError, KeyError, UnicodeDecodeError) as exc:
        # The parser's message may quote the garbage it choked on: keep it short and printable.
        why = "".join(c if c.isprintable() else "?" for c in str(exc))
        why = why if len(why) <= 100 else why[:97] + "..."
        raise RecordingError(f"{path}: malformed point-cloud file: {why}") from None


def _split_header(data: bytes, end_token: bytes) -> tuple[list[str], int]:
    """Header lines up to and including the line starting with ``end_token``; data offset."""
    pos = 0
    lines: list[str] = []
    while pos < min(len(data), MAX_HEADER):
        nl = data.find(b"\n", pos)
        if nl < 0:
            break
        line = data[pos:nl].decode("ascii", "replace").strip()
        pos = nl + 1
        if line and not line.startswith("#"):
            lines.append(line)
            if line.split()[0].encode() == end_token:
                return lines, pos
    raise RecordingError(f"no {end_token.decode()} line in the header (not a point-cloud file?)")


def _read_pcd(data: bytes, path: Path | None = None) -> np.ndarray:
    lines, off = _split_header(data, b"DATA")
    h = {ln.split()[0].upper(): ln.split()[1:] for ln in lines}
    names = h.get("FIELDS") or h.get("COLUMNS")
    if not names:
        raise RecordingError("PCD header has no FIELDS")
    n_f = len(names)
    sizes = [int(s) for s in h.get("SIZE", ["4"] * n_f)]
    types = h.get("TYPE", ["F"] * n_f)
    counts = [int(c) for c in h.get("COUNT", ["1"] * n_f)]
    if not (len(sizes) == len(types) == len(counts) == n_f):
        raise RecordingError("PCD header FIELDS/SIZE/TYPE/COUNT lengths differ")
    npts = int(h.get("POINTS", [0])[0]) if "POINTS" in h else 0
    if not npts:
        npts = int(h.get("WIDTH", [0])[0]) * int(h.get("HEIGHT", [1])[0])
    if npts < 0 or npts > MAX_POINTS:
        raise RecordingError(f"PCD claims {npts} points")
    fmts = []
    for t, s, c in zip(types, sizes, counts, strict=True):
        key = (t.upper(), s)
        if key not in _PCD_TYPES or c < 1 or c > 64:
            raise RecordingError(f"PCD field type {t}{s} x{c} unsupported")
        fmts.append(("<" + _PCD_TYPES[key], (c,)) if c > 1 else "<" + _PCD_TYPES[key])
    uniq = [f"{nm}" if nm not in names[:i] else f"{nm}_{i}" for i, nm in enumerate(names)]
    dt = np.dtype({"names": uniq, "formats": fmts})
    kind = h["DATA"][0].lower() if h.get("DATA") else ""
    if kind == "binary":
        if npts * dt.itemsize > len(data) - off:
            raise RecordingError(
                f"PCD claims {npts} points of {dt.itemsize} bytes, file holds {len(data) - off}"
            )
        return np.frombuffer(data, dt, count=npts, offset=off)
    if kind == "ascii":
        flat = [n for n, c in zip(uniq, counts, strict=True) if c == 1]
        if len(flat) != n_f:
            raise RecordingError("ascii PCD with array fields is not supported")
        txt = data[off:].decode("ascii", "replace")
        vals = np.loadtxt(io.StringIO(txt), dtype=np.float64, ndmin=2, max_rows=npts)
        if vals.shape[1] != n_f or len(vals) < npts:
            raise RecordingError("ascii PCD rows do not match its header")
        out = np.empty(len(vals), dt)
        for i, nm in enumerate(uniq):
            out[nm] = vals[:, i]
        return out
    if kind == "binary_compressed":
        return _read_pcd_compressed(data, off, path, dt, npts)
    raise RecordingError(f"PCD DATA {kind!r} unknown")


def _read_pcd_compressed(
    data: bytes, off: int, path: Path | None, dt: np.dtype, npts: int
) -> np.ndarray:
    """PCL's LZF-compressed PCD, decoded by open3d (which keeps every field by name).

    The two size words are checked first, so a truncated or corrupt file is our error, not
    the decoder's.
    """
    if len(data) - off < 8:
        raise RecordingError("binary_compressed PCD is truncated (no size words)")
    packed, unpacked = np.frombuffer(data, "<u4", count=2, offset=off).tolist()
    if unpacked != npts * dt.itemsize or packed > len(data) - off - 8:
        raise RecordingError(
            f"binary_compressed PCD sizes do not match: {packed} packed bytes of "
            f"{len(data) - off - 8}, {unpacked} unpacked for {npts} points of {dt.itemsize}"
        )
    if path is None:
        raise RecordingError("binary_compressed PCD can only be read from a file")
    import open3d as o3d

    # open3d would print its own warning for a corrupt stream; the error below says it.
    with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
        cloud = o3d.t.io.read_point_cloud(path, format="pcd")
    attrs = {k: cloud.point[k].numpy() for k in cloud.point}
    if len(attrs.get("positions", ())) != npts:
        raise RecordingError(
            f"binary_compressed PCD: decoded {len(attrs.get('positions', ()))} of {npts} points"
        )
    out = np.empty(npts, dt)
    for name in dt.names or ():
        if name in ("x", "y", "z"):
            out[name] = attrs["positions"][:, "xyz".index(name)]
        elif name in attrs:
            out[name] = attrs[name].reshape(out[name].shape)
        else:
            raise RecordingError(f"binary_compressed PCD: field {name!r} could not be decoded")
    return out


def _read_ply(data: bytes) -> np.ndarray:
    if not data.startswith(b"ply"):
        raise RecordingError("not a PLY file (no 'ply' magic)")
    lines, off = _split_header(data, b"end_header")
    fmt = ""
    elements: list[tuple[str, int, list[tuple[str, str]]]] = []
    for ln in lines:
        p = ln.split()
        if p[0] == "format":
            fmt = p[1]
        elif p[0] == "element":
            elements.append((p[1], int(p[2]), []))
        elif p[0] == "property" and elements:
            if p[1] == "list":
                elements[-1][2].append((p[-1], "list"))
            else:
                elements[-1][2].append((p[2], p[1]))
    if not elements or elements[0][0] != "vertex":
        raise RecordingError("PLY without a leading vertex element is not supported")
    _, npts, props = elements[0]
    if npts < 0 or npts > MAX_POINTS:
        raise RecordingError(f"PLY claims {npts} vertices")
    if any(t == "list" or t not in _PLY_TYPES for _, t in props):
        raise RecordingError("PLY vertex has list or unknown property types")
    end = {"binary_little_endian": "<", "binary_big_endian": ">", "ascii": "<"}.get(fmt)
    if end is None:
        raise RecordingError(f"PLY format {fmt!r} unknown")
    dt = np.dtype([(nm, end + _PLY_TYPES[t]) for nm, t in props])
    if fmt == "ascii":
        txt = data[off:].decode("ascii", "replace")
        vals = np.loadtxt(io.StringIO(txt), dtype=np.float64, ndmin=2, max_rows=npts)
        if len(vals) < npts or vals.shape[1] < len(props):
            raise RecordingError("ascii PLY rows do not match its header")
        out = np.empty(npts, dt)
        for i, (nm, _) in enumerate(props):
            out[nm] = vals[:npts, i]
        return out
    if npts * dt.itemsize > len(data) - off:
        raise RecordingError(f"PLY claims {npts} vertices, file is shorter")
    return np.frombuffer(data, dt, count=npts, offset=off)
