"""The odometry methods ``luojia eval`` compares, behind one small interface.

Every method reads the recording through our own reader (``luojia_map.io.open_recording``)
with the same scan filter, so all see the same points with the same per-point times (the
peers' own bag readers cannot read Livox CustomMsg anyway; peers.md). Every method returns
IMU **body** poses in its own odometry world frame, stamped at the time the pose belongs to,
because the ground truth is the body pose: LiDAR-only peers' LiDAR-frame poses are conjugated
with the LiDAR↔IMU extrinsic (scoring the wrong frame costs ~3 cm on aggressive flight).

Each run is timed here, identically for all methods: wall time from opening the recording to
the last pose, scans/s, the realtime factor (recording duration / wall time, > 1 is faster
than the sensor) and peak memory (the process's own VmHWM, meaningful because the runner
executes each method in a fresh process).
"""

from __future__ import annotations

import importlib
import importlib.util
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from luojia_map.errors import InputError
from luojia_map.evaluation.manifest import Sequence
from luojia_map.geometry import invert_pose, make_pose, matrix_to_quat, quat_to_matrix
from luojia_map.types import ImuSample, LidarScan, Trajectory

Progress = Callable[[int, int], None]

#: Peers skip scans with fewer points (a registration on a handful of points is noise).
MIN_SCAN_POINTS = 10


@dataclass
class MethodResult:
    """A method's trajectory (IMU body frame) and its run statistics."""

    trajectory: Trajectory
    stats: dict[str, Any] = field(default_factory=dict)


def process_memory_mb(field: str = "VmHWM") -> float:
    """A memory figure of this process from /proc/self/status, in MiB; NaN where absent.

    ``VmHWM`` is the peak resident set (the method's own, as each cell is a fresh process),
    ``VmRSS`` the current one.
    """
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith(f"{field}:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return float("nan")


def peak_memory_mb() -> float:
    """This process's own peak resident memory (VmHWM), in MiB."""
    return process_memory_mb("VmHWM")


class Method:
    """Base class: subclasses implement :meth:`_run`; :meth:`run` adds uniform timing."""

    name: str = ""
    #: Python modules the method needs; it is "available" when all import.
    requires: tuple[str, ...] = ()
    #: One line on how it is fed and configured, written into results.md for transparency.
    setup: str = ""

    @classmethod
    def available(cls) -> tuple[bool, str]:
        """Whether the method can run here, and why not."""
        for mod in cls.requires:
            if importlib.util.find_spec(mod) is None:
                return False, f"{cls.name} needs the Python package {mod!r} (pip install it)"
        return True, ""

    def run(self, sequence: Sequence, progress: Progress | None = None) -> MethodResult:
        """Run on ``sequence`` and return the body trajectory with timing statistics."""
        t_start = time.perf_counter()
        traj, scans, duration = self._run(sequence, progress)
        wall = time.perf_counter() - t_start
        if len(traj) == 0:
            raise InputError(f"{self.name} produced no poses on {sequence.name}")
        stats = {
            "scans": int(scans),
            "wall_s": wall,
            "scans_per_s": scans / wall if wall > 0 else float("nan"),
            "duration_s": duration,
            "realtime_factor": duration / wall if wall > 0 and duration > 0 else float("nan"),
            "peak_memory_mb": peak_memory_mb(),
        }
        stats.update(traj.meta.get("stats", {}))
        return MethodResult(traj, stats)

    def _run(
        self, sequence: Sequence, progress: Progress | None
    ) -> tuple[Trajectory, int, float]:  # pragma: no cover - interface
        raise NotImplementedError


def open_sequence(
    sequence: Sequence, scan_filter: Any = "default", imu_units: str | None = None
) -> Any:
    """Open a sequence's recording with the shared scan filter (same points for every peer)."""
    from luojia_map.io import ScanFilter, open_recording

    if scan_filter == "default":
        scan_filter = ScanFilter()
    return open_recording(
        sequence.path,
        lidar_topic=sequence.lidar_topic,
        imu_topic=sequence.imu_topic,
        imu_units=imu_units or sequence.imu_units,
        scan_filter=scan_filter,
    )


def _scans_of(rec: Any, sequence: Sequence) -> Iterator[LidarScan]:
    n = 0
    for msg in rec.messages():
        if isinstance(msg, LidarScan):
            yield msg
            n += 1
            if sequence.max_scans is not None and n >= sequence.max_scans:
                return


def lidar_to_body(sequence: Sequence) -> np.ndarray:
    """T_IL, the 4×4 LiDAR→IMU transform: p_I = R_LI·p_L + t_LI."""
    return make_pose(
        quat_to_matrix(np.asarray(sequence.extrinsic_q_li, float)),
        np.asarray(sequence.extrinsic_t_li, float),
    )


def lidar_poses_to_body(
    stamps: np.ndarray, T_lidar: np.ndarray, sequence: Sequence, method: str
) -> Trajectory:
    """Body poses from LiDAR odometry poses: T_{I0,Ik} = T_IL · T_{L0,Lk} · T_IL⁻¹.

    The left factor only re-expresses the world (the first LiDAR frame) in the first body
    frame, which the SE(3) alignment would absorb; the right factor is what matters: it moves
    the tracked point from the LiDAR's optical centre to the IMU, where the ground truth is.
    """
    T_IL = lidar_to_body(sequence)
    T_body = T_IL @ np.asarray(T_lidar, float) @ invert_pose(T_IL)
    return Trajectory(
        np.asarray(stamps, float),
        T_body[:, :3, 3].copy(),
        matrix_to_quat(T_body[:, :3, :3]),
        {"method": method, "frame": "imu"},
    )


class LuojiaMethod(Method):
    """Our IESKF LiDAR-inertial odometry (``luojia_map.pipeline.run_odometry``)."""

    name = "luojia"
    no_imu = False
    requires = ("luojia_map.pipeline",)
    setup = "IESKF LiDAR-inertial, MapConfig defaults + the sequence's overrides"

    def _run(self, sequence: Sequence, progress: Progress | None) -> tuple[Trajectory, int, float]:
        from luojia_map.config import MapConfig
        from luojia_map.pipeline import run_odometry

        # The manifest's extrinsic first (the same one the peers' poses are converted with),
        # then the sequence's own config overrides on top.
        T_IL = lidar_to_body(sequence)
        config = MapConfig().with_overrides(
            {"imu": {"extrinsic_t": T_IL[:3, 3].tolist(), "extrinsic_R": T_IL[:3, :3].tolist()}}
        )
        if sequence.config:
            config = config.with_overrides(sequence.config)
        kwargs: dict[str, Any] = {"no_imu": self.no_imu}
        if sequence.max_scans is not None:
            kwargs["max_scans"] = sequence.max_scans
        if progress is not None:
            kwargs["progress"] = lambda done, total, info=None: progress(done, total)
        # luojia filters its own points (config.preprocess); the manifest's IMU units win
        # over the config's "auto".
        units = sequence.imu_units if sequence.imu_units != "auto" else config.imu.units
        with open_sequence(sequence, scan_filter=None, imu_units=units) as rec:
            duration = float(rec.duration_s or 0.0)
            result = run_odometry(rec, config, **kwargs)
        traj = result.trajectory
        traj.meta.setdefault("method", self.name)
        return traj, len(traj), duration


class LuojiaLidarOnlyMethod(LuojiaMethod):
    """The same estimator with the IMU switched off: the ablation that shows what it buys."""

    name = "luojia-lo"
    no_imu = True
    setup = "the same estimator with the IMU off (constant-velocity prediction)"


class IcpPeerMethod(Method):
    """A LiDAR-only ICP peer fed scan by scan through its Python API (KISS-ICP and kin).

    One loop serves every such peer: our reader with the shared scan filter, scans of fewer
    than MIN_SCAN_POINTS skipped, ``register_frame(points, times)`` then ``last_pose`` (the LiDAR
    pose in the peer's odometry world), converted to body poses at the end. Subclasses say
    how to build the odometry (:meth:`_odometry`), which per-point times it wants
    (:meth:`_scan_times`) and which instant its pose belongs to (:meth:`_stamp`).
    """

    voxel_size = 0.4
    max_range = 40.0
    min_range = 0.3

    def _configure(self, cfg: Any) -> Any:
        """The settings every ICP peer shares (its config loaded with ``load_config(None)``)."""
        cfg.data.max_range = self.max_range
        cfg.data.min_range = self.min_range
        cfg.data.deskew = True
        cfg.mapping.voxel_size = self.voxel_size
        return cfg

    def _odometry(self) -> Any:  # pragma: no cover - interface
        """A fresh odometry object with ``register_frame`` and ``last_pose``."""
        raise NotImplementedError

    def _scan_times(self, offsets: np.ndarray) -> np.ndarray:
        """The per-point times the peer's deskewing expects (default: our offsets, seconds)."""
        return offsets

    def _stamp(self, scan: LidarScan, offsets: np.ndarray) -> float:
        """The time the pose after ``scan`` belongs to (default: the scan's end)."""
        return scan.t_end

    def _final_poses(self, odom: Any, poses: list[np.ndarray]) -> list[np.ndarray]:
        """Every scan's pose once the run is over (default: each one as it was registered;
        a SLAM peer gives them after its last optimisation)."""
        return poses

    def _run(self, sequence: Sequence, progress: Progress | None) -> tuple[Trajectory, int, float]:
        odom = self._odometry()
        stamps: list[float] = []
        poses: list[np.ndarray] = []
        with open_sequence(sequence) as rec:
            duration = float(rec.duration_s or 0.0)
            total = int(rec.num_scans or 0)
            for scan in _scans_of(rec, sequence):
                if scan.num_points < MIN_SCAN_POINTS:
                    continue
                off = scan.offsets.astype(np.float64)
                odom.register_frame(scan.points.astype(np.float64), self._scan_times(off))
                stamps.append(self._stamp(scan, off))
                poses.append(np.asarray(odom.last_pose, float).copy())
                if progress is not None:
                    progress(len(stamps), total)
        if not poses:
            raise InputError(f"{self.name}: no usable scans in {sequence.path}")
        poses = self._final_poses(odom, poses)
        traj = lidar_poses_to_body(np.array(stamps), np.stack(poses), sequence, self.name)
        return traj, len(stamps), duration


class KissIcpMethod(IcpPeerMethod):
    """KISS-ICP (Vizzo et al., RA-L 2023) through its Python API.

    Settings per peers.md / anchors §C.1: max_range 40 m and min_range 0.3 m for rooms, the
    voxel size set explicitly (load_config would freeze it to max_range/100 = 1 m), deskewing
    on with our per-point offsets. Its pose belongs to the scan END (it deskews to the last
    point), so it is stamped with the scan's end time. One registration thread, so the figures
    are reproducible and parallel cells do not oversubscribe the cores.
    """

    name = "kiss-icp"
    requires = ("kiss_icp",)
    setup = "Python API, voxel 0.4 m, range 0.3-40 m, deskew on, 1 thread, pose at scan end"
    voxel_size = 0.4
    threads = 1

    def _odometry(self) -> Any:
        from kiss_icp.config import load_config
        from kiss_icp.kiss_icp import KissICP

        cfg = self._configure(load_config(None))
        cfg.registration.max_num_threads = self.threads
        return KissICP(cfg)


class GenzIcpMethod(IcpPeerMethod):
    """GenZ-ICP (Lee et al., RA-L 2024) through its Python API, indoor preset.

    Its deskewing expects per-scan times normalised to [0, 1] and expresses the scan at
    mid-scan (0.5); fed raw times it fails silently (peers.md), so times are normalised here
    and the pose is stamped at the scan's middle.
    """

    name = "genz-icp"
    requires = ("genz_icp",)
    setup = "Python API, voxel 0.3 m, range 0.3-40 m, deskew on [0,1] times, pose at mid-scan"
    voxel_size = 0.3

    def _odometry(self) -> Any:
        from genz_icp.config import load_config
        from genz_icp.genz_icp import GenZICP

        return GenZICP(self._configure(load_config(None)))

    def _scan_times(self, offsets: np.ndarray) -> np.ndarray:
        lo, hi = float(offsets.min()), float(offsets.max())
        return (offsets - lo) / (hi - lo) if hi > lo else np.full_like(offsets, 0.5)

    def _stamp(self, scan: LidarScan, offsets: np.ndarray) -> float:
        return scan.t0 + 0.5 * (float(offsets.min()) + float(offsets.max()))


class KissSlamMethod(IcpPeerMethod):
    """KISS-SLAM (Guadagnino et al., 2025): KISS-ICP with local maps, MapClosures' place
    recognition and a pose graph, through its Python API (``kiss_slam.slam.KissSLAM``).

    The odometry is set as for KISS-ICP (range 0.3-40 m, voxel 0.4 m, deskew on, 1 thread);
    its own defaults otherwise, except the local maps: a new one every 25 m of travel, not 100
    m, so flights of a few hundred metres give the loop closer places to match. Fed scan by
    scan like the ICP peers, then finished as its own pipeline finishes a run (the last local
    map closed, a fine-grained optimisation over every scan), whose per-scan poses are
    scored. It needs numpy < 2.3 (map-closures pins it): install it in a venv of its own.
    """

    name = "kiss-slam"
    requires = ("kiss_slam",)
    setup = (
        "Python API, KISS-ICP odometry as kiss-icp (voxel 0.4 m, range 0.3-40 m, deskew, "
        "1 thread), local maps every 25 m, final fine-grained optimisation, pose at scan end"
    )
    voxel_size = 0.4
    threads = 1
    splitting_distance = 25.0

    def _odometry(self) -> Any:
        from kiss_slam.config import load_config
        from kiss_slam.slam import KissSLAM

        cfg = load_config(None)
        odo = cfg.odometry
        odo.preprocessing.max_range = self.max_range
        odo.preprocessing.min_range = self.min_range
        odo.preprocessing.deskew = True
        odo.mapping.voxel_size = self.voxel_size
        odo.registration.max_num_threads = self.threads
        cfg.local_mapper.splitting_distance = self.splitting_distance
        return _KissSlamFeed(KissSLAM(cfg))

    def _final_poses(self, odom: Any, poses: list[np.ndarray]) -> list[np.ndarray]:
        slam = odom.slam
        slam.generate_new_node()
        slam.local_map_graph.erase_last_local_map()
        final, _ = slam.fine_grained_optimization()
        if len(final) != len(poses):
            raise InputError(f"kiss-slam gave {len(final)} poses for {len(poses)} scans")
        return [np.asarray(T, float) for T in final]


class _KissSlamFeed:
    """KISS-SLAM behind the ICP peers' interface (``register_frame``, ``last_pose``)."""

    def __init__(self, slam: Any) -> None:
        self.slam = slam

    def register_frame(self, points: np.ndarray, times: np.ndarray) -> None:
        self.slam.process_scan(points, times)

    @property
    def last_pose(self) -> np.ndarray:
        """The latest pose in the run's world (the odometry restarts at each local map)."""
        node = self.slam.local_map_graph.last_local_map
        return np.asarray(node.keypose @ self.slam.odometry.last_pose, float)


class RkoLioMethod(Method):
    """RKO-LIO (Malladi et al., RA-L 2026) through its Python API (``rko_lio.lio.LIO``).

    Base frame = our IMU frame (imu2base identity, lidar2base = T_IL), so its poses are body
    poses already. Accelerations go in m/s² (our reader converts the MID-360's g). Voxel
    0.5 m, range 0.3-40 m and the initialisation phase, as peers.md found to work in rooms.
    A scan is registered only once IMU data past its end time has been added, as its own
    sequencer does.
    """

    name = "rko-lio"
    requires = ("rko_lio",)
    setup = "Python API, voxel 0.5 m, range 0.3-40 m, init phase, base = IMU, m/s² accel"
    voxel_size = 0.5
    min_range = 0.3
    max_range = 40.0

    def _run(self, sequence: Sequence, progress: Progress | None) -> tuple[Trajectory, int, float]:
        from rko_lio.config import LIOConfig
        from rko_lio.lio import LIO

        cfg = LIOConfig(
            voxel_size=self.voxel_size,
            min_range=self.min_range,
            max_range=self.max_range,
            initialization_phase=True,
        )
        lio = LIO(cfg)
        T_IL = lidar_to_body(sequence)
        eye = np.eye(4)
        pending: list[LidarScan] = []
        registered = 0
        last_imu = -np.inf

        def register(scan: LidarScan) -> None:
            nonlocal registered
            ns = np.round((scan.t0 + scan.offsets.astype(np.float64)) * 1e9).astype(np.int64)
            lio.register_scan(
                scan.points.astype(np.float64),
                ns,
                extrinsic_lidar2base=T_IL,
                start_time_ns=round(scan.t0 * 1e9),
                end_time_ns=int(ns.max()),
            )
            registered += 1

        with open_sequence(sequence) as rec:
            if rec.imu_topic is None:
                raise InputError(f"rko-lio needs an IMU topic; {sequence.path} has none")
            duration = float(rec.duration_s or 0.0)
            total = int(rec.num_scans or 0)
            n_scans = 0
            for msg in rec.messages():
                if isinstance(msg, ImuSample):
                    lio.add_imu_measurement(
                        msg.accel, msg.gyro, round(msg.t * 1e9), extrinsic_imu2base=eye
                    )
                    last_imu = msg.t
                    while pending and pending[0].t_end <= last_imu:
                        register(pending.pop(0))
                        if progress is not None:
                            progress(registered, total)
                elif msg.num_points >= MIN_SCAN_POINTS:
                    if sequence.max_scans is not None and n_scans >= sequence.max_scans:
                        break
                    pending.append(msg)
                    n_scans += 1
        stamps_ns, poses = lio.poses_with_timestamps()
        poses = np.asarray(poses, float).reshape(-1, 7)
        if len(poses) == 0:
            raise InputError(f"rko-lio produced no poses on {sequence.name}")
        traj = Trajectory(
            np.asarray(stamps_ns, float) * 1e-9,
            poses[:, :3].copy(),
            poses[:, 3:7] / np.linalg.norm(poses[:, 3:7], axis=1, keepdims=True),
            {"method": self.name, "frame": "imu"},
        )
        return traj, registered, duration


METHODS: dict[str, type[Method]] = {
    m.name: m
    for m in (
        LuojiaMethod,
        LuojiaLidarOnlyMethod,
        KissIcpMethod,
        GenzIcpMethod,
        RkoLioMethod,
        KissSlamMethod,
    )
}
DEFAULT_METHODS = ("luojia", "luojia-lo", "kiss-icp")


def resolve_method(spec: str) -> Method:
    """A method by registry name, or ``package.module:Class`` for plug-ins (and test doubles)."""
    if spec in METHODS:
        return METHODS[spec]()
    if ":" in spec:
        mod_name, _, attr = spec.partition(":")
        try:
            obj = getattr(importlib.import_module(mod_name), attr)
        except (ImportError, AttributeError) as exc:
            raise InputError(f"cannot load method {spec!r}: {exc}") from None
        return obj() if isinstance(obj, type) else obj
    raise InputError(f"unknown method {spec!r} (known: {', '.join(METHODS)})")


def method_label(spec: str) -> str:
    """The name a method shows in tables: its registry name or the plug-in's ``name``."""
    if spec in METHODS or ":" not in spec:
        return spec
    try:
        return str(resolve_method(spec).name or spec)
    except InputError:
        return spec


def setup_of(spec: str) -> str:
    """How a method is fed and configured, for results.md (a plug-in by its spec)."""
    return METHODS[spec].setup if spec in METHODS else f"plug-in {spec}"


def check_available(specs: list[str]) -> None:
    """Raise InputError early, before any work, if a requested method cannot run here."""
    for spec in specs:
        if spec in METHODS:
            ok, why = METHODS[spec].available()
            if not ok:
                raise InputError(why)
        else:
            resolve_method(spec)
