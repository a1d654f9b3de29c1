"""The compiled per-point kernels (``luojia_map._core``, built by ``make setup``), if present.

Every kernel has a numpy reference next to its caller; :func:`kernels` returns the compiled
module or ``None``, and the callers take the numpy path on ``None``. The tests run both paths
on the same data, and :func:`numpy_only` (or ``LUOJIA_KERNELS=numpy``) forces numpy.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from types import ModuleType

try:
    from luojia_map import _core as _compiled
except ImportError:  # a source checkout without the build: numpy serves, more slowly
    _compiled = None

#: ``LUOJIA_KERNELS=numpy`` in the environment runs the numpy references (to compare, or to
#: rule the compiled core out when chasing a bug).
_forced_numpy = os.environ.get("LUOJIA_KERNELS", "").strip().lower() == "numpy"


def kernels() -> ModuleType | None:
    """The compiled module, or None when it is not built or numpy is forced."""
    return None if _forced_numpy else _compiled


def name() -> str:
    """Which kernels run: "compiled" or "numpy" (recorded in report.json)."""
    return "numpy" if kernels() is None else "compiled"


@contextmanager
def numpy_only() -> Iterator[None]:
    """Run the numpy references inside this block (process-wide; not thread-safe)."""
    global _forced_numpy
    before, _forced_numpy = _forced_numpy, True
    try:
        yield
    finally:
        _forced_numpy = before


@contextmanager
def using(kernels: str) -> Iterator[None]:
    """Run the block with the given kernels, "compiled" or "numpy" (tests run both)."""
    if kernels not in ("compiled", "numpy"):
        raise ValueError(f"kernels must be 'compiled' or 'numpy', not {kernels!r}")
    if kernels == "compiled" and _compiled is None:
        raise ImportError("the compiled core (luojia_map._core) is not built: make setup")
    if kernels == "numpy":
        with numpy_only():
            yield
    else:
        yield
