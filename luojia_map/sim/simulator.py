"""The MID-360 flight simulator: scans with motion distortion, a 200 Hz IMU, exact ground truth.

Time is kept relative to the start of the recording inside (float64 seconds, or integer ns
for stamps), and the epoch (1.7e9 s, so stamps look like a real bag's) is added only on
output. Scan starts and IMU stamps lie on an integer-nanosecond grid, so a bag (which stores
ns) keeps exactly the times the simulator used; per-point offsets are cast on a 5 µs grid
and stored as float32, which is within 4 ns of it.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import open3d as o3d

from luojia_map.errors import InputError
from luojia_map.geometry import matrix_to_quat
from luojia_map.sensors import (
    MID360_IMU_RATE,
    MID360_MAX_RANGE,
    MID360_MIN_RANGE,
    MID360_R_LI,
    MID360_T_LI,
)
from luojia_map.sim.effects import occlude_by_people, stray_returns
from luojia_map.sim.mid360 import Mid360Pattern
from luojia_map.sim.people import People, people_for
from luojia_map.sim.scenes import SCENES, Scene, get_scene
from luojia_map.sim.trajectory import PROFILES, Flight, State
from luojia_map.types import STANDARD_GRAVITY, ImuSample, LidarScan, Trajectory, format_tum

#: Gravity in the world frame (z up).
GRAVITY = np.array([0.0, 0.0, -STANDARD_GRAVITY])

#: Livox tag of a simulated noise return: spatial-confidence bits 0-1 = 01, "high-confidence
#: noise" in the livox_ros_driver2 point format (what ScanFilter(drop_noise_tags) removes).
NOISE_TAG = 0x01

Progress = Callable[[int, int, dict[str, Any]], None]


_IMU_CHUNK = 8192  # IMU samples whose flight state is evaluated at once


@dataclass(frozen=True)
class SimOptions:
    """Sensor-model switches; the defaults are a realistic MID-360 with its built-in IMU.

    Tests turn the noise off (``SimOptions.noise_free()``) to check the kinematics exactly.
    """

    imu_noise: bool = True
    imu_bias: bool = True
    gyro_noise: float = 0.002  # rad/s, white noise std per 200 Hz sample
    accel_noise: float = 0.02  # m/s², white noise std per sample
    gyro_bias_range: tuple[float, float] = (0.002, 0.005)  # rad/s per axis, random sign
    accel_bias_range: tuple[float, float] = (0.02, 0.05)  # m/s² per axis, random sign
    range_noise: float = 0.02  # m, std along the beam
    dropout: float = 0.01  # probability a return is lost at random
    grazing_dropout: float = 0.5  # extra loss probability where |cos(incidence)| < 0.08
    # Lost returns as (0, 0, 0) points, as the driver sends them. Off in memory, so callers
    # need not filter; simulate_to_file turns it on, and the readers drop the zeros again.
    emit_missing: bool = False
    # Fraction of returns replaced by spurious near-range "dust" returns tagged NOISE_TAG
    # (off by default: the geometry tests and estimators get clean returns).
    noise_rate: float = 0.0
    # Fraction of returns whose range is off by up to ``stray_range`` either way, untagged:
    # the mixed-pixel returns of edges and the dust a real MID-360 reports as surface
    # (sim/effects.py; off by default, the survey tests turn it on: 0.001 is realistic).
    stray_rate: float = 0.0
    stray_range: float = 0.5  # m
    # People walking through the scene (sim/people.py); 0 = a static site.
    people: int = 0
    rest: float = 2.0  # seconds at rest before the flight starts
    epoch: float = 1.7e9  # recording start time (s), integer so stamps stay on the ns grid
    imu_rate: float = MID360_IMU_RATE

    @staticmethod
    def noise_free(**overrides: object) -> SimOptions:
        """No IMU noise or bias, no range noise, no dropouts: the pure geometry."""
        base = SimOptions(
            imu_noise=False, imu_bias=False, range_noise=0.0, dropout=0.0, grazing_dropout=0.0
        )
        return replace(base, **overrides)  # type: ignore[arg-type]  # replace() checks the names


@dataclass
class Simulation:
    """A simulated MID-360 flight; scans are ray cast lazily when :meth:`messages` runs."""

    scene: Scene
    flight: Flight
    duration: float
    seed: int
    options: SimOptions
    pattern: Mid360Pattern = field(default_factory=Mid360Pattern)
    t_LI: np.ndarray = field(default_factory=lambda: MID360_T_LI.copy())  # noqa: N815
    R_LI: np.ndarray = field(default_factory=lambda: MID360_R_LI.copy())
    frame_id: str = "livox_frame"
    people: People | None = None  # walkers in the scene (SimOptions.people), None: static

    def __post_init__(self) -> None:
        opt = self.options
        rng = np.random.default_rng([self.seed, 3])
        if opt.imu_bias:
            lo, hi = opt.gyro_bias_range
            self.gyro_bias = rng.uniform(lo, hi, 3) * rng.choice([-1.0, 1.0], 3)
            lo, hi = opt.accel_bias_range
            self.accel_bias = rng.uniform(lo, hi, 3) * rng.choice([-1.0, 1.0], 3)
        else:
            self.gyro_bias = np.zeros(3)
            self.accel_bias = np.zeros(3)
        self._frame_ns = round(1e9 / self.pattern.frame_rate)
        self._imu_ns = round(1e9 / opt.imu_rate)
        self._duration_ns = round(self.duration * 1e9)
        self.num_scans = self._duration_ns // self._frame_ns
        # IMU samples cover [0, duration], so the last scan is bracketed by IMU on both sides
        self.num_imu = self._duration_ns // self._imu_ns + 1
        self._imu_cache: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None

    # -- time ----------------------------------------------------------------------------

    @property
    def epoch(self) -> float:
        return self.options.epoch

    @property
    def profile(self) -> str:
        return self.flight.profile

    def scan_start_ns(self) -> np.ndarray:
        """Scan start times (ns after the recording start)."""
        return np.arange(self.num_scans, dtype=np.int64) * self._frame_ns

    def scan_end_ns(self) -> np.ndarray:
        """Scan end times = start + last point's offset (ns after the recording start)."""
        last = (self.pattern.points_per_frame - 1) * self.pattern.point_period_ns
        return self.scan_start_ns() + last

    def imu_ns(self) -> np.ndarray:
        return np.arange(self.num_imu, dtype=np.int64) * self._imu_ns

    def gt_ns(self) -> np.ndarray:
        """GT file stamps (ns after the recording start): every IMU stamp and scan end."""
        return np.union1d(self.imu_ns(), self.scan_end_ns())

    def gt_stamps(self) -> np.ndarray:
        """Absolute stamps of the GT file, sorted."""
        return self.epoch + self.gt_ns() * 1e-9

    # -- truth ---------------------------------------------------------------------------

    def state(self, stamps: np.ndarray) -> State:
        """Full kinematic state (world frame) at absolute ``stamps``."""
        return self.flight.state(np.asarray(stamps, dtype=float) - self.epoch)

    def ground_truth(self, stamps: np.ndarray | None = None) -> Trajectory:
        """IMU body pose in the world frame (first pose = identity) at absolute ``stamps``.

        Without ``stamps``: at every IMU stamp and every scan end, as in the ``.gt.tum`` file.
        """
        stamps = self.gt_stamps() if stamps is None else np.atleast_1d(np.asarray(stamps, float))
        R, p = self.flight.pose(stamps - self.epoch)
        return Trajectory(
            stamps=stamps.copy(),
            positions=p,
            quaternions=matrix_to_quat(R),
            meta={
                "source": "luojia_map.sim",
                "scene": self.scene.name,
                "profile": self.profile,
                "frame": "world (z up, first pose = identity)",
                "body": "imu",
            },
        )

    # -- IMU -----------------------------------------------------------------------------

    def imu_arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """All IMU samples: absolute stamps (n,), gyro (n,3) rad/s, accel (n,3) m/s².

        Specific force f = Rᵀ(a − g) with g = (0, 0, −9.80665), gyro = body angular rate,
        each plus the constant bias and white noise.
        """
        if self._imu_cache is None:
            opt = self.options
            tau = self.imu_ns() * 1e-9
            gyro = np.empty((len(tau), 3))
            accel = np.empty((len(tau), 3))
            # In chunks: the flight state of a 10-minute flight at once (rotations,
            # derivatives) would cost ~65 MB of temporaries for 7 MB of samples.
            for lo in range(0, len(tau), _IMU_CHUNK):
                sl = slice(lo, lo + _IMU_CHUNK)
                st = self.flight.state(tau[sl])
                gyro[sl] = st.omega + self.gyro_bias
                accel[sl] = np.einsum("nji,nj->ni", st.R, st.a - GRAVITY) + self.accel_bias
            if opt.imu_noise:
                rng = np.random.default_rng([self.seed, 2])
                gyro = gyro + rng.normal(0.0, opt.gyro_noise, gyro.shape)
                accel = accel + rng.normal(0.0, opt.accel_noise, accel.shape)
            self._imu_cache = (self.epoch + tau, gyro, accel)
        return self._imu_cache

    # -- LiDAR ---------------------------------------------------------------------------

    def scan(self, k: int, pose_time: float | None = None) -> LidarScan:
        """Ray cast scan ``k``: every beam from the LiDAR pose at its own firing time.

        ``pose_time`` (absolute) casts the whole frame from that single pose instead (no
        motion distortion): the reference an undistortion test compares against.
        """
        if not 0 <= k < self.num_scans:
            raise IndexError(f"scan {k} outside 0..{self.num_scans - 1}")
        opt = self.options
        pat = self.pattern
        t0_ns = k * self._frame_ns
        offsets = pat.frame_offsets()
        tau = t0_ns * 1e-9 + offsets
        if pose_time is not None:
            tau = np.full_like(tau, pose_time - self.epoch)
        d_L, line = pat.directions(k)
        R, p = self.flight.pose(tau)
        origin = p + R @ self.t_LI
        d_W = np.einsum("nij,nj->ni", R, d_L @ self.R_LI.T)

        rays = np.ascontiguousarray(np.hstack([origin, d_W]), dtype=np.float32)
        # open3d's stubs give Tensor(array) no defaults for its dtype and device arguments
        hit = self.scene.raycaster.cast_rays(o3d.core.Tensor(rays))  # type: ignore[call-overload]
        t_hit = hit["t_hit"].numpy().astype(np.float64)
        prim = hit["primitive_ids"].numpy().astype(np.int64)
        normal = hit["primitive_normals"].numpy().astype(np.float64)
        found = np.isfinite(t_hit)
        prim = np.where(found, prim, 0)
        albedo = self.scene.albedo[prim]
        if self.people is not None:
            t_hit, normal, albedo, found = occlude_by_people(
                self.people, origin, d_W, tau, t_hit, normal, albedo
            )

        rng = np.random.default_rng([self.seed, 1, k])
        n = len(t_hit)
        r = np.where(found, t_hit, 0.0)
        if opt.range_noise > 0:
            r = r + rng.normal(0.0, opt.range_noise, n)
        if opt.stray_rate > 0:
            r = stray_returns(r, found, opt.stray_rate, opt.stray_range, (self.seed, k))
        cos_inc = np.abs(np.einsum("ij,ij->i", d_W, normal))
        p_drop = opt.dropout + opt.grazing_dropout * (cos_inc < 0.08)
        drop = rng.random(n) < p_drop
        drop[-1] = False  # keep the frame's last firing, so the scan end time is the nominal one
        valid = found & (r >= MID360_MIN_RANGE) & (r <= MID360_MAX_RANGE) & ~drop

        refl = 255.0 * albedo * (0.25 + 0.75 * cos_inc)
        refl = np.clip(np.round(refl + rng.normal(0.0, 2.0, n)), 1.0, 255.0)
        tag = np.zeros(n, np.uint8)
        if opt.noise_rate > 0:
            # dust / crosstalk: a weak return short of the surface, flagged as the driver does
            noise = valid & (rng.random(n) < opt.noise_rate)
            noise[-1] = False
            k_noise = int(noise.sum())
            r[noise] = rng.uniform(MID360_MIN_RANGE, np.minimum(t_hit[noise], 3.0), k_noise)
            refl[noise] = rng.integers(1, 20, k_noise)
            tag[noise] = NOISE_TAG
        pts = d_L * r[:, None]
        pts[~valid] = 0.0
        refl[~valid] = 0.0
        scan = LidarScan(
            t0=self.epoch + t0_ns * 1e-9,
            points=pts.astype(np.float32),
            offsets=offsets.astype(np.float32),
            intensity=refl.astype(np.float32),
            tag=tag,
            line=line,
            frame_id=self.frame_id,
        )
        return scan if opt.emit_missing else scan.select(valid)

    # -- stream --------------------------------------------------------------------------

    def messages(self, progress: Progress | None = None) -> Iterator[LidarScan | ImuSample]:
        """Scans and IMU samples merged in time order (scans by their start stamp ``t0``;
        an IMU sample stamped exactly at a scan's start comes first). Re-iterable and
        deterministic. ``progress(done_scans, total_scans, info)`` is called after each scan.
        """
        t_imu, gyro, accel = self.imu_arrays()
        imu_ns = self.imu_ns()
        j = 0
        for k, start_ns in enumerate(self.scan_start_ns()):
            while j < self.num_imu and imu_ns[j] <= start_ns:
                yield ImuSample(t=float(t_imu[j]), gyro=gyro[j].copy(), accel=accel[j].copy())
                j += 1
            scan = self.scan(k)
            yield scan
            if progress is not None:
                progress(k + 1, self.num_scans, {"points": scan.num_points})
        while j < self.num_imu:
            yield ImuSample(t=float(t_imu[j]), gyro=gyro[j].copy(), accel=accel[j].copy())
            j += 1

    def world_scans(self) -> Iterator[tuple[np.ndarray, np.ndarray]]:
        """(LiDAR origin at mid-scan, (N, 3) world points) per non-empty scan, every point
        placed with the true pose at its own time: map builders tested without an estimator."""
        for msg in self.messages():
            if not isinstance(msg, LidarScan) or msg.num_points == 0:
                continue
            R, p = self.flight.pose(msg.t0 + msg.offsets.astype(float) - self.epoch)
            pts = np.einsum("nij,nj->ni", R @ MID360_R_LI, msg.points.astype(float))
            pts += p + R @ MID360_T_LI
            Rm, pm = self.flight.pose(np.array([0.5 * (msg.t0 + msg.t_end)]) - self.epoch)
            yield pm[0] + Rm[0] @ MID360_T_LI, pts

    def info(self) -> dict[str, Any]:
        """What was simulated, with the true biases (for checking an estimator's init)."""
        return {
            "scene": self.scene.name,
            "profile": self.profile,
            "duration_s": self.duration,
            "seed": self.seed,
            "epoch": self.epoch,
            "rest_s": self.options.rest,
            "num_scans": self.num_scans,
            "num_imu": self.num_imu,
            "points_per_scan": self.pattern.points_per_frame,
            "gyro_bias": self.gyro_bias.tolist(),
            "accel_bias": self.accel_bias.tolist(),
            "extrinsic_t_LI": self.t_LI.tolist(),
        }


def _check_args(scene: str, profile: str, duration: float) -> None:
    if scene not in SCENES:
        raise InputError(f"unknown scene {scene!r}; choose one of {', '.join(SCENES)}")
    if profile not in PROFILES:
        raise InputError(f"unknown profile {profile!r}; choose one of {', '.join(PROFILES)}")
    if not np.isfinite(duration) or duration < 0.1:
        raise InputError(f"duration must be at least 0.1 s, got {duration}")


def simulate(
    scene: str,
    profile: str = "gentle",
    duration: float = 30.0,
    seed: int = 0,
    *,
    options: SimOptions | None = None,
) -> Simulation:
    """Set up a simulated MID-360 flight in ``scene`` (cheap; ray casting happens lazily)."""
    _check_args(scene, profile, duration)
    opt = options or SimOptions()
    if opt.epoch != round(opt.epoch):
        raise InputError("SimOptions.epoch must be a whole number of seconds")
    return Simulation(
        scene=get_scene(scene, seed),
        flight=Flight(scene, profile, rest=opt.rest, seed=seed),
        duration=float(duration),
        seed=int(seed),
        options=opt,
        people=people_for(scene, opt.people, int(seed)),
    )


def sidecar_paths(out_path: str | Path) -> dict[str, Path]:
    """The files ``simulate_to_file`` writes: ``lab.bag`` → ``lab.gt.tum``, ``lab.scene.ply``."""
    out = Path(out_path)
    stem = out.parent / out.stem if out.suffix else out
    return {
        "recording": out,
        "ground_truth": Path(f"{stem}.gt.tum"),
        "scene": Path(f"{stem}.scene.ply"),
    }


def check_request(
    scene: str, out_path: str | Path, profile: str, duration: float, force: bool
) -> dict[str, Path]:
    """Validate a ``simulate_to_file`` request before any work: scene, profile, duration,
    container suffix and existing outputs. Returns the output paths."""
    from luojia_map.outputs import refuse_overwrite

    _check_args(scene, profile, duration)
    paths = sidecar_paths(out_path)
    suffix = paths["recording"].suffix.lower()
    if suffix not in (".bag", ".mcap"):
        raise InputError(
            f"{paths['recording']}: unknown recording suffix {suffix or '(none)'!r}; "
            "use .bag (ROS1, CustomMsg) or .mcap (ROS2, PointCloud2)"
        )
    refuse_overwrite(paths.values(), force)
    return paths


def simulate_to_file(
    scene: str,
    out_path: str | Path,
    profile: str = "gentle",
    duration: float = 30.0,
    seed: int = 0,
    force: bool = False,
    *,
    options: SimOptions | None = None,
    progress: Progress | None = None,
) -> dict[str, Path]:
    """Simulate and write the recording (``.bag``: ROS1 CustomMsg, ``.mcap``: ROS2
    PointCloud2), the ground truth ``<stem>.gt.tum`` and the mesh ``<stem>.scene.ply``.

    Lost returns are written as zero points, as the MID-360 driver does (default options).
    Returns ``{"recording", "ground_truth", "scene"}`` paths. Nothing is overwritten without
    ``force``; every file is written atomically.
    """
    from luojia_map.io import write_recording
    from luojia_map.outputs import atomic_path, write_text_atomic

    paths = check_request(scene, out_path, profile, duration, force)
    opt = options if options is not None else SimOptions(emit_missing=True)
    sim = simulate(scene, profile, duration, seed, options=opt)

    write_recording(paths["recording"], sim.messages(progress), accel_in_g=True)
    tum = format_tum(sim.ground_truth(), stamps_ns=sim.gt_ns(), epoch=int(sim.epoch))
    write_text_atomic(paths["ground_truth"], tum)
    with atomic_path(paths["scene"]) as tmp:
        if not o3d.io.write_triangle_mesh(tmp, sim.scene.mesh, write_ascii=False):
            raise OSError(f"open3d could not write {paths['scene']}")
    return paths
