"""numpy reference of livox CustomMsg point decoding: a structured view of the buffer."""

from __future__ import annotations

import numpy as np

from luojia_map.io.codec import _CUSTOM_POINT as CUSTOM_POINT  # the wire layout


def custom_points(
    buf: bytes | memoryview, offset: int, n: int, stride: int, big_endian: bool
) -> tuple[np.ndarray, ...]:
    """The compiled ``custom_points``: (N, 3) float32 points, offsets (s, float32),
    intensity (float32), tag and line of the real returns (0 < x² + y² + z² < inf)."""
    dt = CUSTOM_POINT.newbyteorder(">") if big_endian else CUSTOM_POINT
    arr = np.ndarray((n,), dtype=dt, buffer=buf, offset=offset, strides=(stride,))
    pts = np.stack([arr["x"], arr["y"], arr["z"]], axis=1).astype(np.float32)
    r2 = np.einsum("ij,ij->i", pts, pts)
    keep = (r2 > 0) & (r2 < np.inf)
    sel = arr[keep]
    return (
        pts[keep],
        (sel["offset_time"] * 1e-9).astype(np.float32),
        sel["reflectivity"].astype(np.float32),
        np.ascontiguousarray(sel["tag"]),
        np.ascontiguousarray(sel["line"]),
    )
