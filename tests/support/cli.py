"""The ``luojia`` console script in a subprocess, its stderr read live from a pseudo-terminal.

Why a module of its own: the interruption and output-safety tests drive the real console
script and must see *when* a run has made progress (so a signal lands inside the work, not
before it) and what it printed (one error line, no traceback). Nothing here prints or exits.
"""

from __future__ import annotations

import contextlib
import os
import pty
import re
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

#: The console script of the interpreter running the tests (the project's .venv).
LUOJIA = Path(sys.executable).parent / "luojia"

_SGR = re.compile(r"\x1b\[[0-9;]*m")  # colours: removed, the text stays on its line
_ANSI = re.compile(r"\x1b\[[0-?]*[ -/]*[@-~]|\x1b[()][0-9A-B]|\r")  # cursor moves: a break
_PROGRESS = re.compile(r"(\d+)/(\d+)")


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

    def wait_catches(self, sig: int, timeout: float = 60.0) -> None:
        """Wait until the interpreter has installed its handler for ``sig`` (``SigCgt``).

        Before that, a signal takes its default action (a SIGINT kills the process), which
        no program can change; a test of start-up begins here, not after a fixed sleep
        that a loaded machine can outlast.
        """
        self.wait_until(lambda: _catches(self.proc.pid, sig), timeout, f"a handler of {sig}")

    def wait_mapped(self, name: str, timeout: float = 60.0) -> None:
        """Wait until the process has mapped a shared object whose path holds ``name``.

        The CLI's own code is running once numpy's extension is mapped: ``SigCgt`` alone
        comes too early, as Python installs its SIGINT handler before it imports ``site``,
        and a Ctrl-C there is the interpreter's fatal error, which no program can handle.
        """
        self.wait_until(lambda: _maps(self.proc.pid, name), timeout, f"{name} mapped")

    def send(self, sig: int) -> None:
        """Send ``sig`` to the luojia process itself (like ``kill -SIG pid``)."""
        self.proc.send_signal(sig)

    def interrupt_group(self, sig: int = signal.SIGINT) -> None:
        """Send ``sig`` to the luojia process group (what a terminal's Ctrl-C does)."""
        with contextlib.suppress(ProcessLookupError):
            os.killpg(self.proc.pid, sig)

    def finish(self, timeout: float = 120.0) -> int:
        """Wait for exit and return the exit code; SIGKILL the group on timeout (and fail).

        :attr:`max_rss_mb` is the child's own peak resident set (``VmHWM``), read from
        ``/proc`` while it runs. Not ``wait4``'s ``ru_maxrss``: Linux records the forked copy
        of *this* process's memory when the child execs, so that figure is the test runner's
        size whenever the runner is the larger (1 GB late in a CI run).
        """
        out: list[bytes] = []
        assert self.proc.stdout is not None
        pipe = self.proc.stdout
        reader = threading.Thread(target=lambda: out.append(pipe.read()), daemon=True)
        reader.start()
        deadline = time.monotonic() + timeout
        peak_kb = 0
        while True:
            peak_kb = max(peak_kb, _peak_rss_kb(self.proc.pid))
            pid, status = os.waitpid(self.proc.pid, os.WNOHANG)
            if pid:
                break
            if time.monotonic() > deadline:
                self.kill()
                raise AssertionError(
                    f"luojia did not exit within {timeout} s:\n{self.stderr[-2000:]}"
                )
            time.sleep(0.05)
        self.proc.returncode = os.waitstatus_to_exitcode(status)
        self.max_rss_mb = peak_kb / 1024.0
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


def _peak_rss_kb(pid: int) -> int:
    """The process's peak resident set in kB (``VmHWM``); 0 once it has exited."""
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return 0
    m = re.search(r"^VmHWM:\s+(\d+) kB", status, re.MULTILINE)
    return int(m.group(1)) if m else 0


def _catches(pid: int, sig: int) -> bool:
    """Whether process ``pid`` has a handler installed for signal ``sig``."""
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return False
    m = re.search(r"^SigCgt:\s+([0-9a-f]+)", status, re.MULTILINE)
    return bool(m) and bool(int(m.group(1), 16) >> (sig - 1) & 1)


def _maps(pid: int, name: str) -> bool:
    """Whether process ``pid`` has mapped a file whose path contains ``name``."""
    try:
        return name in Path(f"/proc/{pid}/maps").read_text()
    except OSError:
        return False


def run_cli(args: list[str], timeout: float = 300.0, **kw: Any) -> tuple[int, CliRun]:
    """Run ``luojia ARGS`` to completion; return (exit code, the run for its output)."""
    run = CliRun(args, **kw)
    with run:
        code = run.finish(timeout)
    return code, run


def luojia(
    args: list[str], *, cwd: Path | None = None, timeout: float = 300.0, prefix: list[str] = ()
) -> subprocess.CompletedProcess[str]:
    """``luojia ARGS`` as a script runs it: pipes (no terminal), exit code and both streams.

    ``prefix`` runs the console script through another command (see :func:`read_only`).
    """
    env = {**os.environ, "COLUMNS": "300", "TERM": "dumb"}
    env.pop("LUOJIA_DEBUG", None)
    return subprocess.run(
        [*prefix, str(LUOJIA), *args],
        cwd=cwd,
        env=env,
        stdin=subprocess.DEVNULL,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def error_line(proc: subprocess.CompletedProcess[str]) -> str:
    """The one line a failed run printed on stderr; AssertionError if it printed more, or a
    traceback, or an internal error."""
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, f"{proc.args}: stderr is not one line:\n{proc.stderr}"
    assert lines[0].startswith("error: "), f"{proc.args}: {lines[0]}"
    assert "Traceback" not in proc.stderr and "internal error" not in proc.stderr
    return lines[0]


def tree(folder: Path) -> set[str]:
    """Every file and folder under ``folder`` (relative paths): what a run may not add."""
    return {p.relative_to(folder).as_posix() for p in folder.rglob("*")}


@contextlib.contextmanager
def read_only(folder: Path) -> Iterator[list[str]]:
    """Make ``folder`` read-only for one luojia run; yields the ``prefix`` for :func:`luojia`.

    Root writes through file modes, so for root the run gets a mount namespace of its own in
    which ``folder`` is a read-only bind mount (a real ``EROFS``, as on a write-protected data
    drive); anyone else gets the folder at mode 0555 (``EACCES``). Skips the test when root
    may not make a mount namespace.
    """
    import pytest

    if os.geteuid() != 0:
        mode = folder.stat().st_mode
        folder.chmod(0o555)
        try:
            yield []
        finally:
            folder.chmod(mode)
        return
    script = 'mount --bind -o ro "$1" "$1" && shift && exec "$@"'
    prefix = ["unshare", "--mount", "sh", "-c", script, "sh", str(folder)]
    # succeeds only where the mount worked and then refused the write
    probe = subprocess.run(
        [*prefix, "sh", "-c", 'touch "$0/.probe" 2>/dev/null && exit 1 || exit 0', str(folder)],
        capture_output=True,
    )
    if probe.returncode != 0 or (folder / ".probe").exists():
        pytest.skip("cannot make a read-only mount here (unshare --mount not permitted)")
    yield prefix
