"""Verification of a loop candidate: register the two submaps and judge the fit.

open3d's point-to-plane ICP (the candidate's normals; a Tukey kernel against what only one
of them saw) refines the starting pose at three correspondence distances. The fit is then
measured on its own terms: the *overlap* (share of the smaller submap's points that lie on
the other's surface), the point-to-plane RMSE of those points and how firmly the planes fix
every direction (``min_constraint``: the smallest eigenvalue of Σ n·nᵀ per point; a plain
gallery's axis has none). Its covariance is the inverse of the point-to-plane information
JᵀJ/σ², with σ the fit's RMSE and the count of independent residuals taken as the occupied
``correlation_length`` cells: neighbouring residuals share a surface and a range error, and
counting each voxel as independent would make a closure look a hundred times surer than it
is. To it is added a systematic floor, ``closure_floor`` in position (and that over the
matched points' RMS distance from the query's origin in rotation: the lever a surface's
offset turns the fit by, 4 m in a room, not the 20 m ``submap_range``): two visits voxelise
a surface from different viewpoints, and their centroids differ by about that much whatever
the point count (measured on the simulated lab, corridor and cave: ~1 cm, vertical errors the
largest).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import open3d as o3d
from scipy.spatial import cKDTree

from luojia_map.config import LoopClosureConfig
from luojia_map.mapping.voxel_map import voxel_keys

_RMSE_FLOOR = 0.005  # m; a fit is never taken as surer than the range noise allows
_ICP_ITERATIONS = 30


@dataclass(frozen=True)
class Fit:
    """The registration of a query submap onto a candidate, with its figures of merit."""

    T: np.ndarray  # 4×4 query frame → candidate frame
    overlap: float
    rmse: float
    min_constraint: float
    cov: np.ndarray  # 6×6, right perturbation (ω, ρ) in the query frame
    matched: int


@dataclass(frozen=True)
class Surface:
    """A submap ready to be registered onto: its cloud with normals and how well it is
    constrained on its own (λmin of Σ n·nᵀ per point: a plain gallery has ~0 along its axis,
    and no registration onto or of it can fix that direction)."""

    cloud: o3d.geometry.PointCloud
    constraint: float

    @classmethod
    def of(cls, points: np.ndarray, voxel: float) -> Surface:
        pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points, float)))
        pc.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=3.0 * voxel, max_nn=20))
        n = np.asarray(pc.normals)
        constraint = float(np.linalg.eigvalsh(n.T @ n / max(len(n), 1))[0]) if len(n) else 0.0
        return cls(pc, constraint)


def register(
    query: np.ndarray, match: Surface, init: np.ndarray, cfg: LoopClosureConfig
) -> Fit | None:
    """ICP of ``query`` onto ``match`` from ``init``; None when too few points correspond.

    The first, widest pass runs on a thinned query (twice the voxel): it only has to bring
    the clouds within reach of the finer passes, and a start that ends it with less than
    half the overlap asked for is given up there.
    """
    reg = o3d.pipelines.registration
    voxel = cfg.submap_voxel
    src = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(query, float)))
    final = 1.5 * voxel
    T = np.asarray(init, float)
    criteria = reg.ICPConvergenceCriteria(1e-4, 1e-4, _ICP_ITERATIONS)
    for level, dist in enumerate((max(cfg.icp_reach, 2 * final), 2 * final, final)):
        est = reg.TransformationEstimationPointToPlane(reg.TukeyLoss(k=dist))
        cloud = src.voxel_down_sample(2 * voxel) if level == 0 else src
        res = reg.registration_icp(cloud, match.cloud, dist, T, est, criteria)
        T = np.asarray(res.transformation)
        if level == 0 and res.fitness < 0.5 * cfg.min_overlap:
            return None
    return _judge(np.asarray(query, float), match.cloud, T, final, cfg)


def _judge(
    query: np.ndarray,
    tgt: o3d.geometry.PointCloud,
    T: np.ndarray,
    dist: float,
    cfg: LoopClosureConfig,
) -> Fit | None:
    """Overlap, RMSE, constraint and covariance of the fit ``T`` (correspondences ≤ dist)."""
    target = np.asarray(tgt.points)
    normals = np.asarray(tgt.normals)
    moved = query @ T[:3, :3].T + T[:3, 3]
    d_q, nn = cKDTree(target).query(moved, distance_upper_bound=dist)
    hit = np.isfinite(d_q)
    if hit.sum() < 6:
        return None
    d_t, _ = cKDTree(moved).query(target, distance_upper_bound=dist)
    smaller_share = hit.mean() if len(query) <= len(target) else np.isfinite(d_t).mean()
    pair = np.asarray(nn)[hit]
    n_w = normals[pair]
    r = np.einsum("ij,ij->i", n_w, moved[hit] - target[pair])
    rmse = float(np.sqrt(np.mean(r**2)))
    n_q = n_w @ T[:3, :3]  # the normals in the query frame (Rᵀn)
    p_q = query[hit]
    J = np.hstack([np.cross(p_q, n_q), n_q])
    constraint = float(np.linalg.eigvalsh(n_q.T @ n_q / len(n_q))[0])
    independent = len(np.unique(voxel_keys(p_q, cfg.correlation_length)))
    info = J.T @ J / max(rmse, _RMSE_FLOOR) ** 2 * (independent / len(p_q))
    if np.linalg.cond(info) > 1e12:
        return None
    floor = cfg.closure_floor
    lever = max(float(np.sqrt(np.mean(np.sum(p_q**2, axis=1)))), cfg.submap_voxel)
    systematic = np.diag([(floor / lever) ** 2] * 3 + [floor**2] * 3)
    return Fit(
        T=T,
        overlap=float(smaller_share),
        rmse=rmse,
        min_constraint=constraint,
        cov=np.linalg.inv(info) + systematic,
        matched=int(hit.sum()),
    )


def why_rejected(fit: Fit | None, cfg: LoopClosureConfig) -> str | None:
    """The first acceptance test the fit fails, None when it passes them all."""
    if fit is None:
        return "no overlap"
    if fit.overlap < cfg.min_overlap:
        return "overlap"
    if fit.rmse > cfg.max_rmse:
        return "rmse"
    if fit.min_constraint < cfg.min_constraint:
        return "degenerate"
    return None
