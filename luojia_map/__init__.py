"""luojia-map: offline LiDAR-inertial SLAM, occupancy mapping and planning for MID-360 recordings.

The library never prints, never exits the process and never imports the CLI: it raises
:class:`luojia_map.errors.LuojiaError` subclasses and returns warnings as data. Its compiled
core is required: importing the library without the build raises an ImportError that says
how to build it (:mod:`luojia_map.native`).
"""

from luojia_map import native as _native  # noqa: F401 (fails here when not built)

__version__ = "0.1.0"
