"""Trajectory files: TUM, KITTI and CSV-with-header, read into a :class:`Trajectory`.

Ground truth of public datasets comes in all three, and the field's tool (evo) reads TUM and
KITTI the same way we do here (anchors §F.1), so a file evo accepts is a file we accept and a
TUM file we write is one evo reads. Stamps are written with ``%.9f`` so nanosecond clocks
survive the round trip (evo's nearest-stamp association works at 10 ms, KISS-ICP's own ``%.4f``
would already cost 0.1 ms).
"""

from __future__ import annotations

import os
import re
from pathlib import Path
from typing import Any

import numpy as np

from luojia_map.errors import InputError
from luojia_map.geometry import matrix_to_quat, quat_to_matrix
from luojia_map.outputs import write_text_atomic
from luojia_map.types import Trajectory, format_tum

FORMATS = ("tum", "kitti", "csv")

PathLike = str | os.PathLike[str]


def _read_text(path: PathLike) -> str:
    p = Path(path)
    if not p.is_file():
        raise InputError(f"{p}: trajectory file not found")
    try:
        return p.read_text(encoding="utf-8", errors="replace")
    except OSError as exc:
        raise InputError(f"{p}: cannot read ({exc})") from None


def _numeric_rows(path: PathLike, text: str, ncols: int, what: str) -> np.ndarray:
    """Parse whitespace/comma separated rows of exactly ``ncols`` numbers (``#`` comments)."""
    rows: list[list[str]] = []
    lines: list[int] = []
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        fields = [f for f in re.split(r"[,\s]+", line) if f]
        if len(fields) != ncols:
            raise InputError(
                f"{path}:{lineno}: a {what} line needs {ncols} numbers, found {len(fields)}"
            )
        rows.append(fields)
        lines.append(lineno)
    if not rows:
        raise InputError(f"{path}: no poses in {what} file")
    try:
        data = np.array(rows, dtype=float)
    except ValueError:
        for fields, lineno in zip(rows, lines, strict=True):
            try:
                [float(f) for f in fields]
            except ValueError:
                raise InputError(f"{path}:{lineno}: not a number in {fields}") from None
        raise
    bad = ~np.isfinite(data).all(axis=1)
    if bad.any():
        raise InputError(f"{path}:{lines[int(np.argmax(bad))]}: non-finite value")
    return data


def _normalised_quaternions(path: PathLike, q: np.ndarray) -> np.ndarray:
    norm = np.linalg.norm(q, axis=1)
    if (norm < 1e-6).any():
        raise InputError(f"{path}: pose {int(np.argmax(norm < 1e-6))} has a zero quaternion")
    return q / norm[:, None]


def _sorted(traj: Trajectory) -> Trajectory:
    """Sort by stamp (stable) so association can bisect; evo would fall back to a slow search."""
    if len(traj) > 1 and (np.diff(traj.stamps) < 0).any():
        order = np.argsort(traj.stamps, kind="stable")
        traj = Trajectory(
            traj.stamps[order], traj.positions[order], traj.quaternions[order], dict(traj.meta)
        )
        traj.meta["warning"] = "stamps were not sorted; sorted on reading"
    return traj


def read_tum(path: PathLike) -> Trajectory:
    """TUM RGB-D format: ``t x y z qx qy qz qw`` per line, ``#`` comments."""
    data = _numeric_rows(path, _read_text(path), 8, "TUM")
    q = _normalised_quaternions(path, data[:, 4:8])
    return _sorted(Trajectory(data[:, 0].copy(), data[:, 1:4].copy(), q, {"format": "tum"}))


def read_stamps(path: PathLike) -> np.ndarray:
    """A times file (one stamp per line, e.g. KITTI ``times.txt``) as seconds."""
    return _numeric_rows(path, _read_text(path), 1, "times")[:, 0]


def read_kitti(path: PathLike, stamps: np.ndarray | PathLike | None = None) -> Trajectory:
    """KITTI odometry poses: 12 numbers per line, the 3×4 row-major [R|t].

    KITTI files carry no time, so ``stamps`` (an array or a times file) gives one stamp per
    pose; without it the pose index is used, which only associates with another indexed file.
    """
    data = _numeric_rows(path, _read_text(path), 12, "KITTI")
    M = data.reshape(-1, 3, 4)
    R = M[:, :, :3]
    orth = np.abs(R @ np.swapaxes(R, 1, 2) - np.eye(3)).max(axis=(1, 2))
    if (orth > 1e-3).any() or (np.linalg.det(R) <= 0).any():
        raise InputError(f"{path}: line {int(np.argmax(orth)) + 1} is not a rotation matrix")
    meta: dict[str, Any] = {"format": "kitti"}
    if stamps is None:
        t = np.arange(len(M), dtype=float)
        meta["stamps"] = "index"
    else:
        t = (
            np.asarray(stamps, dtype=float)
            if isinstance(stamps, np.ndarray | list | tuple)
            else read_stamps(stamps)
        )
        if len(t) != len(M):
            raise InputError(f"{path}: {len(M)} poses but {len(t)} stamps")
    return _sorted(Trajectory(t, M[:, :, 3].copy(), matrix_to_quat(R), meta))


# CSV column names, after lower-casing, dropping units in brackets and turning separators to _.
_TIME_NAMES = ("t", "time", "timestamp", "stamp", "times", "time_s", "timestamp_s", "sec_time")
_POS = {a: (a, f"t{a}", f"p{a}", f"p_{a}", f"pos_{a}", f"position_{a}") for a in "xyz"}
_QUAT = {a: (f"q{a}", f"q_{a}", f"quat_{a}", f"orientation_{a}", f"rot_{a}") for a in "xyzw"}


def _norm_name(name: str) -> tuple[str, str]:
    """Normalised column key and its bracketed unit (``#timestamp [ns]`` → (timestamp, ns))."""
    unit = ""
    m = re.search(r"\[([^\]]*)\]", name)
    if m:
        unit = m.group(1).strip().lower()
        name = name[: m.start()] + name[m.end() :]
    key = re.sub(r"[^0-9a-z]+", "_", name.strip().lower().lstrip("#%")).strip("_")
    for prefix in ("field_", "pose_", "pose_pose_"):
        if key.startswith(prefix) and key != prefix:
            key = key[len(prefix) :]
    return key, unit


def _find(keys: list[str], names: tuple[str, ...], kind: str, axis: str) -> int | None:
    for i, k in enumerate(keys):
        if k in names:
            return i
    for i, k in enumerate(keys):  # p_RS_R_x (EuRoC), pose.position.x (rostopic)
        if kind == "pos" and k.endswith(f"position_{axis}"):
            return i
        if kind == "quat" and k.endswith(f"orientation_{axis}"):
            return i
        if kind == "pos" and k.startswith("p_") and k.endswith(f"_{axis}"):
            return i
        if kind == "quat" and k.startswith("q_") and k.endswith(f"_{axis}"):
            return i
    return None


def read_csv(path: PathLike) -> Trajectory:
    """CSV with a header row; columns found by name (t/timestamp or sec+nsec, x,y,z, qx..qw).

    Stamps in nanoseconds are recognised by a ``[ns]`` unit, an ``_ns`` name, or by size
    (> 1e14, i.e. more than three years of seconds since the epoch would be in ns).
    """
    text = _read_text(path)
    lines = [ln for ln in text.splitlines() if ln.strip()]
    if len(lines) < 2:
        raise InputError(f"{path}: a CSV trajectory needs a header and at least one row")
    header = [h for h in re.split(r"\s*,\s*", lines[0].strip())]
    keys_units = [_norm_name(h) for h in header]
    keys = [k for k, _ in keys_units]
    cols: dict[str, int] = {}
    sec, nsec = None, None
    if "sec" in keys and "nsec" in keys:
        sec, nsec = keys.index("sec"), keys.index("nsec")
    else:
        it = _find(keys, _TIME_NAMES + ("timestamp_ns", "time_ns", "t_ns"), "time", "")
        if it is None:
            raise InputError(f"{path}: no time column (t, timestamp or sec+nsec) in {header}")
        cols["t"] = it
    for a in "xyz":
        i = _find(keys, _POS[a], "pos", a)
        if i is None:
            raise InputError(f"{path}: no {a} position column in {header}")
        cols[a] = i
    for a in "xyzw":
        i = _find(keys, _QUAT[a], "quat", a)
        if i is None:
            raise InputError(f"{path}: no q{a} column in {header}")
        cols[f"q{a}"] = i
    body = "\n".join(lines[1:]).replace(",", " ")
    data = _numeric_rows(path, body, len(header), "CSV")
    if sec is not None and nsec is not None:
        t = data[:, sec] + data[:, nsec] * 1e-9
    else:
        key, unit = keys_units[cols["t"]]
        t = data[:, cols["t"]]
        if unit == "ns" or key.endswith("_ns") or (len(t) and np.abs(t).max() > 1e14):
            t = t * 1e-9
        elif unit in ("us", "µs"):
            t = t * 1e-6
    pos = data[:, [cols["x"], cols["y"], cols["z"]]]
    q = _normalised_quaternions(path, data[:, [cols["qx"], cols["qy"], cols["qz"], cols["qw"]]])
    return _sorted(Trajectory(t, pos, q, {"format": "csv"}))


def detect_format(path: PathLike) -> str:
    """Guess tum | kitti | csv from the suffix, else from the first data line's width."""
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix == ".csv":
        return "csv"
    if suffix == ".tum":
        return "tum"
    if suffix == ".kitti":
        return "kitti"
    for raw in _read_text(p).splitlines():
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        fields = [f for f in re.split(r"[,\s]+", line) if f]
        try:
            [float(f) for f in fields]
        except ValueError:
            return "csv"
        if len(fields) == 8:
            return "tum"
        if len(fields) == 12:
            return "kitti"
        raise InputError(f"{p}: cannot tell the trajectory format ({len(fields)} columns)")
    raise InputError(f"{p}: empty trajectory file")


def read_trajectory(
    path: PathLike, fmt: str = "auto", stamps: np.ndarray | PathLike | None = None
) -> Trajectory:
    """Read a trajectory in ``fmt`` (tum | kitti | csv | auto)."""
    fmt = fmt.lower()
    if fmt == "auto":
        fmt = detect_format(path)
    if fmt == "tum":
        return read_tum(path)
    if fmt == "kitti":
        return read_kitti(path, stamps)
    if fmt == "csv":
        return read_csv(path)
    raise InputError(f"unknown trajectory format {fmt!r} (use one of {', '.join(FORMATS)})")


def write_tum(path: PathLike, traj: Trajectory) -> Path:
    """Write ``traj`` as a TUM file, atomically."""
    return write_text_atomic(path, format_tum(traj, header=True))


def write_kitti(path: PathLike, traj: Trajectory) -> Path:
    """Write ``traj`` as KITTI poses (stamps are dropped, as the format has none)."""
    R = quat_to_matrix(traj.quaternions)
    M = np.concatenate([R, traj.positions[:, :, None]], axis=2).reshape(-1, 12)
    text = "\n".join(" ".join(f"{v:.9e}" for v in row) for row in M) + "\n"
    return write_text_atomic(path, text)
