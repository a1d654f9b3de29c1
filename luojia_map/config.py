"""Every parameter of ``luojia map``, with defaults for the Livox MID-360 and its built-in IMU.

The tree is ``MapConfig`` → sections (``preprocess``, ``imu``, ``estimator``, ``map``,
``lidar_only``, ``occupancy``, ``loop_closure``, ``survey``, ``output``). A TOML file may
set any subset (a key it lacks, one added since it was written too, takes the default);
``to_toml()`` writes the full, effective configuration so a run can be repeated exactly.
Defaults start from FAST-LIO2's ``mid360`` config (Xu et al., T-RO 2022) and were then tuned
for accuracy on indoor MID-360 flights (0.2-0.3 m voxels instead of 0.5 m, see each field's
comment).
"""

from __future__ import annotations

import dataclasses
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import tomli_w

from luojia_map.errors import ConfigError, InputError
from luojia_map.sensors import MID360_R_LI, MID360_T_LI

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


@dataclass
class PreprocessConfig:
    """Which raw points reach the estimator."""

    blind: float = 0.5  # m; points nearer than this are the drone itself (FAST-LIO2 mid360)
    max_range: float = 100.0  # m; FAST-LIO2's det_range
    drop_noise_tags: bool = True  # Livox tag bits 4-5 must be 00 or 01 (FAST-LIO2 avia_handler)
    every_nth: int = 2  # keep every n-th valid point (FAST-LIO2: 3). 1 = all: ~10-20 % lower
    # ATE on the simulated flights but ~20 % slower (8x instead of 10x real time in the lab)
    scan_voxel: float = 0.2  # m; centroid voxel filter of the deskewed scan (filter_size_surf)
    max_points: int = 0  # registration uses at most this many voxel centroids (0 = all)


@dataclass
class ImuConfig:
    """IMU noise model and the rest initialisation."""

    units: str = "auto"  # "auto" | "g" | "mps2", passed to the reader
    gyro_noise: float = 0.01  # rad/s/√Hz, white gyro noise density
    accel_noise: float = 0.1  # m/s²/√Hz, white accelerometer noise density (a drone's
    # vibration, and room for a moving start's first errors: 0.02, FAST-LIO2's acc_cov as a
    # density, made such starts diverge)
    gyro_bias_walk: float = 1e-4  # rad/s²/√Hz
    gap_gyro_noise: float = 0.1  # rad/s/√Hz; across an IMU gap the filter holds the rate and
    gap_accel_noise: float = 1.0  # m/s²/√Hz; the velocity: this is how wrong that may be (a
    # drone's manoeuvres), so the LiDAR can re-locate the pose after the gap
    accel_bias_walk: float = 1e-4  # m/s³/√Hz: FAST-LIO2's b_acc_cov = 1e-4 per step is 7e-4;
    # a tenth of a mg over a minute keeps the bias learnt at the junctions through a gallery
    init_time: float = 2.0  # s of rest at the start used for gravity and biases (paper: 2 s)
    fallback_init_time: float = 0.1  # s used when the start is not at rest (FAST-LIO2: ~0.1 s)
    rest_gyro_std: float = 0.05  # rad/s; above this per-axis std the start is "not at rest"
    rest_accel_std: float = 0.3  # m/s²; same for the accelerometer
    gravity: float = 9.80665  # m/s²; the accelerometer is scaled so rest reads this
    gap: float = 0.05  # s; an IMU interval longer than this is a gap (constant velocity)
    max_gap: float = 0.5  # s; no IMU data (LiDAR-only: no scan) for longer than this between
    # two scans is a discontinuity (a clock jump, a driver outage): the next scan is
    # registered both bridged at constant velocity and with the pose held (covariance
    # inflated by estimator.reset_*), and the better fit is kept. 0 = off (always bridge)
    max_clock_offset: float = 1.0  # s; the first scan more than this outside the IMU's time
    # span means unsynchronised clocks: LiDAR-only
    no_imu_after: float = 1.0  # s; scans for init_time plus this long without one IMU
    # sample: the recording has none (LiDAR-only). The margin covers an IMU that starts late
    min_init_samples: int = 10  # IMU samples the rest window needs (FAST-LIO2 averages ~10);
    # fewer in the whole buffer at initialisation: LiDAR-only
    gravity_tolerance: float = 0.05  # rest |accel| within this share of `gravity`: an accel
    # bias along gravity (the ICM-40609 has tens of mg); further off: a unit or scale slip,
    # fixed by scaling the accelerometer
    max_scan_lag: int = 20  # scans held waiting for the IMU to pass their end; more (2 s at
    # 10 Hz): the IMU stopped, process them without it rather than hold scans forever
    extrinsic_t: list[float] = field(default_factory=lambda: [float(v) for v in MID360_T_LI])
    extrinsic_R: list[list[float]] = field(  # noqa: N815 (FAST-LIO2 name)
        default_factory=lambda: [[float(v) for v in row] for row in MID360_R_LI]
    )  # LiDAR→IMU, p_I = R·p_L + t (MID-360 manual, FAST-LIO2's extrinsic_T)


@dataclass
class EstimatorConfig:
    """Iterated update and point-to-plane matching."""

    max_iterations: int = 5  # FAST-LIO2: max_iteration 3 → at most 4 passes
    convergence_eps: float = 1e-3  # every |δx| pose component below this ends the iterations
    research_tol: float = 0.005  # rad/m; converged within this of the last neighbour search:
    # no confirming search (0 = always confirm, as FAST-LIO2)
    meas_cov: float = 0.001  # m², point-to-plane residual variance (LASER_POINT_COV)
    num_neighbors: int = 5  # NUM_MATCH_POINTS
    max_neighbor_dist2: float = 5.0  # m²; the k-th neighbour must be nearer than this
    min_spread: float = 0.1  # λ_mid/λ_max of the neighbours' scatter below this: collinear, reject
    # (5 map points along an edge fit any plane through it; such "planes" at wall-roof edges
    # gave normals along a gallery's axis that pulled the pose there)
    plane_threshold: float = 0.05  # m; all neighbours within this of the plane (FAST-LIO2: 0.1;
    # with averaged map points 0.05 rejects more planes that straddle an edge)
    s_test: float = 0.9  # keep a point when 1 − 0.9|r|/√range > s_test (FAST-LIO2)
    count_weighting: bool = False  # weight a scan voxel's residual by its raw point count
    count_weight_cap: int = 10  # ... up to this many points
    plane_sigma: float = 0.02  # m; weight 1/(1+(dev/σ)²) by the plane's worst neighbour (0 = off)
    robust_kernel: float = 0.05  # m; Cauchy kernel width on residuals (0 = off, as FAST-LIO2)
    min_residuals: int = 20  # fewer valid planes than this → no update, IMU only
    init_rot_std: float = 0.01  # rad, prior attitude std at start (gravity-aligned)
    init_pos_std: float = 0.001  # m; the first pose is the world origin, by definition: only
    # a token std (not 0, which would make P singular)
    init_vel_std: float = 0.05  # m/s at rest
    init_vel_std_moving: float = 1.0  # m/s when the start is not at rest: the velocity is
    # unknown, of the order of an indoor flight's speed
    init_tilt_std_moving: float = 0.2  # rad when the start is not at rest: the mean specific
    # force of a moving start includes the platform's acceleration (2 m/s² tilts it 0.2 rad),
    # so the world (the first scan's frame) may be tilted so much from gravity
    init_gyro_bias_std: float = 0.01  # rad/s
    init_accel_bias_std: float = 0.05  # m/s²; at rest the horizontal bias and a tilt of
    # gravity read the same: both get this std, perfectly correlated (lio.predictor)
    init_gravity_std: float = 0.003  # m/s²
    reset_pos_std: float = 1.0  # m; added in quadrature to the position std at a discontinuity
    reset_vel_std: float = 0.5  # m/s; ... to the velocity std (the velocity itself is kept)
    reset_rot_std: float = 0.02  # rad; ... to the attitude std
    time_jump: float = 1.0  # s; a scan ending more than this after the previous one is
    # counted as a time jump (a warning: ten scans missing at 10 Hz; imu.max_gap decides
    # how the stretch is bridged)
    degenerate_eig: float = 0.01  # λmin(HₚᵀHₚ)/N below this counts a scan as geometrically
    # degenerate in report.json (degeneracy.degenerate_scans); a statistic, not the guard
    degeneracy_guard: bool = True  # take out of the update what the scan cannot see: along a
    # direction u whose information is mostly plane-fit noise (normals that only graze u), the
    # grazing rows lose their component along u and the rows that really face u (a far end
    # wall) keep a weight that grows with how many there are (lio.matching)
    alignment_min: float = 0.3  # |n·u| at which a plane faces direction u (sin 17.5°): a plain
    # wall's fitted normal leans a few degrees at random, which is noise along its own plane
    axis_points: float = 10.0  # aligned points' worth of information (Σ w (n·u)²) a weak
    # direction needs to be trusted at all; weight 1 − axis_points/A above (300 points: 0.97)
    weak_points: float = 100.0  # below this much aligned information a direction is weak: the
    # grazing planes' components along it are dropped (their noise would outweigh it)
    carried_std: float = 0.05  # m; a weak direction the scan alone fixes to worse than this
    # was carried by the IMU (report.json degeneracy.stretches)
    map_floor_pos: float = 0.01  # m; in a scan with an unseen direction, its information is
    map_floor_rot: float = 0.001  # rad; capped at the map's own precision, (J⁻¹ + Σ)⁻¹: the
    # thousands of wall residuals are not independent, and the direction of the unseen axis
    # is itself only known to a few mrad, through which they would leak into it
    gate_sigma: float = 3.0  # a residual within this many predicted standard deviations
    # (√(nᵀPn), position covariance along the normal) is kept even where the s-test would
    # drop it: after a stretch the far walls must pull the pose back by its true error
    stretch_merge: float = 1.0  # s; a direction seen for less than this does not end a stretch


@dataclass
class MapSectionConfig:
    """The thinned local map."""

    voxel: float = 0.2  # m; thinning voxel, ≤ 1 point each (filter_size_map; 0.5 in FAST-LIO2)
    point_rule: str = "mean"  # "mean": running mean of the voxel's observations; "nearest":
    # the observation nearest the voxel centre (FAST-LIO2). "mean" averages range noise away.
    mean_cap: int = 100  # observations after which the mean becomes an exponential average
    window_side: float = 200.0  # m; cube around the sensor that is searched (cube_len)
    carried_insert_range: float = 15.0  # m; while the IMU carries a direction and the pose is
    # unsure along it by more than half a voxel, scan points farther than this along it that
    # have a map point within 3 standard deviations are not added: a far wall glimpsed at
    # the drifted pose would become a second copy of the wall the map already holds, which the
    # next scans would lock onto (new structure, a first visit, still goes in)


#: Keys earlier versions wrote into every ``config.toml`` and that no longer do anything (the
#: k-d tree knobs of the numpy map: the compiled index is never rebuilt). An old file that
#: holds them still loads; each one read is named in :attr:`MapConfig.warnings`.
RETIRED_KEYS = ("map.rebuild_fraction", "map.min_rebuild", "map.single_tree_max", "map.workers")


@dataclass
class LidarOnlyConfig:
    """Constant-velocity LiDAR-only mode (``--no-imu`` or no IMU in the recording)."""

    rot_std: float = 0.05  # rad; prior std of the constant-velocity prediction per scan
    pos_std: float = 0.1  # m


@dataclass
class OccupancyConfig:
    """The 3-D occupancy grid built while mapping (written as ``occupancy.bt``)."""

    enabled: bool = True  # ray-cast every deskewed scan into an OctoMap-style grid
    resolution: float = 0.1  # m; cell edge (the paper's planning map)
    prob_hit: float = 0.7  # OctoMap's defaults
    prob_miss: float = 0.4
    max_range: float = 40.0  # m; returns beyond this only clear free space up to it
    queue_depth: int = 4  # scans waiting for the grid's thread: enough to ride out a slow
    # scan's ray casting, few enough that memory stays flat (each holds a deskewed cloud)
    # Free-space evidence for the survey's dynamic-object test (grid/occupancy.py): a ray
    # sample "sees through" its cell unless it lies within void_margin cells, or the last
    # void_fraction of the ray, of its return (a surface it grazes), or next to a cell the
    # scan hit
    void_margin: float = 1.0  # cells
    void_fraction: float = 0.1


@dataclass
class SurveyConfig:
    """The survey cloud and the cleaning of every map (luojia_map/survey)."""

    enabled: bool = False  # write survey.ply and clean map.ply / occupancy.bt (luojia map
    # --survey). Off by default: the scan store costs disk (~150-200 MB a minute of MID-360
    # flight) and the final pass adds to the run's wall time
    every_point_beyond: float = 3.0  # m; farther than this the survey takes every valid
    # return, not only the estimator's preprocess.every_nth: far surfaces are sparse (the
    # returns thin out with the range squared), near ones dense with every n-th (inf: never)
    voxel: float = 0.05  # m; survey.ply keeps the mean of each voxel's points (0: every point)
    smooth: bool = True  # move each voxel mean onto its flat neighbourhood's plane (the
    # voxel's faces cut range noise into slabs; survey/surface.py)
    flatness: float = 0.2  # ... where its 3x3x3 voxels' smallest scatter eigenvalue is under
    # this share of the middle one (a plane, not an edge or a corner)
    confirm_voxel: float = 0.1  # m; the cell the noise test counts scans in (a 5 cm voxel
    # of a far wall one scan hit is confirmed by another scan's return a few cm away)
    min_scans: int = 2  # noise: a return whose confirm cell fewer scans hit is dropped
    tile: float = 3.2  # m; the final pass builds the voxels tile by tile (bounded memory);
    # rounded up to a multiple of survey.voxel, survey.confirm_voxel and map.voxel
    max_unconfirmed: float = 0.5  # share of returns in unconfirmed voxels above which the
    # cloud is too sparse for the rules (far outdoor returns): nothing is removed, and said
    drop_tagged_noise: bool = True  # Livox tag noise bits: spatial (bits 0-1) or intensity
    # (bits 2-3) confidence 01, dropped before the estimator sees them
    dynamic: bool = True  # remove what lies in space other scans saw through (DUFOMap)
    min_void: int = 1  # a dynamic cell was seen through by at least this many scans ...
    void_ratio: float = 0.25  # ... and by at least this share of the scans that hit it (a
    # walker who lingers at the end of a walk is hit by a few scans, then seen through) ...
    surface_guard: float = 4.0  # ... and borders no surface cell (hit more than this many
    # times as often as seen through, plus surface_floor): a pillar's grazed flank is not a
    # walker; a cell hit, no surface, most of whose hit neighbours are dynamic is one too
    surface_floor: float = 3.0  # scans; a surface is hit more often than this when no ray
    # saw through it (fewer: a body's cell no later ray crossed, not a wall)
    rebuild_shift: float = 0.5  # cells; final poses (loop closure) moving a scan's points more
    # than this from the odometry's rebuild the occupancy grid from the scan store


@dataclass
class LoopClosureConfig:
    """Submaps, loop candidates, their verification and the pose graph (:mod:`luojia_map.loop`)."""

    enabled: bool = True  # off: trajectory.tum is the filter's (``--no-loop-closure``)
    submap_travel: float = 4.0  # m; a submap ends after this much travel ...
    submap_time: float = 10.0  # s; ... or this long (hovering), whichever comes first
    submap_voxel: float = 0.25  # m; centroid voxel of a submap's points (its own frame)
    submap_range: float = 20.0  # m; returns farther from the scan's origin are not kept
    min_loop_travel: float = 15.0  # m; a candidate lies this much travel back along the path
    min_path_std: float = 0.02  # m; the graph path between two submaps must be this unsure
    # (σ along its weakest axis) before a closure is searched: a closure adds nothing where
    # the odometry already knows the relative pose better than a registration could
    gate_chi2: float = 16.27  # Mahalanobis² gate on the relative position (χ²₃, 99.9 %)
    place_radius: float = 5.0  # m; two submaps this close (anchors) are the same place
    max_candidates: int = 6  # distinct places verified per query submap
    icp_reach: float = 1.0  # m; a prior this sure (3σ) seeds ICP directly; wider: the
    # place descriptor searches the gate for the starting pose
    icp_reach_deg: float = 10.0  # deg; the same for the heading
    min_overlap: float = 0.5  # share of the smaller submap's points matched after ICP
    max_rmse: float = 0.06  # m; point-to-plane RMSE of the matched points
    min_constraint: float = 0.05  # λmin of the fit's translation information per matched
    # point: below it the two submaps slide along a direction (a plain gallery): rejected
    ambiguity: float = 0.85  # a second place scoring this share of the best one is
    # registered too, and if both fit the closure is refused as ambiguous
    place_keep: float = 0.8  # places the descriptor scores below this share of the query's
    # best place are not registered
    correlation_length: float = 1.0  # m; residuals this close are one independent error
    # (the registration covariance counts one per occupied cell of this size)
    closure_floor: float = 0.01  # m; systematic error of a submap registration, added to its
    # covariance (and this over submap_range, in rad, to the rotation)
    prune_chi2: float = 22.46  # line process: a loop edge whose χ² after optimisation
    # exceeds this (χ²₆, 99.9 %) is pruned
    rebuild_shift: float = 0.05  # m; map.ply and occupancy.bt are cast again at the optimised
    # poses only when some scan's farthest return moves more than this (half a grid cell):
    # a closure that corrects millimetres does not cost a second pass over every scan

    def positive(self) -> dict[str, float]:
        """The settings that must be above zero (the rest may be 0: a test turned off)."""
        names = (
            "submap_travel",
            "submap_time",
            "submap_voxel",
            "submap_range",
            "gate_chi2",
            "place_radius",
            "max_candidates",
            "icp_reach",
            "icp_reach_deg",
            "correlation_length",
            "prune_chi2",
        )
        return {name: getattr(self, name) for name in names}


@dataclass
class OutputConfig:
    overview: bool = True  # write overview.png


@dataclass
class MapConfig:
    """The full configuration of ``luojia map`` (see the section classes for each parameter)."""

    preprocess: PreprocessConfig = field(default_factory=PreprocessConfig)
    imu: ImuConfig = field(default_factory=ImuConfig)
    estimator: EstimatorConfig = field(default_factory=EstimatorConfig)
    map: MapSectionConfig = field(default_factory=MapSectionConfig)
    lidar_only: LidarOnlyConfig = field(default_factory=LidarOnlyConfig)
    occupancy: OccupancyConfig = field(default_factory=OccupancyConfig)
    loop_closure: LoopClosureConfig = field(default_factory=LoopClosureConfig)
    survey: SurveyConfig = field(default_factory=SurveyConfig)
    output: OutputConfig = field(default_factory=OutputConfig)
    #: What loading the configuration has to tell the run (retired keys it ignored);
    #: ``luojia map`` puts these in report.json's ``warnings``. Not a setting: not written.
    warnings: list[str] = field(default_factory=list, compare=False, repr=False)

    def to_dict(self) -> dict[str, Any]:
        return {name: dataclasses.asdict(getattr(self, name)) for name in _section_names()}

    def to_toml(self) -> str:
        """The effective configuration as TOML (every parameter)."""
        return "# luojia map configuration (effective values)\n" + tomli_w.dumps(self.to_dict())

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> MapConfig:
        return cls().with_overrides(data)

    @classmethod
    def from_toml(cls, path: str | os.PathLike[str]) -> MapConfig:
        """Load a (partial) TOML file over the defaults; unknown keys are a ConfigError."""
        path = Path(path)
        try:
            data = tomllib.loads(path.read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise InputError(f"config file {path} not found") from None
        except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
            raise InputError(f"config file {path} is not valid TOML: {exc}") from None
        return cls().with_overrides(data)

    def with_overrides(self, overrides: dict[str, Any]) -> MapConfig:
        """A copy with values replaced; keys nested (``{"map": {"voxel": .3}}``) or dotted."""
        out = dataclasses.replace(self, warnings=list(self.warnings))
        for name in _section_names():
            setattr(out, name, dataclasses.replace(getattr(self, name)))
        for key, value in _flatten(overrides):
            if key in RETIRED_KEYS:
                out.warnings.append(_retired_note(key))
                continue
            parts = key.split(".")
            if len(parts) != 2 or parts[0] not in _section_names():
                raise ConfigError(f"unknown config key {key!r}")
            section = getattr(out, parts[0])
            fields = {f.name: f for f in dataclasses.fields(section)}
            if parts[1] not in fields:
                raise ConfigError(f"unknown config key {key!r}")
            setattr(section, parts[1], _coerce(key, getattr(section, parts[1]), value))
        out.validate()
        return out

    def validate(self) -> None:
        """Reject values the estimator cannot run with (as a ConfigError, not a crash)."""
        choices = {
            ("imu", "units"): ("auto", "g", "mps2"),
            ("map", "point_rule"): ("mean", "nearest"),
        }
        for (sec, name), allowed in choices.items():
            if getattr(getattr(self, sec), name) not in allowed:
                raise ConfigError(f"config key '{sec}.{name}' must be one of {', '.join(allowed)}")
        positive = {
            "preprocess.scan_voxel": self.preprocess.scan_voxel,
            "preprocess.max_range": self.preprocess.max_range,
            "map.voxel": self.map.voxel,
            "map.window_side": self.map.window_side,
            "map.carried_insert_range": self.map.carried_insert_range,
            "estimator.meas_cov": self.estimator.meas_cov,
            "estimator.max_iterations": self.estimator.max_iterations,
            "imu.init_time": self.imu.init_time,
            "imu.gap": self.imu.gap,
            "preprocess.every_nth": self.preprocess.every_nth,
            "occupancy.resolution": self.occupancy.resolution,
            "occupancy.max_range": self.occupancy.max_range,
            "estimator.reset_pos_std": self.estimator.reset_pos_std,
            "estimator.reset_vel_std": self.estimator.reset_vel_std,
            "estimator.reset_rot_std": self.estimator.reset_rot_std,
            "estimator.init_pos_std": self.estimator.init_pos_std,
            "estimator.init_vel_std_moving": self.estimator.init_vel_std_moving,
            "estimator.init_tilt_std_moving": self.estimator.init_tilt_std_moving,
            "estimator.time_jump": self.estimator.time_jump,
            "imu.max_scan_lag": self.imu.max_scan_lag,
            "imu.min_init_samples": self.imu.min_init_samples,
            "occupancy.queue_depth": self.occupancy.queue_depth,
            **{f"loop_closure.{k}": v for k, v in self.loop_closure.positive().items()},
            "estimator.stretch_merge": self.estimator.stretch_merge,
            "estimator.carried_std": self.estimator.carried_std,
        }
        non_negative = {
            "estimator.axis_points": self.estimator.axis_points,
            "estimator.weak_points": self.estimator.weak_points,
            "estimator.map_floor_pos": self.estimator.map_floor_pos,
            "estimator.map_floor_rot": self.estimator.map_floor_rot,
            "estimator.gate_sigma": self.estimator.gate_sigma,
        }
        for key, v in non_negative.items():
            if not v >= 0:
                raise ConfigError(f"config key {key!r} must be >= 0")
        if not 0 < self.estimator.alignment_min < 1:
            raise ConfigError("config key 'estimator.alignment_min' must be in (0, 1)")

        if not 3 <= self.estimator.num_neighbors <= 32:  # a plane needs 3; the k-NN core ≤ 32
            raise ConfigError("config key 'estimator.num_neighbors' must be in 3..32")
        if not (self.imu.no_imu_after >= 0 and self.imu.gravity_tolerance >= 0):
            raise ConfigError(
                "config keys 'imu.no_imu_after', 'imu.gravity_tolerance' must be >= 0"
            )
        if not self.imu.max_gap >= 0:
            raise ConfigError("config key 'imu.max_gap' is out of range (0 turns it off)")
        sv = self.survey
        if not (
            sv.voxel >= 0 and sv.confirm_voxel > 0 and sv.min_scans >= 1 and sv.min_void >= 1
            and 0 < sv.tile <= 1000 and sv.every_point_beyond >= 0
        ):  # fmt: skip
            raise ConfigError(
                "config keys 'survey.voxel' >= 0, 'survey.confirm_voxel' > 0, "
                "'survey.min_scans' >= 1, 'survey.min_void' >= 1, 0 < 'survey.tile' <= 1000 "
                "and 'survey.every_point_beyond' >= 0"
            )
        limits = (sv.void_ratio, sv.surface_guard, sv.surface_floor, sv.rebuild_shift)
        if not all(v >= 0 for v in limits):
            raise ConfigError(
                "config keys 'survey.void_ratio', 'survey.surface_guard', "
                "'survey.surface_floor', 'survey.rebuild_shift' must be >= 0"
            )
        oc = self.occupancy
        if not (oc.void_margin >= 0 and 0 <= oc.void_fraction < 1):
            raise ConfigError(
                "config keys 'occupancy.void_margin' >= 0 and 0 <= 'occupancy.void_fraction' < 1"
            )
        if not 0 < self.occupancy.prob_miss < 0.5 < self.occupancy.prob_hit < 1:
            raise ConfigError("config keys 'occupancy.prob_miss' < 0.5 < 'occupancy.prob_hit'")
        for key, v in positive.items():
            if not v > 0:
                raise ConfigError(f"config key {key!r} is out of range")


def _section_names() -> list[str]:
    return [f.name for f in dataclasses.fields(MapConfig) if f.name != "warnings"]


def _retired_note(key: str) -> str:
    return (
        f"config key {key!r} is retired and was ignored (it tuned the numpy map's k-d trees; "
        "the compiled map index needs no tuning): remove it from the config file"
    )


def _flatten(d: dict[str, Any], prefix: str = "") -> list[tuple[str, Any]]:
    items: list[tuple[str, Any]] = []
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            items.extend(_flatten(v, key + "."))
        else:
            items.append((key, v))
    return items


def _coerce(key: str, current: Any, value: Any) -> Any:
    """Check a value against the default's type (ints accepted for floats)."""
    if isinstance(current, bool):
        if not isinstance(value, bool):
            raise ConfigError(f"config key {key!r} must be true or false")
        return value
    if isinstance(current, int):
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"config key {key!r} must be an integer")
        return value
    if isinstance(current, float):
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"config key {key!r} must be a number")
        return float(value)
    if isinstance(current, str):
        if not isinstance(value, str):
            raise ConfigError(f"config key {key!r} must be a string")
        return value
    if isinstance(current, list):
        arr = _as_float_array(key, value)
        if arr.shape != _shape(current):
            raise ConfigError(f"config key {key!r} must have shape {_shape(current)}")
        return arr.tolist()
    return value


def _as_float_array(key: str, value: Any) -> Any:
    import numpy as np

    try:
        return np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ConfigError(f"config key {key!r} must be numbers") from None


def _shape(current: list[Any]) -> tuple[int, ...]:
    import numpy as np

    return np.asarray(current, dtype=float).shape
