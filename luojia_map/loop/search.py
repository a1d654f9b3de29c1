"""Loop candidates: where the graph's uncertainty lets a query submap be, and the checks
that keep a closure consistent with the graph.

The prior of a query q relative to an earlier submap j is the graph's most certain path
between them: the odometry chain, or the chain to an accepted closure, across it, and the
chain from its other end. World-frame covariances of a chain's edges add (first order), so
a prefix sum over the chain gives every path's covariance at once, vectorised over j. A
submap is a candidate when its place (within ``place_radius``) lies inside the χ² gate of
that covariance, it lies at least ``min_loop_travel`` back along the path, and the path is
unsure enough (``min_path_std``) for a closure to add anything. One candidate is kept per
distinct place, nearest places first.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from luojia_map.config import LoopClosureConfig
from luojia_map.geometry import invert_pose
from luojia_map.loop.edges import Edge
from luojia_map.loop.se3 import adjoint, pose_error, transport


@dataclass(frozen=True)
class Priors:
    """Every node's prior relative to a query: ``T[j]`` maps the query frame into j's."""

    T: np.ndarray  # (N, 4, 4)
    cov: np.ndarray  # (N, 6, 6), right perturbation in the query frame

    def position_cov(self, j: int) -> np.ndarray:
        """The 3×3 covariance of the query's origin in j's frame."""
        R = self.T[j, :3, :3]
        return R @ self.cov[j, 3:, 3:] @ R.T


class GraphPriors:
    """Relative poses and covariances along the odometry chain and the accepted closures."""

    def __init__(self, frames: np.ndarray, chain: list[Edge]) -> None:
        self.frames = np.asarray(frames, float)
        world = [transport(adjoint(self.frames[e.source]), e.cov) for e in chain]
        self._S = np.concatenate([np.zeros((1, 6, 6)), np.cumsum(np.array(world), axis=0)])
        self.loops: list[tuple[Edge, np.ndarray]] = []  # each with its world covariance

    def set_loops(self, edges: list[Edge]) -> None:
        """The closures the priors may run through (those the graph has accepted so far)."""
        self.loops = [(e, transport(adjoint(self.frames[e.source]), e.cov)) for e in edges]

    def _chain(self, a: int, b: np.ndarray) -> np.ndarray:
        """World covariance of the chain from node a to each node of ``b``."""
        S = self._S
        return np.where((b > a)[:, None, None], S[b] - S[a], S[a] - S[b])

    def from_node(self, q: int) -> Priors:
        """Every node's prior relative to node ``q`` along its most certain path."""
        n = len(self.frames)
        nodes = np.arange(n)
        L_q = self.frames[q]
        inv_frames = invert_pose(self.frames)
        T = inv_frames @ L_q
        world = self._chain(q, nodes)
        to_q = adjoint(invert_pose(L_q))
        cov = transport(to_q, world)
        for edge, loop_world in self.loops:
            via = (
                self._chain(q, np.array([edge.source]))[0]
                + loop_world
                + self._chain(edge.target, nodes)
            )
            via_q = transport(to_q, via)
            better = np.trace(via_q[:, 3:, 3:], axis1=1, axis2=2) < np.trace(
                cov[:, 3:, 3:], axis1=1, axis2=2
            )
            if better.any():
                M = self.frames[edge.target] @ edge.T @ inv_frames[edge.source] @ L_q
                T[better] = inv_frames[better] @ M
                cov[better] = via_q[better]
        return Priors(T, cov)


def candidates(q: int, priors: Priors, travel: np.ndarray, cfg: LoopClosureConfig) -> list[int]:
    """The earlier submaps worth verifying for query ``q``, one per place, nearest first."""
    earlier = np.flatnonzero(travel[q] - travel[:q] >= cfg.min_loop_travel)
    if not len(earlier):
        return []
    T, cov = priors.T[earlier], priors.cov[earlier]
    t = T[:, :3, 3]
    R = T[:, :3, :3]
    cov_t = R @ cov[:, 3:, 3:] @ np.swapaxes(R, 1, 2)
    dist = np.linalg.norm(t, axis=1)
    shrink = np.maximum(0.0, 1.0 - cfg.place_radius / np.maximum(dist, 1e-9))
    v = t * shrink[:, None]
    m2 = np.einsum("ni,ni->n", v, np.linalg.solve(cov_t, v[:, :, None])[:, :, 0])
    lever = cov[:, 2, 2] * cfg.place_radius**2  # a heading error moves the place's points
    unsure = np.sqrt(np.linalg.eigvalsh(cov_t)[:, -1] + lever) >= cfg.min_path_std
    keep = (m2 <= cfg.gate_chi2) & unsure
    order = np.argsort(dist[keep])
    picked: list[int] = []
    places: list[np.ndarray] = []
    for j, T_jq in zip(earlier[keep][order], T[keep][order], strict=True):
        where = invert_pose(T_jq)[:3, 3]  # j's origin seen from the query
        if any(np.linalg.norm(where - p) < cfg.place_radius for p in places):
            continue
        picked.append(int(j))
        places.append(where)
        if len(picked) >= cfg.max_candidates:
            break
    return picked


def chi2(delta: np.ndarray, cov: np.ndarray) -> float:
    """Mahalanobis² of a 6-vector under a covariance."""
    return float(delta @ np.linalg.solve(cov, delta))


def consistent_with_prior(
    T_prior: np.ndarray, cov_prior: np.ndarray, T_fit: np.ndarray, cov_fit: np.ndarray
) -> float:
    """χ² of a registration against the graph's prior for the same relative pose."""
    return chi2(pose_error(T_prior, T_fit), cov_prior + cov_fit)


def pairwise_chi2(prior_12: np.ndarray, cov_12: np.ndarray, fit_1: Edge, fit_2: Edge) -> float:
    """χ² of two closures of one query against the graph's prior between their matches.

    Closures q→j₁ (T₁) and q→j₂ (T₂) imply ``T₁·T₂⁻¹`` for j₂→j₁; two places that both
    fit a query but sit where the graph says they cannot both be (a look-alike corner of a
    ring) fail this test (pairwise consistency, as PCM, Mangelson et al. ICRA 2018).
    """
    implied = fit_1.T @ invert_pose(fit_2.T)
    A = adjoint(fit_2.T)
    return chi2(pose_error(prior_12, implied), cov_12 + transport(A, fit_1.cov + fit_2.cov))
