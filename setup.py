"""Build of the compiled cores (pybind11); everything else is declared in pyproject.toml.

Two small C++ modules hold the per-point loops that numpy cannot fuse: the LiDAR-inertial
kernels (deskew, voxel filter, plane fits) and the occupancy ray caster, which also releases
the GIL so the grid really runs beside the estimator. Each has a numpy reference in the
library that the tests compare it with and that serves when the module is not built.
"""

from pybind11.setup_helpers import Pybind11Extension, build_ext
from setuptools import setup

_FLAGS = ["-O3", "-fno-math-errno"]

setup(
    ext_modules=[
        Pybind11Extension(
            "luojia_map._core",
            ["luojia_map/csrc/core.cpp"],
            cxx_std=17,
            extra_compile_args=_FLAGS,
            depends=["luojia_map/csrc/flat_map.hpp"],
        ),
        Pybind11Extension(
            "luojia_map.grid._grid_core",
            ["luojia_map/csrc/grid_core.cpp"],
            cxx_std=17,
            extra_compile_args=_FLAGS,
            depends=["luojia_map/csrc/flat_map.hpp"],
        ),
    ],
    cmdclass={"build_ext": build_ext},
)
