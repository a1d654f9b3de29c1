"""Tell g from m/s² by the median acceleration norm of an IMU's first samples (≈ 1 g at rest)."""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np

from luojia_map.io.codec import DecodeError, decode_imu
from luojia_map.io.source import Raw
from luojia_map.types import STANDARD_GRAVITY

#: Accepted ``imu_units`` settings: detect, or force g or m/s².
IMU_UNITS = ("auto", "g", "mps2")
#: IMU samples looked at for the unit decision (the recording starts at rest, usually).
UNIT_SAMPLES = 200
#: Median norms read as g, and as m/s², without a warning.
G_NORMS = (0.5, 2.0)
MPS2_NORMS = (5.0, 20.0)


def accel_norms(raws: Iterable[Raw], limit: int = UNIT_SAMPLES) -> list[float]:
    """|accel| of the first ``limit`` decodable, plausible IMU messages of ``raws``."""
    norms: list[float] = []
    for raw in raws:
        try:
            _, _, acc = decode_imu(raw.data, raw.cdr)
        except DecodeError:
            continue
        if np.isfinite(acc).all() and np.abs(acc).max() < 1e6:
            norms.append(float(np.linalg.norm(acc)))
        if len(norms) >= limit:
            break
    return norms


def units_from_norms(norms: list[float], topic: str) -> tuple[str, str | None]:
    """``("g" | "mps2", warning or None)`` for the acceleration norms of IMU ``topic``.

    A median between the two bands goes to the nearer one (in log scale), with a warning.
    """
    if not norms:
        return "mps2", f"IMU topic {topic} has no readable sample; assuming m/s²"
    m = float(np.median(norms))
    if G_NORMS[0] <= m <= G_NORMS[1]:
        return "g", None
    if MPS2_NORMS[0] <= m <= MPS2_NORMS[1]:
        return "mps2", None
    m_pos = max(m, 1e-9)
    guess = "g" if abs(math.log(m_pos)) < abs(math.log(m_pos / STANDARD_GRAVITY)) else "mps2"
    return guess, (
        f"IMU |accel| at the start is {m:.3g}, neither ≈1 (g) nor ≈9.8 (m/s²); assuming "
        f"{guess} (override with --imu-units)"
    )
