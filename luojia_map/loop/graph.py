"""The pose graph: optimised with open3d, then spread from the submaps to every scan.

open3d's global optimisation (Levenberg-Marquardt with Choi et al.'s line process, CVPR
2015) is already a dependency, is maintained, and handles graphs of a few thousand nodes in
well under a second, more than an hour of flight at one submap per few metres. Its line
process down-weights a loop edge by ``(μ / (μ + χ²))²`` and prunes it below 0.25, where χ²
is the edge's residual under its own information after optimisation; open3d sets μ from
``max_correspondence_distance``² times the mean information of the edges, so choosing that
distance as ``sqrt(prune_chi2 / mean)`` makes μ = ``prune_chi2``: a closure is pruned when
the rest of the graph disagrees with it beyond its χ² gate. Odometry edges are certain.

The line process weighs each loop edge by its residual *where the nodes are when it starts*:
from the filter's poses, a correct closure that corrects 0.3 m with 1 cm of registration
noise has χ² ≈ 900 and is weighted out before the graph has moved (measured on the seeded
mine: the return to the start pruned, the drift kept). So the graph is optimised twice: first
with every closure certain (the chain bends to meet them, spreading each correction by the
odometry covariance), then from those poses with the line process, which now sees only what
the closures disagree on among themselves; open3d then re-optimises without the pruned ones.
"""

from __future__ import annotations

import numpy as np
import open3d as o3d

from luojia_map.geometry import invert_pose
from luojia_map.loop.edges import Edge
from luojia_map.loop.se3 import interpolate_pose

_PRUNE_CONFIDENCE = 0.25  # open3d's default edge_prune_threshold


def optimise(
    frames: np.ndarray, chain: list[Edge], loops: list[Edge], prune_chi2: float
) -> tuple[np.ndarray, list[bool]]:
    """Optimised node frames (N, 4, 4) and, per loop edge, whether it survived pruning."""
    bent, _ = _optimise(frames, chain, loops, prune_chi2, prune=False)
    return _optimise(bent, chain, loops, prune_chi2, prune=True)


def _optimise(
    frames: np.ndarray, chain: list[Edge], loops: list[Edge], prune_chi2: float, *, prune: bool
) -> tuple[np.ndarray, list[bool]]:
    """One open3d optimisation from ``frames``; with ``prune``, loop edges go through the
    line process, otherwise every edge is certain."""
    reg = o3d.pipelines.registration
    graph = reg.PoseGraph()
    for F in frames:
        graph.nodes.append(reg.PoseGraphNode(np.asarray(F, float)))
    edges = chain + loops
    infos = [e.information for e in edges]
    for i, (e, info) in enumerate(zip(edges, infos, strict=True)):
        uncertain = prune and i >= len(chain)
        graph.edges.append(reg.PoseGraphEdge(e.source, e.target, e.T, info, uncertain=uncertain))
    mean_info = float(np.mean([info[5, 5] for info in infos]))
    option = reg.GlobalOptimizationOption(
        max_correspondence_distance=float(np.sqrt(prune_chi2 / mean_info)),
        edge_prune_threshold=_PRUNE_CONFIDENCE,
        preference_loop_closure=1.0,
        reference_node=0,
    )
    with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
        reg.global_optimization(
            graph,
            reg.GlobalOptimizationLevenbergMarquardt(),
            reg.GlobalOptimizationConvergenceCriteria(),
            option,
        )
    optimised = np.array([np.asarray(node.pose) for node in graph.nodes])
    if not prune:
        return optimised, [True] * len(loops)
    kept = {(int(e.source_node_id), int(e.target_node_id)) for e in graph.edges if e.uncertain}
    return optimised, [(e.source, e.target) in kept for e in loops]


def scan_poses(
    stamps: np.ndarray,
    poses: np.ndarray,
    submap_of: np.ndarray,
    anchors: np.ndarray,
    frames: np.ndarray,
    optimised: np.ndarray,
) -> np.ndarray:
    """Every scan's pose moved by its submap's correction, blended towards the next one's.

    A node's correction is the world-frame motion ``C = F_opt · F⁻¹`` the optimisation gave
    its frame; a scan between anchors k and k+1 gets C interpolated by time, so the
    trajectory stays continuous across submap boundaries.
    """
    C = optimised @ invert_pose(frames)
    out = np.empty_like(poses)
    t_anchor = stamps[anchors]
    for k in range(len(frames)):
        idx = np.flatnonzero(submap_of == k)
        if not len(idx):
            continue
        if k + 1 < len(frames):
            span = t_anchor[k + 1] - t_anchor[k]
            w = np.clip((stamps[idx] - t_anchor[k]) / span, 0.0, 1.0) if span > 0 else 0 * idx
            corr = interpolate_pose(C[k], C[k + 1], w)
        else:
            corr = np.broadcast_to(C[k], (len(idx), 4, 4))
        out[idx] = corr @ poses[idx]
    return out
