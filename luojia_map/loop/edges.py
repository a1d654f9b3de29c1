"""The pose graph's edges, and the odometry edges' covariance composed from the filter's P.

The filter's pose covariance P is its uncertainty *relative to its own map*, and it mixes two
things. Where the scans fix the pose, P settles at the registration noise R, independent from
scan to scan: two anchors differ by two such errors. Where the scans cannot fix a direction
(a gallery's axis, issue 12), the IMU carries it and P grows by the drift W it accumulates,
which later scans inherit. Modelling ``P_k = R + W_k`` with R the noise of the best-fixed
scans (per world axis, the 1st percentile of the run's variances) and ``W_k = (P_k − R)₊``,
the relative pose of anchors a and b has the world-frame covariance

    Σ_ab = |W_b − W_a| + 2·R,

the drift gained between them (or shed, when the filter re-localises and the two ends are
independent again) plus each end's own noise. Both P are first moved into the world frame
(:func:`~luojia_map.loop.se3.filter_to_world`), and Σ_ab into the frame of b, where an open3d
edge's error lives.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from luojia_map.geometry import invert_pose
from luojia_map.loop.se3 import filter_to_world, psd_part, sym_abs, transport
from luojia_map.loop.submaps import ScanTrack, Submap

_NOISE_PERCENTILE = 1.0


@dataclass(frozen=True)
class Edge:
    """A relative pose between two graph nodes: ``T = frame(target)⁻¹ · frame(source)``.

    ``cov`` is the 6×6 covariance of its right perturbation, (ω, ρ) in the source frame.
    """

    source: int
    target: int
    T: np.ndarray
    cov: np.ndarray

    @property
    def information(self) -> np.ndarray:
        return np.linalg.inv(self.cov)


def registration_noise(track: ScanTrack) -> np.ndarray:
    """R: per axis (world frame), the 1st percentile of the filter's pose variance.

    A low percentile, not the median: where the drift grows all run long (a mine's
    galleries, a loop flown with a gyro bias), most scans carry drift, and only the
    best-fixed few show the noise alone. On the seeded mine the 0th to 10th percentiles
    agree within 10 %; on a run whose drift grows from the start the 10th already holds
    drift, and 2·R summed over every edge then inflated the heading prior of a ring's
    return threefold, wide enough to let a look-alike corner turned by 90° through.
    """
    _, poses, covs, _ = track.arrays()
    ok = np.isfinite(covs).all(axis=(1, 2))
    if not ok.any():
        raise ValueError("no scan has a finite pose covariance")
    world = np.array(
        [filter_to_world(T[:3, :3], P) for T, P in zip(poses[ok], covs[ok], strict=True)]
    )
    return np.diag(np.percentile(np.diagonal(world, axis1=1, axis2=2), _NOISE_PERCENTILE, axis=0))


def odometry_edges(submaps: list[Submap], track: ScanTrack) -> list[Edge]:
    """One edge from every submap to the one before, its covariance from the filter's P."""
    if len(submaps) < 2:
        return []
    _, poses, covs, _ = track.arrays()
    noise = registration_noise(track)
    drift = []
    for sm in submaps:
        k = sm.anchor_scan
        known = np.isfinite(covs[k]).all()  # a scan without P: taken as drift-free
        drift.append(
            psd_part(filter_to_world(poses[k][:3, :3], covs[k]) - noise) if known else 0 * noise
        )
    edges = []
    for a, b in itertools.pairwise(submaps):
        world = sym_abs(drift[b.index] - drift[a.index]) + 2.0 * noise
        to_b = np.zeros((6, 6))
        to_b[:3, :3] = to_b[3:, 3:] = b.frame[:3, :3].T
        edges.append(
            Edge(
                source=b.index,
                target=a.index,
                T=invert_pose(a.frame) @ b.frame,
                cov=transport(to_b, world),
            )
        )
    return edges
