"""The map report: the typed facts of one run and their ``report.json`` form.

:class:`OdometryReport` is what the estimator made of a stream; :class:`MapReport` adds the
run around it (its wall time, the input, the exploration figures, the loop closure) and is
built once, when all of those are known. :meth:`MapReport.to_dict` is the ``report.json``
contract: every key the README lists, in the order and with the value types of earlier
releases.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from luojia_map.lio.init import InitResult
from luojia_map.lio.state import NavState
from luojia_map.lio.stretches import Stretch

if TYPE_CHECKING:
    from luojia_map.loop.report import LoopClosureReport


@dataclass(frozen=True)
class StageTiming:
    """One stage's time per scan (ms); None when no scan was processed."""

    median: float | None
    p95: float | None


def stage_timings(
    stages: tuple[str, ...], per_scan: list[tuple[float, ...]]
) -> dict[str, StageTiming]:
    """Median and 95th percentile of each stage over the scans (rows of ``per_scan``)."""
    if not per_scan:
        return {k: StageTiming(None, None) for k in stages}
    arr = np.asarray(per_scan)
    return {
        k: StageTiming(float(np.median(arr[:, i])), float(np.percentile(arr[:, i], 95)))
        for i, k in enumerate(stages)
    }


@dataclass(frozen=True)
class EigSummary:
    """A per-scan eigenvalue over the run: its minimum, 5th percentile and median."""

    min: float
    p5: float
    median: float

    @classmethod
    def of(cls, values: np.ndarray) -> EigSummary | None:
        """Over the finite values (scans with an update); None if there is none."""
        v = values[np.isfinite(values)]
        if not len(v):
            return None
        return cls(float(v.min()), float(np.percentile(v, 5)), float(np.median(v)))


@dataclass(frozen=True)
class DegeneracyReport:
    """λmin(HᵀH) per scan, summarised; the per-point translation one is scale-free.

    ``degenerate_axis_world`` is the world direction the degenerate scans could not fix, a
    corridor's axis: a count alone does not say where to expect drift.
    """

    threshold: float
    min_eig_hth: EigSummary | None
    min_eig_pos_per_point: EigSummary | None
    degenerate_scans: int
    degenerate_axis_world: list[float] | None
    carried_scans: int = 0  # scans that left a direction to the IMU (the guard's verdict)
    stretches: tuple[Stretch, ...] = ()  # runs of them (lio.stretches)

    @classmethod
    def summarise(
        cls,
        eigs: list[tuple[float, float]],
        threshold: float,
        axis: list[float] | None,
        stretches: list[Stretch],
        carried_scans: int,
    ) -> DegeneracyReport:
        """From each scan's (λmin(HᵀH), λmin of the position block per residual)."""
        arr = np.asarray(eigs, dtype=float).reshape(-1, 2)
        pos = arr[:, 1]
        degenerate = int(np.sum(np.isfinite(pos) & (pos < threshold)))
        return cls(
            threshold=threshold,
            min_eig_hth=EigSummary.of(arr[:, 0]),
            min_eig_pos_per_point=EigSummary.of(pos),
            degenerate_scans=degenerate,
            degenerate_axis_world=(
                [round(float(c), 4) for c in axis] if axis is not None and degenerate else None
            ),
            carried_scans=carried_scans,
            stretches=tuple(stretches),
        )

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"threshold": self.threshold}
        for key in ("min_eig_hth", "min_eig_pos_per_point"):
            summary = getattr(self, key)
            out[key] = dataclasses.asdict(summary) if summary is not None else None
        out["degenerate_scans"] = self.degenerate_scans
        if self.degenerate_axis_world is not None:
            out["degenerate_axis_world"] = self.degenerate_axis_world
        out["carried_scans"] = self.carried_scans
        out["stretches"] = [s.to_dict() for s in self.stretches]
        return out


@dataclass(frozen=True)
class InitReport:
    """How the filter started: the rest initialisation, or none (LiDAR-only)."""

    imu_units: str | None  # what the reader found ("g", "mps2"), None when not known
    result: InitResult | None  # None: LiDAR-only, the world not gravity aligned
    #: The recording's length (s): the rest window averaged cannot be longer. None: unknown.
    recording_s: float | None = None

    @property
    def lidar_only(self) -> bool:
        return self.result is None

    def to_dict(self) -> dict[str, Any]:
        if self.result is None:
            return {"imu_units": self.imu_units, "lidar_only": True, "gravity_aligned": False}
        out = {**self.result.to_report(), "imu_units": self.imu_units, "gravity_aligned": True}
        if self.recording_s is not None:
            # the window asked for (imu.init_time) is what a long recording gives; a shorter
            # one is averaged whole, and the report says how long that really was
            out["window_s"] = min(out["window_s"], self.recording_s)
        return out


@dataclass(frozen=True)
class LocalMapReport:
    """The thinned local map at the end of the run."""

    voxel_m: float
    window_side_m: float
    local_points: int
    archived_points: int
    tree_rebuilds: int


@dataclass(frozen=True)
class FinalState:
    """The filter's IMU state at the last scan (LiDAR-inertial runs only)."""

    gyro_bias: list[float]
    accel_bias: list[float]
    gravity: list[float]
    velocity: list[float]

    @classmethod
    def of(cls, x: NavState) -> FinalState:
        return cls(x.bg.tolist(), x.ba.tolist(), x.g.tolist(), x.v.tolist())


@dataclass(frozen=True)
class InputReport:
    """The recording a ``luojia map`` run read."""

    path: str
    container: str | None
    lidar_topic: str
    imu_topic: str | None  # None: none found, or ``--no-imu``


#: Every counter a run keeps (the estimator's and the reader's), reported as 0 when nothing
#: happened: an empty ``counts`` would not say whether all was well or nothing was counted.
COUNT_KEYS = (
    "empty_scans",
    "scan_time_not_increasing",
    "time_jumps",
    "discontinuities",
    "discontinuities_held",
    "imu_gap_intervals",
    "imu_out_of_order",
    "imu_non_finite",
    "no_effective_points",
    "degenerate_scans",
    "state_jumps",
    "imu_out_of_range",
    "impossible_points",
    "impossible_stamps",
)


@dataclass(frozen=True)
class RunInfo:
    """Which luojia made a report, when, and from which command line."""

    luojia_version: str
    started_utc: str  # ISO 8601, seconds
    command_line: list[str]  # the CLI's; for a library call, the process's (sys.argv)

    @classmethod
    def now(cls, command_line: list[str] | None = None) -> RunInfo:
        import datetime
        import sys

        from luojia_map import __version__

        started = datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")
        return cls(__version__, started, list(sys.argv if command_line is None else command_line))


@dataclass(frozen=True)
class OdometryReport:
    """What the estimator made of one stream of messages."""

    scans: int
    duration_s: float  # first scan start to last scan end (recording clock)
    map_points: int
    init: InitReport
    timings_ms: dict[str, StageTiming]
    degeneracy: DegeneracyReport
    lidar_only: bool
    kernels: str  # always "compiled": the core is required (luojia_map.native)
    interrupted: bool
    warnings: list[str]
    counts: dict[str, int]
    map: LocalMapReport
    final_state: FinalState | None  # None in LiDAR-only runs


@dataclass(frozen=True)
class MapReport:
    """``report.json``: the odometry over the run's wall time, with its input and grid."""

    odometry: OdometryReport
    wall_s: float  # the whole run (reading included for ``luojia map``)
    input: InputReport | None = None
    exploration: dict[str, Any] | None = None  # the occupancy grid's figures
    run: RunInfo | None = None  # the version, start time and command line of the run
    loop_closure: LoopClosureReport | None = None  # the pose graph (luojia_map.loop)
    cleaning: dict[str, Any] | None = None  # the survey pass's removals (survey.cleaning)

    @property
    def scans_per_s(self) -> float:
        return self.odometry.scans / self.wall_s if self.wall_s > 0 else 0.0

    @property
    def realtime_factor(self) -> float:
        return self.odometry.duration_s / self.wall_s if self.wall_s > 0 else 0.0

    def to_dict(self) -> dict[str, Any]:
        """The ``report.json`` object (keys in their documented order)."""
        o = self.odometry
        out: dict[str, Any] = {
            "scans": o.scans,
            "duration_s": o.duration_s,
            "wall_s": self.wall_s,
            "scans_per_s": self.scans_per_s,
            "realtime_factor": self.realtime_factor,
            "map_points": o.map_points,
            "init": o.init.to_dict(),
            "timings_ms": {k: dataclasses.asdict(v) for k, v in o.timings_ms.items()},
            "degeneracy": o.degeneracy.to_dict(),
            "lidar_only": o.lidar_only,
            "kernels": o.kernels,
            "interrupted": o.interrupted,
            "warnings": list(o.warnings),
            "counts": {**dict.fromkeys(COUNT_KEYS, 0), **o.counts},
            "map": dataclasses.asdict(o.map),
        }
        if o.final_state is not None:
            out["final_state"] = dataclasses.asdict(o.final_state)
        if self.input is not None:
            out["input"] = dataclasses.asdict(self.input)
        if self.exploration is not None:
            out["exploration"] = dict(self.exploration)
        if self.run is not None:
            out.update(dataclasses.asdict(self.run))
        if self.loop_closure is not None:
            out["loop_closure"] = self.loop_closure.to_dict()
        if self.cleaning is not None:
            out["cleaning"] = dict(self.cleaning)
        return out
