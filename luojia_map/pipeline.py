"""``luojia map`` as a library call: recording in, trajectory + thinned map + report out.

:func:`run_odometry` drives the streaming estimator (:mod:`luojia_map.lio.odometry`) over a
:class:`MessageSource`: a :class:`~luojia_map.io.Recording`, or a time-ordered iterable of
messages wrapped by :meth:`MessageStream.of` (tests feed the simulator directly);
:func:`run_mapping` adds files: it opens the recording, locks the output folder, closes the
run's loops (:mod:`luojia_map.loop`, unless ``loop_closure.enabled`` is off: then the
filter's poses stand) and writes ``trajectory.tum`` (the optimised poses), ``odometry.tum``
(the filter's), ``map.ply``, ``report.json`` (a :class:`~luojia_map.map_report.MapReport`
built once the run is over), ``config.toml``, ``overview.png``, ``scans.csv`` (one row per
scan) and ``report.html`` (:mod:`luojia_map.report`) atomically. A Ctrl-C (or SIGTERM,
which the CLI turns into one) stops the scan loop, the outputs for the scans done so far are
written with ``"interrupted": true`` (the filter's poses, no loop closure), and
:class:`~luojia_map.errors.Interrupted` is raised.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import os
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from luojia_map.config import MapConfig
from luojia_map.errors import Interrupted, OutputError, RecordingError
from luojia_map.geometry import matrix_to_quat
from luojia_map.io.sources import MAP_FOLDER_FILES
from luojia_map.lio.odometry import STAGES, LioOdometry, ScanResult
from luojia_map.map_report import (
    DegeneracyReport,
    FinalState,
    InitReport,
    InputReport,
    LocalMapReport,
    MapReport,
    OdometryReport,
    RunInfo,
    stage_timings,
)
from luojia_map.native import trim_heap
from luojia_map.outputs import OutputDir, signals_deferred, write_json_atomic, write_text_atomic
from luojia_map.report.scans import ScanSeries
from luojia_map.types import ImuSample, LidarScan, Trajectory, format_tum

if TYPE_CHECKING:
    from luojia_map.loop.outputs import Closed
    from luojia_map.loop.stage import LoopClosure
    from luojia_map.survey.final_pass import Poses

OUTPUT_NAMES = MAP_FOLDER_FILES  # what a run writes; io knows them to tell a map folder

Progress = Callable[[int, int, dict[str, Any]], None]

#: The ``imu_topic`` of a :class:`MessageStream`: its IMU samples, if any, are in the stream.
STREAM_TOPIC = "(in the stream)"
#: How often the mapping loop hands the C heap's free pages back (:func:`trim_heap`): every
#: ~20 s of flight, a fraction of a millisecond a scan at most.
TRIM_EVERY_SCANS = 200


class GridBuilder(Protocol):
    def insert_scan(self, origin_world: np.ndarray, points_world: np.ndarray) -> Any: ...


class MessageSource(Protocol):
    """What :func:`run_odometry` reads: the messages and the facts the report needs.

    A :class:`~luojia_map.io.Recording` is one; :meth:`MessageStream.of` makes one of a
    plain iterable of messages (the simulator, tests, edited streams).
    """

    @property
    def imu_topic(self) -> str | None:
        """The IMU topic read, None when the recording has none (then LiDAR-only)."""
        ...

    @property
    def imu_units(self) -> str | None:
        """The IMU units found ("g", "mps2"), None when not known."""
        ...

    @property
    def num_scans(self) -> int:
        """LiDAR messages expected (0 when not known; for progress only)."""
        ...

    @property
    def warnings(self) -> list[str]:
        """The reader's warnings, read after the messages (they grow while reading)."""
        ...

    @property
    def counts(self) -> dict[str, int]:
        """What the reader dropped, by kind (read after the messages, as the warnings)."""
        ...

    def messages(self) -> Iterable[LidarScan | ImuSample]: ...


@dataclass
class MessageStream:
    """A time-ordered iterable of messages as a :class:`MessageSource`."""

    stream: Iterable[LidarScan | ImuSample]
    num_scans: int = 0
    imu_units: str | None = None
    imu_topic: str | None = STREAM_TOPIC  # any IMU is in the stream itself
    warnings: list[str] = field(default_factory=list)
    counts: dict[str, int] = field(default_factory=dict)

    @classmethod
    def of(cls, messages: Iterable[LidarScan | ImuSample], num_scans: int = 0) -> MessageStream:
        """Wrap ``messages`` (IMU samples, if any, interleaved in time order)."""
        return cls(messages, num_scans=num_scans)

    def messages(self) -> Iterable[LidarScan | ImuSample]:
        return self.stream


@dataclass
class OdometryResult:
    """Poses at every scan end plus the map and the report of the run."""

    trajectory: Trajectory
    map_points: np.ndarray
    map_intensity: np.ndarray
    report: MapReport  # over the scan loop's wall time; no input or exploration
    scans: ScanSeries | None = None  # each scan's figures (scans.csv)
    filter_trajectory: Trajectory | None = None  # the filter's, when loop closure moved it

    @property
    def odometry(self) -> OdometryReport:
        return self.report.odometry

    @property
    def interrupted(self) -> bool:
        return self.report.odometry.interrupted

    @property
    def lidar_only(self) -> bool:
        return self.report.odometry.lidar_only

    @property
    def warnings(self) -> list[str]:
        return self.report.odometry.warnings


@dataclass
class MapResult:
    out_dir: Path
    paths: dict[str, Path]
    report: MapReport
    trajectory: Trajectory


class _ScanLog:
    """What a run keeps of each scan: its pose, stage times and conditioning."""

    def __init__(self) -> None:
        self.stamps: list[float] = []
        self._R: list[np.ndarray] = []
        self._p: list[np.ndarray] = []
        self.per_scan_ms: list[tuple[float, ...]] = []
        self.eigs: list[tuple[float, float]] = []
        self.sizes: list[tuple[int, int, int]] = []  # points, residuals, iterations

    def __len__(self) -> int:
        return len(self.stamps)

    def add(self, r: ScanResult) -> None:
        self.stamps.append(r.stamp)
        self._R.append(r.R)
        self._p.append(r.p)
        self.per_scan_ms.append(tuple(r.timings_ms.get(k, 0.0) for k in STAGES))
        self.eigs.append((r.min_eig, r.min_eig_pos))
        self.sizes.append((r.num_points, r.num_residuals, r.iterations))

    def series(self) -> ScanSeries:
        """The per-scan table of scans.csv (wall time: the "total" stage)."""
        n = len(self)
        sizes = np.array(self.sizes, dtype=float).reshape(n, 3)
        eigs = np.array(self.eigs, dtype=float).reshape(n, 2)
        stage_ms = np.array(self.per_scan_ms, dtype=float).reshape(n, len(STAGES))
        return ScanSeries(
            t=np.array(self.stamps, dtype=float),
            position=np.array(self._p, dtype=float).reshape(n, 3),
            wall_ms=stage_ms[:, STAGES.index("total")],
            points=sizes[:, 0],
            residuals=sizes[:, 1],
            iterations=sizes[:, 2],
            min_eig_hth=eigs[:, 0],
            min_eig_pos=eigs[:, 1],
        )

    def trajectory(self) -> Trajectory:
        R = np.array(self._R).reshape(-1, 3, 3)
        return Trajectory(
            stamps=np.array(self.stamps, dtype=float),
            positions=np.array(self._p, dtype=float).reshape(-1, 3),
            quaternions=matrix_to_quat(R) if len(self) else np.zeros((0, 4)),
            meta={
                "frame": "world (z up, gravity aligned, origin at the first pose)",
                "body": "imu",
            },
        )


def run_odometry(
    source: MessageSource,
    config: MapConfig | None = None,
    no_imu: bool = False,
    *,
    max_scans: int | None = None,
    on_scan: Callable[[ScanResult], None] | None = None,
    grid_builder: GridBuilder | None = None,
    progress: Progress | None = None,
    total: int | None = None,
    keep_partial_on_interrupt: bool = False,
) -> OdometryResult:
    """Run the estimator over a recording or a :class:`MessageStream`.

    ``on_scan(result)`` gets every scan's pose and deskewed world points; ``grid_builder``
    gets ``insert_scan(lidar_origin_world, points_world)`` per scan. On KeyboardInterrupt the
    result so far is returned with ``interrupted=True`` if ``keep_partial_on_interrupt``,
    else the interrupt propagates.
    """
    cfg = config or MapConfig()
    pre_warnings: list[str] = []
    use_imu = not no_imu
    if use_imu and source.imu_topic is None:
        use_imu = False
        pre_warnings.append(
            "the recording has no IMU topic: running LiDAR-only (constant velocity)"
        )
    if total is None:
        total = source.num_scans or 0
    if max_scans is not None:
        total = min(total, max_scans) if total else max_scans

    odo = LioOdometry(
        cfg, use_imu=use_imu, keep_points=on_scan is not None or grid_builder is not None
    )
    log = _ScanLog()
    first_t0: list[float] = []
    interrupted = False
    t_wall = time.perf_counter()

    def take(results: list[ScanResult]) -> bool:
        for r in results:
            if max_scans is not None and len(log) >= max_scans:
                return True
            log.add(r)
            if len(log) % TRIM_EVERY_SCANS == 0:
                trim_heap()
            if grid_builder is not None and len(r.points_world):
                grid_builder.insert_scan(r.origin, r.points_world)
            if on_scan is not None:
                on_scan(r)
            if progress is not None:
                el = time.perf_counter() - t_wall
                progress(
                    len(log),
                    total,
                    {"scans_per_s": len(log) / el if el > 0 else 0.0, "map_points": len(odo.map)},
                )
        return max_scans is not None and len(log) >= max_scans

    try:
        done = False
        try:
            for msg in source.messages():
                if isinstance(msg, LidarScan) and not first_t0:
                    first_t0.append(msg.t0)
                if take(odo.push(msg)):
                    done = True
                    break
        except RecordingError as exc:
            # A corrupt tail must not cost the scans before it (issue 7): keep them and say so.
            if not first_t0:
                raise
            pre_warnings.append(f"reading stopped early, results cover the data before: {exc}")
        if not done:
            take(odo.flush())
    except KeyboardInterrupt:
        if not keep_partial_on_interrupt:
            raise
        interrupted = True
    wall = time.perf_counter() - t_wall

    map_pts, map_int = odo.map.all_points()
    duration = float(log.stamps[-1] - first_t0[0]) if len(log) and first_t0 else 0.0
    warnings = cfg.warnings + pre_warnings + list(source.warnings or []) + odo.warnings
    odometry = OdometryReport(
        scans=len(log),
        duration_s=duration,
        map_points=len(map_pts),
        init=InitReport(imu_units=source.imu_units, result=odo.init, recording_s=duration),
        timings_ms=stage_timings(STAGES, log.per_scan_ms),
        degeneracy=DegeneracyReport.summarise(
            log.eigs,
            cfg.estimator.degenerate_eig,
            odo.diagnostics.degenerate_axis,
            odo.finish_stretches(),
            odo.stretches.carried_scans,
        ),
        lidar_only=odo.lidar_only,
        kernels="compiled",  # the only kernels there are (luojia_map.native)
        interrupted=interrupted,
        warnings=warnings,
        counts={**source.counts, **odo.counts},
        map=LocalMapReport(
            voxel_m=cfg.map.voxel,
            window_side_m=cfg.map.window_side,
            local_points=len(odo.map),
            archived_points=odo.map.archived,
            tree_rebuilds=odo.map.rebuilds,
        ),
        final_state=(
            FinalState.of(odo.state) if odo.state is not None and not odo.lidar_only else None
        ),
    )
    return OdometryResult(
        trajectory=log.trajectory(),
        map_points=map_pts,
        map_intensity=map_int,
        report=MapReport(odometry, wall_s=wall),
        scans=log.series(),
    )


def default_out_dir(input_path: str | os.PathLike[str]) -> Path:
    """``<input stem>.luojia/`` in the working folder (a relative path).

    Every command's default output goes in the working folder: a recording often sits on a
    read-only data drive, and beside it a run would fail where the user can write.
    """
    p = Path(input_path)
    name = p.resolve().name
    stem = name if p.is_dir() else Path(name).stem
    return Path(f"{stem}.luojia")


def run_mapping(
    input_path: str | os.PathLike[str],
    out_dir: str | os.PathLike[str] | None = None,
    config: MapConfig | None = None,
    *,
    lidar_topic: str | None = None,
    imu_topic: str | None = None,
    max_scans: int | None = None,
    no_imu: bool = False,
    force: bool = False,
    progress: Progress | None = None,
    grid_builder: GridBuilder | None = None,
    command_line: list[str] | None = None,
) -> MapResult:
    """Map a recording into ``out_dir`` (default ``<stem>.luojia/``); see the module doc.

    Unless ``config.occupancy.enabled`` is off (or a ``grid_builder`` is given), every
    deskewed scan is also ray-cast into an occupancy grid, written as ``occupancy.bt``, and
    the exploration figures go into ``report.json["exploration"]``. ``command_line`` (the
    CLI's argv) is recorded in report.json with the version and the start time.
    """
    from luojia_map.io import open_recording

    run_info = RunInfo.now(command_line)
    cfg = config or MapConfig()
    out = Path(out_dir) if out_dir is not None else default_out_dir(input_path)
    occupancy = _occupancy_builder(cfg) if grid_builder is None else None
    t_start = time.perf_counter()
    # The recording is opened (its topics and units checked) before the folder is made, so a
    # wrong path or topic leaves nothing behind; OutputDir removes a folder it made for a run
    # that then fails. With the survey on, its scan store is the only copy of the scans kept
    # (the loop stage then keeps poses only, and the final pass rebuilds at its poses).
    with (
        open_recording(
            input_path, lidar_topic=lidar_topic, imu_topic=imu_topic, imu_units=cfg.imu.units
        ) as rec,
        OutputDir(out, OUTPUT_NAMES, force=force) as od,
        _survey_store(od, cfg) as store,
        _loop_stage(cfg, od.path, keep_scans=store is None) as loop,
    ):
        source = _without_tagged_noise(rec, cfg)
        # With loop closure on, the grid is cast once, at the end, from the spooled scans
        # at their final poses (on two threads), not while mapping too: a closure moves the
        # poses of most of a flight that returns to its start, and the grid cast while
        # mapping was thrown away (mine-s0: 24 s of casting, twice). The scans are kept
        # for it either way: in the loop stage's spool, or with the survey on in its scan
        # store, whose final pass casts it.
        grid_at_end = occupancy is not None and loop is not None
        background = (
            BackgroundBuilder(occupancy, cfg.occupancy.queue_depth)
            if occupancy is not None and not grid_at_end
            else None
        )
        try:
            res = run_odometry(
                source,
                cfg,
                no_imu=no_imu,
                max_scans=max_scans,
                grid_builder=grid_builder or background,
                progress=progress,
                keep_partial_on_interrupt=True,
                on_scan=_fan_out(store, loop),
            )
        finally:
            # A few queued scans still land. The reading is over (finished, or
            # stopped by a first Ctrl-C), so a press now is dropped, as while saving.
            with signals_deferred(redeliver=False):
                for worker in (background, store):
                    if worker is not None:
                        worker.close()
        info = InputReport(
            path=str(Path(input_path)),
            container=getattr(rec, "container", None),
            lidar_topic=rec.lidar_topic,
            imu_topic=None if no_imu else rec.imu_topic,
        )
        if res.odometry.scans == 0:
            if res.interrupted:  # nothing to save: keep whatever the folder held before
                raise Interrupted("interrupted before the first scan; nothing written")
            raise RecordingError(f"{input_path}: no LiDAR scan could be processed")
        closed = _close_loops(loop, res, cfg, grid=occupancy is not None, pending=grid_at_end)
        res, occupancy = _with_closures(res, closed, occupancy)
        cleaning = None
        if store is not None:
            res, cleaning = _survey_pass(
                store, res, cfg, occupancy, od, source, _final_poses(closed), grid_at_end
            )
        wall = time.perf_counter() - t_start  # the whole run, reading included
        trim_heap()
        report = MapReport(
            res.odometry,
            wall_s=wall,
            input=info,
            exploration=_exploration(
                occupancy, background, res.odometry.duration_s, wall, at_end=grid_at_end
            ),
            run=run_info,
            loop_closure=closed.report,
            cleaning=cleaning,
        )
        # The first Ctrl-C asked for these files, and a run that got this far is complete:
        # a press while saving is dropped rather than leave a half-written set.
        with signals_deferred(redeliver=False):
            paths = _write_outputs(od, res, report, cfg, occupancy, closed.segments)
        if cleaning is not None:
            paths["survey.ply"] = od.file("survey.ply")
    if res.interrupted:
        raise Interrupted(
            f"interrupted after {report.odometry.scans} scans; partial outputs written to {out}"
        )
    if closed.report.skipped == "interrupted":
        raise Interrupted(f"interrupted while closing loops; the filter's outputs written to {out}")
    return MapResult(out_dir=out, paths=paths, report=report, trajectory=res.trajectory)


@contextlib.contextmanager
def _loop_stage(cfg: MapConfig, folder: Path, *, keep_scans: bool) -> Iterator[LoopClosure | None]:
    """The loop closure stage (None when it is off), with a spool of the scans in ``folder``
    to rebuild the map from when ``keep_scans`` (no survey store keeps them)."""
    if not cfg.loop_closure.enabled:
        yield None
        return
    from luojia_map.loop.rebuild import ScanSpool
    from luojia_map.loop.stage import LoopClosure

    spool = ScanSpool(folder) if keep_scans else None
    try:
        yield LoopClosure(cfg.loop_closure, spool)
    finally:
        if spool is not None:
            spool.close()


def _close_loops(
    loop: LoopClosure | None, res: OdometryResult, cfg: MapConfig, grid: bool, pending: bool
) -> Closed:
    """The loop closure stage's outputs (a disabled report when it is off).

    A Ctrl-C while it runs leaves the filter's outputs, written as usual (without
    occupancy.bt when its grid was ``pending``, left to this stage), and the run then ends
    as interrupted (``loop_closure.skipped``: "interrupted").
    """
    from luojia_map.loop.outputs import Closed, close_loops
    from luojia_map.loop.report import LoopClosureReport

    if loop is None:
        return Closed(LoopClosureReport(enabled=False))
    try:
        return close_loops(
            loop,
            res.trajectory,
            cfg,
            grid=grid,
            interrupted=res.interrupted,
            grid_pending=pending,
        )
    except KeyboardInterrupt:
        return Closed(LoopClosureReport(enabled=True, skipped="interrupted"))


def _with_closures(
    res: OdometryResult, closed: Closed, occupancy: Any
) -> tuple[OdometryResult, Any]:
    """The run's result at the optimised poses (the filter's kept for odometry.tum), and
    the grid the stage cast (when it did)."""
    if closed.occupancy is not None:
        occupancy = closed.occupancy
    if closed.trajectory is None:
        return res, occupancy
    res = dataclasses.replace(res, trajectory=closed.trajectory, filter_trajectory=res.trajectory)
    if closed.map_points is not None and closed.map_intensity is not None:
        odometry = dataclasses.replace(res.odometry, map_points=len(closed.map_points))
        res = dataclasses.replace(
            res,
            map_points=closed.map_points,
            map_intensity=closed.map_intensity,
            report=dataclasses.replace(res.report, odometry=odometry),
        )
    return res, occupancy


class _StoreFeed:
    """``on_scan`` of run_odometry: each deskewed scan into the scan store
    (:class:`~luojia_map.survey.feed.SurveyFeed`), on a worker thread of its own: the
    store's writes overlap the estimator. :meth:`close` waits for the queued scans."""

    def __init__(self, feed: Any, depth: int) -> None:
        self.feed = feed
        self.store = feed.store
        self._worker = BackgroundWorker(feed.add, depth, "survey")

    def add(self, r: ScanResult) -> None:
        if r.point_times is not None:
            self._worker.put(r.stamp, r.R, r.p, r.points_world, r.point_times, r.intensity, r.rest)

    def close(self) -> None:
        self._worker.close()


@contextlib.contextmanager
def _survey_store(od: OutputDir, cfg: MapConfig) -> Iterator[_StoreFeed | None]:
    """The run's scan store in the output folder (removed however the run ends), or None
    when ``survey.enabled`` is off."""
    if not cfg.survey.enabled:
        yield None
        return
    from luojia_map.survey import ScanStore, SurveyFeed

    with ScanStore(od.path) as store:
        feed = _StoreFeed(SurveyFeed(store, cfg), cfg.occupancy.queue_depth)
        try:
            yield feed
        finally:
            with signals_deferred(redeliver=False):
                feed.close()


def _without_tagged_noise(rec: Any, cfg: MapConfig) -> Any:
    """The recording less its Livox-tagged noise returns (``survey.drop_tagged_noise``)."""
    if not (cfg.survey.enabled and cfg.survey.drop_tagged_noise):
        return rec
    from luojia_map.survey import TaggedNoiseDropped

    return TaggedNoiseDropped(rec)


def _survey_pass(
    feed: _StoreFeed,
    res: OdometryResult,
    cfg: MapConfig,
    occupancy: Any,
    od: OutputDir,
    source: Any,
    final_poses: Poses | None = None,
    grid_pending: bool = False,
) -> tuple[OdometryResult, dict[str, Any] | None]:
    """survey.ply (staged), the cleaned map and grid from the stored scans at their final
    poses (the odometry's, or the pose graph's ``final_poses``); a ``grid_pending`` (nothing
    cast while mapping) is cast there, into ``occupancy``.

    A Ctrl-C here keeps the odometry's map and grid (uncleaned), no survey.ply, and marks
    the run interrupted.
    """
    from luojia_map.survey import final_pass

    staged = od.staged("survey.ply")
    try:
        out = final_pass(
            feed.store,
            cfg,
            grid=occupancy.grid if occupancy is not None and not grid_pending else None,
            cast_into=occupancy if grid_pending else None,
            final_poses=final_poses,
            survey_path=staged,
            tagged_points=getattr(source, "dropped", 0),
        )
    except KeyboardInterrupt:
        staged.unlink(missing_ok=True)
        odometry = dataclasses.replace(res.odometry, interrupted=True)
        return dataclasses.replace(
            res, report=dataclasses.replace(res.report, odometry=odometry)
        ), None
    if occupancy is not None and out.grid is not None:
        occupancy.grid = out.grid
    warnings = res.odometry.warnings + ([out.report.skipped] if out.report.skipped else [])
    odometry = dataclasses.replace(res.odometry, map_points=len(out.map_points), warnings=warnings)
    res = dataclasses.replace(
        res,
        map_points=out.map_points,
        map_intensity=out.map_intensity,
        report=dataclasses.replace(res.report, odometry=odometry),
    )
    return res, out.report.to_dict()


def _fan_out(*stages: Any) -> Callable[[ScanResult], None] | None:
    """``on_scan`` for every stage that is on (None when none is: no points kept)."""
    adds = [stage.add for stage in stages if stage is not None]
    if not adds:
        return None

    def add(r: ScanResult) -> None:
        for each in adds:
            each(r)

    return add


def _final_poses(closed: Closed) -> Poses | None:
    """The pose graph's poses for the survey's final pass (None: the filter's stand)."""
    from luojia_map.survey.final_pass import Poses

    if closed.poses is None:
        return None
    return Poses(closed.poses[:, :3, :3].copy(), closed.poses[:, :3, 3].copy())


def _exploration(
    occupancy: Any,
    background: BackgroundBuilder | None,
    duration: float,
    wall: float,
    *,
    at_end: bool = False,
) -> dict[str, Any] | None:
    """The grid's exploration figures over the run, and what its casting added to it."""
    if occupancy is None:
        return None
    figures: dict[str, Any] = dict(occupancy.report(duration, wall))
    if wall > 0:
        # The grid's busy time as a share of the run it ran inside: at most 1 (its thread
        # overlaps the estimator, so the time over "the rest" could exceed 1).
        figures["occupancy_share_of_mapping"] = min(figures["occupancy_time_s"] / wall, 1.0)
    # what the grid really added: the estimator's time blocked on the grid's thread, or the
    # whole cast when it ran after the scans (with loop closure)
    waited = background.waited_s if background is not None else None
    if at_end:
        waited = figures["occupancy_time_s"]
    if waited is not None:
        figures["occupancy_wait_s"] = waited
        figures["occupancy_added_share"] = waited / (wall - waited) if wall > waited else math.nan
    return figures


class BackgroundWorker:
    """Runs ``job(*args)`` for each :meth:`put` in order on a worker thread, so the work
    overlaps the estimator.

    Compiled kernels release the GIL (numpy does inside its array loops), so on two cores
    the job for scan k runs while scan k+1 is registered. A bounded queue keeps at most
    ``depth`` scans waiting (memory stays flat); an error in the worker is raised again at
    :meth:`close`. ``waited_s`` is the time the estimator's thread spent blocked on the
    worker (a full queue, the final drain): what the job added to the run.
    """

    def __init__(self, job: Callable[..., None], depth: int, name: str) -> None:
        import queue
        import threading

        self._job = job
        self._queue: queue.Queue[tuple[Any, ...] | None] = queue.Queue(maxsize=depth)
        self._error: BaseException | None = None
        self.waited_s = 0.0
        self._thread = threading.Thread(target=self._work, name=name, daemon=True)
        self._thread.start()

    def _work(self) -> None:
        while True:
            item = self._queue.get()
            if item is None:
                return
            if self._error is None:
                try:
                    self._job(*item)
                except BaseException as exc:  # kept for close(): a thread cannot raise
                    self._error = exc

    def put(self, *args: Any) -> None:
        if self._error is not None:
            raise self._error
        t = time.perf_counter()
        # A Ctrl-C raised inside Queue.put (waiting on a full queue) can leave the queue's
        # condition without the worker's wakeup, and close() then waits forever: the signal
        # is held until the put is done, then raised (at most one scan's job time later).
        with signals_deferred():
            self._queue.put(args)
        self.waited_s += time.perf_counter() - t

    def close(self) -> None:
        """Wait for the queued scans; re-raise the worker's error, if any (once: a second
        close does nothing)."""
        if self._thread.is_alive():
            t = time.perf_counter()
            self._queue.put(None)
            self._thread.join()
            self.waited_s += time.perf_counter() - t
        error, self._error = self._error, None
        if error is not None:
            raise error


class BackgroundBuilder(BackgroundWorker):
    """Feeds a grid builder from a worker thread (:class:`BackgroundWorker`), so ray casting
    overlaps the estimator; ``waited_s`` is what the grid added to the run
    (``occupancy.queue_depth`` scans may wait)."""

    def __init__(self, builder: GridBuilder, depth: int) -> None:
        self.builder = builder
        super().__init__(builder.insert_scan, depth, "occupancy")

    def insert_scan(self, origin_world: np.ndarray, points_world: np.ndarray) -> None:
        self.put(origin_world, points_world)


def _occupancy_builder(cfg: MapConfig) -> Any:
    if not cfg.occupancy.enabled:
        return None
    from luojia_map.grid import get_occupancy_builder

    return get_occupancy_builder(cfg.occupancy, evidence=cfg.survey.enabled)


def _write_page(
    path: Path, res: OdometryResult, report: MapReport, cfg: MapConfig, grid: Any
) -> None:
    """report.html from the run in memory (the same page ``luojia report`` makes of the folder)."""
    from luojia_map.report import MapData, map_page_parts

    data = MapData(
        report=report.to_dict(),
        trajectory=res.trajectory,
        points=res.map_points,
        intensity=res.map_intensity,
        grid=grid.to_dense() if grid is not None else None,
        config_toml=cfg.to_toml(),
        scans=res.scans,
        source=str(path.parent),
    )
    write_text_atomic(path, map_page_parts(data))


def _write_outputs(
    od: OutputDir,
    res: OdometryResult,
    report: MapReport,
    cfg: MapConfig,
    occupancy: Any,
    closures: np.ndarray | None = None,
) -> dict[str, Path]:
    """Write every output under a staged name, then rename the whole set into place.

    A failure part-way (a full disk) leaves the folder's earlier set untouched and is
    reported as an :class:`OutputError` naming the file.
    """
    from luojia_map.export import clouds

    grid = occupancy.grid if occupancy is not None and occupancy.grid.num_known > 0 else None
    writers: dict[str, Callable[[Path], object]] = {
        "trajectory.tum": lambda p: write_text_atomic(p, format_tum(res.trajectory)),
        "odometry.tum": lambda p: write_text_atomic(
            p, format_tum(res.filter_trajectory or res.trajectory)
        ),
        "map.ply": lambda p: clouds.write_ply(
            p, res.map_points, res.map_intensity, allow_empty=True
        ),
        "config.toml": lambda p: write_text_atomic(p, cfg.to_toml()),
    }
    writers["report.json"] = lambda p: write_json_atomic(p, report.to_dict())
    scans = res.scans
    if scans is not None:
        writers["scans.csv"] = lambda p: write_text_atomic(p, scans.to_csv())
    # the page before matplotlib (the overview) is loaded: their peaks do not add up
    writers["report.html"] = lambda p: _write_page(p, res, report, cfg, grid)
    if grid is not None:
        from luojia_map.grid import write_bt

        writers["occupancy.bt"] = lambda p: write_bt(grid, p)
    if cfg.output.overview:
        from luojia_map.figures import write_overview

        stamps = res.trajectory.stamps
        carried = np.zeros(len(stamps), bool)
        for st in report.odometry.degeneracy.stretches:
            carried |= (stamps >= st.t_start) & (stamps <= st.t_end)
        writers["overview.png"] = lambda p: write_overview(
            p,
            res.map_points,
            res.trajectory.positions,
            grid=grid,
            carried=carried,
            closures=closures,
        )
    for name, write in writers.items():
        try:
            trim_heap()  # each writer's peak on top of what is in use, not of what was
            write(od.staged(name))
        except OSError as exc:
            raise OutputError(f"cannot write {od.file(name)}: {exc.strerror or exc}") from None
    od.commit()
    return {name: od.file(name) for name in writers}
