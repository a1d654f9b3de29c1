"""Shared CLI helpers: consoles, progress bars, option checks and choices, signal handling."""

from __future__ import annotations

import contextlib
import enum
import math
import signal
from collections.abc import Iterator
from pathlib import Path
from types import TracebackType
from typing import Annotated, Any

import typer
from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TaskID,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)

console = Console()
err_console = Console(stderr=True)

_invocation: list[str] = []


#: The longest flight one command simulates (s), `simulate` and `datasets make` alike: an hour
#: is far beyond a UAV battery.
MAX_SIMULATED_S = 3600.0

#: ``--lidar-topic`` / ``--imu-topic`` of the commands that read a recording.
LidarTopic = Annotated[
    str | None, typer.Option("--lidar-topic", help="LiDAR topic (default: found by type).")
]
ImuTopic = Annotated[
    str | None, typer.Option("--imu-topic", help="IMU topic (default: found by type).")
]


def remember_invocation(args: list[str]) -> None:
    """Keep the command line being run (the entry point calls this once)."""
    _invocation[:] = ["luojia", *args]


def invocation() -> list[str]:
    """The command line being run, ``luojia`` first (recorded in report.json)."""
    return list(_invocation)


class ImuUnits(str, enum.Enum):
    """``--imu-units``: the IMU's acceleration units, or ``auto`` (found from the rest norm)."""

    auto = "auto"
    g = "g"
    mps2 = "mps2"


def make_progress(unit: str = "scans") -> Progress:
    """A progress bar that shows count, rate and time; rate text comes from the task's fields."""
    return Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[rate]}"),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        console=err_console,
        transient=False,
    )


class LiveProgress:
    """A progress bar drawn from its first update and erased when the run fails.

    A run refused at the start (a missing file, a wrong topic) so prints its one error line
    and no empty bar; one that fails later leaves the error, not the bar above it.
    """

    def __init__(self, unit: str = "scans") -> None:
        self.bar = make_progress(unit)

    def add_task(self, description: str, total: float | None = None) -> TaskID:
        """A task line (not shown before the first :meth:`update`)."""
        return self.bar.add_task(description, total=total, rate="")

    def update(self, task: TaskID, **fields: Any) -> None:
        """Update ``task`` (``completed``, ``total``, ``rate``...), drawing the bar if needed."""
        if not self.bar.live.is_started:
            self.bar.start()
        self.bar.update(task, **fields)

    def remove_task(self, task: TaskID) -> None:
        self.bar.remove_task(task)

    def __enter__(self) -> LiveProgress:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if self.bar.live.is_started:
            if exc_type is not None:
                self.bar.live.transient = True  # erased on a terminal, never printed to a file
            self.bar.stop()


def say(text: str, to: Console = console) -> None:
    """One message, printed as it is: no markup (brackets stay), no highlighting, and long
    lines left to the terminal to wrap (a path stays whole to copy)."""
    to.print(text, highlight=False, markup=False, soft_wrap=True)


def print_warning(text: str, to: Console = err_console) -> None:
    """A ``warning:`` line (the text printed as it is: brackets in it are not markup)."""
    from rich.markup import escape

    to.print(f"[yellow]warning:[/yellow] {escape(text)}", highlight=False, soft_wrap=True)


def flag(name: str, help: str) -> Any:
    """A boolean option shown as ``--name/--no-name`` (no value to type)."""
    return typer.Option(f"--{name}/--no-{name}", metavar="", help=help)


def _number(value: float | None, ok: bool, what: str) -> float | None:
    if value is not None and not (math.isfinite(value) and ok):
        raise typer.BadParameter(f"must be {what}, got {value}")
    return value


def finite(ctx: Any, param: Any, value: float | None) -> float | None:
    """Option callback: refuse NaN and ±inf, which typer's float type lets through."""
    return _number(value, True, "a finite number")


def positive(ctx: Any, param: Any, value: float | None) -> float | None:
    """Option callback: a finite number > 0."""
    return _number(value, value is not None and value > 0, "a finite number > 0")


def non_negative(ctx: Any, param: Any, value: float | None) -> float | None:
    """Option callback: a finite number >= 0."""
    return _number(value, value is not None and value >= 0, "a finite number >= 0")


def within(lo: float, hi: float) -> Any:
    """An option callback: a finite number in ``[lo, hi]`` (a range its help names)."""

    def check(ctx: Any, param: Any, value: float | None) -> float | None:
        return _number(value, value is not None and lo <= value <= hi, f"in [{lo:g}, {hi:g}]")

    return check


#: The most cells a command builds a dense grid of: about 2 GB while a plan or an export works
#: on it (the worst case the tests cover, 600 × 600 × 120 cells, is 43 million).
MAX_GRID_CELLS = 200_000_000


def check_grid_cells(map_path: Path, resolution: float, option: str = "--resolution") -> None:
    """Refuse a cell size that would make a dense grid of the map beyond MAX_GRID_CELLS,
    before any is built (a tiny cell would otherwise exhaust the memory)."""
    import numpy as np

    from luojia_map.errors import InputError
    from luojia_map.map_folder import map_extent

    lo, hi = map_extent(map_path)
    with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
        cells = float(np.prod(np.floor((hi - lo) / resolution) + 2))
    if not cells <= MAX_GRID_CELLS:
        size = " × ".join(f"{v:.2f}" for v in hi - lo)
        raise InputError(
            f"{option} {resolution:g} m would make {cells:.3g} cells of this {size} m map "
            f"(at most {MAX_GRID_CELLS:.0e}): use a coarser one"
        )


#: the largest coordinate a point option takes (m): far beyond any map, far below overflow
MAX_COORDINATE_M = 1e7


def parse_xyz(text: str, name: str) -> tuple[float, float, float]:
    """Parse ``X,Y,Z`` into floats within ±``MAX_COORDINATE_M``, with a one-line error
    naming the option (1e308 is finite, but no map holds it and its arithmetic overflows)."""
    from luojia_map.errors import InputError

    parts = text.replace(" ", "").split(",")
    try:
        if len(parts) != 3:
            raise ValueError
        x, y, z = (float(p) for p in parts)
        if not all(math.isfinite(v) and abs(v) <= MAX_COORDINATE_M for v in (x, y, z)):
            raise ValueError
    except ValueError:
        raise InputError(
            f"{name} must be X,Y,Z (three numbers within ±{MAX_COORDINATE_M:.0e} m), got {text!r}"
        ) from None
    return x, y, z


@contextlib.contextmanager
def writing(path: Path) -> Iterator[None]:
    """Turn an OSError while writing ``path`` (a read-only folder, a full disk) into an
    :class:`~luojia_map.errors.OutputError`: one line, exit code 2."""
    from luojia_map.errors import OutputError

    try:
        yield
    except OSError as exc:
        if exc.filename is not None and Path(exc.filename).parent != Path(path).parent:
            raise  # about a file elsewhere (the input), not the output or its staged copy
        raise OutputError(f"cannot write {path}: {exc.strerror or exc}") from None


@contextlib.contextmanager
def sigterm_as_interrupt() -> Iterator[None]:
    """Treat SIGTERM like Ctrl-C so the library's keep-what-is-done path handles both."""

    def _raise(signum: int, frame: object) -> None:
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, _raise)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)
