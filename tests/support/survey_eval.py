"""Scores of a map folder against the simulator's truth: the survey issue's figures.

Distances are to the true scene mesh; the map's world frame is the simulator's (both have
their origin at the first pose, and the estimator's ATE is millimetres). "The surface the
sensor saw" is the noise-free returns of the same flight (the walkers' excluded), one per
5 cm voxel. People's points are labelled by the walkers' ground truth at each point's time;
ERASOR's preservation and rejection rates are taken on 0.2 m voxels.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from luojia_map.sim import SimOptions, simulate


def aligned_to_truth(xyz: np.ndarray, trajectory: Path, ground_truth: Path) -> np.ndarray:
    """A map's points in the truth's frame by the trajectory's SE(3) alignment (issue 14's
    figures are "after aligning the trajectory": a 0.26 degree heading offset at the first
    pose alone puts a corridor's far end 7 cm off)."""
    from luojia_map.evaluation.metrics import associate, ate
    from luojia_map.evaluation.trajectory_io import read_tum

    fit = ate(*associate(read_tum(ground_truth), read_tum(trajectory), 0.01))
    return np.asarray(xyz, float) @ fit.rotation.T + fit.translation


def cloud_figures(scene: Any, xyz: np.ndarray) -> dict[str, float]:
    """p50 / p95 distance to the true surface (m) and the share within 10 cm."""
    d = scene.distance(xyz)
    return {
        "points": float(len(xyz)),
        "p50": float(np.median(d)),
        "p95": float(np.percentile(d, 95)),
        "within_10cm": float(np.mean(d <= 0.10)),
    }


def seen_surface(scene_name: str, duration: float, people: int = 0, seed: int = 0) -> np.ndarray:
    """One noise-free return per 5 cm voxel of the flight: the static surface it saw."""
    sim = simulate(
        scene_name, "gentle", duration, seed, options=SimOptions.noise_free(people=people)
    )
    pts = np.concatenate([p for _, p in sim.world_scans()])
    keys = np.floor(pts / 0.05).astype(np.int64)
    _, first = np.unique(keys, axis=0, return_index=True)
    pts = pts[first]
    return pts[sim.scene.distance(pts) < 0.01]  # on the scene, not on a walker


def coverage(seen: np.ndarray, xyz: np.ndarray, radius: float = 0.10) -> float:
    """Share of the seen surface with a cloud point within ``radius``."""
    d, _ = cKDTree(xyz).query(seen, distance_upper_bound=radius)
    return float(np.mean(np.isfinite(d)))


def grid_on_surface(scene: Any, centres: np.ndarray, resolution: float) -> float:
    """Share of occupied cells whose centre is within 1.5 cells of the true surface."""
    return float(np.mean(scene.distance(centres) <= 1.5 * resolution))


@dataclass(frozen=True)
class PeopleRates:
    preservation: float  # static 0.2 m voxels still holding a kept static point
    rejection: float  # person 0.2 m voxels holding no kept person point
    person_points_removed: float
    static_points_kept: float


def people_rates(sim: Any, world: np.ndarray, times: np.ndarray, kept: np.ndarray) -> PeopleRates:
    """ERASOR's PR / RR of per-point keep labels, on 0.2 m voxels of the raw returns."""
    tau = times - sim.epoch
    person = sim.people.distance(world, tau) < 0.08
    static = (sim.scene.distance(world) < 0.08) & ~person

    def voxels(mask: np.ndarray) -> np.ndarray:
        k = np.floor(world[mask] / 0.2).astype(np.int64) + (1 << 20)
        return np.unique((k[:, 0] << 42) | (k[:, 1] << 21) | k[:, 2])

    S, D = voxels(static), voxels(person)
    S_kept, D_kept = voxels(static & kept), voxels(person & kept)
    return PeopleRates(
        preservation=len(np.intersect1d(S, S_kept)) / max(len(S), 1),
        rejection=1.0 - len(np.intersect1d(D, D_kept)) / max(len(D), 1),
        person_points_removed=float(1.0 - kept[person].mean()),
        static_points_kept=float(kept[static].mean()),
    )


def occupied_on_paths(sim: Any, centres: np.ndarray, resolution: float) -> int:
    """Occupied cells in the space a walker swept, farther than 1.5 cells from the site."""
    on_path = sim.people.on_path(centres)
    return int(np.sum(on_path & (sim.scene.distance(centres) > 1.5 * resolution)))
