"""luojia_map.grid: dense and probabilistic occupancy grids, OctoMap files, loaders.

- :mod:`.occupancy`: the log-odds grid (OctoMap's model and keys, the compiled ray caster);
- :mod:`.exploration`: the site's box and exploration figures, the pipeline's timed builder;
- :mod:`.dense`: the dense three-state grid the planner reads;
- :mod:`.octomap`: ``.bt`` / ``.ot`` read and write;
- :mod:`.load`: any supported grid or cloud file as a grid.
"""

from luojia_map.grid.dense import FREE, OCCUPIED, UNKNOWN, DenseGrid
from luojia_map.grid.exploration import TimedOccupancy, exploration_stats, get_occupancy_builder
from luojia_map.grid.load import load_cloud, load_grid
from luojia_map.grid.occupancy import OccupancyGrid
from luojia_map.grid.octomap import read_bt, write_bt, write_ot

__all__ = [
    "FREE",
    "OCCUPIED",
    "UNKNOWN",
    "DenseGrid",
    "OccupancyGrid",
    "TimedOccupancy",
    "exploration_stats",
    "get_occupancy_builder",
    "load_cloud",
    "load_grid",
    "read_bt",
    "write_bt",
    "write_ot",
]
