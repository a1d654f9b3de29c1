"""The thinned map: one point per voxel in the compiled index, exact k-NN, a moving window.

It is written as PLY by :func:`luojia_map.export.clouds.write_ply` (one writer for every
cloud the toolkit saves).
"""

from luojia_map.mapping.voxel_map import VoxelMap, get_voxel_map, voxel_downsample, voxel_keys

__all__ = ["VoxelMap", "get_voxel_map", "voxel_downsample", "voxel_keys"]
