"""Checks of what a run left on disk: a ``luojia map`` folder read back with real readers.

The output-safety tests need to know that every final file parses, nothing half-written or
locked is left, and earlier outputs are byte-identical; these helpers assert exactly that.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import numpy as np

#: Names a writer uses while a file is not final (outputs.atomic_path, rosbags, open3d).
_TEMP_NAME = re.compile(r"(^\..*\.tmp)|(\.tmp(\.|$))|(\.part$)|(~$)")


def snapshot(folder: Path) -> dict[str, bytes]:
    """Every regular file under ``folder`` by relative path, with its bytes."""
    return {
        p.relative_to(folder).as_posix(): p.read_bytes()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


def leftovers(folder: Path) -> list[str]:
    """Temporary or lock files under ``folder``: what an interrupted writer must not leave."""
    return [
        p.relative_to(folder).as_posix()
        for p in folder.rglob("*")
        if _TEMP_NAME.search(p.name) or p.name == ".luojia.lock"
    ]


def read_tum_strict(path: Path) -> np.ndarray:
    """A TUM file as an (N, 8) array, checking what a consumer relies on.

    Stamps strictly increasing, every value finite, unit quaternions; AssertionError if not.
    """
    text = path.read_text()
    rows = [ln.split() for ln in text.splitlines() if ln.strip() and not ln.startswith("#")]
    assert all(len(r) == 8 for r in rows), f"{path}: a line without 8 fields"
    arr = np.array(rows, dtype=float).reshape(-1, 8)
    assert text == "" or text.endswith("\n"), f"{path}: last line is cut"
    assert np.all(np.isfinite(arr)), f"{path}: non-finite values"
    assert np.all(np.diff(arr[:, 0]) > 0), f"{path}: stamps not increasing"
    assert np.allclose(np.linalg.norm(arr[:, 4:], axis=1), 1.0, atol=1e-6), f"{path}: quaternion"
    return arr


def check_map_folder(folder: Path, *, need_all: bool = True) -> dict[str, Any]:
    """Validate a ``luojia map`` output folder with real readers; return its report.

    trajectory.tum holds one pose per reported scan, map.ply opens in open3d with the
    reported number of points, config.toml reloads, overview.png is a PNG, and no temporary
    or lock file is left.
    """
    import open3d as o3d

    from luojia_map.config import MapConfig

    names = {p.name for p in folder.iterdir()}
    left = leftovers(folder)
    assert not left, f"left behind in {folder}: {left}"
    if need_all:
        missing = {"trajectory.tum", "map.ply", "report.json", "config.toml"} - names
        assert not missing, f"missing outputs {missing} in {folder}: {sorted(names)}"
    report = json.loads((folder / "report.json").read_text())
    tum = read_tum_strict(folder / "trajectory.tum")
    assert len(tum) == report["scans"], (len(tum), report["scans"])
    cloud = o3d.io.read_point_cloud(str(folder / "map.ply"))
    assert len(cloud.points) == report["map_points"], (len(cloud.points), report["map_points"])
    if len(cloud.points):
        assert np.all(np.isfinite(np.asarray(cloud.points)))
    MapConfig.from_toml(folder / "config.toml")
    if "overview.png" in names:
        assert (folder / "overview.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    return report
