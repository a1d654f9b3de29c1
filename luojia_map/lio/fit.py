"""One scan registered under one hypothesis: predict, deskew, downsample, match (no side effects).

Nothing here changes the estimator, the map or the motion model, so the estimator can try a
scan twice (bridged across a stretch without data, and with the pose held) and keep the fit
that matches better.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from luojia_map.config import MapConfig
from luojia_map.lio.ieskf import ConsiderFn, UpdateResult, iterated_update
from luojia_map.lio.imu_buffer import ImuGaps
from luojia_map.lio.matching import Guard, PointToPlane, Visibility
from luojia_map.lio.predictor import Mode, Predictor
from luojia_map.lio.scan import undistort
from luojia_map.lio.state import BA, DIM, GRAV, POS, NavState
from luojia_map.lio.stretches import carried_direction
from luojia_map.mapping.voxel_map import VoxelMap, voxel_downsample


@dataclass(frozen=True)
class PreparedScan:
    """A scan's usable points (LiDAR frame, filtered) and its time span."""

    points: np.ndarray  # (N, 3)
    times: np.ndarray  # (N,) per-point times
    intensity: np.ndarray  # (N,)
    has_times: bool  # False: the scan is instantaneous, no deskew
    t0: float
    t_end: float
    # the valid points every_nth leaves out (points, times, intensity), kept for the survey
    # cloud (survey.every_point_beyond): deskewed with the same prediction, never registered
    rest: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None


@dataclass(frozen=True)
class Estimate:
    """The filter's state and covariance at time ``t``."""

    x: NavState
    P: np.ndarray
    t: float


@dataclass(frozen=True)
class Conditioning:
    """How firmly a scan's plane matches fix the pose (from HᵀH of the final iteration)."""

    min_eig: float  # λmin of the 6×6 HᵀH the update used
    min_eig_pos: float  # λmin of the plane normals' information Σ w nnᵀ, per residual
    weakest: np.ndarray  # world direction of that smallest eigenvalue
    visibility: Visibility  # what the scan saw along each direction


@dataclass
class Fit:
    """One scan registered under one prediction."""

    x: NavState
    P: np.ndarray
    q_end: np.ndarray  # deskewed points, IMU frame at the scan end
    ds: np.ndarray  # their voxel centroids
    ds_int: np.ndarray
    gaps: ImuGaps | None  # IMU intervals the prediction bridged at constant velocity
    resume: float | None  # the pose was held from this time (a discontinuity), or None
    res: UpdateResult | None = None  # the LiDAR update, None when there was none
    visibility: Visibility | None = None  # of the update's last linearisation
    iterations: int = 0
    n_res: int = 0
    score: float = 0.0  # robust inlier count of the final match: higher fits better
    timings_ms: dict[str, float] = field(default_factory=dict)
    rest_end: np.ndarray | None = None  # PreparedScan.rest deskewed as q_end (survey only)

    def conditioning(self) -> Conditioning | None:
        """How well the update's planes fixed the pose (None without an update)."""
        if self.res is None or self.visibility is None:
            return None
        vis = self.visibility
        return Conditioning(
            min_eig=float(np.linalg.eigvalsh(self.res.hth)[0]),
            min_eig_pos=float(vis.information[0] / max(self.n_res, 1)),
            weakest=vis.directions[0].copy(),
            visibility=vis,
        )


def _count_weights(counts: np.ndarray, cap: int) -> np.ndarray:
    """Information of a voxel centroid grows with its raw points (variance σ²/n); capped,
    normalised to mean 1 so ``meas_cov`` keeps its meaning."""
    w = np.minimum(counts, cap).astype(float)
    return w / w.mean()


class ScanFitter:
    """Predicts, deskews, downsamples and matches a scan against the local map."""

    def __init__(self, cfg: MapConfig, local_map: VoxelMap) -> None:
        self._pp = cfg.preprocess
        self._es = cfg.estimator
        self._map = local_map
        self._R_LI = np.asarray(cfg.imu.extrinsic_R, dtype=float)
        self._t_LI = np.asarray(cfg.imu.extrinsic_t, dtype=float)
        es = cfg.estimator
        self._floor = np.array([es.map_floor_rot**2] * 3 + [es.map_floor_pos**2] * 3)

    def fit(
        self,
        scan: PreparedScan,
        start: Estimate,
        resume: float | None,
        predictor: Predictor,
        first: bool,
    ) -> Fit:
        """Register ``scan`` predicted from ``start`` (``resume``: the pose held from then).

        The ``first`` scan of a run, with an empty map, only fixes the world origin.
        """
        tm: dict[str, float] = {}
        t1 = time.perf_counter()
        pred = predictor.predict(start.x, start.P, start.t, scan.t_end)
        t2 = time.perf_counter()
        tm["propagate"] = (t2 - t1) * 1e3

        q = scan.points @ self._R_LI.T + self._t_LI
        x_pred = pred.x
        q_end = undistort(q, scan.times, pred.segments, x_pred.R, x_pred.p) if scan.has_times else q
        t3 = time.perf_counter()
        tm["undistort"] = (t3 - t2) * 1e3

        ds, ds_int, ds_cnt = voxel_downsample(
            q_end, self._pp.scan_voxel, scan.intensity.astype(float), return_counts=True
        )
        t4 = time.perf_counter()
        tm["downsample"] = (t4 - t3) * 1e3

        fit = Fit(x_pred, pred.P, q_end, ds, ds_int, pred.gaps, resume, timings_ms=tm)
        if scan.rest is not None:
            rq = scan.rest[0] @ self._R_LI.T + self._t_LI
            fit.rest_end = (
                undistort(rq, scan.rest[1], pred.segments, x_pred.R, x_pred.p)
                if scan.has_times
                else rq
            )
        if len(self._map) == 0:
            if first:
                x_pred.p = np.zeros(3)  # the world origin is the first pose
        elif len(ds):
            gated = predictor.mode is Mode.LIDAR_INERTIAL
            res, fit.visibility = self._update(x_pred, pred.P, ds, ds_cnt, gated)
            fit.x, fit.P, fit.res = res.state, res.P, res
            fit.iterations, fit.n_res = res.iterations, res.num_residuals
            fit.score = float(res.info.get("inliers", 0.0))
        tm["update"] = (time.perf_counter() - t4) * 1e3
        return fit

    def _update(
        self, x: NavState, P: np.ndarray, ds: np.ndarray, counts: np.ndarray, gated: bool
    ) -> tuple[UpdateResult, Visibility | None]:
        """The iterated point-to-plane update of the predicted (x, P) with the centroids, and
        what the last linearisation saw along each direction."""
        es, max_points = self._es, self._pp.max_points
        if max_points and len(ds) > max_points:  # a fixed stride keeps it deterministic
            sel = np.linspace(0, len(ds) - 1, max_points).astype(np.int64)
            ds, counts = ds[sel], counts[sel]
        meas = PointToPlane(
            self._map,
            ds,
            np.linalg.norm(ds - self._t_LI, axis=1),
            k=es.num_neighbors,
            max_nn_dist2=es.max_neighbor_dist2,
            plane_threshold=es.plane_threshold,
            s_test=es.s_test,
            robust=es.robust_kernel,
            min_spread=es.min_spread,
            weights=_count_weights(counts, es.count_weight_cap) if es.count_weighting else None,
            plane_sigma=es.plane_sigma,
            guard=self._guard(P, gated),
        )
        res = iterated_update(
            x,
            P,
            meas,
            r=es.meas_cov,
            max_iterations=es.max_iterations,
            eps=es.convergence_eps,
            min_residuals=es.min_residuals,
            research_tol=es.research_tol,
            information_floor=self._floor if es.degeneracy_guard else None,
            consider=self._consider(meas) if gated and es.degeneracy_guard else None,
        )
        return res, meas.visibility

    def _consider(self, meas: PointToPlane) -> ConsiderFn:
        """The Schmidt update of a scan that leaves a direction u to the IMU.

        Along u the scan sees nothing; what moves the accelerometer bias and gravity along it
        in a full update is the correlation the junction left between them, the attitude and
        the position: in a gallery the scan's attitude is measured against a map the filter
        built itself, tilted by its own past errors, and through that correlation every tilt
        of that map would be taken for a bias (or a gravity) along u, which the IMU then
        integrates into the dead reckoning along u. So the bias along u (body frame, Rᵀu) and
        gravity along u (world) keep their prior estimates and variances in such a scan; the
        junctions, where u is seen, estimate them.
        """
        es = self._es

        def consider(x: NavState, hth: np.ndarray, info: dict[str, Any]) -> np.ndarray | None:
            u = carried_direction(meas.visibility, hth, es.meas_cov, es.carried_std)
            if u is None:
                return None
            E = np.eye(DIM)
            b = x.R.T @ u
            E[BA, BA] -= np.outer(b, b)
            E[GRAV, GRAV] -= np.outer(u, u)
            return E

        return consider

    def _guard(self, P: np.ndarray, gated: bool) -> Guard:
        """The degeneracy guard (when on) and, when ``gated``, the covariance gate for the
        prior ``P`` (only a propagated covariance: the LiDAR-only prior is a fixed guess)."""
        es = self._es
        align = es.alignment_min if es.degeneracy_guard else 0.0
        pos_cov = P[POS, POS].copy() if es.gate_sigma > 0 and gated else None
        return Guard(align, es.axis_points, es.weak_points, pos_cov, es.gate_sigma)
