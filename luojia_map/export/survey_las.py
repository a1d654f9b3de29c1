"""The survey cloud as LAS/LAZ 1.4 (point format 6): gps_time, scan, 16-bit intensity, CRS.

``gps_time`` is each point's time on the recording's clock (seconds; the MID-360 driver stamps
with whatever clock the host keeps, often GPS or UTC seconds), ``point_source_id`` the index
of the scan that measured it (modulo 65536: LAS keeps 16 bits, 1.8 hours of 10 Hz scans),
``intensity`` the reflectivity scaled to the 16 bits LAS asks for (0..255 × 257). A
``crs`` (``EPSG:NNNN``) goes into the header as OGC WKT (laspy, with pyproj's definition).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from luojia_map.errors import InputError
from luojia_map.export.clouds import LAS_SCALE
from luojia_map.outputs import atomic_path
from luojia_map.survey.cloud import SurveyCloud


def parse_crs(text: str) -> Any:
    """A pyproj CRS from ``EPSG:NNNN``; InputError for anything else."""
    code = text.strip().upper().removeprefix("EPSG:")
    if not code.isdigit():
        raise InputError(f"--crs {text!r}: give it as EPSG:NNNN (e.g. EPSG:32650)")
    try:
        import pyproj
    except ImportError:  # pragma: no cover - a dependency of the package
        raise InputError("--crs needs pyproj: pip install pyproj") from None
    try:
        return pyproj.CRS.from_epsg(int(code))
    except pyproj.exceptions.CRSError:
        raise InputError(f"--crs {text!r}: no such EPSG code") from None


def intensity16(intensity: np.ndarray) -> np.ndarray:
    """Reflectivity as LAS's 16-bit intensity: 0..255 spread over 0..65535."""
    i = np.asarray(intensity, float)
    scale = 257.0 if len(i) and np.nanmax(i) <= 255.0 else 1.0
    return np.clip(np.rint(np.nan_to_num(i) * scale), 0, 65535).astype(np.uint16)


def write_survey_las(
    path: str | os.PathLike[str], cloud: SurveyCloud, crs: str | None = None
) -> Path:
    """Write the survey cloud as LAS/LAZ (by suffix) with times, scans and an optional CRS."""
    import laspy

    if len(cloud) == 0:
        raise InputError("the survey cloud is empty: no points to write")
    header = laspy.LasHeader(point_format=6, version="1.4")
    header.scales = np.full(3, LAS_SCALE)
    header.offsets = np.floor(cloud.xyz.min(axis=0))
    if crs is not None:
        header.add_crs(parse_crs(crs))
    las = laspy.LasData(header)
    las.x, las.y, las.z = cloud.xyz[:, 0], cloud.xyz[:, 1], cloud.xyz[:, 2]
    las.intensity = intensity16(cloud.intensity)
    las.gps_time = cloud.time
    las.point_source_id = (cloud.scan % 65536).astype(np.uint16)
    p = Path(path)
    with atomic_path(p) as tmp:
        if p.suffix.lower() == ".laz":
            las.write(str(tmp), do_compress=True, laz_backend=laspy.LazBackend.Lazrs)
        else:
            las.write(str(tmp), do_compress=False)
    return p
