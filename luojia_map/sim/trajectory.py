"""Smooth flight trajectories with analytic derivatives, so the simulated IMU is exact.

A flight is a base curve P(u) with roll/pitch/yaw angles E(u), both sums of sinusoids (or a
path along the cave's sinusoidal centreline), evaluated at a warped time u(t): u stays 0 for
the first ``rest`` seconds, then its rate u̇ rises to 1 along a 7th-order smoothstep, so the
flight leaves rest with continuous velocity, acceleration and jerk (C³). Velocity,
acceleration and body angular velocity come from the chain rule, never finite differences:

    p(t) = P(u),  ṗ = P'(u) u̇,  p̈ = P''(u) u̇² + P'(u) ü,
    R = Rz(ψ) Ry(θ) Rx(φ),  ω_body = E_b(φ, θ) · (φ̇, θ̇, ψ̇).

Everything is returned in the world frame of the first pose (level, yaw 0, at the origin),
so gravity stays along −z.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from luojia_map.errors import InputError
from luojia_map.sim.mine import mine_layout
from luojia_map.sim.scenes import CAVE_START_S, MINE_FLIGHT_HEIGHT, cave_centreline, start_pose

PROFILES = ("gentle", "aggressive")

#: The mine flight's speed along the ring per profile (m/s).
MINE_SPEED = {"gentle": 2.0, "aggressive": 3.0}


def laps_duration(scene: str, profile: str, seed: int, laps: float, rest: float = 2.0) -> float:
    """Seconds of recording for ``laps`` laps of the mine's ring (rest and ramp included)."""
    if scene != "mine":
        raise InputError(f"laps are a mine flight's measure, not the {scene}'s")
    if profile not in PROFILES:
        raise InputError(f"unknown profile {profile!r}; choose one of {', '.join(PROFILES)}")
    if not laps > 0:
        raise InputError(f"laps must be positive, got {laps}")
    ramp_lag = 1.0  # the 2 s ramp covers 1 s of cruise
    return rest + ramp_lag + laps * mine_layout(seed).lap / MINE_SPEED[profile] + 1.0


@dataclass(frozen=True)
class Sines:
    """f(u) = c + r·u + Σ a_k sin(w_k u + φ_k), with its first two derivatives."""

    amp: tuple[float, ...] = ()
    freq: tuple[float, ...] = ()
    phase: tuple[float, ...] = ()
    const: float = 0.0
    rate: float = 0.0

    def __call__(self, u: np.ndarray, order: int = 2) -> list[np.ndarray]:
        """[f, f', f''] up to ``order`` (pose-only callers skip the derivatives)."""
        out = [self.const + self.rate * u, np.full_like(u, self.rate), np.zeros_like(u)][
            : order + 1
        ]
        phases = self.phase or (0.0,) * len(self.amp)
        for a, w, ph in zip(self.amp, self.freq, phases, strict=True):
            arg = w * u + ph
            s = np.sin(arg)
            out[0] = out[0] + a * s
            if order >= 1:
                out[1] = out[1] + a * w * np.cos(arg)
            if order >= 2:
                out[2] = out[2] - a * w * w * s
        return out


def _zero_at_start(f: Sines) -> Sines:
    """The same function shifted so that f(0) = 0 (angles must start level with yaw 0)."""
    f0 = f(np.zeros(1), order=0)[0][0]
    return Sines(f.amp, f.freq, f.phase, f.const - f0, f.rate)


class TimeWarp:
    """u(t): 0 during the rest, then u̇ ramps 0 → 1 over ``ramp`` s (7th-order smoothstep)."""

    def __init__(self, rest: float = 2.0, ramp: float = 2.0):
        self.rest = rest
        self.ramp = ramp

    def __call__(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        t = np.asarray(t, dtype=float)
        T = self.ramp
        s = np.clip((t - self.rest) / T, 0.0, 1.0)
        # S(s) = 35s⁴ − 84s⁵ + 70s⁶ − 20s⁷: zero 1st-3rd derivatives at both ends.
        S = s**4 * (35 - 84 * s + 70 * s**2 - 20 * s**3)
        intS = s**5 * (7 - 14 * s + 10 * s**2 - 2.5 * s**3)  # ∫₀ˢ S, equals 1/2 at s = 1
        dS = 140 * s**3 * (1 - s) ** 3  # S'(s)
        after = t > self.rest + T
        u = np.where(after, 0.5 * T + (t - self.rest - T), T * intS)
        ud = np.where(after, 1.0, S)
        udd = np.where(after, 0.0, dS / T)
        return u, ud, udd


@dataclass
class State:
    """Kinematic state of the IMU body in the world frame at a batch of times."""

    p: np.ndarray  # (n, 3) position
    v: np.ndarray  # (n, 3) velocity
    a: np.ndarray  # (n, 3) acceleration
    R: np.ndarray  # (n, 3, 3) body-to-world rotation
    omega: np.ndarray  # (n, 3) angular velocity in the body frame


def euler_zyx_matrix(roll: np.ndarray, pitch: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll), stacked."""
    cr, sr = np.cos(roll), np.sin(roll)
    cp, sp = np.cos(pitch), np.sin(pitch)
    cy, sy = np.cos(yaw), np.sin(yaw)
    R = np.empty(np.shape(roll) + (3, 3))
    R[..., 0, 0] = cy * cp
    R[..., 0, 1] = cy * sp * sr - sy * cr
    R[..., 0, 2] = cy * sp * cr + sy * sr
    R[..., 1, 0] = sy * cp
    R[..., 1, 1] = sy * sp * sr + cy * cr
    R[..., 1, 2] = sy * sp * cr - cy * sr
    R[..., 2, 0] = -sp
    R[..., 2, 1] = cp * sr
    R[..., 2, 2] = cp * cr
    return R


def euler_zyx_body_rate(
    roll: np.ndarray, pitch: np.ndarray, droll: np.ndarray, dpitch: np.ndarray, dyaw: np.ndarray
) -> np.ndarray:
    """Body angular velocity of R = Rz(ψ)Ry(θ)Rx(φ) from the Euler angle rates."""
    cr, sr = np.cos(roll), np.sin(roll)
    cp, sp = np.cos(pitch), np.sin(pitch)
    return np.stack(
        [
            droll - dyaw * sp,
            dpitch * cr + dyaw * sr * cp,
            -dpitch * sr + dyaw * cr * cp,
        ],
        axis=-1,
    )


class Flight:
    """A trajectory: path + attitude in the site frame, expressed in the first pose's frame."""

    def __init__(
        self, scene: str, profile: str, rest: float = 2.0, ramp: float = 2.0, seed: int = 0
    ):
        if profile not in PROFILES:
            raise InputError(f"unknown profile {profile!r}; choose one of {', '.join(PROFILES)}")
        self.scene = scene
        self.profile = profile
        self.warp = TimeWarp(rest, ramp)
        self.seed = seed
        self._build(scene, profile)
        start_xyz, start_yaw = start_pose(scene, seed)
        P0 = self._path(np.zeros(1), order=0)[0]
        E0 = self._euler(np.zeros(1), order=0)[0]
        if not np.allclose(P0[0], start_xyz, atol=1e-9) or not np.allclose(
            E0[0], [0.0, 0.0, start_yaw], atol=1e-9
        ):
            raise AssertionError(f"{scene}/{profile} flight does not start at the scene's start")
        self._p0 = start_xyz
        self._yaw0 = start_yaw
        c, s = np.cos(start_yaw), np.sin(start_yaw)
        self._Rz0T = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])

    # -- design --------------------------------------------------------------------------

    def _build(self, scene: str, profile: str) -> None:
        aggressive = profile == "aggressive"
        if scene == "lab":
            # An elliptic orbit around the central pillar, clear of the furniture.
            cx, cy, a, b = 3.14, 2.37, 1.6, 1.1
            w = 2.0 if aggressive else 0.5
            hz, wz = (0.35, 1.3) if aggressive else (0.25, 0.37)
            self.px = Sines((a,), (w,), (np.pi / 2,), const=cx)
            self.py = Sines((b,), (w,), (0.0,), const=cy)
            self.pz = Sines((hz,), (wz,), (0.0,), const=1.3)
            if aggressive:
                yaw = Sines((0.5,), (1.7,), (0.0,), rate=2.2)
                roll = Sines((0.2, 0.05), (1.9, 3.1), (0.0, 0.0))
                pitch = Sines((0.2, 0.05), (2.3, 2.7), (0.0, 0.0))
            else:
                yaw = Sines((0.6, 0.25), (0.25, 0.61), (0.0, 0.0))
                roll = Sines((0.05,), (0.7,), (0.0,))
                pitch = Sines((0.05,), (0.9,), (0.0,))
        elif scene == "corridor":
            # Out along the corridor and back (x ≈ 2.7 … 32.3 m), a small weave, yaw swings.
            # x = x0 + 13 (1 − cos ωu) + 7 sin ωu: already moving when the rest ends.
            w = 0.16 if aggressive else 0.05
            self.px = Sines((-13.0, 7.0), (w, w), (np.pi / 2, 0.0), const=17.5)
            if aggressive:
                self.py = Sines((0.3,), (1.1,), (0.0,))
                self.pz = Sines((0.25,), (0.9,), (0.0,), const=1.25)
                yaw = Sines((1.0, 0.15), (2.4, 0.7), (0.0, 0.0))
                roll = Sines((0.15,), (1.7,), (0.0,))
                pitch = Sines((0.15,), (2.1,), (0.0,))
            else:
                self.py = Sines((0.15,), (0.4,), (0.0,))
                self.pz = Sines((0.15,), (0.3,), (0.0,), const=1.25)
                yaw = Sines((0.3,), (0.2,), (0.0,))
                roll = Sines((0.04,), (0.6,), (0.0,))
                pitch = Sines((0.04,), (0.8,), (0.0,))
        elif scene == "cave":
            # Along the tunnel axis (s ≈ 3 … 36 m) and back, looking along the tunnel.
            w = 0.13 if aggressive else 0.045
            self.s_of_u = Sines((-15.0, 7.0), (w, w), (np.pi / 2, 0.0), const=CAVE_START_S + 15.0)
            if aggressive:
                self.off_y = Sines((0.25,), (0.9,), (0.0,))
                self.off_z = Sines((0.2,), (1.1,), (0.0,))
                yaw = Sines((0.9,), (2.4,), (0.0,))
                roll = Sines((0.15,), (1.5,), (0.0,))
                pitch = Sines((0.15,), (1.9,), (0.0,))
            else:
                self.off_y = Sines((0.2,), (0.3,), (0.0,))
                self.off_z = Sines((0.15,), (0.4,), (0.0,))
                yaw = Sines((0.2,), (0.3,), (0.0,))
                roll = Sines((0.04,), (0.6,), (0.0,))
                pitch = Sines((0.04,), (0.8,), (0.0,))
        elif scene == "mine":
            # Laps around the ring of galleries at a steady speed, weaving a little, looking
            # ahead along the path (yaw = the path's heading plus a wobble).
            self.ring = mine_layout(self.seed)
            self.speed = MINE_SPEED[profile]
            if aggressive:
                self.off_y = Sines((0.3, 0.08), (0.7, 1.9), (0.0, 0.0))
                self.off_z = Sines((0.25,), (0.9,), (0.0,), const=MINE_FLIGHT_HEIGHT)
                yaw = Sines((0.6, 0.2), (1.3, 2.9), (0.0, 0.0))
                roll = Sines((0.12,), (1.7,), (0.0,))
                pitch = Sines((0.12,), (2.1,), (0.0,))
            else:
                self.off_y = Sines((0.25,), (0.3,), (0.0,))
                self.off_z = Sines((0.2,), (0.4,), (0.0,), const=MINE_FLIGHT_HEIGHT)
                yaw = Sines((0.15,), (0.35,), (0.0,))
                roll = Sines((0.04,), (0.6,), (0.0,))
                pitch = Sines((0.04,), (0.8,), (0.0,))
        else:
            start_pose(scene)  # raises the unknown-scene error
            raise AssertionError(scene)
        self.yaw = _zero_at_start(yaw)
        self.roll = _zero_at_start(roll)
        self.pitch = _zero_at_start(pitch)

    def _path(self, u: np.ndarray, order: int = 2) -> list[np.ndarray]:
        """Site-frame position [P(u), dP/du, d²P/du²] up to ``order``."""
        if self.scene == "cave":
            s = self.s_of_u(u, order)
            c = cave_centreline(s[0], order)
            P = [c[0].copy()]
            if order >= 1:
                P.append(c[1] * s[1][:, None])
            if order >= 2:
                P.append(c[2] * (s[1] ** 2)[:, None] + c[1] * s[2][:, None])
            for axis, f in ((1, self.off_y), (2, self.off_z)):
                for i, g in enumerate(f(u, order)):
                    P[i][:, axis] += g
            return P
        if self.scene == "mine":
            return self._ring_path(u, order)
        parts = [f(u, order) for f in (self.px, self.py, self.pz)]
        return [np.stack([p[i] for p in parts], axis=-1) for i in range(order + 1)]

    def _ring_path(self, u: np.ndarray, order: int) -> list[np.ndarray]:
        """The mine's centreline C(s), s = s₀ + v·u, offset by w(u) along the left normal N.

        With T, N the unit tangent and normal, dT/du = κvN and dN/du = −κvT, so
        P' = vT + w'N − wκvT and P'' = v²κN + w''N − 2w'κvT − wκ'v²T − wκ²v²N.
        """
        v = self.speed
        f = self.ring.frame(self.ring.start_s + v * u)
        T = np.stack([np.cos(f.theta), np.sin(f.theta)], -1)
        N = np.stack([-T[:, 1], T[:, 0]], -1)
        w = self.off_y(u, order)
        z = self.off_z(u, order)
        k, dk = f.kappa[:, None], f.dkappa[:, None]
        xy = [f.xy + w[0][:, None] * N]
        if order >= 1:
            w0, w1 = w[0][:, None], w[1][:, None]
            xy.append(v * T + w1 * N - w0 * k * v * T)
        if order >= 2:
            w2 = w[2][:, None]
            xy.append(
                v * v * k * N + w2 * N - 2 * w1 * k * v * T - w0 * dk * v * v * T
                - w0 * k * k * v * v * N
            )  # fmt: skip
        return [np.column_stack([xy[i], z[i]]) for i in range(order + 1)]

    def _euler(self, u: np.ndarray, order: int = 1) -> list[np.ndarray]:
        """Site-frame [(roll, pitch, yaw)(u), their u-derivatives] up to ``order`` (≤ 1)."""
        r, p, y = (f(u, order) for f in (self.roll, self.pitch, self.yaw))
        if self.scene == "mine":
            f = self.ring.frame(self.ring.start_s + self.speed * u)
            y[0] = y[0] + f.theta
            if order >= 1:
                y[1] = y[1] + f.kappa * self.speed
        if self.scene == "cave":
            # heading along the tunnel axis: ψ = atan2(c'_y, c'_x) at s(u)
            s = self.s_of_u(u, order)
            c = cave_centreline(s[0], order + 1)
            y[0] = y[0] + np.arctan2(c[1][:, 1], c[1][:, 0])
            if order >= 1:
                c1, c2 = c[1], c[2]
                dhead_ds = (c1[:, 0] * c2[:, 1] - c1[:, 1] * c2[:, 0]) / (
                    c1[:, 0] ** 2 + c1[:, 1] ** 2
                )
                y[1] = y[1] + dhead_ds * s[1]
        return [np.stack([r[i], p[i], y[i]], -1) for i in range(order + 1)]

    # -- evaluation ----------------------------------------------------------------------

    def state(self, t: np.ndarray) -> State:
        """World-frame state at times ``t`` (seconds since the start of the recording)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        u, ud, udd = self.warp(t)
        P, P1, P2 = self._path(u)
        E, E1 = self._euler(u)
        v_site = P1 * ud[:, None]
        a_site = P2 * (ud**2)[:, None] + P1 * udd[:, None]
        Ed = E1 * ud[:, None]
        R_site = euler_zyx_matrix(E[:, 0], E[:, 1], E[:, 2])
        omega = euler_zyx_body_rate(E[:, 0], E[:, 1], Ed[:, 0], Ed[:, 1], Ed[:, 2])
        Rz0T = self._Rz0T
        return State(
            p=(P - self._p0) @ Rz0T.T,
            v=v_site @ Rz0T.T,
            a=a_site @ Rz0T.T,
            R=Rz0T @ R_site,
            omega=omega,
        )

    def pose(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World-frame (R (n,3,3), p (n,3)) at times ``t``; cheaper than :meth:`state`."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        u = self.warp(t)[0]
        P = self._path(u, order=0)[0]
        E = self._euler(u, order=0)[0]
        R = self._Rz0T @ euler_zyx_matrix(E[:, 0], E[:, 1], E[:, 2])
        return R, (P - self._p0) @ self._Rz0T.T
