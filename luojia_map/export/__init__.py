"""Export a map to the files surveyors' tools open; the format comes from the suffix.

Sources: a ``luojia map`` output folder (its survey cloud ``survey.ply`` for points when it
has one, ``--cloud thinned`` for ``map.ply``; ``occupancy.bt`` for cells, each standing in for
the other when absent), a point cloud (PLY/PCD/LAS/LAZ; a survey.ply keeps its times and
scans), or an OctoMap ``.bt``/``.ot`` (points = occupied cell centres). Survey clouds go to
LAS/LAZ 1.4 with ``gps_time``, the scan as point source and an optional ``crs``
(:mod:`.survey_las`); to PLY as survey.ply again. An ``.ot`` written from a ``.bt`` or a
cloud carries the clamping log-odds (0.971 / 0.1192): the probabilities were not kept.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from luojia_map.errors import InputError
from luojia_map.export.clouds import write_las, write_pcd, write_ply
from luojia_map.export.slices import (
    SliceImage,
    draw_slice,
    pgm_yaml_paths,
    slice_image,
    write_pgm_yaml,
    write_slice_png,
)
from luojia_map.export.survey_las import parse_crs, write_survey_las
from luojia_map.export.transform import Transform, fit_control_points, load_transform
from luojia_map.grid.dense import OCCUPIED, UNKNOWN, DenseGrid
from luojia_map.grid.load import (
    MAP_CLOUD_FILE,
    MAP_GRID_FILE,
    cells_to_dense,
    load_cloud,
    load_grid_info,
)
from luojia_map.outputs import refuse_overwrite
from luojia_map.survey.cloud import (
    SURVEY_FILE,
    SurveyCloud,
    is_survey_ply,
    read_survey,
    write_survey,
)

POINT_FORMATS = ("ply", "pcd", "las", "laz")
CLOUDS = ("survey", "thinned")
GRID_FORMATS = ("bt", "ot", "pgm", "png")
FORMATS = POINT_FORMATS + GRID_FORMATS
BARE_CLOUD_WARNING = "a bare cloud has no rays: only occupied cells"

__all__ = [
    "BARE_CLOUD_WARNING",
    "FORMATS",
    "POINT_FORMATS",
    "ExportResult",
    "SliceImage",
    "Transform",
    "draw_slice",
    "export_map",
    "fit_control_points",
    "format_of",
    "load_transform",
    "map_points",
    "output_paths",
    "slice_image",
]


@dataclass
class ExportResult:
    paths: list[Path]
    format: str
    count: int  # points written, or known cells
    transform: Transform | None = None
    slice: SliceImage | None = None
    warnings: list[str] = field(default_factory=list)
    grid: DenseGrid | None = None  # the grid written (grid formats only)


def format_of(path: str | os.PathLike[str], fmt: str | None = None) -> str:
    """The output format: ``fmt`` if given, else the file's suffix."""
    f = (fmt or Path(path).suffix.lstrip(".")).lower().lstrip(".")
    if f not in FORMATS:
        shown = f".{f}" if f else "(no suffix)"
        raise InputError(
            f"unknown output type {shown}: choose one of {', '.join('.' + x for x in FORMATS)}"
        )
    return f


def output_paths(path: str | os.PathLike[str], fmt: str) -> list[Path]:
    """Every file an export writes (a PGM comes with its YAML)."""
    return list(pgm_yaml_paths(path)) if fmt == "pgm" else [Path(path)]


def map_points(source: str | os.PathLike[str]) -> tuple[np.ndarray, np.ndarray | None]:
    """Points of a map: a folder's map.ply (else its occupied cells), a cloud, a .bt's cells."""
    p = Path(source)
    if p.is_dir():
        if (p / MAP_CLOUD_FILE).is_file():
            return load_cloud(p / MAP_CLOUD_FILE)
        if not (p / MAP_GRID_FILE).is_file():
            raise InputError(
                f"{p}: not a luojia map folder (no {MAP_CLOUD_FILE} or {MAP_GRID_FILE})"
            )
        p = p / MAP_GRID_FILE
    if p.suffix.lower() in (".bt", ".ot"):
        grid, _ = load_grid_info(p, None)
        idx = np.argwhere(grid.occupied)
        if len(idx) == 0:
            raise InputError(f"{p}: the map is empty: no occupied cells")
        return grid.center_of(idx), None
    return load_cloud(p)


def _transform_grid(grid: DenseGrid, tr: Transform) -> DenseGrid:
    """Known cells re-keyed in the new frame (cell size scaled with the similarity)."""
    idx = np.argwhere(grid.states != UNKNOWN)
    st = grid.states[idx[:, 0], idx[:, 1], idx[:, 2]]
    return cells_to_dense(tr.apply(grid.center_of(idx)), st, grid.resolution * tr.scale)


def export_map(
    source: str | os.PathLike[str],
    out: str | os.PathLike[str],
    *,
    fmt: str | None = None,
    ascii: bool = False,
    height: float | None = None,
    resolution: float | None = None,
    transform: str | os.PathLike[str] | Transform | None = None,
    force: bool = False,
    cloud: str | None = None,
    crs: str | None = None,
) -> ExportResult:
    """Write ``source`` as ``out``; nothing is overwritten without ``force``.

    ``resolution`` matters for grid formats from a cloud (default 0.1 m) or to resample a
    ``.bt``; ``height`` (metres, in the output frame) picks the slice of ``.pgm``/``.png``.
    ``cloud`` picks a map folder's cloud (``survey``, the default when it has one, or
    ``thinned``); ``crs`` (``EPSG:NNNN``) goes into a LAS/LAZ header.
    """
    f = format_of(out, fmt)
    _check_options(source, f, cloud, crs)
    paths = output_paths(out, f)
    refuse_overwrite(paths, force)
    tr = load_transform(transform) if isinstance(transform, str | os.PathLike) else transform
    result = ExportResult(paths=paths, format=f, count=0, transform=tr)
    survey = _survey_source(source, cloud) if f in POINT_FORMATS else None
    if survey is not None:
        result.count = _export_survey(survey, out, f, tr, crs, ascii)
        return result
    if f in POINT_FORMATS:
        pts, inten = map_points(source)
        if tr is not None:
            pts = tr.apply(pts)
        if f == "ply":
            write_ply(out, pts, inten, ascii=ascii)
        elif f == "pcd":
            write_pcd(out, pts, inten)
        elif crs is not None:
            write_survey_las(out, _as_survey(pts, inten), crs)
        else:
            write_las(out, pts, inten, compress=f == "laz")
        result.count = len(pts)
        return result
    grid, kind = load_grid_info(
        source, resolution if resolution is not None else _default_res(source)
    )
    if kind == "cloud":
        result.warnings.append(BARE_CLOUD_WARNING)
    if tr is not None:
        grid = _transform_grid(grid, tr)
    if not (grid.states != UNKNOWN).any():
        raise InputError(f"{source}: the map is empty: no known cells")
    result.count = int((grid.states != UNKNOWN).sum())
    result.grid = grid
    if f in ("bt", "ot"):
        from luojia_map.grid.octomap import read_ot_grid, write_bt, write_ot

        same = (
            kind == "ot"
            and tr is None
            and (resolution is None or np.isclose(resolution, grid.resolution))
        )
        # .ot to .ot keeps the log-odds; anything else goes through the max-likelihood grid
        (write_bt if f == "bt" else write_ot)(
            read_ot_grid(source) if same and f == "ot" else grid, out
        )
    elif f == "pgm":
        result.slice = write_pgm_yaml(grid, out, height)
    else:
        result.slice = write_slice_png(grid, out, height)
    if result.slice is not None and not (grid.states[:, :, result.slice.z_index] == OCCUPIED).any():
        result.warnings.append(
            f"the slice at z = {result.slice.height:.2f} m has no occupied cells"
        )
    return result


def _check_options(
    source: str | os.PathLike[str], f: str, cloud: str | None, crs: str | None
) -> None:
    """Refuse options that contradict each other or the source, before any work."""
    if cloud is not None:
        if cloud not in CLOUDS:
            raise InputError(f"--cloud {cloud!r}: choose one of {', '.join(CLOUDS)}")
        if not Path(source).is_dir():
            raise InputError("--cloud picks one of a map folder's clouds: give a map folder")
        if f not in POINT_FORMATS:
            raise InputError(f"--cloud exports points: .{f} is a grid format")
        if cloud == "survey" and not (Path(source) / SURVEY_FILE).is_file():
            raise InputError(f"{source}: no {SURVEY_FILE} (mapped with survey.enabled off?)")
    if crs is not None:
        if f not in ("las", "laz"):
            raise InputError(f"--crs is written into LAS/LAZ headers only, not .{f}")
        parse_crs(crs)


def _survey_source(source: str | os.PathLike[str], cloud: str | None) -> Path | None:
    """The survey cloud to export, or None (the thinned map, a plain cloud, a grid)."""
    p = Path(source)
    if p.is_dir():
        path = p / SURVEY_FILE
        return path if cloud != "thinned" and path.is_file() else None
    return p if p.suffix.lower() == ".ply" and p.is_file() and is_survey_ply(p) else None


def _export_survey(
    path: Path,
    out: str | os.PathLike[str],
    f: str,
    tr: Transform | None,
    crs: str | None,
    ascii: bool,
) -> int:
    """Write a survey cloud: LAS/LAZ with its times and scans, survey PLY, or PCD."""
    cloud = read_survey(path)
    if tr is not None:
        cloud = SurveyCloud(tr.apply(cloud.xyz), cloud.intensity, cloud.time, cloud.scan)
    if f in ("las", "laz"):
        write_survey_las(out, cloud, crs)
    elif f == "ply" and not ascii:
        write_survey(out, cloud)
    elif f == "ply":
        write_ply(out, cloud.xyz, cloud.intensity, ascii=True)
    else:
        write_pcd(out, cloud.xyz, cloud.intensity)
    return len(cloud)


def _as_survey(pts: np.ndarray, inten: np.ndarray | None) -> SurveyCloud:
    """A plain cloud as a survey cloud without times (0) or scans (0), for a CRS'd LAS."""
    n = len(pts)
    i = np.zeros(n, np.float32) if inten is None else inten
    return SurveyCloud(pts, i, np.zeros(n), np.zeros(n, np.int64))


def _default_res(source: str | os.PathLike[str]) -> float | None:
    """Keep a .bt's own resolution; a cloud gets 0.1 m."""
    p = Path(source)
    if p.suffix.lower() in (".bt", ".ot") or (p.is_dir() and (p / MAP_GRID_FILE).is_file()):
        return None
    return 0.1
