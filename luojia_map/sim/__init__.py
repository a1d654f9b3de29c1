"""Simulated Livox MID-360 flights with exact ground truth.

``simulate(scene, profile, duration, seed)`` returns a :class:`Simulation` whose
``messages()`` yield :class:`~luojia_map.types.LidarScan` (points in the LiDAR frame, per-point
offsets; only real returns — files get the driver's zero points for lost ones) and
:class:`~luojia_map.types.ImuSample` (m/s²) in time order; ``ground_truth(stamps)`` gives the
IMU body pose in the world frame (z up, first pose identity); ``scene`` is the mesh in that
same world frame.
"""

from luojia_map.sim.mid360 import Mid360Pattern
from luojia_map.sim.scenes import SCENES, Scene, get_scene
from luojia_map.sim.simulator import (
    GRAVITY,
    SimOptions,
    Simulation,
    check_request,
    sidecar_paths,
    simulate,
    simulate_to_file,
)
from luojia_map.sim.trajectory import PROFILES, Flight, laps_duration
from luojia_map.types import format_tum

__all__ = [
    "GRAVITY",
    "PROFILES",
    "SCENES",
    "Flight",
    "Mid360Pattern",
    "Scene",
    "SimOptions",
    "Simulation",
    "check_request",
    "format_tum",
    "get_scene",
    "laps_duration",
    "sidecar_paths",
    "simulate",
    "simulate_to_file",
]
