"""numpy reference of the survey smoothing (compiled: ``VoxelCloud.voxels(min_scans, flatness)``).

A voxel's mean does not average range noise away along the surface normal: the voxel's
faces cut the noise (2 cm on a MID-360) into slabs, and a voxel beside the surface holds
only the noise's tail, so its mean sits 3-5 cm off. Across the 3×3×3 voxels around it the
points of a flat patch are many, and their plane is fixed to a millimetre: where that
neighbourhood is flat (its smallest scatter eigenvalue under ``flatness`` of the middle
one), the voxel's mean is projected onto the plane, as moving-least-squares smoothing does;
at edges, corners and thin parts it stays where it is.
"""

from __future__ import annotations

import numpy as np

_SHIFTS = np.array([(a, b, c) for a in (-1, 0, 1) for b in (-1, 0, 1) for c in (-1, 0, 1)])


def onto_surface(xyz: np.ndarray, count: np.ndarray, voxel: float, flatness: float) -> np.ndarray:
    """The voxel means ``xyz`` (with their point counts) projected onto the plane fitted to
    their 3×3×3 voxel neighbourhood where it is flat."""
    n = len(xyz)
    if n < 4:
        return xyz.copy()
    keys = np.floor(xyz / voxel).astype(np.int64)
    lo = keys.min(axis=0) - 1
    span = keys.max(axis=0) - lo + 2
    packed = _pack(keys - lo, span)
    order = np.argsort(packed)
    sorted_keys = packed[order]
    w = count.astype(float)
    sw = np.zeros(n)
    s1 = np.zeros((n, 3))
    s2 = np.zeros((n, 3, 3))
    outer = xyz[:, :, None] * xyz[:, None, :]
    for shift in _SHIFTS:
        q = _pack(keys - lo + shift, span)
        pos = np.minimum(np.searchsorted(sorted_keys, q), n - 1)
        hit = sorted_keys[pos] == q
        j = order[pos[hit]]
        sw[hit] += w[j]
        s1[hit] += w[j, None] * xyz[j]
        s2[hit] += w[j, None, None] * outer[j]
    centre = s1 / sw[:, None]
    cov = s2 / sw[:, None, None] - centre[:, :, None] * centre[:, None, :]
    lam, vec = np.linalg.eigh(cov)
    normal = vec[:, :, 0]
    flat = lam[:, 0] < flatness * lam[:, 1]
    off = np.einsum("ij,ij->i", xyz - centre, normal)
    out = xyz.copy()
    out[flat] -= off[flat, None] * normal[flat]
    return out


def _pack(k: np.ndarray, span: np.ndarray) -> np.ndarray:
    return (k[:, 0] * span[1] + k[:, 1]) * span[2] + k[:, 2]
