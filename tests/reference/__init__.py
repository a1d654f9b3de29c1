"""numpy references of the compiled kernels: the oracles the tests compare them with.

Each module here is the plain, readable numpy form of one kernel family of the compiled core
(``luojia_map/csrc``); the library never imports them. The tests compare the compiled
kernels with these by stated tolerances (each assert says its bound and why), not bit for
bit, so the C++ is free to use whatever correct arithmetic is fastest.

- :mod:`.scan`: the point filter (``select_points``) and the deskew (``deskew``);
- :mod:`.ieskf`: IMU propagation (``propagate``);
- :mod:`.matching`: the plane fits (``fit_planes``) and normal equations (``accumulate``);
- :mod:`.voxel_map`: the scan voxel filter (``voxel_centroids``) and the map table with its
  k-NN (``VoxelIndex``);
- :mod:`.codec`: livox CustomMsg decoding (``custom_points``);
- :mod:`.occupancy`: the occupancy ray caster (``_grid_core.cast_points``/``apply_scan``).
"""
