"""Where a suite's cells run: child processes from a local thread pool, or Dask tasks.

Both yield each cell's :class:`~luojia_map.evaluation.cell.CellOutcome` as it finishes and
run it through the same :func:`~luojia_map.evaluation.cell.execute_cell`, so the executor
changes where the work happens, never what the table says.
"""

from __future__ import annotations

import contextlib
import uuid
from collections.abc import Callable, Generator, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ThreadPoolExecutor, wait
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

from luojia_map.errors import InputError
from luojia_map.evaluation.cell import (
    CellOutcome,
    CellRequest,
    Children,
    ScanProgress,
    execute_cell,
)
from luojia_map.evaluation.manifest import Sequence
from luojia_map.evaluation.results import CellKey
from luojia_map.outputs import signals_deferred

if TYPE_CHECKING:
    from distributed import Client

#: How often (s) the local executor looks at its cells: progress refresh and Ctrl-C latency.
POLL_S = 0.5

#: (scans done, scans in the recording) of every running cell, refreshed by the executor.
LiveCells = dict[CellKey, tuple[int, int]]


@dataclass(frozen=True)
class CellTask:
    """A cell to compute: the sequence, the method's table label and its spec."""

    sequence: Sequence
    label: str
    spec: str  # registry name or module:Class

    @property
    def key(self) -> CellKey:
        return (self.sequence.name, self.label)

    @property
    def request(self) -> CellRequest:
        return CellRequest(self.sequence, self.spec)


#: (task, outcome) of each cell as it finishes; closing it stops the cells still running.
Finished = Generator[tuple["CellTask", CellOutcome], None, None]


class Executor(Protocol):
    """Runs cells and yields (task, outcome) as they finish."""

    def run(self, tasks: list[CellTask], live: LiveCells, tick: Callable[[], None]) -> Finished: ...


class LocalExecutor:
    """Up to ``workers`` cells at a time, each in its own child process (from a thread)."""

    def __init__(self, workers: int, timeout_s: float | None) -> None:
        self.workers = workers
        self.timeout_s = timeout_s

    def run(self, tasks: list[CellTask], live: LiveCells, tick: Callable[[], None]) -> Finished:
        """Yield outcomes as cells finish (ties in task order).

        ``live`` holds each running cell's scan progress, relayed from the children, and
        ``tick`` is called every :data:`POLL_S` so the caller can show it.
        """
        if not tasks:
            return
        children = Children()
        pool = ThreadPoolExecutor(max_workers=self.workers, thread_name_prefix="luojia-cell")
        futures: dict[Future[CellOutcome], int] = {}
        # A Ctrl-C raised inside concurrent.futures' lock juggling can leave a future's lock
        # held, and the pool then never shuts down: signals only set a flag here, and the loop
        # turns it into KeyboardInterrupt at a safe point (within POLL_S).
        with signals_deferred(redeliver=False) as signals:
            try:
                for i, task in enumerate(tasks):
                    relay = _relay(live, task.key)
                    f = pool.submit(execute_cell, task.request, self.timeout_s, children, relay)
                    futures[f] = i
                pending = set(futures)
                while pending:
                    if signals:
                        raise KeyboardInterrupt
                    finished, pending = wait(pending, timeout=POLL_S, return_when=FIRST_COMPLETED)
                    if signals:
                        raise KeyboardInterrupt
                    tick()
                    for f in sorted(finished, key=futures.__getitem__):
                        yield tasks[futures[f]], f.result()
            finally:
                children.kill_all()
                pool.shutdown(wait=True, cancel_futures=True)


def _relay(live: LiveCells, key: CellKey) -> ScanProgress:
    def on_progress(done: int, total: int) -> None:
        live[key] = (done, total)

    return on_progress


class DaskExecutor:
    """Each cell a Dask task (which starts the cell's process on its worker)."""

    def __init__(self, client: Client, timeout_s: float | None) -> None:
        self.client = client
        self.timeout_s = timeout_s

    def run(self, tasks: list[CellTask], live: LiveCells, tick: Callable[[], None]) -> Finished:
        """Yield outcomes as tasks finish; a task lost with its worker is a failed cell."""
        from distributed import as_completed

        futures = []
        try:
            tag = uuid.uuid4().hex[:8]
            task_of = {}
            for task in tasks:
                key = f"luojia-cell-{task.sequence.name}-{task.label}-{tag}"
                f = self.client.submit(
                    execute_cell, task.request, self.timeout_s, key=key, pure=False
                )
                task_of[f.key] = task
                futures.append(f)
            for f in as_completed(futures):
                try:
                    outcome = f.result()
                except Exception as exc:  # a task lost with its worker
                    outcome = CellOutcome.failed(f"dask task failed: {type(exc).__name__}: {exc}")
                yield task_of[f.key], outcome
        finally:
            self.client.cancel(futures)


@contextlib.contextmanager
def dask_client(scheduler: str | None, workers: int) -> Iterator[Client]:
    """A Dask client on ``scheduler``, else on a LocalCluster of ``workers`` it starts."""
    try:
        from distributed import Client, LocalCluster
    except ImportError:
        raise InputError(
            "--executor dask needs dask.distributed (pip install 'dask[distributed]')"
        ) from None
    cluster = None
    if scheduler:
        try:
            client = Client(scheduler, timeout="20s")
        except (OSError, TimeoutError) as exc:
            raise InputError(f"cannot reach the Dask scheduler at {scheduler}: {exc}") from None
    else:
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, dashboard_address=None)
        client = Client(cluster)
    try:
        yield client
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
