"""Random MID-360-shaped message streams and a PCD writer, for the reader tests and benchmark.

Not a simulator (see ``luojia_map.sim``) nor the geometric stream of :mod:`.box_world` (a box
world seen along a trajectory): points here are random, but shaped like the MID-360's output
(per-point offsets over 0.1 s, reflectivity 0..255, tags, 4 lines, some zero points marking
missing returns), and the IMU is at rest, so readers can be checked exactly against what was
written.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np

from luojia_map.types import STANDARD_GRAVITY, ImuSample, LidarScan

SCAN_RATE_HZ = 10.0
IMU_RATE_HZ = 200.0
#: First stamp: an epoch-like time, as a real recording has.
T_START = 1_700_000_000.0


def random_mid360_messages(
    duration: float = 1.0,
    points_per_scan: int = 2000,
    *,
    seed: int = 0,
    zero_fraction: float = 0.0,
) -> Iterator[LidarScan | ImuSample]:
    """Scans of random points and IMU samples at rest (accel ≈ (0, 0, g) m/s²), in time order.

    ``zero_fraction`` of the points are all-zero (missing returns, which readers drop).
    """
    rng = np.random.default_rng(seed)
    per_scan = round(IMU_RATE_HZ / SCAN_RATE_HZ)
    dt_scan = 1.0 / SCAN_RATE_HZ
    for k in range(round(duration * SCAN_RATE_HZ)):
        t0 = T_START + k * dt_scan
        for j in range(per_scan):
            yield ImuSample(
                t=t0 + j / IMU_RATE_HZ,
                gyro=rng.normal(0.0, 0.01, 3),
                accel=np.array([0.0, 0.0, STANDARD_GRAVITY]) + rng.normal(0.0, 0.02, 3),
            )
        pts = rng.normal(0.0, 5.0, (points_per_scan, 3)).astype(np.float32)
        if zero_fraction > 0:
            pts[rng.random(points_per_scan) < zero_fraction] = 0.0
        yield LidarScan.from_points(
            t0,
            pts,
            offsets=np.sort(rng.uniform(0.0, dt_scan, points_per_scan)).astype(np.float32),
            intensity=rng.integers(0, 256, points_per_scan).astype(np.float32),
            tag=rng.choice(np.array([0, 0x10, 0x01, 0x04], np.uint8), points_per_scan),
            line=rng.integers(0, 4, points_per_scan).astype(np.uint8),
            frame_id="livox_frame",
        )


def write_scan_pcd(path: Path, scan: LidarScan) -> None:
    """A binary PCD with x y z intensity and absolute ``time_stamp`` seconds (Velodyne-style)."""
    n = scan.num_points
    arr = np.zeros(
        n, [("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("intensity", "<f4"), ("time_stamp", "<f8")]
    )
    for i, k in enumerate("xyz"):
        arr[k] = scan.points[:, i]
    arr["intensity"] = scan.intensity
    arr["time_stamp"] = scan.t0 + scan.offsets.astype(np.float64)
    head = (
        "# .PCD v0.7\nVERSION 0.7\nFIELDS x y z intensity time_stamp\nSIZE 4 4 4 4 8\n"
        f"TYPE F F F F F\nCOUNT 1 1 1 1 1\nWIDTH {n}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\n"
        f"POINTS {n}\nDATA binary\n"
    )
    path.write_bytes(head.encode() + arr.tobytes())
