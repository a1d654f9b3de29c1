"""``report.json["cleaning"]``: what the final pass removed from each map, and why.

Three reasons, counted per map: ``tagged`` (the Livox tag's noise bits, dropped before the
estimator, so every map loses them), ``noise`` (returns no other scan confirms: their
cell of ``survey.confirm_voxel`` was hit by fewer than ``survey.min_scans`` scans) and
``dynamic`` (returns in space other scans saw through: DUFOMap's rule, the grid's
free-space evidence).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class MapCleaning:
    """One map's count before cleaning, its removals and what is left."""

    before: int
    noise: int
    dynamic: int
    after: int
    unit: str  # "points", "voxels" or "cells"


@dataclass(frozen=True)
class CleaningReport:
    """The cleaning of the survey cloud, the thinned map and the occupancy grid."""

    tagged_points: int  # Livox-tagged noise returns dropped from the input (all maps)
    survey: MapCleaning
    map: MapCleaning
    occupancy: MapCleaning | None  # None: no grid
    grid_rebuilt: bool  # the grid was cast again from the store at the final poses
    survey_points: int  # points in survey.ply (voxel means, or every kept point)
    store_points: int  # points the store held (every deskewed scan)
    store_mb: float  # its size on disk
    voxels_mb: float  # memory of the largest tile's survey voxels (what bounds the pass)
    final_pass_s: float  # wall time of the final pass (grid rebuild included)
    rules: dict[str, Any]
    skipped: str | None = None  # why nothing was removed (a cloud too sparse for the rules)
    tiles: int = 0  # tiles the final pass built the voxels in, one at a time
    tile_m: float = 0.0  # their edge (m) ...
    tile_halo_m: float = 0.0  # ... and how far each also reads into its neighbours
    largest_tile_points: int = 0  # points (halo included) of the largest tile
    spill_mb: float = 0.0  # the tiles' file on disk (the static points, halo copies included)
    spill_buffer_mb: float = 0.0  # memory of the largest batch sorted into the tiles
    tiles_while_mapping: bool = False  # the tiles the store filled while mapping were used

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)
