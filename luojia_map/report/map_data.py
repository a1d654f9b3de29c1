"""What a map page shows, read from a ``luojia map`` folder (of this or an earlier version).

Only ``report.json`` is required: every other file a page uses (trajectory.tum, map.ply,
occupancy.bt, config.toml, scans.csv) may be absent, as in a folder an earlier version
wrote or one a user pruned; its sections then say the data is not in the report.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from luojia_map.errors import InputError
from luojia_map.grid.dense import DenseGrid
from luojia_map.report.scans import SCANS_CSV, ScanSeries, read_scans_csv
from luojia_map.types import Trajectory

REPORT_JSON = "report.json"
TRAJECTORY_TUM = "trajectory.tum"
MAP_PLY = "map.ply"
OCCUPANCY_BT = "occupancy.bt"
CONFIG_TOML = "config.toml"
#: The files a page reads besides report.json, in the order its sections use them.
OPTIONAL_FILES = (TRAJECTORY_TUM, MAP_PLY, OCCUPANCY_BT, CONFIG_TOML, SCANS_CSV)


@dataclass(frozen=True)
class MapData:
    """Everything a map page shows; None for what the folder (or the run) does not have."""

    report: dict[str, Any]  # report.json
    trajectory: Trajectory | None = None
    points: np.ndarray | None = None  # (N, 3) map.ply
    intensity: np.ndarray | None = None  # (N,) when map.ply has it
    grid: DenseGrid | None = None  # occupancy.bt
    config_toml: str | None = None
    scans: ScanSeries | None = None
    source: str = ""  # the folder, for the page's header
    missing: tuple[str, ...] = ()  # the optional files the folder lacks


def read_report_json(path: Path) -> dict[str, Any]:
    """report.json as a dict; an InputError that names the file if it is not one."""
    try:
        doc = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise InputError(f"{path}: not a readable report.json ({exc})") from None
    if not isinstance(doc, dict) or "scans" not in doc:
        raise InputError(f'{path}: not a luojia report.json (no "scans" key)')
    return doc


def load_map_data(folder: str | os.PathLike[str]) -> MapData:
    """Read a map folder for its page; InputError (one line) when it is not a map folder."""
    from luojia_map.evaluation.trajectory_io import read_tum
    from luojia_map.grid.load import load_cloud
    from luojia_map.grid.octomap import read_bt

    d = Path(folder)
    if not d.is_dir():
        raise InputError(f"{d}: no such map folder")
    if not (d / REPORT_JSON).is_file():
        raise InputError(
            f"{d}: not a luojia map folder: {REPORT_JSON} is missing (write one with `luojia map`)"
        )
    report = read_report_json(d / REPORT_JSON)
    have = {name: (d / name).is_file() for name in OPTIONAL_FILES}
    points = intensity = None
    if have[MAP_PLY]:
        points, intensity = _cloud_or_empty(d / MAP_PLY, load_cloud)
    return MapData(
        report=report,
        trajectory=read_tum(d / TRAJECTORY_TUM) if have[TRAJECTORY_TUM] else None,
        points=points,
        intensity=intensity,
        grid=read_bt(d / OCCUPANCY_BT) if have[OCCUPANCY_BT] else None,
        config_toml=(d / CONFIG_TOML).read_text() if have[CONFIG_TOML] else None,
        scans=read_scans_csv(d / SCANS_CSV) if have[SCANS_CSV] else None,
        source=str(d),
        missing=tuple(name for name, ok in have.items() if not ok),
    )


def _cloud_or_empty(path: Path, load: Any) -> tuple[np.ndarray, np.ndarray | None]:
    """map.ply's points; a run that kept no point wrote an empty cloud, not a broken one."""
    if _ply_vertex_count(path) == 0:
        return np.zeros((0, 3)), None
    pts, inten = load(path)
    return np.asarray(pts, dtype=float), inten


def _ply_vertex_count(path: Path) -> int | None:
    """The ``element vertex N`` of a PLY header (None when the header does not say)."""
    with path.open("rb") as fh:
        head = fh.read(1024)
    for line in head.split(b"\n"):
        if line.startswith(b"element vertex"):
            try:
                return int(line.split()[2])
            except (IndexError, ValueError):
                return None
        if line.strip() == b"end_header":
            break
    return None
