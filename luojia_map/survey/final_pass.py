"""The final pass: every stored scan at its final pose becomes survey.ply, the cleaned map.ply
and the cleaned occupancy grid.

:func:`final_pass` takes the :class:`~luojia_map.survey.store.ScanStore`, one pose per scan
(``final_poses``: the odometry's by default; loop closure passes its optimised ones) and the
configuration, and reads the store scan by scan:

1. **the grid**: the one built during mapping (its free-space evidence came from the same
   rays), unless the final poses move some scan's points more than ``survey.rebuild_shift``
   cells from where the grid put them; then the grid is cast again from the store;
2. **dynamic cells** from the grid's evidence (DUFOMap's rule, :meth:`OccupancyGrid.
   dynamic_cells`): a return in a cell other scans saw through is a moving object;
3. **the survey voxels** (:class:`_grid_core.VoxelCloud`): the other returns are averaged per
   ``survey.voxel``; a voxel fewer than ``survey.min_scans`` scans hit is noise (a stray
   return no other scan confirms); with ``survey.smooth`` each mean is moved onto the plane
   of its flat neighbourhood (range noise averaged across voxels: a voxel's faces cut the
   2 cm noise into slabs, so a lone mean sits off the surface; the compiled rule is the one
   of the test oracle ``tests/reference/surface.py``). With ``survey.voxel = 0`` every
   point is kept: a second read of the store writes the points whose
   ``survey.confirm_voxel`` passed the test;
4. **map.ply**: the survey voxels merged per ``map.voxel`` (the mean of the same points);
5. **the grid cleaned**: an occupied cell holding no survey point is cleared, to free where
   rays saw through it (a walker's trail), else to unknown (a stray return in unseen space).
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from luojia_map.config import MapConfig
from luojia_map.grid.occupancy import KEY_OFFSET, CellFlags, OccupancyGrid, pack_keys
from luojia_map.native import grid_core
from luojia_map.survey.cleaning import CleaningReport, MapCleaning
from luojia_map.survey.cloud import SurveyCloud, SurveyWriter, offset_for, write_survey
from luojia_map.survey.store import ScanStore, StoredScan


@dataclass(frozen=True)
class Poses:
    """One IMU body pose per stored scan, at the scan's end time."""

    R: np.ndarray  # (n, 3, 3) body → world
    p: np.ndarray  # (n, 3)

    def __len__(self) -> int:
        return len(self.p)


@dataclass
class SurveyResult:
    """What the final pass made."""

    cloud: SurveyCloud | None  # None when it was streamed to ``survey_path`` (voxel 0)
    map_points: np.ndarray
    map_intensity: np.ndarray
    grid: OccupancyGrid | None
    report: CleaningReport


def final_pass(
    store: ScanStore,
    config: MapConfig,
    *,
    grid: OccupancyGrid | None = None,
    final_poses: Poses | None = None,
    survey_path: str | Path | None = None,
    tagged_points: int = 0,
    live: Any = None,
) -> SurveyResult:
    """Build the survey cloud, the cleaned map and the cleaned grid (see the module doc).

    ``grid`` is the grid cast during mapping at the store's odometry poses (None: no grid,
    unless ``occupancy.enabled``, when one is cast here). ``survey_path`` gets survey.ply;
    without it the cloud is returned in memory. ``live`` is the
    :class:`~luojia_map.survey.feed.SurveyFeed`'s voxels summed while mapping: used (and
    its dynamic voxels left out) when the final poses are the odometry's, instead of reading
    the store again.
    """
    t0 = time.perf_counter()
    odo = Poses(*store.odometry_poses())
    poses = odo if final_poses is None or _same(odo, final_poses) else final_poses
    if len(poses) != len(store):
        raise ValueError(f"{len(poses)} final poses for {len(store)} stored scans")
    rebuilt = False
    if config.occupancy.enabled and (
        grid is None or _moved(store, odo, poses) > config.survey.rebuild_shift * grid.resolution
    ):
        grid = cast_grid(store, poses, config)
        rebuilt = True
    sv = config.survey
    dynamic = (
        grid.dynamic_cells(sv.min_void, sv.void_ratio, sv.surface_guard, sv.surface_floor)
        if grid is not None and sv.dynamic
        else None
    )
    if live is not None and poses is odo and _tiles(config, grid):
        voxels, dyn_map, dynamic_points = _without_dynamic(live, config, dynamic)
    else:
        voxels, dyn_map, dynamic_points = _accumulate(store, poses, config, dynamic)
    min_scans, skipped = sv.min_scans, None
    unconfirmed = voxels.points_below(min_scans) / max(store.num_points - dynamic_points, 1)
    if unconfirmed > sv.max_unconfirmed:
        # The rules' premise fails: a surface is not hit by several scans per voxel (far,
        # sparse returns: a road 100 m out). Removing what they flag would gut the maps.
        skipped = (
            f"{unconfirmed:.0%} of the returns fall in survey voxels no other scan hits (more "
            f"than survey.max_unconfirmed = {sv.max_unconfirmed:.0%}): the cloud is too "
            "sparse to tell noise or moving objects from the site; nothing was removed"
        )
        min_scans, dynamic = 1, None
        voxels, dyn_map, dynamic_points = _accumulate(store, poses, config, None)
    noise_points = int(voxels.points_below(min_scans))
    flat = sv.flatness if sv.smooth and sv.voxel > 0 else 0.0
    xyz, inten, t, scan, count, _ = voxels.voxels(min_scans, flat)
    if sv.voxel > 0:
        whole = SurveyCloud(xyz, inten, t, scan.astype(np.int64))
        cloud: SurveyCloud | None = whole
        map_pts, map_int = merge_voxels(xyz, inten, count, config.map.voxel)
        if survey_path is not None:
            write_survey(survey_path, whole)
        kept = int(count.sum())
    else:
        if survey_path is None:
            raise ValueError("survey.voxel = 0 streams every point: give a survey_path")
        kept = int(count.sum())
        map_pts, map_int = _stream_points(
            store, poses, config, dynamic, voxels, survey_path, kept, min_scans
        )
        cloud = None
    points_in = store.num_points
    static_map = _map_keys(voxels.voxels(1)[0], config)  # noise included
    map_before = len(np.union1d(static_map, dyn_map))
    map_no_dynamic = len(static_map)
    occupancy = clean_grid(grid, xyz if sv.voxel > 0 else None, dynamic, store, poses, config)
    report = CleaningReport(
        tagged_points=int(tagged_points),
        survey=MapCleaning(
            before=points_in + int(tagged_points),
            noise=noise_points + int(tagged_points),
            dynamic=dynamic_points,
            after=kept,
            unit="points",
        ),
        map=MapCleaning(
            before=map_before,
            noise=map_no_dynamic - len(map_pts),
            dynamic=map_before - map_no_dynamic,
            after=len(map_pts),
            unit="voxels",
        ),
        occupancy=occupancy,
        grid_rebuilt=rebuilt,
        survey_points=len(xyz) if sv.voxel > 0 else kept,
        store_points=points_in,
        store_mb=store.disk_bytes / 1e6,
        voxels_mb=voxels.bytes / 1e6,
        final_pass_s=time.perf_counter() - t0,
        rules=_rules(config),
        skipped=skipped,
    )
    return SurveyResult(cloud, map_pts, map_int, grid, report)


def cast_grid(store: ScanStore, poses: Poses, config: MapConfig) -> OccupancyGrid:
    """The occupancy grid cast again from the store at ``poses``."""
    from luojia_map.grid.exploration import get_occupancy_builder

    grid = get_occupancy_builder(config.occupancy).grid
    t_LI = np.asarray(config.imu.extrinsic_t, float)
    for s in store.scans():
        R, p = poses.R[s.index], poses.p[s.index]
        if len(s.points):
            grid.insert_scan(R @ t_LI + p, s.world(R, p))
    return grid


def merge_voxels(
    xyz: np.ndarray, intensity: np.ndarray, count: np.ndarray, voxel: float
) -> tuple[np.ndarray, np.ndarray]:
    """Survey voxel means merged into ``voxel``-sized ones, weighted by their point counts
    (the mean of the same points): the thinned map."""
    if len(xyz) == 0:
        return np.zeros((0, 3)), np.zeros(0, np.float32)
    _, inv = np.unique(_voxel_keys(xyz, voxel), return_inverse=True)
    w = count.astype(float)
    n = np.bincount(inv, weights=w)
    pts = np.stack([np.bincount(inv, weights=w * xyz[:, a]) for a in range(3)], axis=1)
    inten = np.bincount(inv, weights=w * intensity) / n
    return pts / n[:, None], inten.astype(np.float32)


def clean_grid(
    grid: OccupancyGrid | None,
    survey_xyz: np.ndarray | None,
    dynamic: CellFlags | None,
    store: ScanStore,
    poses: Poses,
    config: MapConfig,
) -> MapCleaning | None:
    """Clear the occupied cells holding no survey point: free where seen through, else
    unknown. ``survey_xyz`` None (voxel 0): the kept points are read again from the store."""
    if grid is None:
        return None
    keys, lo = grid.known()
    occupied = keys[lo >= 0]
    if survey_xyz is None:
        survey_xyz = _kept_points(store, poses, config, dynamic)
    supported: np.ndarray = (
        np.unique(pack_keys(grid.keys_of(survey_xyz))) if len(survey_xyz) else np.zeros(0, np.int64)
    )
    lost = occupied[~np.isin(pack_keys(occupied), supported)]
    centres = (lost - KEY_OFFSET + 0.5) * grid.resolution
    seen = dynamic.at(centres) if dynamic is not None else np.zeros(len(lost), bool)
    _, voids, _ = _evidence_at(grid, lost)
    to_free = seen | (voids > 0)
    grid.set_cells(lost[to_free], grid.l_min)
    grid.set_cells(lost[~to_free], np.nan)
    return MapCleaning(
        before=len(occupied),
        noise=int((~seen).sum()),
        dynamic=int(seen.sum()),
        after=len(occupied) - len(lost),
        unit="cells",
    )


def _evidence_at(grid: OccupancyGrid, keys: np.ndarray) -> tuple[np.ndarray, np.ndarray, Any]:
    """(keys, voids, hits) of given known cells."""
    all_keys, voids, hits = grid.evidence()
    order = np.argsort(pack_keys(all_keys))
    packed = pack_keys(all_keys)[order]
    pos = np.minimum(np.searchsorted(packed, pack_keys(keys)), max(len(packed) - 1, 0))
    if len(packed) == 0:
        return keys, np.zeros(len(keys), np.uint16), np.zeros(len(keys), np.uint16)
    return keys, voids[order][pos], hits[order][pos]


def _moved(store: ScanStore, a: Poses, b: Poses) -> float:
    """The farthest any stored point moves between two pose sets (m): translation plus the
    rotation's chord at the scan's reach."""
    if len(store) == 0:
        return 0.0
    dp = np.linalg.norm(a.p - b.p, axis=1)
    dR = np.linalg.norm(a.R - b.R, axis=(1, 2)) / np.sqrt(2.0)  # 2 sin(θ/2) per unit length
    return float(np.max(dp + dR * store.reach))


def _accumulate(
    store: ScanStore, poses: Poses, config: MapConfig, dynamic: CellFlags | None
) -> tuple[Any, np.ndarray, int]:
    """Read the store once: survey voxel sums of the static returns, the map voxels the
    dynamic ones fell in, and how many there were."""
    sv = config.survey
    voxels = grid_core.VoxelCloud(sv.voxel if sv.voxel > 0 else sv.confirm_voxel)
    dyn_keys: list[np.ndarray] = []
    n_dynamic = 0
    for s in store.scans():
        world = s.world(poses.R[s.index], poses.p[s.index])
        skip = _dynamic_mask(world, dynamic)
        if skip.any():
            n_dynamic += int(skip.sum())
            dyn_keys.append(np.unique(_voxel_keys(world[skip], config.map.voxel)))
        voxels.add(world, s.intensity, s.times, s.index, skip.view(np.uint8))
    dyn = np.unique(np.concatenate(dyn_keys)) if dyn_keys else np.zeros(0, np.int64)
    return voxels, dyn, n_dynamic


def _without_dynamic(
    voxels: Any, config: MapConfig, dynamic: CellFlags | None
) -> tuple[Any, np.ndarray, int]:
    """The live survey voxels less the dynamic ones (what :func:`_accumulate` gives from the
    store, when each survey voxel lies in one grid cell): the map voxels they fell in and how
    many points they held."""
    if dynamic is None:
        return voxels, np.zeros(0, np.int64), 0
    centres = voxels.centres()
    mask = dynamic.at(centres)
    n_dynamic = int(voxels.exclude(mask.view(np.uint8)))
    return voxels, _map_keys(centres[mask], config), n_dynamic


def _tiles(config: MapConfig, grid: OccupancyGrid | None) -> bool:
    """Whether the survey voxels tile the grid's cells and the map's voxels (each survey voxel
    inside one of each), so a voxel is dynamic or not as a whole."""
    from luojia_map.survey.feed import survey_voxel

    v = survey_voxel(config)
    sizes = [config.map.voxel] + ([grid.resolution] if grid is not None else [])
    return all(s / v >= 1 and abs(s / v - round(s / v)) < 1e-9 for s in sizes)


def _same(a: Poses, b: Poses) -> bool:
    return bool(np.array_equal(a.R, b.R) and np.array_equal(a.p, b.p))


def _dynamic_mask(world: np.ndarray, dynamic: CellFlags | None) -> np.ndarray:
    return dynamic.at(world) if dynamic is not None else np.zeros(len(world), bool)


def _kept(world: np.ndarray, dynamic: CellFlags | None, voxels: Any, n: int) -> np.ndarray:
    """The returns neither dynamic nor in a voxel too few scans confirm."""
    return ~_dynamic_mask(world, dynamic) & (voxels.scans_at(world) >= n)


def _stream_points(
    store: ScanStore,
    poses: Poses,
    config: MapConfig,
    dynamic: CellFlags | None,
    voxels: Any,
    path: str | Path,
    count: int,
    n: int,
) -> tuple[np.ndarray, np.ndarray]:
    """survey.voxel = 0: every kept point (in a voxel ``n`` scans hit) written in scan order;
    the thinned map of them."""
    thin = grid_core.VoxelCloud(config.map.voxel)
    with SurveyWriter(path, count, offset_for(*_extent(store, poses))) as out:
        for s in store.scans():
            world = s.world(poses.R[s.index], poses.p[s.index])
            keep = _kept(world, dynamic, voxels, n)
            out.write(
                SurveyCloud(
                    world[keep], s.intensity[keep], s.times[keep], np.full(keep.sum(), s.index)
                )
            )
            thin.add(world, s.intensity, s.times, s.index, (~keep).view(np.uint8))
        out.close()
    pts, inten, *_ = thin.voxels(1)
    return pts, inten


def _kept_points(
    store: ScanStore, poses: Poses, config: MapConfig, dynamic: CellFlags | None
) -> np.ndarray:
    """One representative per confirm voxel of the kept points (for the grid's support)."""
    sv = config.survey
    voxels = grid_core.VoxelCloud(sv.confirm_voxel)
    for s in store.scans():
        world = s.world(poses.R[s.index], poses.p[s.index])
        skip = _dynamic_mask(world, dynamic).view(np.uint8)
        voxels.add(world, s.intensity, s.times, s.index, skip)
    return voxels.voxels(sv.min_scans)[0]


def _extent(store: ScanStore, poses: Poses) -> tuple[np.ndarray, np.ndarray]:
    """A box holding every stored point at ``poses`` (from each scan's reach)."""
    if len(store) == 0:
        return np.zeros(3), np.zeros(3)
    r = store.reach[:, None]
    return (poses.p - r).min(axis=0), (poses.p + r).max(axis=0)


def _voxel_keys(xyz: np.ndarray, voxel: float) -> np.ndarray:
    k = np.floor(np.asarray(xyz, float) / voxel).astype(np.int64) + (1 << 20)
    return (k[:, 0] << 42) | (k[:, 1] << 21) | k[:, 2]


def _map_keys(xyz: np.ndarray, config: MapConfig) -> np.ndarray:
    return np.unique(_voxel_keys(xyz, config.map.voxel)) if len(xyz) else np.zeros(0, np.int64)


def _rules(config: MapConfig) -> dict[str, Any]:
    sv, oc = config.survey, config.occupancy
    return {
        "survey_voxel_m": sv.voxel,
        "noise_min_scans": sv.min_scans,
        "noise_voxel_m": sv.voxel if sv.voxel > 0 else sv.confirm_voxel,
        "dynamic": sv.dynamic,
        "dynamic_min_void_scans": sv.min_void,
        "dynamic_void_ratio": sv.void_ratio,
        "dynamic_surface_guard": sv.surface_guard,
        "dynamic_surface_floor": sv.surface_floor,
        "void_margin_cells": oc.void_margin,
        "void_fraction": oc.void_fraction,
    }


#: point_labels' reasons.
KEPT, NOISE, DYNAMIC = 0, 1, 2


def point_labels(
    store: ScanStore, config: MapConfig, grid: OccupancyGrid, final_poses: Poses | None = None
) -> Iterator[tuple[StoredScan, np.ndarray, np.ndarray]]:
    """Each stored scan with its world points and what the final pass does with each one
    (KEPT, NOISE or DYNAMIC), for checking the cleaning against ground truth."""
    poses = Poses(*store.odometry_poses()) if final_poses is None else final_poses
    sv = config.survey
    dynamic = grid.dynamic_cells(sv.min_void, sv.void_ratio, sv.surface_guard, sv.surface_floor)
    voxels, _, _ = _accumulate(store, poses, config, dynamic)
    for s in store.scans():
        world = s.world(poses.R[s.index], poses.p[s.index])
        labels = np.where(voxels.scans_at(world) >= sv.min_scans, KEPT, NOISE)
        labels[_dynamic_mask(world, dynamic)] = DYNAMIC
        yield s, world, labels
