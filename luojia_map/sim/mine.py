"""A mine level for the simulator: two long plain galleries joined by cross-cuts, seeded.

The hard case of LiDAR odometry underground is the long plain gallery: walls, floor and roof
fix everything but the position along the axis, and once both ends are beyond the sensor's
40 m the scan says nothing about it. This level is a ring: gallery A along +x, a cross-cut,
gallery B back along −x, a second cross-cut; the galleries are longer than twice the sensor
range, so the middle of each is out of reach of both ends, while the junctions carry a few
features (machines, roof supports, drums) that fix the axis again. Lengths, widths, height
and the features vary with the seed.

The flight path is the ring's centreline with smooth corners: the curvature rises and falls
along each 90° turn as a C¹ bump, κ(σ) = (π/2)/L_c · 30x²(1−x)², x = σ/L_c, so the heading is
the quintic smoothstep and the simulated IMU sees no jump in acceleration. Positions on a
turn are the integral of the unit tangent, tabulated once on a fine grid and read with cubic
Hermite interpolation (exact derivatives at the knots), so they agree with the analytic
velocity and acceleration to far below a micrometre.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

#: The corner turn's length of path (m): the peak curvature is 1.875·(π/2)/L_c, i.e. a
#: 1.6 m radius at 5 m, 2.5 m/s² of lateral acceleration at 2 m/s.
TURN_LENGTH = 5.0
_TURN_KNOTS = 8001  # tabulation of one turn (0.6 mm steps)
_PATH_CLEARANCE = 0.9  # m: features stay this far from the centrelines the flight follows


def _bump(x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """b(x) = 30x²(1−x)² (∫₀¹ b = 1), its integral B (quintic smoothstep) and b'."""
    b = 30.0 * x**2 * (1.0 - x) ** 2
    B = x**3 * (10.0 - 15.0 * x + 6.0 * x**2)
    db = 60.0 * x * (1.0 - x) * (1.0 - 2.0 * x)
    return b, B, db


@dataclass(frozen=True)
class _Turn:
    """One 90° left turn in its own frame: starts at the origin heading +x."""

    length: float
    sigma: np.ndarray  # knots along the turn
    xy: np.ndarray  # (K, 2) positions at the knots

    @staticmethod
    def build(length: float) -> _Turn:
        sigma = np.linspace(0.0, length, _TURN_KNOTS)
        # Gauss-Legendre (5 nodes) per interval: the integral of the unit tangent to ~1e-15.
        nodes, weights = np.polynomial.legendre.leggauss(5)
        a, b = sigma[:-1, None], sigma[1:, None]
        s = 0.5 * (a + b) + 0.5 * (b - a) * nodes[None, :]
        th = 0.5 * np.pi * _bump(s / length)[1]
        w = 0.5 * (b - a) * weights[None, :]
        dx = np.sum(w * np.cos(th), axis=1)
        dy = np.sum(w * np.sin(th), axis=1)
        xy = np.zeros((len(sigma), 2))
        xy[1:, 0] = np.cumsum(dx)
        xy[1:, 1] = np.cumsum(dy)
        return _Turn(length, sigma, xy)

    @property
    def cut(self) -> float:
        """How far before (and after) the corner point the turn starts (and ends)."""
        return float(self.xy[-1, 0])

    def heading(self, sigma: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """θ(σ), κ(σ) = θ'(σ) and κ'(σ) along the turn."""
        b, B, db = _bump(sigma / self.length)
        k = 0.5 * np.pi / self.length
        return k * self.length * B, k * b, k * db / self.length

    def position(self, sigma: np.ndarray) -> np.ndarray:
        """(n, 2) positions, cubic Hermite between the knots with the exact tangents."""
        h = self.sigma[1] - self.sigma[0]
        j = np.clip((sigma / h).astype(np.int64), 0, len(self.sigma) - 2)
        t = (sigma - self.sigma[j]) / h
        th0 = self.heading(self.sigma[j])[0]
        th1 = self.heading(self.sigma[j + 1])[0]
        m0 = np.stack([np.cos(th0), np.sin(th0)], -1) * h
        m1 = np.stack([np.cos(th1), np.sin(th1)], -1) * h
        t2, t3 = t * t, t * t * t
        h00, h10 = 2 * t3 - 3 * t2 + 1, t3 - 2 * t2 + t
        h01, h11 = -2 * t3 + 3 * t2, t3 - t2
        return (
            h00[:, None] * self.xy[j]
            + h10[:, None] * m0
            + h01[:, None] * self.xy[j + 1]
            + h11[:, None] * m1
        )


@dataclass(frozen=True)
class RingFrame:
    """The centreline at arc lengths s: position, heading, curvature and its derivative."""

    xy: np.ndarray  # (n, 2)
    theta: np.ndarray  # heading (unwrapped over laps)
    kappa: np.ndarray  # dθ/ds
    dkappa: np.ndarray  # dκ/ds


@dataclass(frozen=True)
class MineLayout:
    """One mine level (site frame: gallery A along +x at y = 0, floor at z = 0).

    Cross-cut centrelines at x = 0 and x = ``length``; gallery B's centreline at
    y = ``spacing``. The rock between the galleries is one solid pillar; the galleries end
    in plain walls beyond the junctions (what a LiDAR sees down a gallery).
    """

    length: float  # m between the cross-cut centrelines (a gallery's plain stretch + a junction)
    spacing: float  # m between the gallery centrelines (the cross-cut's length)
    gallery_width: float
    crosscut_width: float
    height: float
    features: tuple[tuple[str, tuple[float, ...]], ...]  # ("box", lo+hi) | ("post", x, y, r)
    start_x: float = 10.0  # the flight starts here in gallery A, heading +x
    turn: _Turn = field(default_factory=lambda: _Turn.build(TURN_LENGTH), repr=False)

    @property
    def straights(self) -> tuple[float, float]:
        """Lengths of the straight pieces along a gallery and along a cross-cut."""
        c = 2.0 * self.turn.cut
        return self.length - c, self.spacing - c

    @property
    def lap(self) -> float:
        """Path length of one lap around the ring."""
        a, b = self.straights
        return 2.0 * (a + b) + 4.0 * self.turn.length

    @property
    def start_s(self) -> float:
        """Arc length of the start point (the lap begins where gallery A's straight does)."""
        return self.start_x - self.turn.cut

    def frame(self, s: np.ndarray) -> RingFrame:
        """The centreline at arc lengths ``s`` (any real: the ring repeats every lap)."""
        s = np.asarray(s, dtype=float)
        lap_index, sl = np.divmod(s, self.lap)
        a, b = self.straights
        lt = self.turn.length
        # the ring's eight pieces: straight, turn, straight, turn, ... (counter-clockwise)
        starts = np.cumsum([0.0, a, lt, b, lt, a, lt, b])
        piece = np.clip(np.searchsorted(starts, sl, side="right") - 1, 0, 7)
        local = sl - starts[piece]
        side = piece // 2  # 0: gallery A, 1: cross-cut 2, 2: gallery B, 3: cross-cut 1
        c = self.turn.cut
        # where each side's straight starts, and its heading
        origin = np.array(
            [[c, 0.0], [self.length, c], [self.length - c, self.spacing], [0.0, self.spacing - c]]
        )
        heading0 = 0.5 * np.pi * side
        on_turn = piece % 2 == 1
        xy = np.empty((len(sl), 2))
        theta = heading0.astype(float).copy()
        kappa = np.zeros(len(sl))
        dkappa = np.zeros(len(sl))
        straight_len = np.where(side % 2 == 0, a, b)
        # straights: origin + local·(cos, sin)
        cs, sn = np.cos(heading0), np.sin(heading0)
        st = ~on_turn
        xy[st, 0] = origin[side[st], 0] + local[st] * cs[st]
        xy[st, 1] = origin[side[st], 1] + local[st] * sn[st]
        if on_turn.any():
            sig = local[on_turn]
            q = self.turn.position(sig)
            th, k, dk = self.turn.heading(sig)
            sd = side[on_turn]
            o = origin[sd] + straight_len[on_turn, None] * np.stack([cs[on_turn], sn[on_turn]], -1)
            c0, s0 = cs[on_turn], sn[on_turn]
            xy[on_turn, 0] = o[:, 0] + c0 * q[:, 0] - s0 * q[:, 1]
            xy[on_turn, 1] = o[:, 1] + s0 * q[:, 0] + c0 * q[:, 1]
            theta[on_turn] += th
            kappa[on_turn] = k
            dkappa[on_turn] = dk
        theta = theta + 2.0 * np.pi * lap_index
        return RingFrame(xy, theta, kappa, dkappa)


def mine_layout(seed: int) -> MineLayout:
    """The level of ``seed``: sizes and junction features drawn from the seed."""
    rng = np.random.default_rng([int(seed), 7])
    length = float(rng.uniform(85.0, 150.0))
    spacing = float(rng.uniform(11.0, 20.0))
    gw = float(rng.uniform(3.6, 5.0))
    cw = float(rng.uniform(3.4, 4.6))
    height = float(rng.uniform(3.0, 4.5))
    features: list[tuple[str, tuple[float, ...]]] = []
    # Each junction gets 2-4 features where the flight never goes: in the bay between the
    # cross-cut and the gallery's end wall, and roof supports along the outer side wall.
    junctions = (
        (0.0, 0.0, -1, -1),
        (length, 0.0, 1, -1),
        (length, spacing, 1, 1),
        (0.0, spacing, -1, 1),
    )
    for jx, jy, sx, sy in junctions:
        wall_x = jx + sx * cw / 2  # the gallery's end wall
        wall_y = jy + sy * gw / 2  # the gallery's outer side wall
        depth_max = cw / 2 - _PATH_CLEARANCE  # the bay's depth clear of the flight path
        for kind in rng.choice(["machine", "post", "drum", "crates"], size=rng.integers(2, 5)):
            if kind == "post":
                x = jx - sx * rng.uniform(1.0, 6.0)
                y = wall_y - sy * rng.uniform(0.4, 0.7)
                features.append(("post", (x, y, float(rng.uniform(0.1, 0.2)))))
                continue
            size = {
                "machine": (rng.uniform(0.8, 1.4), rng.uniform(1.5, 2.6), rng.uniform(1.0, 1.8)),
                "drum": (rng.uniform(0.6, 0.9), rng.uniform(0.6, 0.9), rng.uniform(0.6, 1.1)),
                "crates": (rng.uniform(0.6, 1.2), rng.uniform(0.8, 1.6), rng.uniform(0.4, 1.2)),
            }[str(kind)]
            dx = min(size[0], depth_max)
            dy = min(size[1], gw - 0.4)
            gap = rng.uniform(0.0, depth_max - dx)  # off the end wall
            x0 = wall_x + gap if sx < 0 else wall_x - gap - dx
            y0 = jy + rng.uniform(-gw / 2 + 0.1, gw / 2 - 0.1 - dy)
            features.append(("box", (x0, y0, 0.0, x0 + dx, y0 + dy, size[2])))
    return MineLayout(length, spacing, gw, cw, height, tuple(features))


def mine_parts_spec(layout: MineLayout) -> list[tuple[str, tuple[float, ...], float, bool]]:
    """The level as primitives: (kind, geometry, albedo, is_shell), for scenes.py to mesh.

    The free space is one box (both galleries, both cross-cuts and the bays beyond) minus the
    rock pillar between the galleries and the junction features.
    """
    L, D = layout.length, layout.spacing
    gw, cw, h = layout.gallery_width, layout.crosscut_width, layout.height
    k = 0.01  # solids sink this far into floor and roof, so no faces are coplanar
    out: list[tuple[str, tuple[float, ...], float, bool]] = [
        ("box", (-cw / 2, -gw / 2, 0.0, L + cw / 2, D + gw / 2, h), 0.4, True),
        ("box", (cw / 2, gw / 2, -k, L - cw / 2, D - gw / 2, h + k), 0.4, False),
    ]
    for kind, geo in layout.features:
        if kind == "post":
            x, y, r = geo
            out.append(("post", (x, y, r, -k, h + k), 0.7, False))
        else:
            x0, y0, z0, x1, y1, z1 = geo
            out.append(("box", (x0, y0, z0 - k, x1, y1, z1), 0.8, False))
    return out
