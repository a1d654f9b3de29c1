"""``luojia map`` as a library call: recording in, trajectory + thinned map + report out.

:func:`run_odometry` drives the streaming estimator (:mod:`luojia_map.lio.odometry`) over a
:class:`~luojia_map.io.Recording` or any time-ordered iterable of messages (tests and the
evaluation feed the simulator directly); :func:`run_mapping` adds files: it opens the
recording, locks the output folder, and writes ``trajectory.tum``, ``map.ply``,
``report.json``, ``config.toml`` and ``overview.png`` atomically. A Ctrl-C (or SIGTERM,
which the CLI turns into one) stops the scan loop, the outputs for the scans done so far are
written with ``"interrupted": true``, and :class:`~luojia_map.errors.Interrupted` is raised.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from luojia_map import native
from luojia_map.config import MapConfig
from luojia_map.errors import Interrupted, OutputError, RecordingError
from luojia_map.geometry import matrix_to_quat
from luojia_map.lio.odometry import STAGES, LioOdometry, ScanResult
from luojia_map.outputs import OutputDir, signals_deferred, write_json_atomic, write_text_atomic
from luojia_map.types import ImuSample, LidarScan, Trajectory, format_tum

OUTPUT_NAMES = (
    "trajectory.tum",
    "map.ply",
    "occupancy.bt",
    "report.json",
    "config.toml",
    "overview.png",
)

Progress = Callable[[int, int, dict], None]


class GridBuilder(Protocol):
    def insert_scan(self, origin_world: np.ndarray, points_world: np.ndarray) -> Any: ...


@dataclass
class OdometryResult:
    """Poses at every scan end plus the map and the report fields of the run."""

    trajectory: Trajectory
    map_points: np.ndarray
    map_intensity: np.ndarray
    report: dict
    interrupted: bool = False
    lidar_only: bool = False
    warnings: list[str] = field(default_factory=list)


@dataclass
class MapResult:
    out_dir: Path
    paths: dict[str, Path]
    report: dict
    trajectory: Trajectory


def run_odometry(
    recording: Any,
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
    """Run the estimator over a Recording (``.messages()``) or an iterable of messages.

    ``on_scan(result)`` gets every scan's pose and deskewed world points; ``grid_builder``
    gets ``insert_scan(lidar_origin_world, points_world)`` per scan. On KeyboardInterrupt the
    result so far is returned with ``interrupted=True`` if ``keep_partial_on_interrupt``,
    else the interrupt propagates.
    """
    cfg = config or MapConfig()
    has_msgs = hasattr(recording, "messages")
    messages: Iterable[LidarScan | ImuSample] = recording.messages() if has_msgs else recording
    imu_topic = getattr(recording, "imu_topic", "given") if has_msgs else "given"
    pre_warnings: list[str] = []
    use_imu = not no_imu
    if use_imu and imu_topic is None:
        use_imu = False
        pre_warnings.append(
            "the recording has no IMU topic: running LiDAR-only (constant velocity)"
        )
    if total is None:
        total = int(getattr(recording, "num_scans", 0) or 0)
    if max_scans is not None:
        total = min(total, max_scans) if total else max_scans

    odo = LioOdometry(
        cfg, use_imu=use_imu, keep_points=on_scan is not None or grid_builder is not None
    )
    stamps: list[float] = []
    poses_R: list[np.ndarray] = []
    poses_p: list[np.ndarray] = []
    per_scan: list[tuple[float, ...]] = []
    eigs: list[tuple[float, float]] = []
    first_t0: list[float] = []
    interrupted = False
    t_wall = time.perf_counter()

    def take(results: list[ScanResult]) -> bool:
        for r in results:
            if max_scans is not None and len(stamps) >= max_scans:
                return True
            stamps.append(r.stamp)
            poses_R.append(r.R)
            poses_p.append(r.p)
            per_scan.append(tuple(r.timings_ms.get(k, 0.0) for k in STAGES))
            eigs.append((r.min_eig, r.min_eig_pos))
            if grid_builder is not None and len(r.points_world):
                grid_builder.insert_scan(r.origin, r.points_world)
            if on_scan is not None:
                on_scan(r)
            if progress is not None:
                el = time.perf_counter() - t_wall
                progress(
                    len(stamps),
                    total,
                    {
                        "scans_per_s": len(stamps) / el if el > 0 else 0.0,
                        "map_points": len(odo.map),
                    },
                )
        return max_scans is not None and len(stamps) >= max_scans

    try:
        done = False
        try:
            for msg in messages:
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

    n = len(stamps)
    R = np.array(poses_R).reshape(-1, 3, 3)
    traj = Trajectory(
        stamps=np.array(stamps, dtype=float),
        positions=np.array(poses_p, dtype=float).reshape(-1, 3),
        quaternions=matrix_to_quat(R) if n else np.zeros((0, 4)),
        meta={"frame": "world (z up, gravity aligned, origin at the first pose)", "body": "imu"},
    )
    map_pts, map_int = odo.map.all_points()
    duration = (stamps[-1] - first_t0[0]) if n and first_t0 else 0.0
    rec_warn = list(getattr(recording, "warnings", []) or [])
    if native.name() == "numpy":
        pre_warnings.append(
            "the compiled core (luojia_map._core) is not built: numpy kernels ran, about "
            "twice as slow; `make setup` builds it"
        )
    warnings = pre_warnings + rec_warn + odo.warnings
    report = {
        "scans": n,
        "duration_s": duration,
        "wall_s": wall,
        "scans_per_s": n / wall if wall > 0 else 0.0,
        "realtime_factor": duration / wall if wall > 0 else 0.0,
        "map_points": len(map_pts),
        "init": _init_report(odo, recording if has_msgs else None),
        "timings_ms": _timing_summary(per_scan),
        "degeneracy": _degeneracy_summary(
            eigs, cfg.estimator.degenerate_eig, odo.diagnostics.degenerate_axis
        ),
        "lidar_only": odo.lidar_only,
        "kernels": native.name(),
        "interrupted": interrupted,
        "warnings": warnings,
        "counts": odo.counts,
        "map": {
            "voxel_m": cfg.map.voxel,
            "window_side_m": cfg.map.window_side,
            "local_points": len(odo.map),
            "archived_points": odo.map.archived,
            "tree_rebuilds": odo.map.rebuilds,
        },
    }
    if odo.state is not None and not odo.lidar_only:
        report["final_state"] = {
            "gyro_bias": odo.state.bg.tolist(),
            "accel_bias": odo.state.ba.tolist(),
            "gravity": odo.state.g.tolist(),
            "velocity": odo.state.v.tolist(),
        }
    return OdometryResult(
        trajectory=traj,
        map_points=map_pts,
        map_intensity=map_int,
        report=report,
        interrupted=interrupted,
        lidar_only=odo.lidar_only,
        warnings=warnings,
    )


def _init_report(odo: LioOdometry, recording: Any) -> dict:
    units = getattr(recording, "imu_units", None) if recording is not None else None
    if odo.init is None:
        return {"imu_units": units, "lidar_only": True, "gravity_aligned": False}
    out = odo.init.to_report()
    out["imu_units"] = units
    out["gravity_aligned"] = True
    return out


def _timing_summary(per_scan: list[tuple[float, ...]]) -> dict:
    if not per_scan:
        return {k: {"median": None, "p95": None} for k in STAGES}
    arr = np.asarray(per_scan)
    return {
        k: {"median": float(np.median(arr[:, i])), "p95": float(np.percentile(arr[:, i], 95))}
        for i, k in enumerate(STAGES)
    }


def _degeneracy_summary(
    eigs: list[tuple[float, float]], threshold: float, axis: list[float] | None = None
) -> dict:
    """λmin(HᵀH) per scan, summarised; the per-point translation one is scale-free.

    ``axis`` (LioOdometry.degenerate_axis) is the world direction the degenerate scans could
    not fix, a corridor's axis: a count alone does not say where to expect drift.
    """
    arr = np.asarray(eigs, dtype=float).reshape(-1, 2)
    out: dict[str, Any] = {"threshold": threshold}
    for i, key in enumerate(("min_eig_hth", "min_eig_pos_per_point")):
        v = arr[:, i][np.isfinite(arr[:, i])]
        out[key] = (
            {"min": float(v.min()), "p5": float(np.percentile(v, 5)), "median": float(np.median(v))}
            if len(v)
            else None
        )
    v = arr[:, 1]
    out["degenerate_scans"] = int(np.sum(np.isfinite(v) & (v < threshold)))
    if axis is not None and out["degenerate_scans"]:
        out["degenerate_axis_world"] = [round(float(c), 4) for c in axis]
    return out


def default_out_dir(input_path: str | os.PathLike[str]) -> Path:
    """``<input stem>.luojia/`` beside the input."""
    p = Path(input_path)
    stem = p.name if p.is_dir() else p.stem
    return p.parent / f"{stem}.luojia"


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
) -> MapResult:
    """Map a recording into ``out_dir`` (default ``<stem>.luojia/``); see the module doc.

    Unless ``config.occupancy.enabled`` is off (or a ``grid_builder`` is given), every
    deskewed scan is also ray-cast into an occupancy grid, written as ``occupancy.bt``, and
    the exploration figures go into ``report.json["exploration"]``.
    """
    from luojia_map.io import open_recording

    cfg = config or MapConfig()
    out = Path(out_dir) if out_dir is not None else default_out_dir(input_path)
    occupancy = _occupancy_builder(cfg) if grid_builder is None else None
    t_start = time.perf_counter()
    with OutputDir(out, OUTPUT_NAMES, force=force) as od:
        with open_recording(
            input_path, lidar_topic=lidar_topic, imu_topic=imu_topic, imu_units=cfg.imu.units
        ) as rec:
            background = (
                BackgroundBuilder(occupancy, cfg.occupancy.queue_depth)
                if occupancy is not None
                else None
            )
            try:
                res = run_odometry(
                    rec,
                    cfg,
                    no_imu=no_imu,
                    max_scans=max_scans,
                    grid_builder=grid_builder or background,
                    progress=progress,
                    keep_partial_on_interrupt=True,
                )
            finally:
                if background is not None:
                    # A few queued scans still land. The reading is over (finished, or
                    # stopped by a first Ctrl-C), so a press now is dropped, as while saving.
                    with signals_deferred(redeliver=False):
                        background.close()
            info = {
                "path": str(Path(input_path)),
                "container": getattr(rec, "container", None),
                "lidar_topic": rec.lidar_topic,
                "imu_topic": None if no_imu else rec.imu_topic,
            }
        if res.report["scans"] == 0:
            if res.interrupted:  # nothing to save: keep whatever the folder held before
                raise Interrupted("interrupted before the first scan; nothing written")
            raise RecordingError(f"{input_path}: no LiDAR scan could be processed")
        report = dict(res.report)
        report["input"] = info
        report["wall_s"] = time.perf_counter() - t_start  # whole run, reading included
        w = report["wall_s"]
        report["scans_per_s"] = report["scans"] / w if w > 0 else 0.0
        report["realtime_factor"] = report["duration_s"] / w if w > 0 else 0.0
        if occupancy is not None:
            report["exploration"] = occupancy.report(report["duration_s"], w)
            if background is not None:
                # what the grid really added: the estimator's time blocked on its thread
                waited = background.waited_s
                report["exploration"]["occupancy_wait_s"] = waited
                report["exploration"]["occupancy_added_share"] = (
                    waited / (w - waited) if w > waited else float("nan")
                )
        # The first Ctrl-C asked for these files, and a run that got this far is complete:
        # a press while saving is dropped rather than leave a half-written set.
        with signals_deferred(redeliver=False):
            paths = _write_outputs(od, res, report, cfg, occupancy)
    if res.interrupted:
        raise Interrupted(
            f"interrupted after {report['scans']} scans; partial outputs written to {out}"
        )
    return MapResult(out_dir=out, paths=paths, report=report, trajectory=res.trajectory)


class BackgroundBuilder:
    """Feeds a grid builder from a worker thread, so ray casting overlaps the estimator.

    The compiled ray caster releases the GIL (numpy does inside its array loops), so on two
    cores the occupancy update of scan k runs while scan k+1 is registered. A bounded queue
    keeps at most ``depth`` scans waiting (memory stays flat); an error in the worker is
    raised again at :meth:`close`. ``waited_s`` is the time the estimator's thread spent
    blocked on the grid (a full queue, the final drain): what the grid added to the run.
    """

    def __init__(self, builder: GridBuilder, depth: int) -> None:
        import queue
        import threading

        self.builder = builder
        self._queue: queue.Queue = queue.Queue(maxsize=depth)
        self._error: BaseException | None = None
        self.waited_s = 0.0
        self._thread = threading.Thread(target=self._work, name="occupancy", daemon=True)
        self._thread.start()

    def _work(self) -> None:
        while True:
            item = self._queue.get()
            if item is None:
                return
            if self._error is None:
                try:
                    self.builder.insert_scan(*item)
                except BaseException as exc:  # kept for close(): a thread cannot raise
                    self._error = exc

    def insert_scan(self, origin_world: np.ndarray, points_world: np.ndarray) -> None:
        if self._error is not None:
            raise self._error
        t = time.perf_counter()
        self._queue.put((origin_world, points_world))
        self.waited_s += time.perf_counter() - t

    def close(self) -> None:
        """Wait for the queued scans; re-raise the worker's error, if any."""
        if self._thread.is_alive():
            t = time.perf_counter()
            self._queue.put(None)
            self._thread.join()
            self.waited_s += time.perf_counter() - t
        if self._error is not None:
            raise self._error


def _occupancy_builder(cfg: MapConfig) -> Any:
    if not cfg.occupancy.enabled:
        return None
    from luojia_map.grid import TimedOccupancy

    c = cfg.occupancy
    return TimedOccupancy(
        c.resolution, prob_hit=c.prob_hit, prob_miss=c.prob_miss, max_range=c.max_range
    )


def _write_outputs(
    od: OutputDir, res: OdometryResult, report: dict, cfg: MapConfig, occupancy: Any
) -> dict[str, Path]:
    """Write every output under a staged name, then rename the whole set into place.

    A failure part-way (a full disk) leaves the folder's earlier set untouched and is
    reported as an :class:`OutputError` naming the file.
    """
    from luojia_map.export import clouds

    grid = occupancy.grid if occupancy is not None and occupancy.grid.num_known > 0 else None
    writers: dict[str, Callable[[Path], object]] = {
        "trajectory.tum": lambda p: write_text_atomic(p, format_tum(res.trajectory)),
        "map.ply": lambda p: clouds.write_ply(
            p, res.map_points, res.map_intensity, allow_empty=True
        ),
        "config.toml": lambda p: write_text_atomic(p, cfg.to_toml()),
    }
    if grid is not None:
        from luojia_map.grid import write_bt

        writers["occupancy.bt"] = lambda p: write_bt(grid, p)
    if cfg.output.overview:
        from luojia_map.figures import write_overview

        writers["overview.png"] = lambda p: write_overview(
            p, res.map_points, res.trajectory.positions, grid=grid
        )
    writers["report.json"] = lambda p: write_json_atomic(p, report)
    for name, write in writers.items():
        try:
            write(od.staged(name))
        except OSError as exc:
            raise OutputError(f"cannot write {od.file(name)}: {exc.strerror or exc}") from None
    od.commit()
    return {name: od.file(name) for name in writers}
