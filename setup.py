"""Build the compiled core (pybind11), which the library requires; the rest is pyproject.toml.

Two small C++17 modules hold every per-point loop: ``luojia_map._core`` (CustomMsg decoding,
the point filter, IMU propagation, deskew, the scan voxel filter, the map index with its
exact k-NN, the plane fits and normal equations) and ``luojia_map._grid_core`` (the occupancy
ray caster, which releases the GIL so the grid really runs beside the estimator). ``make
setup`` and ``pip install .`` both build them; the library refuses to import without them.
Their numpy references are test oracles (``tests/reference``), compared by stated tolerances.
"""

from pybind11.setup_helpers import Pybind11Extension, build_ext
from setuptools import setup

# -O3 and no errno from math functions; no -march: the build runs on any x86-64 / aarch64
# machine, and the compiler may fuse multiply-adds wherever the target has them.
_FLAGS = ["-O3", "-fno-math-errno"]
_HEADERS = ["luojia_map/csrc/flat_map.hpp"]

setup(
    ext_modules=[
        Pybind11Extension(
            "luojia_map._core",
            ["luojia_map/csrc/core.cpp"],
            cxx_std=17,
            extra_compile_args=_FLAGS,
            depends=_HEADERS,
        ),
        Pybind11Extension(
            "luojia_map._grid_core",
            ["luojia_map/csrc/grid_core.cpp"],
            cxx_std=17,
            extra_compile_args=_FLAGS,
            depends=_HEADERS,
        ),
    ],
    cmdclass={"build_ext": build_ext},
)
