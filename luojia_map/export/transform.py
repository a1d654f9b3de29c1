"""Put a map into a surveyor's frame: a given 4×4, or a similarity fitted to control points."""

from __future__ import annotations

import csv
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from luojia_map.errors import InputError
from luojia_map.geometry import umeyama

CONTROL_COLUMNS = ("map_x", "map_y", "map_z", "survey_x", "survey_y", "survey_z")


@dataclass
class Transform:
    """A 4×4 ``matrix`` (survey ← map); for a control-point fit, its scale and residuals."""

    matrix: np.ndarray
    scale: float = 1.0
    residuals: np.ndarray | None = None  # (N,) metres, survey frame, per control point
    names: list[str] = field(default_factory=list)

    @property
    def rms(self) -> float:
        if self.residuals is None or len(self.residuals) == 0:
            return float("nan")
        return float(np.sqrt(np.mean(self.residuals**2)))

    def apply(self, points: np.ndarray) -> np.ndarray:
        pts = np.asarray(points, np.float64).reshape(-1, 3)
        return pts @ self.matrix[:3, :3].T + self.matrix[:3, 3]


def fit_control_points(map_pts: np.ndarray, survey_pts: np.ndarray) -> Transform:
    """Similarity (scale, rotation, translation) survey ≈ c·R·map + t by Umeyama (1991)."""
    try:
        R, t, c = umeyama(map_pts, survey_pts, with_scale=True)
    except ValueError as exc:
        raise InputError(f"control points: {exc}") from None
    T = np.eye(4)
    T[:3, :3] = c * R
    T[:3, 3] = t
    tr = Transform(matrix=T, scale=c)
    tr.residuals = np.linalg.norm(tr.apply(map_pts) - survey_pts, axis=1)
    return tr


def load_transform(path: str | os.PathLike[str]) -> Transform:
    """A 4×4 from ``.npy`` or text (3×4 accepted), or a control-point CSV fitted with scale.

    A CSV needs the header ``map_x,map_y,map_z,survey_x,survey_y,survey_z`` (other columns,
    e.g. a point name, are kept as labels for the residuals) and at least 3 pairs.
    """
    p = Path(path)
    if not p.is_file():
        raise InputError(f"{p}: no such transform file")
    if p.suffix.lower() == ".npy":
        try:
            m = np.load(p, allow_pickle=False)
        except (OSError, ValueError) as exc:
            raise InputError(f"{p}: cannot read .npy ({exc})") from None
        return _matrix_transform(np.asarray(m, float), p)
    try:
        text = p.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{p}: cannot read ({exc})") from None
    first = next((ln for ln in text.splitlines() if ln.strip() and not ln.startswith("#")), "")
    if "map_x" in first:
        return _control_transform(text, p)
    try:
        rows = [
            [float(v) for v in ln.replace(",", " ").split()]
            for ln in text.splitlines()
            if ln.strip() and not ln.lstrip().startswith("#")
        ]
        m = np.array(rows, float)
    except ValueError:
        raise InputError(
            f"{p}: expected a 4×4 matrix or a CSV with {','.join(CONTROL_COLUMNS)}"
        ) from None
    return _matrix_transform(m, p)


def _matrix_transform(m: np.ndarray, p: Path) -> Transform:
    if m.shape == (3, 4):
        m = np.vstack([m, [0, 0, 0, 1]])
    if m.shape != (4, 4) or not np.isfinite(m).all():
        raise InputError(f"{p}: expected a 4×4 matrix, got shape {m.shape}")
    if not np.allclose(m[3], [0, 0, 0, 1]):
        raise InputError(f"{p}: the last row of the matrix must be 0 0 0 1")
    if abs(np.linalg.det(m[:3, :3])) < 1e-12:
        raise InputError(f"{p}: the matrix is singular")
    scale = float(np.cbrt(abs(np.linalg.det(m[:3, :3]))))
    return Transform(matrix=m, scale=scale)


def _control_transform(text: str, p: Path) -> Transform:
    lines = [ln for ln in text.splitlines() if ln.strip() and not ln.startswith("#")]
    reader = csv.DictReader(lines)
    fields = [f.strip() for f in (reader.fieldnames or [])]
    missing = [c for c in CONTROL_COLUMNS if c not in fields]
    if missing:
        raise InputError(f"{p}: control-point CSV lacks column(s) {', '.join(missing)}")
    reader.fieldnames = fields
    vals: list[list[float]] = []
    names: list[str] = []
    for i, row in enumerate(reader, start=2):
        try:
            vals.append([float(row[c]) for c in CONTROL_COLUMNS])
        except (TypeError, ValueError):
            raise InputError(f"{p}: line {i}: six numbers expected") from None
        label = next((row[c] for c in fields if c not in CONTROL_COLUMNS and row.get(c)), None)
        names.append(str(label) if label else f"#{len(names) + 1}")
    if len(vals) < 3:
        raise InputError(f"{p}: need at least 3 control point pairs, got {len(vals)}")
    a = np.array(vals)
    tr = fit_control_points(a[:, :3], a[:, 3:])
    tr.names = names
    return tr
