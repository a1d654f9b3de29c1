"""Load the compiled core (required), or fail at import saying how to build it.

Every per-point kernel runs in two C++17 modules built by ``make setup`` or ``pip install .``
(``setup.py``): ``luojia_map._core`` (decoding, filters, propagation, deskew, the map index,
the plane fits) and ``luojia_map._grid_core`` (the occupancy ray caster). There is no slower
fallback to choose at run time: the numpy references of the kernels live in the tests
(``tests/reference``), as oracles the compiled kernels are compared with.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools
from collections.abc import Callable
from types import ModuleType

#: What a user without the build is told to run.
BUILD_HINT = "run `make setup` in the source checkout (or `pip install .` there) to build it"

#: Kernels each module must have: a build from an older checkout that lacks one is stale.
_KERNELS = {
    "luojia_map._core": (
        "accumulate", "custom_points", "deskew", "fit_planes", "propagate", "select_points",
        "voxel_centroids", "VoxelIndex",
    ),
    "luojia_map._grid_core": ("apply_scan", "cast_points", "store_records", "VoxelCloud"),
}  # fmt: skip


def _load(name: str) -> ModuleType:
    import importlib

    try:
        module = importlib.import_module(name)
    except ImportError as exc:
        raise ImportError(
            f"luojia-map's compiled core ({name}) is not built: {BUILD_HINT}"
        ) from exc
    missing = [k for k in _KERNELS[name] if not hasattr(module, k)]
    if missing:
        raise ImportError(
            f"luojia-map's compiled core ({name}) is a stale build without "
            f"{', '.join(missing)}: {BUILD_HINT}"
        )
    return module


#: The LiDAR-inertial kernels (``csrc/core.cpp``).
core = _load("luojia_map._core")
#: The occupancy ray caster (``csrc/grid_core.cpp``).
grid_core = _load("luojia_map._grid_core")


def trim_heap() -> None:
    """Give the C heap's free memory back to the system (glibc's ``malloc_trim``).

    Why: the arrays of every scan are freed into glibc's heap, which keeps those pages
    once its mmap threshold has risen past their size (it does after the first large
    frees), so a long run's resident size counts memory nothing uses. Measured on a mine
    flight: 190 MB resident after the exploration figures, 125 MB after a trim. A no-op
    where the C library is not glibc.
    """
    trim = _malloc_trim()
    if trim is not None:
        trim(0)


@functools.lru_cache(maxsize=1)
def _malloc_trim() -> Callable[[int], int] | None:
    name = ctypes.util.find_library("c")
    try:
        return ctypes.CDLL(name).malloc_trim if name else None
    except (OSError, AttributeError):
        return None
