"""The final pass: every stored scan at its final pose becomes survey.ply, the cleaned map.ply
and the cleaned occupancy grid, tile by tile in bounded memory.

:func:`final_pass` takes the :class:`~luojia_map.survey.store.ScanStore`, one pose per scan
(``final_poses``: the odometry's by default; loop closure passes its optimised ones) and the
configuration:

1. **the grid**: the one built during mapping (its free-space evidence came from the same
   rays), unless the final poses move some scan's points more than ``survey.rebuild_shift``
   cells from where the grid put them; then the grid is cast again from the store;
2. **dynamic cells** from the grid's evidence (DUFOMap's rule, :meth:`OccupancyGrid.
   dynamic_cells`): a return in a cell other scans saw through is a moving object;
3. **the tiles** (:mod:`.tiles`): every return at its final pose on disk by the
   ``survey.tile`` tile holding it (with a halo into its neighbours). When the final poses
   are the odometry's, the store filled them while mapping (:meth:`ScanStore.fill_tiles`);
   otherwise one read of the store places each return at its final pose and spills it.
   A tile's returns in dynamic cells are dropped as the tile is read (a point and its halo
   copies get the same answer: the rule is the point's cell);
4. **each tile's voxels** (:class:`_grid_core.VoxelCloud`): its returns averaged per
   ``survey.voxel``; a voxel whose ``survey.confirm_voxel`` cell fewer than
   ``survey.min_scans`` scans hit is noise (a stray return no other scan confirms within a
   few cm); with ``survey.smooth`` each mean is moved onto the plane of its flat 3×3×3
   neighbourhood (range noise averaged across voxels: a voxel's faces cut the 2 cm noise
   into slabs, so a lone mean sits off the surface; the compiled rule is the one of the test
   oracle ``tests/reference/surface.py``). The tile's own voxels are appended to survey.ply
   (:class:`~luojia_map.survey.cloud.SurveyWriter`) and merged per ``map.voxel`` into the
   map (tiles are whole map voxels: no mean is split), then the tile is forgotten. With
   ``survey.voxel = 0`` every kept point of the tile is written;
5. **the grid cleaned**: an occupied cell holding no survey point is cleared, to free where
   rays saw through it (a walker's trail), else to unknown (a stray return in unseen space).

Memory is the voxels of the tiles in flight (``TILE_THREADS`` built at once, one more
waiting to be written) plus the spill's buffer and the map (0.2 m), not the flight: a
1-hour flight's survey.ply is as cheap to make per minute as a 1-minute one's.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from luojia_map.config import MapConfig
from luojia_map.grid.occupancy import KEY_OFFSET, CellFlags, OccupancyGrid, pack_keys
from luojia_map.native import grid_core
from luojia_map.survey.cleaning import CleaningReport, MapCleaning
from luojia_map.survey.cloud import SurveyCloud, SurveyWriter, offset_for
from luojia_map.survey.store import ScanStore, StoredScan
from luojia_map.survey.tiles import TILE_RECORD, TileLayout, TileSpill

#: Tiles built at once in the final pass (the target machine's two cores).
TILE_THREADS = 2

_T = TypeVar("_T")
_R = TypeVar("_R")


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

    cloud: SurveyCloud | None  # None when it was streamed to ``survey_path``
    map_points: np.ndarray
    map_intensity: np.ndarray
    grid: OccupancyGrid | None
    report: CleaningReport


@dataclass
class _Totals:
    """What the tiles add up to: counts for the report, the map, the grid's support."""

    kept: int = 0  # points in the survey's kept voxels (or kept points, voxel 0)
    noise: int = 0  # points in unconfirmed voxels
    survey_points: int = 0  # rows of survey.ply
    largest_voxels_b: int = 0  # bytes of the largest tile's voxels
    largest_tile_points: int = 0  # records (halo included) of the largest tile
    tiles: int = 0
    dynamic: int = 0  # points in dynamic cells (each counted in its own tile, not as halo)

    def __post_init__(self) -> None:
        self.map_pts: list[np.ndarray] = []
        self.map_int: list[np.ndarray] = []
        self.map_keys: list[np.ndarray] = []  # every map voxel a static return fell in
        self.supported: list[np.ndarray] = []  # packed grid keys holding a survey point
        self.cloud: list[SurveyCloud] = []  # kept in memory when there is no survey_path
        self.dyn_keys: list[np.ndarray] = []  # map voxels a dynamic return fell in

    def add(self, other: _Totals) -> None:
        """Another tile's totals into these (the tiles built on worker threads)."""
        for name in ("kept", "noise", "survey_points", "tiles", "dynamic"):
            setattr(self, name, getattr(self, name) + getattr(other, name))
        self.largest_voxels_b = max(self.largest_voxels_b, other.largest_voxels_b)
        self.largest_tile_points = max(self.largest_tile_points, other.largest_tile_points)
        for name in ("map_pts", "map_int", "map_keys", "supported", "cloud", "dyn_keys"):
            getattr(self, name).extend(getattr(other, name))


def final_pass(
    store: ScanStore,
    config: MapConfig,
    *,
    grid: OccupancyGrid | None = None,
    final_poses: Poses | None = None,
    survey_path: str | Path | None = None,
    tagged_points: int = 0,
    cast_into: Any = None,
) -> SurveyResult:
    """Build the survey cloud, the cleaned map and the cleaned grid (see the module doc).

    ``grid`` is the grid cast during mapping at the store's odometry poses (None: no grid,
    unless ``occupancy.enabled``, when one is cast here). ``survey_path`` gets survey.ply,
    written tile by tile; without it the cloud is returned in memory (small runs, tests).
    ``cast_into``: an empty grid builder (``insert_scans``, the pipeline's timed one) to cast
    the grid into here, once, at the final poses, in place of ``grid``: with loop closure on
    nothing is cast while mapping, as without the survey (a closure would have it cast twice).
    """
    t0 = time.perf_counter()
    odo = Poses(*store.odometry_poses())
    poses = odo if final_poses is None or _same(odo, final_poses) else final_poses
    if len(poses) != len(store):
        raise ValueError(f"{len(poses)} final poses for {len(store)} stored scans")
    extent = _extent(store, poses)
    live = store.take_live_tiles()
    if live is not None and not (poses is odo and _fits(live.layout, config, *extent)):
        live.close()
        live = None
    sv = config.survey
    min_scans, skipped, rebuilt = sv.min_scans, None, False
    if live is None:
        spill = TileSpill(store.folder, TileLayout.for_config(config, offset_for(*extent)))
    else:
        spill = live
    with spill:
        # the tiles the store did not fill are filled by the grid's read of the store, if
        # the grid is cast here (one read, one transform per scan), else by a read of their own
        fill = spill if live is None else None
        if cast_into is not None:
            grid, fill = cast_grid(store, poses, config, cast_into, spill=fill), None
        elif config.occupancy.enabled and (
            grid is None
            or _moved(store, odo, poses) > config.survey.rebuild_shift * grid.resolution
        ):
            grid, fill, rebuilt = cast_grid(store, poses, config, spill=fill), None, True
        if fill is not None:
            _spill(store, poses, fill)
        dynamic = (
            grid.dynamic_cells(sv.min_void, sv.void_ratio, sv.surface_guard, sv.surface_floor)
            if grid is not None and sv.dynamic
            else None
        )
        tot = _tiles(spill, store, config, grid, min_scans, survey_path, dynamic)
        static_points = store.num_points - tot.dynamic
        unconfirmed = tot.noise / max(static_points, 1)
        if unconfirmed > sv.max_unconfirmed:
            # The rules' premise fails: a surface is not hit by several scans per confirm
            # cell (far, sparse returns: a road 100 m out). Removing what they flag would
            # gut the maps.
            skipped = (
                f"{unconfirmed:.0%} of the returns fall in survey voxels no other scan "
                f"confirms (more than survey.max_unconfirmed = {sv.max_unconfirmed:.0%}): the "
                "cloud is too sparse to tell noise or moving objects from the site; nothing "
                "was removed"
            )
            min_scans, dynamic = 1, None
            tot = _tiles(spill, store, config, grid, min_scans, survey_path, None)
        spill_mb = spill.disk_bytes / 1e6
        buffer_b = spill.largest_buffer
        layout = spill.layout
    dynamic_points = tot.dynamic
    dyn_map = np.unique(np.concatenate(tot.dyn_keys)) if tot.dyn_keys else np.zeros(0, np.int64)
    map_pts = np.concatenate(tot.map_pts) if tot.map_pts else np.zeros((0, 3))
    map_int = np.concatenate(tot.map_int) if tot.map_int else np.zeros(0, np.float32)
    static_map = np.concatenate(tot.map_keys) if tot.map_keys else np.zeros(0, np.int64)
    map_before = len(np.union1d(static_map, dyn_map))
    map_no_dynamic = len(static_map)  # tiles are whole map voxels: no key is in two tiles
    supported = np.unique(np.concatenate(tot.supported)) if tot.supported else None
    occupancy = clean_grid(grid, None, dynamic, store, poses, config, supported=supported)
    cloud = _joined(tot.cloud) if survey_path is None else None
    points_in = store.num_points
    report = CleaningReport(
        tagged_points=int(tagged_points),
        survey=MapCleaning(
            before=points_in + int(tagged_points),
            noise=tot.noise + int(tagged_points),
            dynamic=dynamic_points,
            after=tot.kept,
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
        survey_points=tot.survey_points,
        store_points=points_in,
        store_mb=store.disk_bytes / 1e6,
        voxels_mb=tot.largest_voxels_b / 1e6,
        final_pass_s=time.perf_counter() - t0,
        rules=_rules(config),
        skipped=skipped,
        tiles=tot.tiles,
        tile_m=layout.edge_m,
        tile_halo_m=layout.halo * layout.unit,
        largest_tile_points=tot.largest_tile_points,
        spill_mb=spill_mb,
        spill_buffer_mb=buffer_b / 1e6,
        tiles_while_mapping=live is not None,
    )
    return SurveyResult(cloud, map_pts, map_int, grid, report)


def _spill(store: ScanStore, poses: Poses, spill: TileSpill) -> None:
    """Read the store once: every return at its final pose into the tiles."""
    for s in store.scans():
        _spill_scan(s, s.world(poses.R[s.index], poses.p[s.index]), spill)


def _spill_scan(s: StoredScan, world: np.ndarray, spill: TileSpill) -> None:
    dt = s.dt if s.dt is not None else (s.times - s.stamp).astype(np.float32)
    spill.add(world, dt, s.intensity, s.index)


def _fits(layout: TileLayout, config: MapConfig, low: np.ndarray, high: np.ndarray) -> bool:
    """Tiles filled while mapping serve the final pass: the layout its config asks for (the
    origin aside), and every point within float32's survey range of their origin."""
    from luojia_map.export.clouds import FLOAT32_LIMIT

    want = TileLayout.for_config(config, layout.origin)
    same = (want.unit, want.edge, want.halo) == (layout.unit, layout.edge, layout.halo)
    reach = max(np.abs(low - layout.origin).max(), np.abs(high - layout.origin).max())
    return same and bool(reach < FLOAT32_LIMIT)


def _tiles(
    spill: TileSpill,
    store: ScanStore,
    config: MapConfig,
    grid: OccupancyGrid | None,
    min_scans: int,
    survey_path: str | Path | None,
    dynamic: CellFlags | None,
) -> _Totals:
    """Every tile's voxels in turn: survey.ply appended, the map, the grid's support; the
    returns in ``dynamic`` cells left out (and counted)."""
    tot = _Totals()
    stamps = store.stamps
    writer = SurveyWriter(survey_path, None, spill.layout.origin) if survey_path else None

    def one(tile: tuple[int, np.ndarray, np.ndarray], into: _Totals) -> Iterator[SurveyCloud]:
        key, offsets, counts = tile
        into.tiles += 1
        into.largest_tile_points = max(into.largest_tile_points, int(counts.sum()))
        return _tile(spill, key, offsets, counts, stamps, config, grid, min_scans, dynamic, into)

    def built(tile: tuple[int, np.ndarray, np.ndarray]) -> tuple[_Totals, list[SurveyCloud]]:
        own = _Totals()
        return own, list(one(tile, own))

    try:
        if config.survey.voxel > 0:
            # a tile's voxels are a few MB: TILE_THREADS tiles are built at once, in order
            for own, parts in _in_order(built, spill.tiles(), TILE_THREADS):
                tot.add(own)
                for part in parts:
                    _out(part, writer, tot)
        else:  # every point: a tile streams a chunk at a time, on this thread
            for tile in spill.tiles():
                for part in one(tile, tot):
                    _out(part, writer, tot)
        if writer is not None:
            writer.close()
    finally:
        if writer is not None:
            writer.abandon()
    return tot


def _out(part: SurveyCloud, writer: SurveyWriter | None, tot: _Totals) -> None:
    if writer is not None:
        writer.write(part)
    else:
        tot.cloud.append(part)


def _in_order(fn: Callable[[_T], _R], items: Iterable[_T], threads: int) -> Iterator[_R]:
    """``fn`` of each item on ``threads`` worker threads, the results in the items' order,
    at most ``threads`` + 1 held at once (the compiled voxel steps release the GIL, so two
    tiles take the two cores of the target machine)."""
    with ThreadPoolExecutor(threads, thread_name_prefix="survey-tile") as pool:
        pending: deque[Future[_R]] = deque()
        for item in items:
            pending.append(pool.submit(fn, item))
            if len(pending) > threads:
                yield pending.popleft().result()
        while pending:
            yield pending.popleft().result()


def _records(rec: np.ndarray, layout: TileLayout, stamps: np.ndarray) -> tuple[np.ndarray, ...]:
    """World points (float64), intensity, absolute times and scans of spilled records."""
    xyz = np.stack([rec["x"], rec["y"], rec["z"]], axis=1).astype(np.float64) + layout.origin
    scan = rec["scan"].astype(np.int32)
    return xyz, rec["i"].copy(), stamps[scan] + rec["dt"].astype(np.float64), scan


def _tile(
    spill: TileSpill,
    key: int,
    offsets: np.ndarray,
    counts: np.ndarray,
    stamps: np.ndarray,
    config: MapConfig,
    grid: OccupancyGrid | None,
    min_scans: int,
    dynamic: CellFlags | None,
    tot: _Totals,
) -> Iterator[SurveyCloud]:
    """One tile: its voxels (and its halo's, for the neighbourhood rules), its own kept
    voxels (or points) out as survey rows, its map voxels and grid support into ``tot``."""
    sv, lay = config.survey, spill.layout
    lo, hi = lay.core_box(key)
    voxels = grid_core.VoxelCloud(lay.unit) if sv.voxel > 0 else None
    # two scans in an aligned confirm cell are read off the survey voxels themselves
    by_two = voxels is not None and min_scans <= 2 and _whole(sv.confirm_voxel / lay.unit)
    confirm = None if by_two else grid_core.VoxelCloud(sv.confirm_voxel)
    for rows, skip in _static(spill, offsets, counts, lo, hi, dynamic, config.map.voxel, tot):
        if confirm is not None:
            confirm.add_records(rows, lay.origin, stamps, skip)
        if voxels is not None:
            voxels.add_records(rows, lay.origin, stamps, skip)
    if voxels is None:  # every point: a second read of the tile writes the confirmed ones
        assert confirm is not None
        tot.largest_voxels_b = max(tot.largest_voxels_b, confirm.bytes)
        thin = grid_core.VoxelCloud(config.map.voxel)
        keys: list[np.ndarray] = []
        for rows, skip in _static(spill, offsets, counts, lo, hi, dynamic, config.map.voxel, None):
            rec = rows.view(TILE_RECORD).reshape(-1)
            xyz, inten, t, scan = _records(rec if skip is None else rec[skip == 0], lay, stamps)
            core = _inside(lay.voxel_of(xyz), lo, hi)
            ok = confirm.scans_at(xyz) >= min_scans
            tot.noise += int((core & ~ok).sum())
            keep = core & ok
            keys.append(_map_keys(xyz[core], config))
            thin.add_scans(xyz[keep], inten[keep], t[keep], scan[keep])
            if grid is not None and keep.any():
                tot.supported.append(np.unique(pack_keys(grid.keys_of(xyz[keep]))))
            tot.kept += int(keep.sum())
            tot.survey_points += int(keep.sum())
            yield SurveyCloud(xyz[keep], inten[keep], t[keep], scan[keep].astype(np.int64))
        tot.map_keys.append(np.unique(np.concatenate(keys)))
        if len(thin):
            pts, pint, *_ = thin.voxels(1)
            tot.map_pts.append(pts)
            tot.map_int.append(pint)
        return
    tot.largest_voxels_b = max(
        tot.largest_voxels_b, voxels.bytes + (confirm.bytes if confirm is not None else 0)
    )
    centres = voxels.centres()
    count = voxels.counts()
    core = _inside(lay.voxel_of(centres), lo, hi)
    if confirm is not None:
        ok = confirm.scans_at(centres) >= min_scans
    elif min_scans == 2:
        ok = voxels.confirmed_by_two(sv.confirm_voxel).astype(bool)
    else:
        ok = count > 0
    tot.noise += int(count[core & ~ok].sum())
    tot.map_keys.append(_map_keys(centres[core], config))
    voxels.exclude((~ok).view(np.uint8))  # unconfirmed: in no output and no neighbourhood
    flat = sv.flatness if sv.smooth else 0.0
    xyz, inten, t, scan, cnt, nscans = voxels.voxels(1, flat)
    mine = core[ok]
    xyz, inten, t, scan, cnt = xyz[mine], inten[mine], t[mine], scan[mine], cnt[mine]
    tot.kept += int(cnt.sum())
    tot.survey_points += len(xyz)
    # the registration map takes the voxels other scans hit themselves: its 0.2 m means
    # have no use for a lone far return, which a stray confirmed a few cm off would pull
    strict = nscans[mine] >= min_scans
    if strict.any():
        pts, pint = merge_voxels(
            centres[ok][mine][strict], xyz[strict], inten[strict], cnt[strict], config.map.voxel
        )
        tot.map_pts.append(pts)
        tot.map_int.append(pint)
    if len(xyz):
        if grid is not None:
            tot.supported.append(np.unique(pack_keys(grid.keys_of(xyz))))
    yield SurveyCloud(xyz, inten, t, scan.astype(np.int64))


def _static(
    spill: TileSpill,
    offsets: np.ndarray,
    counts: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    dynamic: CellFlags | None,
    map_voxel: float,
    tot: _Totals | None,
) -> Iterator[tuple[np.ndarray, np.ndarray | None]]:
    """A tile's records as (M, 6) words, with those in dynamic cells flagged (uint8, None
    when there are none) for the compiled voxels to skip; ``tot`` (if given) counts the
    flagged ones the tile owns (its halo's belong to, and are counted by, their own tiles)."""
    lay = spill.layout
    for rec in spill.chunks(offsets, counts):
        rows = rec.view(np.uint32).reshape(-1, 6)
        skip = _dynamic_rows(dynamic, rows, lay.origin) if dynamic is not None else None
        if skip is None or not skip.any():
            yield rows, None
            continue
        if tot is not None:
            moving = rows[skip > 0].view(np.float32)[:, :3].astype(np.float64)
            moving += lay.origin
            own = _inside(lay.voxel_of(moving), lo, hi)
            tot.dynamic += int(own.sum())
            if own.any():
                tot.dyn_keys.append(np.unique(_voxel_keys(moving[own], map_voxel)))
        yield rows, skip


def _dynamic_rows(dynamic: CellFlags, rows: np.ndarray, origin: np.ndarray) -> np.ndarray:
    """``dynamic.at`` of tile records, in the compiled core (no float64 copy of the tile)."""
    return grid_core.lookup_records(
        rows, origin, dynamic._inv, dynamic._flags, dynamic._bkeys, dynamic._bslot
    )


def _whole(ratio: float) -> bool:
    return round(ratio) >= 1 and abs(ratio - round(ratio)) < 1e-6


def _inside(vox: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    return np.all((vox >= lo) & (vox < hi), axis=1)


def _joined(parts: list[SurveyCloud]) -> SurveyCloud:
    if not parts:
        return SurveyCloud(np.zeros((0, 3)), np.zeros(0, np.float32), np.zeros(0), np.zeros(0, int))
    return SurveyCloud(
        np.concatenate([c.xyz for c in parts]),
        np.concatenate([c.intensity for c in parts]),
        np.concatenate([c.time for c in parts]),
        np.concatenate([c.scan for c in parts]),
    )


def cast_grid(
    store: ScanStore,
    poses: Poses,
    config: MapConfig,
    builder: Any = None,
    *,
    spill: TileSpill | None = None,
) -> OccupancyGrid:
    """The occupancy grid cast from the store at ``poses`` (into ``builder``'s grid, else a
    new one): each scan's returns the estimator registered, the rays the grid casts while
    mapping (not the survey's own). ``spill`` also gets every return of each scan as it is
    read (while the casting threads work on the scans before)."""
    from luojia_map.grid.exploration import get_occupancy_builder

    if builder is None:
        builder = get_occupancy_builder(config.occupancy)
    t_LI = np.asarray(config.imu.extrinsic_t, float)

    def placed() -> Iterator[tuple[np.ndarray, np.ndarray]]:
        for s in store.scans():
            R, p = poses.R[s.index], poses.p[s.index]
            n = len(s.stored) if s.registered < 0 else s.registered
            if spill is None:
                if n:
                    yield R @ t_LI + p, s.world(R, p, n)
                continue
            world = s.world(R, p)
            _spill_scan(s, world, spill)
            if n:
                yield R @ t_LI + p, world[:n]

    builder.insert_scans(placed())  # cast on two threads, applied in order
    return builder.grid


def merge_voxels(
    centres: np.ndarray, xyz: np.ndarray, intensity: np.ndarray, count: np.ndarray, voxel: float
) -> tuple[np.ndarray, np.ndarray]:
    """Survey voxel means merged into the ``voxel``-sized ones holding their voxels' centres
    (a smoothed mean may have moved across a face), weighted by their point counts (the mean
    of the same points): the thinned map."""
    if len(xyz) == 0:
        return np.zeros((0, 3)), np.zeros(0, np.float32)
    _, inv = np.unique(_voxel_keys(centres, voxel), return_inverse=True)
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
    *,
    supported: np.ndarray | None = None,
) -> MapCleaning | None:
    """Clear the occupied cells holding no survey point: free where seen through, else
    unknown. The survey's points are ``survey_xyz``, or given as the packed keys of the
    cells holding them (``supported``: the tiles' own, never the whole cloud at once)."""
    if grid is None:
        return None
    _, occupied = grid.known_summary()  # the occupied cells only, a few blocks at a time
    if supported is None:
        xyz = np.zeros((0, 3)) if survey_xyz is None else survey_xyz
        supported = np.unique(pack_keys(grid.keys_of(xyz))) if len(xyz) else np.zeros(0, np.int64)
    lost = occupied[~np.isin(pack_keys(occupied), supported)]
    centres = (lost - KEY_OFFSET + 0.5) * grid.resolution
    seen = dynamic.at(centres) if dynamic is not None else np.zeros(len(lost), bool)
    voids, _ = grid.evidence_at(lost)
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


def _moved(store: ScanStore, a: Poses, b: Poses) -> float:
    """The farthest any stored point moves between two pose sets (m): translation plus the
    rotation's chord at the scan's reach."""
    if len(store) == 0:
        return 0.0
    dp = np.linalg.norm(a.p - b.p, axis=1)
    dR = np.linalg.norm(a.R - b.R, axis=(1, 2)) / np.sqrt(2.0)  # 2 sin(θ/2) per unit length
    return float(np.max(dp + dR * store.reach))


def _same(a: Poses, b: Poses) -> bool:
    return bool(np.array_equal(a.R, b.R) and np.array_equal(a.p, b.p))


def _dynamic_mask(world: np.ndarray, dynamic: CellFlags | None) -> np.ndarray:
    return dynamic.at(world) if dynamic is not None else np.zeros(len(world), bool)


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
        "noise_confirm_cell_m": sv.confirm_voxel,
        "every_point_beyond_m": sv.every_point_beyond,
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
    (KEPT, NOISE or DYNAMIC), for checking the cleaning against ground truth (the confirm
    cells of the whole flight in memory: short test flights only)."""
    poses = Poses(*store.odometry_poses()) if final_poses is None else final_poses
    sv = config.survey
    dynamic = grid.dynamic_cells(sv.min_void, sv.void_ratio, sv.surface_guard, sv.surface_floor)
    confirm = grid_core.VoxelCloud(sv.confirm_voxel)
    for s in store.scans():
        world = s.world(poses.R[s.index], poses.p[s.index])
        skip = _dynamic_mask(world, dynamic).view(np.uint8)
        confirm.add(world, s.intensity, s.times, s.index, skip)
    for s in store.scans():
        world = s.world(poses.R[s.index], poses.p[s.index])
        labels = np.where(confirm.scans_at(world) >= sv.min_scans, KEPT, NOISE)
        labels[_dynamic_mask(world, dynamic)] = DYNAMIC
        yield s, world, labels
