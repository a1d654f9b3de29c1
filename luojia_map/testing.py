"""Shared helpers for the reliability tests and the memory benchmark.

Why a module of its own: the interruption and output-safety tests drive the real ``luojia``
console script in subprocesses and must see *when* a run has made progress (so a signal lands
inside the work, not before it) and *what* it left behind (every final file parses, nothing
half-written, earlier outputs byte-identical). The degenerate-input tests need the same few
message-stream edits (an IMU gap, a blind scan, one sensor removed). The memory benchmark
needs a peak-RSS figure from a fresh process per run. Nothing here prints or exits.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import pty
import re
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

from luojia_map.types import ImuSample, LidarScan

#: The console script of the interpreter running the tests (the project's .venv).
LUOJIA = Path(sys.executable).parent / "luojia"

_SGR = re.compile(r"\x1b\[[0-9;]*m")  # colours: removed, the text stays on its line
_ANSI = re.compile(r"\x1b\[[0-?]*[ -/]*[@-~]|\x1b[()][0-9A-B]|\r")  # cursor moves: a break
_PROGRESS = re.compile(r"(\d+)/(\d+)")
#: Names a writer uses while a file is not final (outputs.atomic_path, rosbags, open3d).
_TEMP_NAME = re.compile(r"(^\..*\.tmp)|(\.tmp(\.|$))|(\.part$)|(~$)")


class CliRun:
    """A ``luojia`` subprocess whose stderr is a pseudo-terminal, read as it is written.

    With a terminal on stderr rich draws its live progress bar ("37/250"), so a test can
    wait until the run has really done some work before it signals. The child leads a
    process group of its own, so :meth:`interrupt_group` reaches it and the children it
    keeps in that group, as a terminal's Ctrl-C does (not ones that start their own
    session, like ``luojia eval``'s cells).
    """

    def __init__(
        self, args: list[str], *, cwd: Path | None = None, env: dict[str, str] | None = None
    ) -> None:
        master, slave = pty.openpty()
        full_env = {
            **os.environ,
            "COLUMNS": "400",
            "LINES": "50",
            "TERM": "xterm-256color",  # CI may say "dumb", and rich then draws no live bar
            "PYTHONUNBUFFERED": "1",
        }
        for var in ("NO_COLOR", "TTY_INTERACTIVE", "TTY_COMPATIBLE"):
            full_env.pop(var, None)
        full_env.update(env or {})
        self.args = [str(LUOJIA), *args]
        self.proc = subprocess.Popen(
            self.args,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=slave,
            cwd=cwd,
            env=full_env,
            start_new_session=True,
        )
        os.close(slave)
        self._master = master
        self._chunks: list[str] = []
        self._lock = threading.Lock()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()
        self.stdout = ""
        self.max_rss_mb = float("nan")

    def _read(self) -> None:
        while True:
            try:
                data = os.read(self._master, 65536)
            except OSError:  # EIO: every holder of the slave side has closed it
                break
            if not data:
                break
            with self._lock:
                self._chunks.append(data.decode("utf-8", "replace"))

    @property
    def stderr(self) -> str:
        """Everything written to stderr so far, without terminal control sequences."""
        with self._lock:
            raw = "".join(self._chunks)
        return _ANSI.sub("\n", _SGR.sub("", raw))

    def progress(self) -> tuple[int, int]:
        """The last ``done/total`` the progress bar showed, (0, 0) before the first.

        The first ``N/M`` of the last line that has one: the bar's own count comes before
        any ``N/M`` in a rate text ("3/5 ok").
        """
        for line in reversed(self.stderr.splitlines()):
            m = _PROGRESS.search(line)
            if m:
                return int(m.group(1)), int(m.group(2))
        return 0, 0

    def wait_until(self, cond: Callable[[], bool], timeout: float, what: str) -> None:
        """Poll ``cond`` until true; AssertionError (with stderr) on timeout or early exit."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if cond():
                return
            if self.proc.poll() is not None:
                raise AssertionError(
                    f"luojia exited ({self.proc.returncode}) before {what}:\n{self.stderr[-2000:]}"
                )
            time.sleep(0.05)
        raise AssertionError(f"timed out waiting for {what}:\n{self.stderr[-2000:]}")

    def wait_progress(self, done: int, timeout: float = 120.0) -> int:
        """Wait until the progress bar shows at least ``done`` items; return what it shows."""
        self.wait_until(lambda: self.progress()[0] >= done, timeout, f"{done} items of progress")
        return self.progress()[0]

    def send(self, sig: int) -> None:
        """Send ``sig`` to the luojia process itself (like ``kill -SIG pid``)."""
        self.proc.send_signal(sig)

    def interrupt_group(self, sig: int = signal.SIGINT) -> None:
        """Send ``sig`` to the luojia process group (what a terminal's Ctrl-C does)."""
        with contextlib.suppress(ProcessLookupError):
            os.killpg(self.proc.pid, sig)

    def finish(self, timeout: float = 120.0) -> int:
        """Wait for exit and return the exit code; SIGKILL the group on timeout (and fail).

        The child is reaped with ``wait4`` so :attr:`max_rss_mb` is *its* peak resident set,
        not the largest of every process this test run has started.
        """
        out: list[bytes] = []
        assert self.proc.stdout is not None
        pipe = self.proc.stdout
        reader = threading.Thread(target=lambda: out.append(pipe.read()), daemon=True)
        reader.start()
        deadline = time.monotonic() + timeout
        while True:
            pid, status, usage = os.wait4(self.proc.pid, os.WNOHANG)
            if pid:
                break
            if time.monotonic() > deadline:
                self.kill()
                raise AssertionError(
                    f"luojia did not exit within {timeout} s:\n{self.stderr[-2000:]}"
                )
            time.sleep(0.05)
        self.proc.returncode = os.waitstatus_to_exitcode(status)
        self.max_rss_mb = usage.ru_maxrss / 1024.0  # kB on Linux
        reader.join(timeout=10)
        self.stdout = b"".join(out).decode("utf-8", "replace")
        self._reader.join(timeout=5)
        with contextlib.suppress(OSError):
            os.close(self._master)
        return self.proc.returncode

    def kill(self) -> None:
        """SIGKILL the whole group (cleanup; never a broad name match)."""
        with contextlib.suppress(ProcessLookupError):
            os.killpg(self.proc.pid, signal.SIGKILL)
        with contextlib.suppress(ChildProcessError):
            self.proc.wait(timeout=30)

    def messages(self) -> list[str]:
        """The stderr lines that are messages (``error:``, ``warning:``, ``interrupted``...).

        Progress-bar redraws are left out, so a test can check an error is one line.
        """
        keys = ("error", "warning", "interrupted", "traceback", "aborted")
        return [
            ln.strip()
            for ln in self.stderr.splitlines()
            if any(k in ln.lower() for k in keys) and "━" not in ln
        ]

    def __enter__(self) -> CliRun:
        return self

    def __exit__(self, *exc: object) -> None:
        if self.proc.poll() is None:
            self.kill()
        with contextlib.suppress(OSError):
            os.close(self._master)


def run_cli(args: list[str], timeout: float = 300.0, **kw: Any) -> tuple[int, CliRun]:
    """Run ``luojia ARGS`` to completion; return (exit code, the run for its output)."""
    run = CliRun(args, **kw)
    with run:
        code = run.finish(timeout)
    return code, run


# --------------------------------------------------------------------------- files


def snapshot(folder: Path) -> dict[str, bytes]:
    """Every regular file under ``folder`` by relative path, with its bytes."""
    return {
        p.relative_to(folder).as_posix(): p.read_bytes()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


def leftovers(folder: Path) -> list[str]:
    """Temporary or lock files under ``folder``: what an interrupted writer must not leave."""
    return [
        p.relative_to(folder).as_posix()
        for p in folder.rglob("*")
        if _TEMP_NAME.search(p.name) or p.name == ".luojia.lock"
    ]


def read_tum_strict(path: Path) -> np.ndarray:
    """A TUM file as an (N, 8) array, checking what a consumer relies on.

    Stamps strictly increasing, every value finite, unit quaternions; AssertionError if not.
    """
    text = path.read_text()
    rows = [ln.split() for ln in text.splitlines() if ln.strip() and not ln.startswith("#")]
    assert all(len(r) == 8 for r in rows), f"{path}: a line without 8 fields"
    arr = np.array(rows, dtype=float).reshape(-1, 8)
    assert text == "" or text.endswith("\n"), f"{path}: last line is cut"
    assert np.all(np.isfinite(arr)), f"{path}: non-finite values"
    assert np.all(np.diff(arr[:, 0]) > 0), f"{path}: stamps not increasing"
    assert np.allclose(np.linalg.norm(arr[:, 4:], axis=1), 1.0, atol=1e-6), f"{path}: quaternion"
    return arr


def check_map_folder(folder: Path, *, need_all: bool = True) -> dict:
    """Validate a ``luojia map`` output folder with real readers; return its report.

    trajectory.tum holds one pose per reported scan, map.ply opens in open3d with the
    reported number of points, config.toml reloads, overview.png is a PNG, and no temporary
    or lock file is left.
    """
    import open3d as o3d

    from luojia_map.config import MapConfig

    names = {p.name for p in folder.iterdir()}
    left = leftovers(folder)
    assert not left, f"left behind in {folder}: {left}"
    if need_all:
        missing = {"trajectory.tum", "map.ply", "report.json", "config.toml"} - names
        assert not missing, f"missing outputs {missing} in {folder}: {sorted(names)}"
    report = json.loads((folder / "report.json").read_text())
    tum = read_tum_strict(folder / "trajectory.tum")
    assert len(tum) == report["scans"], (len(tum), report["scans"])
    cloud = o3d.io.read_point_cloud(str(folder / "map.ply"))
    assert len(cloud.points) == report["map_points"], (len(cloud.points), report["map_points"])
    if len(cloud.points):
        assert np.all(np.isfinite(np.asarray(cloud.points)))
    MapConfig.from_toml(folder / "config.toml")
    if "overview.png" in names:
        assert (folder / "overview.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    return report


# ------------------------------------------------------------------ message streams

Message = LidarScan | ImuSample


def drop_imu(messages: Iterable[Message], t_from: float, t_to: float) -> Iterator[Message]:
    """The stream without IMU samples in [t_from, t_to) (a driver that stalled)."""
    for m in messages:
        if isinstance(m, ImuSample) and t_from <= m.t < t_to:
            continue
        yield m


def blind_scans(
    messages: Iterable[Message], which: Callable[[int, LidarScan], bool], radius: float = 0.3
) -> Iterator[Message]:
    """Scans picked by ``which(index, scan)`` squeezed inside ``radius`` m (all 'blind')."""
    k = 0
    for m in messages:
        if isinstance(m, LidarScan):
            if which(k, m):
                pts = m.points.astype(np.float64)
                r = np.linalg.norm(pts, axis=1, keepdims=True)
                squeezed = (pts / np.maximum(r, 1e-9) * radius * 0.9).astype(np.float32)
                m = dataclasses.replace(m, points=squeezed)
            k += 1
        yield m


def only(messages: Iterable[Message], kind: type) -> Iterator[Message]:
    """Only the messages of one sensor (``LidarScan`` or ``ImuSample``)."""
    return (m for m in messages if isinstance(m, kind))


# ------------------------------------------------------------------------- memory


def vm_hwm_mb() -> float:
    """This process's peak resident set (VmHWM) in MiB."""
    from luojia_map.evaluation.methods import peak_memory_mb

    return peak_memory_mb()


def vm_rss_mb() -> float:
    """This process's current resident set (VmRSS) in MiB."""
    from luojia_map.evaluation.methods import process_memory_mb

    return process_memory_mb("VmRSS")


def reset_peak_rss() -> bool:
    """Start this process's VmHWM afresh from its current resident set (Linux ≥ 4.0).

    Returns False where ``/proc/self/clear_refs`` cannot be written (the peak then stays the
    whole process's).
    """
    try:
        with open("/proc/self/clear_refs", "w") as fh:
            fh.write("5")
        return True
    except OSError:
        return False


def _memory_child(spec: dict) -> dict:
    """Run one memory measurement in this (fresh) process and return its figures.

    Besides the end-of-run peak, the resident set is sampled every ``trace_every`` scans,
    so a flat curve can be told apart from a slow leak that a peak alone would hide.
    ``spec["config"]`` (a TOML path) replaces the defaults. With ``spec["occupancy"]`` a
    "stream" run also ray-casts its scans into the occupancy grid ``luojia map`` builds
    (unless the configuration turns ``occupancy.enabled`` off), so it holds what ``luojia
    map`` holds; a "file" run is ``luojia map`` and follows the configuration alone.
    """
    from luojia_map.config import MapConfig
    from luojia_map.pipeline import MessageStream, _occupancy_builder, run_mapping, run_odometry
    from luojia_map.sim import simulate

    base = vm_hwm_mb()  # after the imports: the floor every run pays
    t0 = time.perf_counter()
    cfg = MapConfig.from_toml(spec["config"]) if spec.get("config") else MapConfig()
    every = int(spec.get("trace_every", 300))
    trace: list[tuple[int, float]] = []

    def sample(done: int, total: int, info: dict) -> None:
        if done % every == 0:
            trace.append((done, round(vm_rss_mb(), 1)))

    occupancy = None
    if spec["mode"] == "stream":
        if spec.get("occupancy"):
            occupancy = _occupancy_builder(cfg)
        sim = simulate(spec["scene"], spec.get("profile", "gentle"), spec["duration"], 0)
        sim.imu_arrays()  # made (and cached) up front by messages() anyway: its cost apart
        input_mb = vm_hwm_mb()
        # The simulator's one-off IMU arrays (~35 MiB of temporaries for 10 min) are the
        # input's cost, not the pipeline's: the mapping peak starts after them.
        reset = reset_peak_rss()
        res = run_odometry(
            MessageStream.of(sim.messages()), cfg, grid_builder=occupancy, progress=sample
        )
        rep = res.report.to_dict()
        occ = occupancy.grid if occupancy is not None else None
        cells = occ.num_known if occ is not None else None
        blocks = occ._nblocks if occ is not None else None
        pool_mb = occ._pool.nbytes / 2**20 if occ is not None else None
    else:
        mapped = run_mapping(spec["input"], spec["out"], cfg, force=True, progress=sample)
        rep = mapped.report.to_dict()
        ex = rep.get("exploration")
        cells = ex["occupied_cells"] + ex["free_cells"] if ex else None
        blocks = pool_mb = input_mb = None
        reset = False
    return {
        **spec,
        "occupancy": occupancy is not None or (spec["mode"] == "file" and cfg.occupancy.enabled),
        "scans": rep["scans"],
        "map_points": rep["map_points"],
        "local_points": rep["map"]["local_points"],
        "archived_points": rep["map"]["archived_points"],
        "occupancy_cells": cells,
        "occupancy_blocks": blocks,
        "occupancy_pool_mb": pool_mb,
        "wall_s": time.perf_counter() - t0,
        "baseline_mb": base,
        "input_peak_mb": input_mb,  # stream: VmHWM once the simulator's IMU arrays exist
        # the mapping's own peak (from the input built on; the whole run's for "file")
        "mapping_peak_mb": vm_hwm_mb() if reset or spec["mode"] == "file" else None,
        "peak_rss_mb": max(vm_hwm_mb(), input_mb or 0.0),  # the whole process's
        "rss_trace": trace,
    }


def measure_peak_rss(spec: dict, timeout: float = 3600.0) -> dict:
    """Run ``_memory_child(spec)`` in a fresh interpreter; its VmHWM is the run's own peak.

    ``spec``: {"mode": "stream", "scene", "profile", "duration"} feeds the simulator's
    generator straight into ``run_odometry`` (no file; ``"occupancy": True`` adds the
    occupancy grid); {"mode": "file", "input", "out"} runs ``run_mapping`` on a recording.
    Either may name a ``"config"`` TOML.
    """
    code = (
        "import json, sys\n"
        "from luojia_map.testing import _memory_child\n"
        "print('RESULT ' + json.dumps(_memory_child(json.loads(sys.argv[1]))))\n"
    )
    env = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
    out = subprocess.run(
        [sys.executable, "-c", code, json.dumps(spec)],
        capture_output=True,
        text=True,
        timeout=timeout,
        env=env,
        check=False,
    )
    for line in out.stdout.splitlines():
        if line.startswith("RESULT "):
            return json.loads(line[7:])
    raise RuntimeError(f"memory child failed ({out.returncode}): {out.stderr[-2000:]}")


# ------------------------------------------------------------------------ data


def sim_bag(root: Path, scene: str, duration: float, profile: str = "gentle") -> Path:
    """A simulated recording ``root/<scene>-<profile>-<duration>/<scene>.bag``, made once.

    Test modules of one pytest session pass the same ``root`` (under the session's base
    temp folder), so the recording and its ``.gt.tum`` / ``.scene.ply`` are generated once.
    """
    from luojia_map.sim import simulate_to_file

    folder = root / f"{scene}-{profile}-{duration:g}"
    bag = folder / f"{scene}.bag"
    if not (bag.exists() and bag.with_name(f"{scene}.gt.tum").exists()):
        folder.mkdir(parents=True, exist_ok=True)
        simulate_to_file(scene, bag, profile, duration, 0, force=True)
    return bag
