"""Submaps: the run cut into short stretches, each a voxelised cloud in its own level frame.

A submap ends after ``loop_closure.submap_travel`` metres of travel or ``submap_time``
seconds (hovering), whichever comes first; it holds the deskewed points of its scans within
``submap_range`` of each scan's origin, placed by the filter's poses relative to the first
scan (the *anchor*, whose gravity-aligned frame is the submap's frame and the pose graph's
node), thinned to one centroid per ``submap_voxel``. Within a few metres the filter's
relative poses are far better than any loop closure could make them, so a submap is rigid.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from luojia_map.config import LoopClosureConfig
from luojia_map.geometry import invert_pose, make_pose
from luojia_map.loop.se3 import level_frame
from luojia_map.mapping.voxel_map import voxel_downsample


class StageScan(Protocol):
    """What the loop stage reads of a scan (the estimator's ``ScanResult`` has it all)."""

    @property
    def stamp(self) -> float: ...  # end time (s)
    @property
    def R(self) -> np.ndarray: ...  # noqa: N802  (3×3 body → world, as ScanResult names it)
    @property
    def p(self) -> np.ndarray: ...  # body position (world)
    @property
    def pose_cov(self) -> np.ndarray: ...  # the filter's 6×6 pose block of P
    @property
    def origin(self) -> np.ndarray: ...  # the LiDAR's origin (world)
    @property
    def points_world(self) -> np.ndarray: ...  # deskewed points (world)
    @property
    def intensity(self) -> np.ndarray: ...


@dataclass
class ScanTrack:
    """What the loop stage keeps of every scan: its time, body pose and pose covariance."""

    stamps: list[float] = field(default_factory=list)
    poses: list[np.ndarray] = field(default_factory=list)  # 4×4 IMU body → world
    covs: list[np.ndarray] = field(default_factory=list)  # the filter's 6×6 pose block
    submap_of: list[int] = field(default_factory=list)  # the submap each scan belongs to

    def __len__(self) -> int:
        return len(self.stamps)

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        n = len(self)
        return (
            np.asarray(self.stamps, float),
            np.asarray(self.poses, float).reshape(n, 4, 4),
            np.asarray(self.covs, float).reshape(n, 6, 6),
            np.asarray(self.submap_of, np.int64),
        )


@dataclass
class Submap:
    """One stretch of the run: its anchor scan, frame and thinned points."""

    index: int
    anchor_scan: int  # index of its first scan in the run
    stamp: float  # the anchor's time
    body: np.ndarray  # 4×4 anchor body pose (the filter's)
    frame: np.ndarray  # 4×4 its level frame in the odometry world (the graph node)
    travel: float  # path length from the run's start to the anchor (m)
    points: np.ndarray = field(default_factory=lambda: np.zeros((0, 3), np.float32))

    @property
    def nbytes(self) -> int:
        return int(self.points.nbytes)


class SubmapBuilder:
    """Cuts the scans into submaps as they come and thins each one when it is complete."""

    def __init__(self, cfg: LoopClosureConfig) -> None:
        self.cfg = cfg
        self.submaps: list[Submap] = []
        self.track = ScanTrack()
        self._parts: list[np.ndarray] = []
        self._travel = 0.0
        self._last_p: np.ndarray | None = None

    def add(self, scan: StageScan) -> None:
        """One scan: its pose, covariance, LiDAR origin and deskewed world points."""
        stamp, R, p = scan.stamp, scan.R, scan.p
        if self._last_p is not None:
            self._travel += float(np.linalg.norm(p - self._last_p))
        self._last_p = np.asarray(p, float).copy()
        if not self.submaps or self._ends(stamp):
            self._close()
            self.submaps.append(
                Submap(
                    index=len(self.submaps),
                    anchor_scan=len(self.track),
                    stamp=float(stamp),
                    body=make_pose(R, p),
                    frame=level_frame(R, p),
                    travel=self._travel,
                )
            )
        self.track.stamps.append(float(stamp))
        self.track.poses.append(make_pose(R, p))
        self.track.covs.append(np.asarray(scan.pose_cov, float).reshape(6, 6).copy())
        self.track.submap_of.append(len(self.submaps) - 1)
        self._keep_points(scan.origin, scan.points_world)

    def finish(self) -> list[Submap]:
        """Thin the last submap; every submap is complete after this."""
        self._close()
        return self.submaps

    def _ends(self, stamp: float) -> bool:
        cur = self.submaps[-1]
        return (
            self._travel - cur.travel >= self.cfg.submap_travel
            or stamp - cur.stamp >= self.cfg.submap_time
        )

    def _keep_points(self, origin: np.ndarray, points_world: np.ndarray) -> None:
        pts = np.asarray(points_world, float).reshape(-1, 3)
        if not len(pts):
            return
        near = np.sum((pts - origin) ** 2, axis=1) <= self.cfg.submap_range**2
        to_frame = invert_pose(self.submaps[-1].frame)
        local = pts[near] @ to_frame[:3, :3].T + to_frame[:3, 3]
        thinned, _ = voxel_downsample(local, self.cfg.submap_voxel)
        self._parts.append(np.asarray(thinned, np.float32))

    def _close(self) -> None:
        if not self.submaps or not self._parts:
            return
        merged = np.concatenate(self._parts).astype(float)
        thinned, _ = voxel_downsample(merged, self.cfg.submap_voxel)
        self.submaps[-1].points = np.asarray(thinned, np.float32)
        self._parts = []
