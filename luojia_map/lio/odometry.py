"""Streaming LiDAR-inertial odometry: messages in, one pose and deskewed cloud per scan out.

The engine holds scans until the IMU has passed their end time, then per scan: forward-
propagates the IESKF through the IMU samples, undistorts every point to the scan end
(backward propagation), downsamples, runs the iterated point-to-plane update against the
local map and inserts the scan into the map (FAST-LIO2, Xu et al. T-RO 2022, Fig. 2). Without
an IMU it runs the same update with a constant-velocity prediction and deskew.

Messy input never raises: empty scans, out-of-order stamps and IMU gaps are counted and
reported as warnings. A stretch without data longer than ``imu.max_gap`` (a clock jump, a
driver outage) is registered twice, bridged at constant velocity and with the pose held, and
the hypothesis the scan fits better is kept.
"""

from __future__ import annotations

import time
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from luojia_map.config import MapConfig
from luojia_map.geometry import so3_exp, so3_log
from luojia_map.lio.ieskf import ImuNoise, Segments, UpdateResult, iterated_update, propagate
from luojia_map.lio.init import InitResult, static_init
from luojia_map.lio.matching import PointToPlane
from luojia_map.lio.scan import preprocess, undistort
from luojia_map.lio.state import BA, BG, DIM, GRAV, POS, ROT, VEL, NavState
from luojia_map.mapping.voxel_map import get_voxel_map, voxel_downsample
from luojia_map.types import ImuSample, LidarScan

STAGES = ("preprocess", "propagate", "undistort", "downsample", "update", "map", "total")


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
    timings_ms: dict = field(default_factory=dict)


@dataclass
class _Fit:
    """One scan registered under one prediction (see LioOdometry._fit)."""

    x: NavState
    P: np.ndarray
    q_end: np.ndarray  # deskewed points, IMU frame at the scan end
    ds: np.ndarray  # their voxel centroids
    ds_int: np.ndarray
    gap: tuple[int, float, float] | None  # IMU gap intervals, longest outage (start, length)
    resume: float | None  # the pose was held from this time (a discontinuity), or None
    res: UpdateResult | None = None
    iterations: int = 0
    n_res: int = 0
    score: float = 0.0  # robust inlier count of the final match: higher fits better


def _count_weights(counts: np.ndarray, cap: int) -> np.ndarray:
    """Information of a voxel centroid grows with its raw points (variance σ²/n); capped,
    normalised to mean 1 so ``meas_cov`` keeps its meaning."""
    w = np.minimum(counts, cap).astype(float)
    return w / w.mean()


class LioOdometry:
    """The estimator as a push-style stream (bounded buffers, no file access)."""

    def __init__(self, config: MapConfig, use_imu: bool = True, keep_points: bool = True):
        self.cfg = config
        self.keep_points = keep_points  # fill ScanResult.points_world (grid builders need it)
        self.use_imu = use_imu
        self.lidar_only = not use_imu
        self.init: InitResult | None = None
        self._counts: dict[str, int] = {}
        self._notes: list[str] = []
        self._scans: deque[LidarScan] = deque()
        self._imu_t: list[float] = []
        self._imu_g: list[np.ndarray] = []
        self._imu_a: list[np.ndarray] = []
        self._imu_seen = 0
        self._max_gap = 0.0  # longest IMU outage bridged at constant velocity (s) ...
        self._gap_open: tuple[float, float] | None = None  # ... but the latest (start, length)
        self._t_reset = -np.inf  # time of the last discontinuity reset (nothing before counts)
        self._longest_reset = 0.0  # longest stretch a reset skipped (s)
        # Σ uuᵀ over degenerate scans, u the weakest world direction of the position block.
        self._deg_scatter = np.zeros((3, 3))
        im = config.imu
        self.noise = ImuNoise(im.gyro_noise, im.accel_noise, im.gyro_bias_walk, im.accel_bias_walk)
        self.R_LI = np.asarray(im.extrinsic_R, dtype=float)
        self.t_LI = np.asarray(im.extrinsic_t, dtype=float)
        self.map = get_voxel_map(config.map)
        self.x: NavState | None = None
        self.P: np.ndarray | None = None
        self.t_state: float | None = None
        self._accel_scale = 1.0
        # LiDAR-only constant-velocity memory: body rate and world velocity.
        self._cv_w = np.zeros(3)
        self._cv_v = np.zeros(3)
        self.scans_done = 0

    # ------------------------------------------------------------------ input
    def push(self, msg: LidarScan | ImuSample) -> list[ScanResult]:
        """Feed one message (time-ordered stream); returns the scans it completed."""
        if isinstance(msg, ImuSample):
            if not self.use_imu:
                return []
            if self._imu_t and msg.t <= self._imu_t[-1]:
                self._count("imu_out_of_order")
                return []
            g = np.asarray(msg.gyro, dtype=float)
            a = np.asarray(msg.accel, dtype=float)
            if not (np.all(np.isfinite(g)) and np.all(np.isfinite(a))):
                self._count("imu_non_finite")
                return []
            self._imu_t.append(float(msg.t))
            self._imu_g.append(g)
            self._imu_a.append(a)
            self._imu_seen += 1
        elif isinstance(msg, LidarScan):
            self._scans.append(msg)
        return self._drain(final=False)

    def flush(self) -> list[ScanResult]:
        """Process whatever is still buffered (end of the stream)."""
        return self._drain(final=True)

    # ---------------------------------------------------------------- control
    def _drain(self, final: bool) -> list[ScanResult]:
        out: list[ScanResult] = []
        if self.x is None and not self._try_init(final):
            return out
        while self._scans:
            scan = self._scans[0]
            if not self.lidar_only and not final:
                have = self._imu_t[-1] if self._imu_t else -np.inf
                lagging = len(self._scans) > 20  # the IMU stopped: do not hold scans forever
                if have < scan.t_end and not lagging:
                    break
            self._scans.popleft()
            res = self._process(scan)
            if res is not None:
                out.append(res)
        return out

    def _try_init(self, final: bool) -> bool:
        if not self._scans:
            return False
        first_scan = self._scans[0]
        if self.lidar_only:
            self._start(first_scan.t0, np.eye(3), np.zeros(3), None)
            return True
        im = self.cfg.imu
        span = (self._imu_t[-1] - self._imu_t[0]) if self._imu_t else 0.0
        scans_span = self._scans[-1].t0 - first_scan.t0
        if span < im.init_time and not final:
            if not self._imu_t and scans_span > im.init_time + 1.0:
                self._switch_lidar_only("the recording has no IMU data")
                return self._try_init(final)
            return False
        if len(self._imu_t) < 10:
            self._switch_lidar_only("too few IMU samples to initialise")
            return self._try_init(final)
        # The IMU samples must reach the first scan's time: an IMU that started earlier is
        # fine, one whose clock runs elsewhere (not synchronised) cannot be fused.
        lo, hi = self._imu_t[0] - im.max_clock_offset, self._imu_t[-1] + im.max_clock_offset
        offset = self._imu_t[0] - first_scan.t0
        if not lo <= first_scan.t0 <= hi:
            self._switch_lidar_only(
                f"the IMU clock is {offset:+.3f} s from the LiDAR clock (not synchronised)"
            )
            return self._try_init(final)
        t = np.asarray(self._imu_t)
        init = static_init(
            t,
            np.asarray(self._imu_g),
            np.asarray(self._imu_a),
            window=im.init_time,
            fallback=im.fallback_init_time,
            rest_gyro_std=im.rest_gyro_std,
            rest_accel_std=im.rest_accel_std,
            gravity=im.gravity,
        )
        self.init = init
        self._notes.extend(init.warnings)
        self._accel_scale = init.accel_scale
        self._start(first_scan.t0, init.R0, init.gyro_bias, init)
        return True

    def _switch_lidar_only(self, why: str) -> None:
        self._notes.append(f"{why}: running LiDAR-only (constant velocity)")
        self.lidar_only = True
        self.use_imu = False

    def _start(self, t0: float, R0: np.ndarray, bg: np.ndarray | None, init: InitResult | None):
        es = self.cfg.estimator
        self.x = NavState(R=R0.copy(), bg=np.zeros(3) if bg is None else bg.copy())
        if init is not None:
            self.x.g = init.gravity.copy()
            self.x.ba = init.accel_bias.copy()
        n = 6 if self.lidar_only else DIM
        P = np.zeros((n, n))
        P[ROT, ROT] = np.eye(3) * es.init_rot_std**2
        P[POS, POS] = np.eye(3) * 1e-6
        if not self.lidar_only:
            vel_std = es.init_vel_std if (init is None or init.at_rest) else 1.0
            P[VEL, VEL] = np.eye(3) * vel_std**2
            P[BG, BG] = np.eye(3) * es.init_gyro_bias_std**2
            P[BA, BA] = np.eye(3) * es.init_accel_bias_std**2
            P[GRAV, GRAV] = np.eye(3) * es.init_gravity_std**2
        self.P = P
        self.t_state = float(t0)

    # -------------------------------------------------------------- per scan
    def _process(self, scan: LidarScan) -> ScanResult | None:
        assert self.x is not None and self.P is not None and self.t_state is not None
        tm: dict[str, float] = {}
        t_start = time.perf_counter()
        cfg = self.cfg
        pp = cfg.preprocess
        if scan.num_points == 0:  # no time span, nothing to register: the IMU carries on
            self._count("empty_scans")
            return None
        pts_l, times, inten = preprocess(
            scan, pp.blind, pp.max_range, pp.drop_noise_tags, max(1, pp.every_nth)
        )
        t_end = float(scan.t_end)
        if not np.isfinite(t_end) or t_end <= self.t_state + 1e-6:
            self._count("scan_time_not_increasing")
            return None
        if t_end - self.t_state > 1.0 and self.scans_done:
            self._count("time_jumps")
        if len(pts_l) == 0:
            self._count("empty_scans")
        t1 = time.perf_counter()
        tm["preprocess"] = (t1 - t_start) * 1e3

        x_prev, t_prev = self.x, self.t_state
        fit = self._fit(pts_l, times, inten, scan.has_point_times, t_end, None, tm)
        resume = self._discontinuity(float(scan.t0), t_end) if self.scans_done else None
        if resume is not None:
            # Two readings of a stretch without data: the platform went on moving (bridge at
            # constant velocity, as any short gap) or only the clock moved / it stood still
            # (hold the pose). The scan decides: the pose its points fit better wins, and a
            # held pose also gets an inflated covariance for the update to re-localise.
            self._count("discontinuities")
            self._longest_reset = max(self._longest_reset, resume - t_prev)
            held = self._fit(pts_l, times, inten, scan.has_point_times, t_end, resume, tm)
            if held.score >= fit.score:
                fit = held
                self._count("discontinuities_held")
                if self._gap_open is not None and self._gap_open[0] < t_prev:
                    # an outage that ran into this one was bridged only up to the last scan
                    self._gap_open = (self._gap_open[0], t_prev - self._gap_open[0])
                self._t_reset = resume
        if fit.gap is not None:
            self._count("imu_gap_intervals", fit.gap[0])
            self._note_gap(fit.gap[1], fit.gap[2])
        x_new, P_new, q_end, ds, ds_int = fit.x, fit.P, fit.q_end, fit.ds, fit.ds_int
        iterations, n_res = fit.iterations, fit.n_res
        min_eig = min_eig_pos = float("nan")
        res = fit.res
        es = cfg.estimator
        if res is not None:
            if n_res < es.min_residuals:
                self._count("no_effective_points")
            else:
                raw = res.info.get("raw_hth", res.hth)
                min_eig = float(np.linalg.eigvalsh(raw)[0])
                lam_p, V_p = np.linalg.eigh(raw[3:, 3:])  # world frame: H's columns are normals
                min_eig_pos = float(lam_p[0] / max(n_res, 1))
                if min_eig_pos < es.degenerate_eig:
                    self._count("degenerate_scans")
                    self._deg_scatter += np.outer(V_p[:, 0], V_p[:, 0])
        t5 = time.perf_counter()

        if self.lidar_only and self.scans_done and fit.resume is None:  # no rate over a reset
            dt = t_end - t_prev
            self._cv_w = so3_log(x_prev.R.T @ x_new.R) / dt
            self._cv_v = (x_new.p - x_prev.p) / dt
        self.x, self.P, self.t_state = x_new, P_new, t_end
        self._trim_imu(t_end)

        R, p = x_new.R, x_new.p
        if len(ds):
            self.map.insert(ds @ R.T + p, ds_int)
        origin = R @ self.t_LI + p
        self.map.follow(origin)
        t6 = time.perf_counter()
        tm["map"] = (t6 - t5) * 1e3
        tm["total"] = (t6 - t_start) * 1e3
        self.scans_done += 1
        return ScanResult(
            stamp=t_end,
            R=R.copy(),
            p=p.copy(),
            origin=origin,
            points_world=(
                (q_end @ R.T + p).astype(np.float32) if self.keep_points else np.zeros((0, 3))
            ),
            intensity=inten,
            num_points=len(ds),
            num_residuals=n_res,
            iterations=iterations,
            min_eig=min_eig,
            min_eig_pos=min_eig_pos,
            timings_ms=tm,
        )

    def _fit(
        self,
        pts_l: np.ndarray,
        times: np.ndarray,
        inten: np.ndarray,
        has_times: bool,
        t_end: float,
        resume: float | None,
        tm: dict[str, float],
    ) -> _Fit:
        """Predict to ``t_end`` (from ``resume`` with the pose held, if given), deskew,
        downsample and register one scan; no side effects, so two hypotheses can be tried."""
        assert self.x is not None and self.P is not None and self.t_state is not None
        cfg, pp = self.cfg, self.cfg.preprocess
        t1 = time.perf_counter()
        ts, P0, floor = self.t_state, self.P, self._t_reset
        if resume is not None:
            ts, P0, floor = resume, self._inflated(self.P), resume
        gap = None
        if self.lidar_only:
            x_pred, P_pred, seg = self._predict_cv(ts, t_end)
        else:
            x_pred, P_pred, seg, gap = self._predict_imu(self.x, P0, ts, t_end, floor)
        t2 = time.perf_counter()
        tm["propagate"] = tm.get("propagate", 0.0) + (t2 - t1) * 1e3

        q = pts_l @ self.R_LI.T + self.t_LI
        q_end = undistort(q, times, seg, x_pred.R, x_pred.p) if has_times else q
        t3 = time.perf_counter()
        tm["undistort"] = tm.get("undistort", 0.0) + (t3 - t2) * 1e3

        ds, ds_int, ds_cnt = voxel_downsample(
            q_end, pp.scan_voxel, inten.astype(float), return_counts=True
        )
        t4 = time.perf_counter()
        tm["downsample"] = tm.get("downsample", 0.0) + (t4 - t3) * 1e3

        reg, reg_cnt = ds, ds_cnt
        if pp.max_points and len(ds) > pp.max_points:  # a fixed stride keeps it deterministic
            sel = np.linspace(0, len(ds) - 1, pp.max_points).astype(np.int64)
            reg, reg_cnt = ds[sel], ds_cnt[sel]
        fit = _Fit(x_pred, P_pred, q_end, ds, ds_int, gap, resume)
        if len(self.map) == 0:
            if self.scans_done == 0:
                x_pred.p = np.zeros(3)  # the world origin is the first pose
        elif len(ds):
            es = cfg.estimator
            meas = PointToPlane(
                self.map,
                reg,
                np.linalg.norm(reg - self.t_LI, axis=1),
                k=es.num_neighbors,
                max_nn_dist2=es.max_neighbor_dist2,
                plane_threshold=es.plane_threshold,
                s_test=es.s_test,
                robust=es.robust_kernel,
                min_spread=es.min_spread,
                weights=_count_weights(reg_cnt, es.count_weight_cap)
                if es.count_weighting
                else None,
                plane_sigma=es.plane_sigma,
            )
            res = iterated_update(
                x_pred,
                P_pred,
                meas,
                r=es.meas_cov,
                max_iterations=es.max_iterations,
                eps=es.convergence_eps,
                min_residuals=es.min_residuals,
                research_tol=es.research_tol,
                degenerate_eig=es.degenerate_eig if es.degeneracy_guard else 0.0,
            )
            fit.x, fit.P, fit.res = res.state, res.P, res
            fit.iterations, fit.n_res = res.iterations, res.num_residuals
            fit.score = float(res.info.get("inliers", 0.0))
        tm["update"] = tm.get("update", 0.0) + (time.perf_counter() - t4) * 1e3
        return fit

    def _discontinuity(self, t0: float, t_end: float) -> float | None:
        """The time to resume from when [t_state, t_end] holds a stretch with no data longer
        than ``imu.max_gap`` (no IMU sample; LiDAR-only: no scan), else None.

        Bridging such a stretch at constant velocity is right if the platform kept moving,
        but a clock jump of 10 s (the data seamless) lands the pose metres off, beyond the
        reach of the scan-to-map matching; there holding the pose is right. ``_process``
        tries both. An IMU outage while the scans go on is never one: each scan interval
        is short and the LiDAR bridges it.
        """
        assert self.t_state is not None
        mg, ts = self.cfg.imu.max_gap, self.t_state
        if mg <= 0:
            return None
        if self.lidar_only:
            return min(max(ts, t0), t_end) if t0 - ts > mg else None
        T = np.asarray(self._imu_t)
        edges = np.concatenate([[ts], T[(T > ts) & (T < t_end)], [t_end]])
        spans = np.diff(edges)
        k = int(np.argmax(spans))
        if spans[k] <= mg:
            return None
        back = edges[k + 1] if k + 1 < len(edges) - 1 else t_end  # first sample after it
        return min(max(ts, min(back, t0)), t_end)

    def _inflated(self, P: np.ndarray) -> np.ndarray:
        """P after a discontinuity: the held pose (and kept velocity) are much less sure."""
        es = self.cfg.estimator
        P = P.copy()
        eye = np.eye(3)
        P[ROT, ROT] += eye * es.reset_rot_std**2
        P[POS, POS] += eye * es.reset_pos_std**2
        if P.shape[0] > 6:  # the velocity is kept: after a clock jump it is still right
            P[VEL, VEL] += eye * es.reset_vel_std**2
        return P

    def _predict_imu(
        self, x: NavState, P: np.ndarray, ts: float, t_end: float, floor: float
    ) -> tuple[NavState, np.ndarray, Segments, tuple[int, float, float] | None]:
        """Propagate (x, P) from ``ts`` to ``t_end``; also the IMU gap intervals crossed and
        the longest outage (start, length), no outage counted from before ``floor``."""
        T = np.asarray(self._imu_t)
        G = np.asarray(self._imu_g).reshape(-1, 3)
        A = np.asarray(self._imu_a).reshape(-1, 3) * self._accel_scale
        inner = T[(T > ts) & (T < t_end)]
        knots = np.concatenate([[ts], inner, [t_end]])
        info = None
        if len(T) == 0:
            gk = np.zeros((len(knots), 3))
            ak = np.tile(-(x.R.T @ x.g), (len(knots), 1))
            gap = np.ones(len(knots) - 1, bool)
            info = (len(gap), float(ts), float(t_end - ts))
        else:
            gk = np.stack([np.interp(knots, T, G[:, c]) for c in range(3)], axis=1)
            ak = np.stack([np.interp(knots, T, A[:, c]) for c in range(3)], axis=1)
            mids = 0.5 * (knots[:-1] + knots[1:])
            i = np.searchsorted(T, mids)
            prev = np.where(i > 0, T[np.maximum(i - 1, 0)], -np.inf)
            nxt = np.where(i < len(T), T[np.minimum(i, len(T) - 1)], np.inf)
            gap = (nxt - prev) > self.cfg.imu.gap
            # The outage is the time between the samples around it, not this scan interval
            # (a 1 s outage spans ten): from the last sample before it (or the last reset)
            # to the first after it (or, the IMU not back yet, to this scan's end).
            start = np.maximum(np.where(np.isfinite(prev), prev, knots[:-1]), floor)
            outage = np.where(np.isfinite(nxt), nxt, t_end) - start
            if gap.any():
                j = int(np.argmax(np.where(gap, outage, -np.inf)))
                info = (int(gap.sum()), float(start[j]), float(outage[j]))
        return (*propagate(x, P, knots, gk, ak, self.noise, gap), info)

    def _note_gap(self, start: float, length: float) -> None:
        """Record an outage; the latest stays open, as a reset may still cut it short."""
        if self._gap_open is not None and self._gap_open[0] != start:
            self._max_gap = max(self._max_gap, self._gap_open[1])
        length = max(length, self._gap_open[1]) if self._gap_open else length
        self._gap_open = (start, length)

    def _predict_cv(self, ts: float, t_end: float) -> tuple[NavState, np.ndarray, Segments]:
        assert self.x is not None
        dt = t_end - ts
        x = self.x.copy()
        seg = Segments(
            t=np.array([ts]),
            R=x.R[None].copy(),
            p=x.p[None].copy(),
            v=self._cv_v[None].copy(),
            w=self._cv_w[None].copy(),
            acc=np.zeros((1, 3)),
        )
        x.R = x.R @ so3_exp(self._cv_w * dt)
        x.p = x.p + self._cv_v * dt
        lo = self.cfg.lidar_only
        P = np.diag([lo.rot_std**2] * 3 + [lo.pos_std**2] * 3)
        return x, P, seg

    def _trim_imu(self, t_end: float) -> None:
        if not self._imu_t:
            return
        T = self._imu_t
        # Keep the last sample before t_end so the next interval can interpolate from it.
        k = int(np.searchsorted(np.asarray(T), t_end, side="right")) - 1
        if k > 0:
            del self._imu_t[:k], self._imu_g[:k], self._imu_a[:k]

    # --------------------------------------------------------------- report
    def _count(self, key: str, n: int = 1) -> None:
        self._counts[key] = self._counts.get(key, 0) + n

    @property
    def counts(self) -> dict[str, int]:
        return dict(self._counts)

    @property
    def warnings(self) -> list[str]:
        """Human-readable warnings (one per kind of problem, with counts)."""
        msgs = list(self._notes)
        c = self._counts
        text = {
            "empty_scans": "{n} scans had no usable points (all blind, out of range or noise)",
            "scan_time_not_increasing": "{n} scans skipped: their end time did not increase",
            "time_jumps": "{n} time jumps over 1 s between scans",
            "imu_out_of_order": "{n} IMU samples out of order or duplicated, dropped",
            "imu_non_finite": "{n} IMU samples with NaN/inf, dropped",
            "no_effective_points": "{n} scans without enough plane matches: IMU-only pose",
            "degenerate_scans": "{n} scans were geometrically degenerate"
            + self._axis_text()
            + " (the "
            + ("constant-velocity prior" if self.lidar_only else "IMU")
            + " carried the weak directions)",
        }
        for key, fmt in text.items():
            if c.get(key):
                msgs.append(fmt.format(n=c[key]))
        if c.get("discontinuities"):
            held = c.get("discontinuities_held", 0)
            msgs.append(
                f"{c['discontinuities']} stretches over {self.cfg.imu.max_gap:g} s without "
                f"data (longest {self._longest_reset:.3f} s): {held} not bridged, the pose "
                "held (the next scan fit it better: a clock jump or a stop), "
                f"{c['discontinuities'] - held} bridged at constant velocity"
            )
        if c.get("imu_gap_intervals"):
            msgs.append(
                f"IMU gaps: {c['imu_gap_intervals']} intervals without IMU data (longest "
                f"{self._longest_gap:.3f} s), bridged at constant velocity"
            )
        return msgs

    @property
    def _longest_gap(self) -> float:
        return max(self._max_gap, self._gap_open[1] if self._gap_open else 0.0)

    @property
    def degenerate_axis(self) -> list[float] | None:
        """The world direction most degenerate scans could not fix (principal axis of their
        weakest position eigenvectors, sign-free, largest component made positive)."""
        if not self._counts.get("degenerate_scans"):
            return None
        _, V = np.linalg.eigh(self._deg_scatter)
        u = V[:, -1]
        u = u if u[np.argmax(np.abs(u))] > 0 else -u
        return [float(v) for v in u]

    def _axis_text(self) -> str:
        u = self.degenerate_axis
        if u is None:
            return ""
        return ", mostly along [{:.2f}, {:.2f}, {:.2f}] in the world frame".format(
            *(np.round(u, 2) + 0.0)  # + 0.0: no "-0.00"
        )

    @property
    def state(self) -> NavState | None:
        return self.x
