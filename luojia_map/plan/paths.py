"""Line-of-sight checks and pruning of lattice paths on the inflated grid."""

from __future__ import annotations

import numpy as np

from luojia_map.plan.gridmap import PlanningMap


def segment_free(pmap: PlanningMap, a: np.ndarray, B: np.ndarray) -> np.ndarray:
    """For segments a→B_j (B: (m, 3)), whether every half-cell sample is free (inflated)."""
    B = np.atleast_2d(B)
    length = np.linalg.norm(B - a, axis=1)
    m = int(np.ceil(length.max() / (pmap.res / 2))) + 1 if len(B) else 1
    frac = np.linspace(0.0, 1.0, m + 1)
    pts = a[None, None, :] + frac[None, :, None] * (B - a)[:, None, :]
    hit = pmap.is_blocked(pts.reshape(-1, 3)).reshape(len(B), -1)
    return ~np.asarray(hit.any(axis=1))


def shortcut_path(pmap: PlanningMap, path: np.ndarray, window: int) -> np.ndarray:
    """Greedy line-of-sight pruning: from each kept vertex jump to the farthest visible one
    among the next ``window`` vertices."""
    if len(path) <= 2:
        return path.copy()
    if segment_free(pmap, path[0], path[-1:])[0]:
        return path[[0, -1]]
    keep = [0]
    i = 0
    n = len(path)
    while i < n - 1:
        cand = np.arange(i + 1, min(n, i + 1 + window))
        ok = segment_free(pmap, path[i], path[cand])
        j = int(cand[np.flatnonzero(ok)[-1]]) if ok.any() else i + 1
        keep.append(j)
        i = j
    return path[keep]
