"""People walking through the simulator's scenes: they occlude the LiDAR, and say who was where.

A person is an upright cylinder (0.22 m radius, 1.75 m tall: shoulders, not a stick) standing
on the floor, walking back and forth along a straight segment with a smooth sinusoidal pace
(at most ``speed`` m/s). Each beam is tested against every body at the beam's own firing time,
so a walker smears across a scan exactly as a real one does. The same model is the ground
truth the survey tests label returns with (:meth:`People.distance`) and check the occupancy
grid against (:meth:`People.on_path`).

The walks are scene-specific (site frame, moved into the world frame of the scene's flights)
and chosen clear of the drone's own flight path and of the furniture.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from luojia_map.errors import InputError
from luojia_map.sim.scenes import start_pose

RADIUS = 0.22  # m; half a person's shoulder width
HEIGHT = 1.75  # m
ALBEDO = 0.5  # clothing's diffuse reflectance in the reflectivity model
SPEED = 1.2  # m/s; the fastest a walker goes (mid-segment)

#: Per scene, walks as (x0, y0, x1, y1, floor z) in the site frame; the n-th person takes the
#: n-th walk. The lab's run beside the walls, outside the flight's orbit around the pillar;
#: the corridor's along its sides, leaving the middle to the drone.
WALKS: dict[str, tuple[tuple[float, float, float, float, float], ...]] = {
    "lab": (
        (1.5, 0.6, 4.2, 0.6, 0.0),
        (1.8, 4.25, 4.6, 4.25, 0.0),
        (5.55, 1.5, 5.55, 3.1, 0.0),
    ),
    "corridor": (
        (8.0, 0.62, 20.0, 0.62, 0.0),
        (12.0, -0.62, 26.0, -0.62, 0.0),
        (18.0, 0.62, 30.0, 0.62, 0.0),
    ),
}


@dataclass(frozen=True)
class Walker:
    """One person: the ends of the walk (world xy), the floor height and the pace."""

    a: np.ndarray
    b: np.ndarray
    floor_z: float
    omega: float  # rad/s of the back-and-forth
    phase: float

    def centre(self, tau: np.ndarray) -> np.ndarray:
        """(n, 2) world xy of the body's axis at times ``tau`` (s after the recording start)."""
        s = 0.5 + 0.5 * np.sin(self.omega * np.asarray(tau, float) + self.phase)
        return self.a + s[:, None] * (self.b - self.a)


class People:
    """The walkers of one simulated flight."""

    def __init__(self, walkers: list[Walker]) -> None:
        self.walkers = walkers

    def __len__(self) -> int:
        return len(self.walkers)

    def occlude(
        self, origin: np.ndarray, d: np.ndarray, tau: np.ndarray, t_hit: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Beams (origins, unit directions, firing times) cut short by a body.

        Returns the new hit distance, the body's normal where it was hit (zeros elsewhere)
        and which person each beam hit (-1: none).
        """
        t_out = np.asarray(t_hit, float).copy()
        t_out[~np.isfinite(t_out)] = np.inf
        normal = np.zeros((len(t_out), 3))
        who = np.full(len(t_out), -1, np.int64)
        for k, w in enumerate(self.walkers):
            t, nrm = _cylinder_hit(origin, d, w.centre(tau), w.floor_z)
            nearer = t < t_out
            t_out[nearer], normal[nearer], who[nearer] = t[nearer], nrm[nearer], k
        t_out[np.isinf(t_out)] = np.nan
        return t_out, normal, who

    def distance(self, points: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """Distance (m) from each world point to the nearest body at that point's time."""
        p = np.asarray(points, float).reshape(-1, 3)
        tau = np.broadcast_to(np.asarray(tau, float), (len(p),))
        best = np.full(len(p), np.inf)
        for w in self.walkers:
            best = np.minimum(best, _cylinder_distance(p, w.centre(tau), w.floor_z))
        return best

    def on_path(self, points: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """True where a world point lies in the space some walker's body swept."""
        p = np.asarray(points, float).reshape(-1, 3)
        out = np.zeros(len(p), bool)
        for w in self.walkers:
            ab = w.b - w.a
            s = np.clip((p[:, :2] - w.a) @ ab / max(float(ab @ ab), 1e-12), 0.0, 1.0)
            radial = np.linalg.norm(p[:, :2] - (w.a + s[:, None] * ab), axis=1)
            z = p[:, 2] - w.floor_z
            out |= (radial <= RADIUS + margin) & (z >= -margin) & (z <= HEIGHT + margin)
        return out


def people_for(scene: str, count: int, seed: int) -> People | None:
    """``count`` walkers on ``scene``'s walks (None for none), with seeded phases."""
    if count <= 0:
        return None
    walks = WALKS.get(scene, ())
    if count > len(walks):
        raise InputError(f"scene {scene!r} has walks for {len(walks)} people, {count} asked for")
    xyz, yaw = start_pose(scene)
    c, s = np.cos(yaw), np.sin(yaw)
    Rz0T = np.array([[c, s], [-s, c]])
    rng = np.random.default_rng([seed, 5])
    walkers = []
    for x0, y0, x1, y1, z in walks[:count]:
        a = (np.array([x0, y0]) - xyz[:2]) @ Rz0T.T
        b = (np.array([x1, y1]) - xyz[:2]) @ Rz0T.T
        half = 0.5 * float(np.linalg.norm(b - a))
        walkers.append(
            Walker(a, b, z - float(xyz[2]), SPEED / max(half, 1e-6), rng.uniform(0, 2 * np.pi))
        )
    return People(walkers)


def _cylinder_hit(
    o: np.ndarray, d: np.ndarray, c: np.ndarray, floor_z: float
) -> tuple[np.ndarray, np.ndarray]:
    """First hit (distance, outward normal) of rays with upright cylinders centred at ``c``
    (one per ray), side or top; inf where a ray misses or starts inside."""
    dx, dy = d[:, 0], d[:, 1]
    ox, oy = o[:, 0] - c[:, 0], o[:, 1] - c[:, 1]
    a = dx * dx + dy * dy
    b = 2.0 * (ox * dx + oy * dy)
    cc = ox * ox + oy * oy - RADIUS * RADIUS
    disc = b * b - 4.0 * a * cc
    outside = cc > 0
    with np.errstate(invalid="ignore", divide="ignore"):
        t_side = (-b - np.sqrt(np.maximum(disc, 0.0))) / (2.0 * a)
        z_side = o[:, 2] + t_side * d[:, 2]
        side = outside & (disc >= 0) & (a > 1e-12) & (t_side > 0)
        side &= (z_side >= floor_z) & (z_side <= floor_z + HEIGHT)
        top_z = floor_z + HEIGHT
        t_top = (top_z - o[:, 2]) / d[:, 2]
        tx, ty = ox + t_top * dx, oy + t_top * dy
        top = (o[:, 2] > top_z) & (t_top > 0) & (tx * tx + ty * ty <= RADIUS * RADIUS)
    t = np.full(len(o), np.inf)
    t[side] = t_side[side]
    use_top = top & (t_top < t)
    t[use_top] = t_top[use_top]
    normal = np.zeros((len(o), 3))
    hit_side = np.isfinite(t) & ~use_top
    th = np.where(hit_side, t, 0.0)
    normal[hit_side, 0] = (ox + th * dx)[hit_side] / RADIUS
    normal[hit_side, 1] = (oy + th * dy)[hit_side] / RADIUS
    normal[use_top, 2] = 1.0
    return t, normal


def _cylinder_distance(p: np.ndarray, c: np.ndarray, floor_z: float) -> np.ndarray:
    """Distance from points to the surface of upright cylinders (0 inside)."""
    radial = np.linalg.norm(p[:, :2] - c, axis=1) - RADIUS
    below = floor_z - p[:, 2]
    above = p[:, 2] - (floor_z + HEIGHT)
    vertical = np.maximum(below, above)
    outside = np.hypot(np.maximum(radial, 0.0), np.maximum(vertical, 0.0))
    return np.where((radial <= 0) & (vertical <= 0), 0.0, outside)
