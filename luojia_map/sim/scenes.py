"""Simulated test sites as closed triangle meshes: the paper's lab, a corridor, a cave, a mine.

Each scene is authored in a "site" frame (floor at z = 0 for the buildings) and then moved
into the simulator's world frame, whose origin is the IMU's first pose (level, yaw 0). The
mesh, the bounds, the signed distance and the free-space sampler all live in that world
frame, so a map built from a simulated flight (whose first pose is the origin, as `luojia map`
writes it) overlays the scene mesh without any alignment.

Free space is modelled as the inside of one closed *shell* minus the inside of closed *solid*
parts (boxes, pillars, furniture). Each part is tested on its own with open3d's parity
occupancy, so parts may touch or interpenetrate (legs sunk 1 cm into the floor) without
breaking the inside/outside test.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import open3d as o3d

from luojia_map.errors import InputError
from luojia_map.sim.mine import mine_layout, mine_parts_spec

SCENES = ("lab", "corridor", "cave", "mine")
#: Scenes whose geometry is drawn from the flight's seed (the others are fixed sites).
SEEDED_SCENES = ("mine",)

#: Lab dimensions from the LUOJIA Explorer paper's test site (metres).
LAB_SIZE = (6.28, 4.74, 3.0)
CORRIDOR_SIZE = (36.0, 2.0, 2.5)
#: The cave centreline runs along +x for this many metres (site frame).
CAVE_LENGTH = 40.0

_SINK = 0.01  # furniture is sunk this far into the floor/walls so no faces are coplanar


@dataclass
class _Part:
    mesh: o3d.geometry.TriangleMesh
    albedo: float  # diffuse reflectance 0..1, drives the simulated reflectivity
    shell: bool = False  # True: the inside is free space (room, tunnel); False: solid


@dataclass
class Scene:
    """A simulated environment in the world (ground-truth) frame.

    ``signed_distance`` is positive in free space and negative inside solid material (an
    obstacle, a wall, or anywhere outside the room/tunnel), like an ESDF: planners and
    clearance checks read it directly. ``is_inside`` is true where a point is *not* free.
    """

    name: str
    mesh: o3d.geometry.TriangleMesh
    bounds: tuple[np.ndarray, np.ndarray]
    albedo: np.ndarray  # (num_triangles,) per-triangle reflectance for the LiDAR model
    _parts: list[o3d.t.geometry.RaycastingScene] = field(repr=False, default_factory=list)
    _shell_flags: list[bool] = field(repr=False, default_factory=list)
    _raycaster: o3d.t.geometry.RaycastingScene | None = field(repr=False, default=None)

    @property
    def raycaster(self) -> o3d.t.geometry.RaycastingScene:
        """One open3d ray-casting scene over every triangle (built once, reused per scan)."""
        if self._raycaster is None:
            rc = o3d.t.geometry.RaycastingScene()
            rc.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(self.mesh))
            self._raycaster = rc
        return self._raycaster

    def is_inside(self, points: np.ndarray) -> np.ndarray:
        """True where a point is inside solid material (not free space)."""
        pts = np.ascontiguousarray(np.asarray(points, dtype=np.float32))
        q = o3d.core.Tensor(pts)  # type: ignore[call-overload]  # stubs lack dtype/device defaults
        solid = np.zeros(len(points), dtype=bool)
        for rc, shell in zip(self._parts, self._shell_flags, strict=True):
            # nsamples=3: majority vote of three parity rays, robust to rays grazing an edge.
            occ = rc.compute_occupancy(q, nsamples=3).numpy().astype(bool)
            solid |= ~occ if shell else occ
        return solid

    def distance(self, points: np.ndarray) -> np.ndarray:
        """Unsigned distance from each point to the nearest scene surface (metres)."""
        pts = np.ascontiguousarray(np.asarray(points, dtype=np.float32))
        q = o3d.core.Tensor(pts)  # type: ignore[call-overload]  # stubs lack dtype/device defaults
        return self.raycaster.compute_distance(q).numpy().astype(np.float64)

    def signed_distance(self, points: np.ndarray) -> np.ndarray:
        """Distance to the nearest surface, positive in free space, negative inside solid."""
        points = np.asarray(points, dtype=float).reshape(-1, 3)
        d = self.distance(points)
        return np.where(self.is_inside(points), -d, d)

    def sample_free(
        self, n: int, clearance: float = 0.5, rng: np.random.Generator | None = None
    ) -> np.ndarray:
        """``n`` uniform random positions in free space at least ``clearance`` from any surface.

        Rejection sampling in the bounding box; raises :class:`InputError` when the clearance
        leaves (almost) no free space, rather than looping forever.
        """
        rng = np.random.default_rng() if rng is None else rng
        lo, hi = self.bounds
        out: list[np.ndarray] = []
        have = 0
        for _ in range(200):
            cand = rng.uniform(lo, hi, size=(max(4 * n, 256), 3))
            ok = cand[self.signed_distance(cand) >= clearance]
            out.append(ok)
            have += len(ok)
            if have >= n:
                return np.concatenate(out)[:n]
        raise InputError(
            f"scene {self.name!r}: could not find {n} free positions with {clearance} m clearance"
        )


# --------------------------------------------------------------------------------------------
# Mesh primitives


def _box(
    lo: tuple[float, float, float], hi: tuple[float, float, float], cell: float = 1.0
) -> o3d.geometry.TriangleMesh:
    """A closed axis-aligned box whose faces are tiled with triangles no larger than ``cell``.

    Small triangles keep open3d's float32 point-to-triangle distance accurate to about a
    micrometre; on one 36 m triangle it is off by up to 0.3 mm near the surface.
    """
    lo_a, hi_a = np.asarray(lo, float), np.asarray(hi, float)
    n = np.maximum(1, np.ceil((hi_a - lo_a) / cell).astype(int)) + 1
    axes = [np.linspace(lo_a[i], hi_a[i], n[i]) for i in range(3)]
    verts: list[np.ndarray] = []
    tris: list[np.ndarray] = []
    for axis in range(3):
        u_ax, v_ax = [a for a in range(3) if a != axis]
        U, V = np.meshgrid(axes[u_ax], axes[v_ax], indexing="ij")
        nu, nv = U.shape
        idx = np.arange(nu * nv).reshape(nu, nv)
        a, b = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel()
        c, d = idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
        for side, value in ((0, lo_a[axis]), (1, hi_a[axis])):
            face = np.empty((nu * nv, 3))
            face[:, axis] = value
            face[:, u_ax] = U.ravel()
            face[:, v_ax] = V.ravel()
            base = sum(len(x) for x in verts)
            quad = [np.stack([a, b, c], -1), np.stack([a, c, d], -1)]
            t = np.concatenate(quad) + base
            tris.append(t if side else t[:, ::-1])  # outward winding (cosmetic only)
            verts.append(face)
    m = o3d.geometry.TriangleMesh(
        o3d.utility.Vector3dVector(np.concatenate(verts)),
        o3d.utility.Vector3iVector(np.concatenate(tris).astype(np.int32)),
    )
    m.remove_duplicated_vertices()
    return m


def _cylinder(
    cx: float, cy: float, radius: float, z0: float, z1: float
) -> o3d.geometry.TriangleMesh:
    m = o3d.geometry.TriangleMesh.create_cylinder(radius=radius, height=z1 - z0, resolution=32)
    m.translate((cx, cy, 0.5 * (z0 + z1)))
    return m


def _assemble(name: str, parts: list[_Part], start_xyz: np.ndarray, start_yaw: float) -> Scene:
    """Move the site-frame parts into the world frame of the first pose and build the scene."""
    c, s = np.cos(start_yaw), np.sin(start_yaw)
    Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    to_world = np.eye(4)
    to_world[:3, :3] = Rz.T
    to_world[:3, 3] = -Rz.T @ np.asarray(start_xyz, float)

    combined = o3d.geometry.TriangleMesh()
    albedo: list[np.ndarray] = []
    part_scenes: list[o3d.t.geometry.RaycastingScene] = []
    flags: list[bool] = []
    for part in parts:
        m = o3d.geometry.TriangleMesh(part.mesh)
        m.transform(to_world)
        combined += m
        albedo.append(np.full(len(m.triangles), part.albedo))
        rc = o3d.t.geometry.RaycastingScene()
        rc.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(m))
        part_scenes.append(rc)
        flags.append(part.shell)
    combined.compute_vertex_normals()
    verts = np.asarray(combined.vertices)
    bounds = (verts.min(axis=0), verts.max(axis=0))
    return Scene(
        name=name,
        mesh=combined,
        bounds=bounds,
        albedo=np.concatenate(albedo),
        _parts=part_scenes,
        _shell_flags=flags,
    )


# --------------------------------------------------------------------------------------------
# Site geometry (site frame). The start poses are shared by both flight profiles of a scene,
# so one scene mesh serves every profile; trajectory.py checks that its paths start there.

LAB_START = (np.array([4.74, 2.37, 1.3]), 0.0)
CORRIDOR_START = (np.array([4.5, 0.0, 1.25]), 0.0)


def cave_centreline(s: np.ndarray, order: int = 2) -> list[np.ndarray]:
    """Cave axis [c(s), c'(s), c''(s)] up to ``order`` (site frame), s in [0, CAVE_LENGTH].

    A sum of sinusoids, so the tunnel curves in plan and climbs/descends, and the flight
    along it has analytic derivatives for the IMU.
    """
    s = np.asarray(s, dtype=float)
    ky, kz = 2 * np.pi / 25.0, 2 * np.pi / 17.0
    ay, az = 3.0, 0.8
    sy, sz = np.sin(ky * s), np.sin(kz * s)
    out = [np.stack([s, ay * sy, az * sz], axis=-1)]
    if order >= 1:
        cy, cz = np.cos(ky * s), np.cos(kz * s)
        out.append(np.stack([np.ones_like(s), ay * ky * cy, az * kz * cz], axis=-1))
    if order >= 2:
        out.append(np.stack([np.zeros_like(s), -ay * ky**2 * sy, -az * kz**2 * sz], axis=-1))
    return out


CAVE_START_S = 4.5
#: The mine flight keeps this height above the floor (m), with a small weave.
MINE_FLIGHT_HEIGHT = 1.5


def _cave_start() -> tuple[np.ndarray, float]:
    c, d1 = cave_centreline(np.array([CAVE_START_S]), order=1)
    return c[0], float(np.arctan2(d1[0, 1], d1[0, 0]))


def _lab_parts() -> list[_Part]:
    X, Y, Z = LAB_SIZE
    k = _SINK
    parts = [
        _Part(_box((0, 0, 0), (X, Y, Z)), 0.55, shell=True),
        # central pillar, floor to ceiling (the flight orbits it)
        _Part(_cylinder(3.14, 2.37, 0.2, -k, Z + k), 0.7),
        # a second, thinner pillar near the far wall
        _Part(_cylinder(1.2, 3.95, 0.15, -k, Z + k), 0.7),
        # boxes in the corners
        _Part(_box((0.2, 0.2, -k), (1.0, 0.9, 0.8)), 0.8),
        _Part(_box((5.2, 3.6, -k), (6.0, 4.5, 1.2)), 0.8),
        _Part(_box((5.45, 3.75, 1.2), (5.85, 4.3, 1.55)), 0.35),  # a smaller box stacked on it
        # a cabinet against the left wall
        _Part(_box((-k, 3.0, -k), (0.4, 4.4, 2.0)), 0.45),
        # a low crate inside the orbit
        _Part(_box((3.55, 2.1, -k), (3.95, 2.55, 0.5)), 0.8),
    ]
    # a table: top plus four legs, near the right wall
    tx0, tx1, ty0, ty1, th = 4.7, 5.9, 0.25, 0.95, 0.74
    parts.append(_Part(_box((tx0, ty0, th), (tx1, ty1, th + 0.04)), 0.6))
    for lx, ly in ((tx0, ty0), (tx1 - 0.05, ty0), (tx0, ty1 - 0.05), (tx1 - 0.05, ty1 - 0.05)):
        parts.append(_Part(_box((lx, ly, -k), (lx + 0.05, ly + 0.05, th)), 0.3))
    return parts


def _corridor_parts() -> list[_Part]:
    L, W, H = CORRIDOR_SIZE
    k = _SINK
    hw = W / 2
    return [
        _Part(_box((0, -hw, 0), (L, hw, H)), 0.5, shell=True),
        # sparse features near the two ends only: the long middle stays degenerate
        _Part(_box((0.4, -hw - k, -k), (1.1, -hw + 0.5, 0.9)), 0.8),
        _Part(_box((1.5, hw - 0.35, -k), (1.9, hw + k, 1.6)), 0.4),
        _Part(_box((34.6, -hw - k, -k), (35.4, -hw + 0.6, 1.1)), 0.8),
        _Part(_cylinder(35.3, 0.55, 0.15, -k, H + k), 0.7),
    ]


def _cave_parts() -> list[_Part]:
    """A closed, irregular tube around the curved centreline, capped at both ends."""
    rng = np.random.default_rng(20240917)  # the cave is the same for every run
    ds, n_theta = 0.2, 96
    s = np.arange(0.0, CAVE_LENGTH + 1e-9, ds)
    theta = np.linspace(0.0, 2 * np.pi, n_theta, endpoint=False)
    S, TH = np.meshgrid(s, theta, indexing="ij")

    # Radial roughness: random smooth 2-D Fourier modes, periodic in theta, from 8 m swells
    # down to 0.5 m bumps (the "boulders" a registration can lock onto).
    bump = np.zeros_like(S)
    for _ in range(40):
        m = rng.integers(1, 9)
        wavelength = rng.uniform(0.5, 8.0)
        amp = 0.05 * np.sqrt(wavelength)  # larger swells for longer wavelengths
        bump += amp * np.sin(2 * np.pi * S / wavelength + m * TH + rng.uniform(0, 2 * np.pi))
    bump = np.clip(bump, -0.45, 0.6)
    # half-width, and half-heights above/below the axis of the mean cross-section: a flatter
    # floor. Each ring stays star-shaped around the axis, so the tube never folds onto itself.
    r_w = 2.3
    r_h = np.where(np.sin(TH) >= 0, 1.7, 1.35)
    a = (r_w + bump) * np.cos(TH)
    b = (r_h + 0.75 * bump) * np.sin(TH)

    c, d1 = cave_centreline(s, order=1)
    T = d1 / np.linalg.norm(d1, axis=1, keepdims=True)
    N = np.cross(np.array([0.0, 0.0, 1.0]), T)
    N /= np.linalg.norm(N, axis=1, keepdims=True)
    B = np.cross(T, N)
    verts = c[:, None, :] + a[..., None] * N[:, None, :] + b[..., None] * B[:, None, :]
    ns = len(s)
    verts = verts.reshape(-1, 3)
    idx = np.arange(ns * n_theta).reshape(ns, n_theta)
    i0 = idx[:-1, :]
    i1 = idx[1:, :]
    j0 = np.roll(i0, -1, axis=1)
    j1 = np.roll(i1, -1, axis=1)
    tris = np.concatenate(
        [np.stack([i0, j0, j1], -1).reshape(-1, 3), np.stack([i0, j1, i1], -1).reshape(-1, 3)]
    )
    # caps: a fan from each end's centre point
    c0 = len(verts)
    verts = np.vstack([verts, c[0], c[-1]])
    ring0, ring1 = idx[0], idx[-1]
    cap0 = np.stack([np.full(n_theta, c0), np.roll(ring0, -1), ring0], -1)
    cap1 = np.stack([np.full(n_theta, c0 + 1), ring1, np.roll(ring1, -1)], -1)
    tris = np.vstack([tris, cap0, cap1])
    mesh = o3d.geometry.TriangleMesh(
        o3d.utility.Vector3dVector(verts), o3d.utility.Vector3iVector(tris.astype(np.int32))
    )
    return [_Part(mesh, 0.45, shell=True)]


def _mine_parts(seed: int) -> list[_Part]:
    """The mine level of ``seed`` as meshes (sim.mine draws its sizes and features)."""
    parts = []
    for kind, geo, albedo, shell in mine_parts_spec(mine_layout(seed)):
        if kind == "box":
            x0, y0, z0, x1, y1, z1 = geo
            mesh = _box((x0, y0, z0), (x1, y1, z1), cell=1.0)
        else:
            x, y, r, z0, z1 = geo
            mesh = _cylinder(x, y, r, z0, z1)
        parts.append(_Part(mesh, albedo, shell=shell))
    return parts


def start_pose(name: str, seed: int = 0) -> tuple[np.ndarray, float]:
    """The first IMU pose of every flight in scene ``name``: site position and yaw.

    ``seed`` matters only for the seeded scenes (:data:`SEEDED_SCENES`).
    """
    if name == "lab":
        return LAB_START
    if name == "corridor":
        return CORRIDOR_START
    if name == "cave":
        return _cave_start()
    if name == "mine":
        layout = mine_layout(seed)
        return np.array([layout.start_x, 0.0, MINE_FLIGHT_HEIGHT]), 0.0
    raise InputError(f"unknown scene {name!r}; choose one of {', '.join(SCENES)}")


def get_scene(name: str, seed: int = 0) -> Scene:
    """Build scene ``name`` (one of :data:`SCENES`) in the world frame of its flights.

    The mine's sizes and features are drawn from ``seed``; the other sites ignore it.
    """
    builders = {
        "lab": _lab_parts,
        "corridor": _corridor_parts,
        "cave": _cave_parts,
        "mine": lambda: _mine_parts(seed),
    }
    if name not in builders:
        raise InputError(f"unknown scene {name!r}; choose one of {', '.join(SCENES)}")
    xyz, yaw = start_pose(name, seed)
    return _assemble(name, builders[name](), xyz, yaw)
