"""Repetitive test sites for the loop closure: a ring of identical galleries, a symmetric room.

Both are made to fool a place recogniser. The ring is a square of four plain galleries whose
four corners are the same corner turned by 90°: a submap at one corner fits every corner
equally well. The room is symmetric under a half turn: seen from its centre it fits itself
turned by 180°. Flights are closed-form paths sampled at scan times, and scans are cast from
the true pose at each scan's end (no motion during a scan, no estimator): the loop closure
stage gets the true poses plus whatever drift a test injects.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
import open3d as o3d

from luojia_map.geometry import make_pose
from luojia_map.loop.se3 import rot_z
from luojia_map.sensors import MID360_R_LI, MID360_T_LI
from luojia_map.sim.scenes import Scene
from luojia_map.sim.simulator import SimOptions, Simulation

HEIGHT = 3.0
FLY_Z = 1.5


def _box(
    lo: tuple[float, float, float], hi: tuple[float, float, float]
) -> o3d.geometry.TriangleMesh:
    lo_a, hi_a = np.asarray(lo, float), np.asarray(hi, float)
    m = o3d.geometry.TriangleMesh.create_box(*(hi_a - lo_a))
    m.translate(lo_a)
    return m


def _scene(name: str, parts: list[o3d.geometry.TriangleMesh]) -> Scene:
    mesh = o3d.geometry.TriangleMesh()
    for p in parts:
        mesh += p
    mesh.compute_vertex_normals()
    v = np.asarray(mesh.vertices)
    return Scene(name, mesh, (v.min(0), v.max(0)), np.full(len(mesh.triangles), 0.5))


def _turned(
    parts: list[o3d.geometry.TriangleMesh], quarter: int
) -> list[o3d.geometry.TriangleMesh]:
    R = rot_z(quarter * np.pi / 2)
    out = []
    for p in parts:
        q = o3d.geometry.TriangleMesh(p)
        q.rotate(R, center=(0.0, 0.0, 0.0))
        out.append(q)
    return out


# ----------------------------------------------------------------------------- the ring
RING_HALF = 15.0  # outer walls at ±15 m
RING_WIDTH = 4.0  # gallery width: the inner block spans ±11 m
RING_PATH = RING_HALF - RING_WIDTH / 2  # the centreline at ±13 m
CORNER_RADIUS = 2.0


def ring_scene() -> Scene:
    """Four plain galleries round a solid block; every corner holds the same two features."""
    h, w = RING_HALF, RING_WIDTH
    parts = [
        _box((-h - 1, -h - 1, -0.3), (h + 1, h + 1, 0.0)),  # floor
        _box((-h - 1, -h - 1, HEIGHT), (h + 1, h + 1, HEIGHT + 0.3)),  # roof
        _box((-(h - w), -(h - w), 0.0), (h - w, h - w, HEIGHT)),  # the inner block
    ]
    corner = [
        _box((h, -h - 0.3, 0.0), (h + 0.3, h + 0.3, HEIGHT)),  # one outer wall ...
        _box((h - 1.6, h - 0.9, 0.0), (h - 0.8, h - 0.1, 2.2)),  # a crate in the corner ...
        _box((h - 0.6, h - 2.8, 0.0), (h, h - 2.3, HEIGHT)),  # ... and a pillar on the wall
    ]
    for k in range(4):
        parts += _turned(corner, k)
    return _scene("ring", parts)


@dataclass(frozen=True)
class RingFlight:
    """Round the ring's centreline at ``speed``, from mid-gallery on the +x side heading +y."""

    speed: float = 2.0
    s0: float = RING_PATH - CORNER_RADIUS  # m along the path at t = 0: mid-gallery
    profile: str = "ring"

    @property
    def lap(self) -> float:
        straight = 2 * (RING_PATH - CORNER_RADIUS)
        return 4 * straight + 2 * np.pi * CORNER_RADIUS

    def pose(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Body → world rotations (N, 3, 3) and positions (N, 3) at times ``t``."""
        s = np.mod(self.s0 + np.atleast_1d(np.asarray(t, float)) * self.speed, self.lap)
        straight = 2 * (RING_PATH - CORNER_RADIUS)
        arc = np.pi / 2 * CORNER_RADIUS
        side = np.minimum((s // (straight + arc)).astype(int), 3)
        u = s - side * (straight + arc)
        # the path of side 0 runs up the +x gallery from y = −(half − r) ... then turns left
        y0 = -(RING_PATH - CORNER_RADIUS)
        on_arc = u > straight
        phi = np.clip((u - straight) / CORNER_RADIUS, 0.0, np.pi / 2)
        centre = np.array([RING_PATH - CORNER_RADIUS, -y0])
        turning = centre + CORNER_RADIUS * np.column_stack([np.cos(phi), np.sin(phi)])
        running = np.column_stack([np.full_like(u, RING_PATH), y0 + np.minimum(u, straight)])
        local = np.where(on_arc[:, None], turning, running)
        yaw_local = np.where(on_arc, np.pi / 2 + phi, np.pi / 2)
        R2 = rot_z(side * np.pi / 2)[:, :2, :2]
        xy = np.einsum("nij,nj->ni", R2, local)
        yaw = yaw_local + side * np.pi / 2
        p = np.column_stack([xy, np.full(len(s), FLY_Z)])
        return rot_z(yaw), p


# ----------------------------------------------------------------------------- the room
ROOM_HALF = (6.0, 4.0)


def symmetric_room() -> Scene:
    """A 12 × 8 m room whose furniture repeats under a half turn about its centre."""
    a, b = ROOM_HALF
    parts = [
        _box((-a - 0.3, -b - 0.3, -0.3), (a + 0.3, b + 0.3, 0.0)),
        _box((-a - 0.3, -b - 0.3, HEIGHT), (a + 0.3, b + 0.3, HEIGHT + 0.3)),
    ]
    half = [
        _box((a, -b - 0.3, 0.0), (a + 0.3, b + 0.3, HEIGHT)),  # an end wall
        _box((-a - 0.3, b, 0.0), (a + 0.3, b + 0.3, HEIGHT)),  # a side wall
        _box((3.0, 1.5, 0.0), (4.2, 3.0, 1.0)),  # a table
        _box((1.0, -3.2, 0.0), (1.5, -2.7, HEIGHT)),  # a pillar
        _box((a - 0.5, -2.0, 0.0), (a, -0.5, 1.8)),  # a cabinet
    ]
    parts += half + _turned(half, 2)
    return _scene("symmetric-room", parts)


@dataclass(frozen=True)
class OrbitFlight:
    """An ellipse round the room's centre, one lap every ``period`` seconds."""

    radii: tuple[float, float] = (3.0, 1.3)
    period: float = 20.0
    profile: str = "orbit"

    def pose(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        w = 2 * np.pi / self.period
        phase = w * np.atleast_1d(np.asarray(t, float))
        x, y = self.radii[0] * np.cos(phase), self.radii[1] * np.sin(phase)
        yaw = np.arctan2(self.radii[1] * np.cos(phase), -self.radii[0] * np.sin(phase))
        return rot_z(yaw), np.column_stack([x, y, np.full(len(phase), FLY_Z)])


# ----------------------------------------------------------------------------- scans
@dataclass(frozen=True)
class TrueScan:
    """One scan at its true pose: end time, body pose (4×4), LiDAR origin, world points."""

    stamp: float
    pose: np.ndarray
    origin: np.ndarray
    points_world: np.ndarray
    intensity: np.ndarray


def true_scans(
    scene: Scene, flight: object, duration: float, every: int = 2, seed: int = 0
) -> Iterator[TrueScan]:
    """Every ``every``-th scan of a flight, cast from the true pose at its end time."""
    sim = Simulation(scene, flight, duration, seed, SimOptions(rest=0.0))  # type: ignore[arg-type]
    ends = sim.epoch + sim.scan_end_ns() * 1e-9
    for k in range(0, sim.num_scans, every):
        scan = sim.scan(k, pose_time=float(ends[k]))
        R, p = flight.pose(np.array([ends[k] - sim.epoch]))  # type: ignore[attr-defined]
        R, p = R[0], p[0]
        body = scan.points.astype(float) @ MID360_R_LI.T + MID360_T_LI
        yield TrueScan(
            stamp=float(ends[k]),
            pose=make_pose(R, p),
            origin=R @ MID360_T_LI + p,
            points_world=body @ R.T + p,
            intensity=scan.intensity,
        )
