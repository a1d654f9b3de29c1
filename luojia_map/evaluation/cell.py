"""One (sequence, method) cell, run in a fresh Python process with a timeout.

Why a process of its own: a peer that segfaults or hangs must cost one cell, not the batch;
peak memory must be the method's own (VmHWM of a fresh process, not ``ru_maxrss`` inherited
from the runner; peers.md); and Dask worker processes are daemonic, so they may not fork
``multiprocessing`` children but may start an ordinary subprocess. The same
:func:`execute_cell` therefore serves the local executor (from a thread) and Dask tasks.

The child is ``python -m luojia_map.evaluation.cell SPEC.json WORKDIR``; it writes
``WORKDIR/trajectory.tum`` and ``WORKDIR/result.json`` and nothing else. It exits by itself
if its parent dies (so an interrupted or killed runner leaves no orphans computing).
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
import traceback
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import cast

from luojia_map.evaluation.manifest import Sequence
from luojia_map.evaluation.results import STATUSES, CellStatus, JsonObject, with_failure

#: on_progress(scans done, scans in the recording), relayed from the child.
ScanProgress = Callable[[int, int], None]


@dataclass(frozen=True)
class CellRequest:
    """What a cell's process runs: a method (registry name or ``module:Class``) on a sequence."""

    sequence: Sequence
    method: str

    def to_json(self) -> JsonObject:
        return {"sequence": self.sequence.to_dict(), "method": self.method}

    @staticmethod
    def from_json(obj: Mapping[str, object]) -> CellRequest:
        seq, method = obj["sequence"], obj["method"]
        if not isinstance(seq, dict) or not isinstance(method, str):
            raise ValueError("a cell request needs a sequence table and a method name")
        return CellRequest(Sequence.from_dict(seq), method)


@dataclass(frozen=True)
class CellOutcome:
    """What a cell's process reported: status, run statistics, and the trajectory when ok.

    The trajectory travels as TUM text, so a remote Dask worker needs no shared folder.
    """

    status: CellStatus
    stats: JsonObject = field(default_factory=dict)
    error: str | None = None
    traceback: str | None = None
    tum: str | None = None

    @staticmethod
    def failed(error: str, wall_s: float | None = None) -> CellOutcome:
        stats: JsonObject = {} if wall_s is None else {"wall_s": wall_s}
        return CellOutcome("failed", stats, error=error)

    def to_json(self) -> JsonObject:
        """The child's result.json (without the trajectory, which is a file beside it)."""
        return with_failure(
            {"status": self.status, "stats": self.stats}, self.error, self.traceback
        )

    @staticmethod
    def from_json(obj: Mapping[str, object], tum: str | None) -> CellOutcome:
        status = obj.get("status")
        stats = obj.get("stats")
        error, tb = obj.get("error"), obj.get("traceback")
        if status == "ok" and tum is None:
            return CellOutcome.failed("the method's process wrote no trajectory")
        return CellOutcome(
            status=status if status in STATUSES else "failed",
            stats=cast(JsonObject, stats) if isinstance(stats, dict) else {},
            error=error if isinstance(error, str) else None,
            traceback=tb if isinstance(tb, str) and tb else None,
            tum=tum if status == "ok" else None,
        )


class Children:
    """The child processes one runner started, so it can kill them on SIGINT/SIGTERM."""

    def __init__(self) -> None:
        self._procs: set[subprocess.Popen[bytes]] = set()
        self._lock = threading.Lock()
        self.stopped = False

    def add(self, proc: subprocess.Popen[bytes]) -> None:
        with self._lock:
            self._procs.add(proc)

    def discard(self, proc: subprocess.Popen[bytes]) -> None:
        with self._lock:
            self._procs.discard(proc)

    def kill_all(self) -> None:
        """Kill every running child (and its process group); later cells are refused."""
        with self._lock:
            self.stopped = True
            procs = list(self._procs)
        for p in procs:
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(p.pid, signal.SIGKILL)


def _tail(path: Path, n: int = 1500) -> str:
    try:
        text = path.read_text(errors="replace")
    except OSError:
        return ""
    return text[-n:].strip()


def execute_cell(
    request: CellRequest,
    timeout_s: float | None,
    children: Children | None = None,
    on_progress: ScanProgress | None = None,
) -> CellOutcome:
    """Run one cell in a child process and return what it reported.

    ``children`` (local runs) lets the runner kill the child on Ctrl-C; Dask tasks pass None.
    A child that dies or outlives ``timeout_s`` gives a "failed" or "timeout" outcome.
    """
    work = Path(tempfile.mkdtemp(prefix="luojia-cell-"))
    try:
        (work / "spec.json").write_text(json.dumps(request.to_json()))
        env = dict(os.environ)
        # The child must import what the parent can (plug-in methods, a source checkout).
        paths = [p for p in sys.path if p] + env.get("PYTHONPATH", "").split(os.pathsep)
        env["PYTHONPATH"] = os.pathsep.join(dict.fromkeys(p for p in paths if p))
        env.setdefault("OMP_NUM_THREADS", "1")
        env.setdefault("OPENBLAS_NUM_THREADS", "1")
        env.setdefault("MKL_NUM_THREADS", "1")
        env["MPLBACKEND"] = "Agg"
        cmd = [
            sys.executable,
            "-m",
            "luojia_map.evaluation.cell",
            str(work / "spec.json"),
            str(work),
        ]
        t0 = time.perf_counter()
        with open(work / "log.txt", "wb") as log:
            proc = subprocess.Popen(
                cmd, stdout=log, stderr=subprocess.STDOUT, env=env, start_new_session=True
            )
            if children is not None:
                children.add(proc)
                if children.stopped:
                    os.killpg(proc.pid, signal.SIGKILL)
            try:
                code = _wait(proc, timeout_s, work / "progress", on_progress)
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
                return CellOutcome(
                    "timeout",
                    {"wall_s": time.perf_counter() - t0},
                    error=f"no result after {timeout_s:.0f} s (killed)",
                )
            finally:
                if children is not None:
                    children.discard(proc)
        result_path = work / "result.json"
        if not result_path.exists():
            how = f"signal {-code}" if code < 0 else f"exit code {code}"
            tail = _tail(work / "log.txt", 400)
            return CellOutcome.failed(
                f"the method's process died ({how})" + (f": {tail}" if tail else ""),
                wall_s=time.perf_counter() - t0,
            )
        result = json.loads(result_path.read_text())
        traj = work / "trajectory.tum"
        return CellOutcome.from_json(result, traj.read_text() if traj.exists() else None)
    finally:
        shutil.rmtree(work, ignore_errors=True)


def _wait(
    proc: subprocess.Popen[bytes],
    timeout_s: float | None,
    progress_file: Path,
    on_progress: ScanProgress | None,
) -> int:
    """Wait for the child, relaying its scan progress; TimeoutExpired after ``timeout_s``."""
    deadline = None if timeout_s is None else time.monotonic() + timeout_s
    while True:
        step = 0.5 if deadline is None else max(0.0, min(0.5, deadline - time.monotonic()))
        try:
            return proc.wait(timeout=step)
        except subprocess.TimeoutExpired:
            if deadline is not None and time.monotonic() >= deadline:
                raise
        if on_progress is not None:
            with contextlib.suppress(OSError, ValueError):
                done, total = (int(v) for v in progress_file.read_text().split())
                on_progress(done, total)


class _ProgressFile:
    """The child's side of the progress relay: "done total" written at most twice a second."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.last = 0.0

    def __call__(self, done: int, total: int) -> None:
        now = time.monotonic()
        if now - self.last < 0.5:
            return
        self.last = now
        tmp = self.path.with_suffix(".tmp")
        tmp.write_text(f"{done} {total}")
        os.replace(tmp, self.path)


def _orphan_watchdog() -> None:
    """Exit when the parent goes away (its pid changes to a reaper's)."""
    parent = os.getppid()

    def watch() -> None:
        while True:
            time.sleep(1.0)
            if os.getppid() != parent:
                os._exit(3)

    threading.Thread(target=watch, daemon=True).start()


def _child(spec_path: Path, work: Path) -> None:
    """The cell's process: run the method, write its trajectory and result.json."""
    from luojia_map.evaluation.methods import resolve_method
    from luojia_map.evaluation.trajectory_io import write_tum
    from luojia_map.outputs import write_json_atomic

    try:
        request = CellRequest.from_json(json.loads(spec_path.read_text()))
        res = resolve_method(request.method).run(
            request.sequence, progress=_ProgressFile(work / "progress")
        )
        write_tum(work / "trajectory.tum", res.trajectory)
        out = CellOutcome("ok", dict(res.stats))
    except BaseException as exc:
        tb = traceback.format_exception(type(exc), exc, exc.__traceback__)
        out = CellOutcome(
            "failed", error=f"{type(exc).__name__}: {exc}", traceback="".join(tb[-6:])
        )
    write_json_atomic(work / "result.json", out.to_json())


if __name__ == "__main__":
    _orphan_watchdog()
    _child(Path(sys.argv[1]), Path(sys.argv[2]))
