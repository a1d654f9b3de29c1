"""``scans.csv``: one compact row per scan, the series report.json summarises.

report.json keeps medians and percentiles; a page that shows speed, processing time or
degeneracy *over the run* needs each scan's figures. The pipeline writes them from the
per-scan results it already has; a folder of an earlier version has no scans.csv and its
page says so. Columns (a contract, like report.json's keys; more may be added at the end):

    t            scan end time (recording clock, s)
    x, y, z      IMU position in the world at ``t`` (m)
    wall_ms      the estimator's time on the scan (all stages, ms)
    points       points registered (after the voxel filter)
    residuals    point-to-plane residuals in the last iteration
    iterations   iterated-update iterations
    min_eig_hth  λmin of the 6×6 HᵀH (nan when the scan had no update)
    min_eig_pos  λmin of the translation block per residual (the degeneracy figure)
"""

from __future__ import annotations

import io
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from luojia_map.errors import InputError

SCANS_CSV = "scans.csv"
SCAN_COLUMNS = (
    "t",
    "x",
    "y",
    "z",
    "wall_ms",
    "points",
    "residuals",
    "iterations",
    "min_eig_hth",
    "min_eig_pos",
)
_FORMATS = ("%.6f", "%.4f", "%.4f", "%.4f", "%.3f", "%d", "%d", "%d", "%.6g", "%.6g")


@dataclass(frozen=True)
class ScanSeries:
    """The per-scan figures of a run, one array per column (all the same length)."""

    t: np.ndarray
    position: np.ndarray  # (N, 3)
    wall_ms: np.ndarray
    points: np.ndarray
    residuals: np.ndarray
    iterations: np.ndarray
    min_eig_hth: np.ndarray
    min_eig_pos: np.ndarray

    def __len__(self) -> int:
        return len(self.t)

    def table(self) -> np.ndarray:
        """(N, 10) float table in :data:`SCAN_COLUMNS` order."""
        cols = [self.t, *self.position.T, self.wall_ms, self.points, self.residuals]
        cols += [self.iterations, self.min_eig_hth, self.min_eig_pos]
        return np.column_stack([np.asarray(c, dtype=float) for c in cols]).reshape(-1, 10)

    def to_csv(self) -> str:
        """The file's text: the header, then one row per scan."""
        buf = io.StringIO()
        np.savetxt(buf, self.table(), delimiter=",", fmt=list(_FORMATS))
        return ",".join(SCAN_COLUMNS) + "\n" + buf.getvalue()

    @classmethod
    def of_table(cls, table: np.ndarray) -> ScanSeries:
        t = np.asarray(table, dtype=float).reshape(-1, len(SCAN_COLUMNS))
        return cls(t[:, 0], t[:, 1:4], t[:, 4], t[:, 5], t[:, 6], t[:, 7], t[:, 8], t[:, 9])


def read_scans_csv(path: str | os.PathLike[str]) -> ScanSeries:
    """Read a scans.csv (columns found by name, so later added columns are ignored)."""
    p = Path(path)
    try:
        lines = p.read_text().splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{p}: cannot read ({exc})") from None
    header = lines[0].split(",") if lines else []
    missing = [c for c in SCAN_COLUMNS if c not in header]
    if missing:
        raise InputError(f"{p}: not a luojia scans.csv (no column {', '.join(missing)})")
    index = [header.index(c) for c in SCAN_COLUMNS]
    try:
        rows = [
            [float(cells[i]) for i in index]
            for cells in (line.split(",") for line in lines[1:] if line.strip())
        ]
    except (ValueError, IndexError) as exc:
        raise InputError(f"{p}: a malformed row ({exc})") from None
    return ScanSeries.of_table(np.array(rows, dtype=float))
