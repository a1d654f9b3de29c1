"""Streaming LiDAR-inertial odometry: messages in, one pose and deskewed cloud per scan out.

The engine holds scans until the IMU has passed their end time, then per scan (FAST-LIO2,
Xu et al. T-RO 2022, Fig. 2): forward-propagates the IESKF through the IMU samples,
undistorts every point to the scan end (backward propagation), downsamples, runs the
iterated point-to-plane update against the local map and inserts the scan into the map.
Without an IMU it runs the same update with a constant-velocity prediction and deskew.

The parts, one job each: :mod:`.imu_buffer` (the samples), :mod:`.predictor` (the motion
model, chosen once at initialisation), :mod:`.fit` (one scan under one hypothesis) and
:mod:`.diagnostics` (counts and warnings). Messy input never raises: empty scans,
out-of-order stamps and IMU gaps are counted and reported as warnings. A stretch without data
longer than ``imu.max_gap`` (a clock jump, a driver outage) is registered twice, bridged at
constant velocity and with the pose held, and the hypothesis the scan fits better is kept.
"""

from __future__ import annotations

import time
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from luojia_map.config import MapConfig
from luojia_map.lio.diagnostics import Diagnostics
from luojia_map.lio.fit import Estimate, Fit, PreparedScan, ScanFitter
from luojia_map.lio.imu_buffer import ImuBuffer
from luojia_map.lio.init import InitResult, static_init
from luojia_map.lio.motion_check import checked_fit
from luojia_map.lio.predictor import ConstantVelocity, ImuPropagation, Mode, Predictor
from luojia_map.lio.scan import preprocess
from luojia_map.lio.state import POS, NavState
from luojia_map.lio.stretches import Stretch, StretchTracker
from luojia_map.mapping.voxel_map import get_voxel_map
from luojia_map.types import ImuSample, LidarScan

STAGES = ("preprocess", "propagate", "undistort", "downsample", "update", "map", "total")

#: A scan must end this much after the last one (s): stamps closer are duplicates.
_MIN_ADVANCE_S = 1e-6


@dataclass
class ScanResult:
    """What the estimator made of one scan."""

    stamp: float  # scan end time (recording clock)
    R: np.ndarray  # IMU body → world at ``stamp``
    p: np.ndarray
    origin: np.ndarray  # LiDAR origin in the world
    points_world: np.ndarray  # (N, 3) deskewed world points (every_nth-filtered; empty if
    # the engine was made with keep_points=False)
    intensity: np.ndarray
    num_points: int  # points that went into registration (after the voxel filter)
    num_residuals: int
    iterations: int
    min_eig: float  # λmin of the 6×6 HᵀH (nan when there was no update)
    min_eig_pos: float  # λmin of the translation block of HᵀH divided by the residual count
    timings_ms: dict[str, float] = field(default_factory=dict)
    # the filter's 6×6 pose covariance at ``stamp``: [δθ (body, right), δp (world)] (the
    # pose block of P; the loop closure's odometry edges are composed from it)
    pose_cov: np.ndarray = field(default_factory=lambda: np.full((6, 6), np.nan))
    point_times: np.ndarray | None = None  # (N,) each world point's time (with points_world)
    # the valid points every_nth left out beyond survey.every_point_beyond, deskewed and in
    # the world like points_world (float32 points, times, intensity): the survey cloud's only
    rest: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None


def _add_times(total: dict[str, float], more: dict[str, float]) -> None:
    """Add a fit's stage times (ms) into the scan's: both hypotheses cost time."""
    for stage, ms in more.items():
        total[stage] = total.get(stage, 0.0) + ms


class LioOdometry:
    """The estimator as a push-style stream (bounded buffers, no file access)."""

    def __init__(self, config: MapConfig, use_imu: bool = True, keep_points: bool = True) -> None:
        self.cfg = config
        self.keep_points = keep_points  # fill ScanResult.points_world (grid builders need it)
        # ... and ScanResult.rest: the returns every_nth skips beyond survey.every_point_beyond
        self.keep_rest = (
            keep_points and config.survey.enabled and config.preprocess.every_nth > 1
            and np.isfinite(config.survey.every_point_beyond)
        )  # fmt: skip
        self.mode = Mode.LIDAR_INERTIAL if use_imu else Mode.LIDAR_ONLY
        self.init: InitResult | None = None
        self.diagnostics = Diagnostics(config)
        self._scans: deque[LidarScan] = deque()
        self._imu = ImuBuffer(config.imu)
        self._t_LI = np.asarray(config.imu.extrinsic_t, dtype=float)
        self.map = get_voxel_map(config.map)
        self._fitter = ScanFitter(config, self.map)
        self.stretches = StretchTracker(config.estimator)  # where the IMU carried a direction
        self._predictor: Predictor | None = None  # chosen at initialisation
        self._est: Estimate | None = None
        self.scans_done = 0

    @property
    def lidar_only(self) -> bool:
        return self.mode is Mode.LIDAR_ONLY

    @property
    def state(self) -> NavState | None:
        return self._est.x if self._est is not None else None

    @property
    def counts(self) -> dict[str, int]:
        return self.diagnostics.counts

    @property
    def warnings(self) -> list[str]:
        """Human-readable warnings (one per kind of problem, with counts)."""
        return self.diagnostics.warnings(self.mode, self.stretches.finish())

    def finish_stretches(self) -> list[Stretch]:
        """The stretches the IMU carried, the last one closed at the end of the run."""
        return self.stretches.finish()

    # ------------------------------------------------------------------ input
    def push(self, msg: LidarScan | ImuSample) -> list[ScanResult]:
        """Feed one message (time-ordered stream); returns the scans it completed."""
        if isinstance(msg, ImuSample):
            if self.lidar_only:
                return []
            rejected = self._imu.append(msg)
            if rejected is not None:
                self.diagnostics.count(rejected)
                return []
        elif isinstance(msg, LidarScan):
            self._scans.append(msg)
        return self._drain(final=False)

    def flush(self) -> list[ScanResult]:
        """Process whatever is still buffered (end of the stream)."""
        return self._drain(final=True)

    # ---------------------------------------------------------------- control
    def _drain(self, final: bool) -> list[ScanResult]:
        out: list[ScanResult] = []
        if self._predictor is None and not self._try_init(final):
            return out
        predictor = self._predictor
        assert predictor is not None
        while self._scans:
            if not final and not predictor.ready(self._scans[0].t_end, len(self._scans)):
                break
            res = self._process(self._scans.popleft(), predictor)
            if res is not None:
                out.append(res)
        return out

    def _try_init(self, final: bool) -> bool:
        """Choose the predictor once enough data is in: the IMU's rest window, or none."""
        if not self._scans:
            return False
        first_scan = self._scans[0]
        if self.lidar_only:
            self._start(first_scan.t0, ConstantVelocity(self.cfg))
            return True
        im, imu = self.cfg.imu, self._imu
        scans_span = self._scans[-1].t0 - first_scan.t0
        if imu.span < im.init_time and not final:
            if not len(imu) and scans_span > im.init_time + im.no_imu_after:
                return self._switch_lidar_only("the recording has no IMU data", final)
            return False
        if len(imu) < im.min_init_samples:
            return self._switch_lidar_only("too few IMU samples to initialise", final)
        # The IMU samples must reach the first scan's time: an IMU that started earlier is
        # fine, one whose clock runs elsewhere (not synchronised) cannot be fused.
        lo, hi = imu.first_time - im.max_clock_offset, imu.last_time + im.max_clock_offset
        if not lo <= first_scan.t0 <= hi:
            offset = imu.first_time - first_scan.t0
            why = f"the IMU clock is {offset:+.3f} s from the LiDAR clock (not synchronised)"
            return self._switch_lidar_only(why, final)
        init = static_init(*imu.arrays(), im)
        self.init = init
        for text in init.warnings:
            self.diagnostics.note(text)
        self._start(first_scan.t0, ImuPropagation(imu, init, self.cfg))
        return True

    def _switch_lidar_only(self, why: str, final: bool) -> bool:
        self.diagnostics.note(f"{why}: running LiDAR-only (constant velocity)")
        self.mode = Mode.LIDAR_ONLY
        self._imu = ImuBuffer(self.cfg.imu)  # nothing more is buffered
        return self._try_init(final)

    def _start(self, t0: float, predictor: Predictor) -> None:
        self._predictor = predictor
        x, P = predictor.start()
        self._est = Estimate(x, P, float(t0))

    # -------------------------------------------------------------- per scan
    def _process(self, scan: LidarScan, predictor: Predictor) -> ScanResult | None:
        """One step of FAST-LIO2's Fig. 2: predict, deskew, update, grow the map."""
        t_start = time.perf_counter()
        prepared = self._prepare(scan)
        if prepared is None:
            return None
        tm = {"preprocess": (time.perf_counter() - t_start) * 1e3}
        fit = self._register(prepared, predictor, tm)
        fit = checked_fit(fit, self._est, prepared.t_end, predictor, self.diagnostics)
        min_eig, min_eig_pos = self._assess(fit)
        carried = self.stretches.carried(fit.visibility, fit.res.hth if fit.res else None)
        self.stretches.scan(prepared.t_end, fit.x.p, fit.P[POS, POS], carried)
        t_map = time.perf_counter()
        self._advance(fit, prepared.t_end, predictor)
        origin = self._grow_map(fit, carried)
        t_done = time.perf_counter()
        tm["map"] = (t_done - t_map) * 1e3
        tm["total"] = (t_done - t_start) * 1e3
        self.scans_done += 1
        R, p = fit.x.R, fit.x.p
        return ScanResult(
            stamp=prepared.t_end,
            R=R.copy(),
            p=p.copy(),
            origin=origin,
            points_world=(
                (fit.q_end @ R.T + p).astype(np.float32) if self.keep_points else np.zeros((0, 3))
            ),
            intensity=prepared.intensity,
            num_points=len(fit.ds),
            num_residuals=fit.n_res,
            iterations=fit.iterations,
            min_eig=min_eig,
            min_eig_pos=min_eig_pos,
            timings_ms=tm,
            pose_cov=fit.P[:6, :6].copy(),
            point_times=prepared.times if self.keep_points else None,
            rest=(
                ((fit.rest_end @ R.T + p).astype(np.float32), *prepared.rest[1:])
                if fit.rest_end is not None and prepared.rest is not None
                else None
            ),
        )

    def _prepare(self, scan: LidarScan) -> PreparedScan | None:
        """The scan's usable points, or None (counted) for a scan there is nothing to do with:
        no points (no time span: the IMU carries on) or an end time that does not advance."""
        assert self._est is not None
        diag, pp = self.diagnostics, self.cfg.preprocess
        if scan.num_points == 0:
            diag.count("empty_scans")
            return None
        nth = max(1, pp.every_nth)
        pts, times, inten = preprocess(
            scan, pp.blind, pp.max_range, pp.drop_noise_tags, 1 if self.keep_rest else nth
        )
        rest = None
        if self.keep_rest:  # every n-th to the estimator (select_points' choice), the rest
            # farther than survey.every_point_beyond kept for the survey cloud
            far = self.cfg.survey.every_point_beyond
            skipped = np.einsum("ij,ij->i", pts, pts) > far * far
            skipped[::nth] = False
            rest = (pts[skipped], times[skipped], inten[skipped])
            pts, times, inten = pts[::nth], times[::nth], inten[::nth]
        t_end = float(scan.t_end)
        if not np.isfinite(t_end) or t_end <= self._est.t + _MIN_ADVANCE_S:
            diag.count("scan_time_not_increasing")
            return None
        if self.scans_done:
            diag.scan_interval(t_end - self._est.t)
        if len(pts) == 0:
            diag.count("empty_scans")
        return PreparedScan(pts, times, inten, scan.has_point_times, float(scan.t0), t_end, rest)

    def _register(self, scan: PreparedScan, predictor: Predictor, tm: dict[str, float]) -> Fit:
        """Fit the scan bridged from the last estimate; after a stretch without data also
        with the pose held, and keep the better fit.

        The two readings of such a stretch: the platform went on moving (bridge at constant
        velocity, as any short gap) or only the clock moved / it stood still (hold the pose,
        its covariance inflated for the update to re-localise). The scan's points decide.
        """
        est, diag = self._est, self.diagnostics
        assert est is not None
        first = self.scans_done == 0
        fit = self._fitter.fit(scan, est, None, predictor, first)
        _add_times(tm, fit.timings_ms)
        resume = None if first else predictor.silence(est.t, scan.t0, scan.t_end)
        if resume is not None:
            diag.discontinuity(resume - est.t)
            held_start = Estimate(est.x, predictor.held_covariance(est.P), resume)
            held = self._fitter.fit(scan, held_start, resume, predictor, first)
            _add_times(tm, held.timings_ms)
            if held.score >= fit.score:
                diag.held(resume, est.t)
                fit = held
        if fit.gaps is not None:
            diag.imu_gaps(fit.gaps)
        return fit

    def _assess(self, fit: Fit) -> tuple[float, float]:
        """λmin of the update's HᵀH and of its position block per residual (nan without an
        update or enough matches); counts the scans without matches and the degenerate."""
        es = self.cfg.estimator
        if fit.res is None:
            return float("nan"), float("nan")
        if fit.n_res < es.min_residuals:
            self.diagnostics.count("no_effective_points")
            return float("nan"), float("nan")
        cond = fit.conditioning()
        assert cond is not None
        if cond.min_eig_pos < es.degenerate_eig:
            self.diagnostics.degenerate(cond.weakest)
        return cond.min_eig, cond.min_eig_pos

    def _advance(self, fit: Fit, t_end: float, predictor: Predictor) -> None:
        """Make the fit the estimate at ``t_end``; the motion model learns from it."""
        assert self._est is not None
        prev = self._est
        if self.scans_done and fit.resume is None:  # no rate over a reset
            predictor.learn(prev.x, fit.x, t_end - prev.t)
        self._est = Estimate(fit.x, fit.P, t_end)
        predictor.consumed(t_end)

    def _grow_map(self, fit: Fit, carried: np.ndarray | None) -> np.ndarray:
        """Insert the scan's centroids at the new pose, move the map window; the LiDAR origin.

        While the pose is unsure along a direction the IMU carried, only the centroids near
        the sensor along it go in (``map.carried_insert_range``).
        """
        R, p = fit.x.R, fit.x.p
        origin = R @ self._t_LI + p
        if len(fit.ds):
            world = fit.ds @ R.T + p
            keep = self._insertable(fit, world - origin, carried)
            self.map.insert(world[keep], fit.ds_int[keep])
        self.map.follow(origin)
        return origin

    def _insertable(
        self, fit: Fit, offsets: np.ndarray, u: np.ndarray | None
    ) -> np.ndarray | slice:
        """Which centroids (offsets from the sensor, world) may go into the map, ``u`` the
        direction the scan left to the IMU."""
        if u is None:
            return slice(None)
        std = float(np.sqrt(max(float(u @ fit.P[POS, POS] @ u), 0.0)))
        if std <= 0.5 * self.cfg.map.voxel:
            return slice(None)
        keep = np.abs(offsets @ u) <= self.cfg.map.carried_insert_range
        far = np.flatnonzero(~keep)
        if len(far):
            reach2 = min(3.0 * std, 2.0) ** 2  # the k-NN searches this far at most
            _, d2 = self.map.knn(fit.ds[far] @ fit.x.R.T + fit.x.p, 1, reach2)
            keep[far] = d2[:, 0] > reach2  # nothing mapped near it: new structure
        return keep
