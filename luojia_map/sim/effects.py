"""Sensor effects beyond range noise: untagged stray returns, and bodies that block beams.

A real MID-360 reports a small share of returns at the wrong range without flagging them:
mixed pixels at depth edges (a beam split between a foreground and a background surface
returns somewhere between) and dust caught by the beam. :func:`stray_returns` moves that share
of the returns along their beams by up to ``stray_range`` either way, so some land in mid-air
and some behind the surface. Each scan draws from its own seeded stream, apart from the
simulator's other draws, so turning an effect on changes nothing else in a flight.
"""

from __future__ import annotations

import numpy as np

from luojia_map.sim.people import ALBEDO, People


def stray_returns(
    r: np.ndarray, found: np.ndarray, rate: float, spread: float, key: tuple[int, int]
) -> np.ndarray:
    """Ranges ``r`` with a ``rate`` share of the found returns off by U(-spread, spread)."""
    rng = np.random.default_rng([key[0], 4, key[1]])
    stray = found & (rng.random(len(r)) < rate)
    stray[-1] = False  # the frame's last firing fixes the scan end time: keep it exact
    out = r.copy()
    out[stray] += rng.uniform(-spread, spread, int(stray.sum()))
    return out


def occlude_by_people(
    people: People,
    origin: np.ndarray,
    d: np.ndarray,
    tau: np.ndarray,
    t_hit: np.ndarray,
    normal: np.ndarray,
    albedo: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The beams' hits with the walkers' bodies in front of the scene: distance, normal,
    reflectance and whether anything was hit."""
    t_new, body_normal, who = people.occlude(origin, d, tau, t_hit)
    on_body = who >= 0
    normal = normal.copy()
    normal[on_body] = body_normal[on_body]
    albedo = np.where(on_body, ALBEDO, albedo)
    return t_new, normal, albedo, np.isfinite(t_new)
