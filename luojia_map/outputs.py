"""Safe output handling: atomic writes, no silent overwrites, one writer per folder.

A surveyor's earlier results must survive a crash, a Ctrl-C or a second run started by
mistake, so every file is written under a temporary name and renamed into place, existing
outputs are refused without ``force``, and an output folder is locked while a run writes it.
"""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

from luojia_map.errors import OutputError

LOCK_NAME = ".luojia.lock"


@contextlib.contextmanager
def atomic_path(final: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield a temporary path beside ``final``; rename it onto ``final`` only on success.

    The temporary keeps ``final``'s suffix so writers that pick a format from it (open3d,
    laspy) still work.
    """
    final = Path(final)
    final.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(
        prefix=f".{final.stem}.", suffix=f".tmp{final.suffix}", dir=final.parent
    )
    os.close(fd)
    tmp = Path(tmp_name)
    os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; outputs get the usual mode
    try:
        yield tmp
        os.replace(tmp, final)
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_bytes_atomic(path: str | os.PathLike[str], data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically and return the path."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
    return Path(path)


def write_text_atomic(path: str | os.PathLike[str], text: str | Iterable[str]) -> Path:
    """Write ``text`` (UTF-8; a string or its parts in order) to ``path`` atomically and
    return the path.

    Encoded a megabyte at a time: a report page is 5-13 MB of text, and encoding it whole
    held a second copy at the run's memory peak.
    """
    step = 1 << 20
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        for part in [text] if isinstance(text, str) else text:
            for at in range(0, len(part), step):
                f.write(part[at : at + step].encode("utf-8"))
    return Path(path)


def write_json_atomic(path: str | os.PathLike[str], obj: Any) -> Path:
    """Write ``obj`` as indented JSON atomically (NaN becomes null, numpy scalars numbers)."""
    return write_text_atomic(path, json.dumps(_jsonable(obj), indent=2) + "\n")


def _jsonable(obj: Any) -> Any:
    """Convert numpy values and non-finite floats into plain JSON values."""
    import math

    import numpy as np

    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        return _jsonable(obj.item())
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, Path):
        return str(obj)
    return obj


def refuse_overwrite(paths: Iterable[str | os.PathLike[str]], force: bool) -> None:
    """Raise :class:`OutputError` if any of ``paths`` exists and ``force`` is false."""
    if force:
        return
    existing = [str(p) for p in paths if Path(p).exists()]
    if existing:
        shown = ", ".join(existing[:3]) + (" ..." if len(existing) > 3 else "")
        raise OutputError(f"{shown} already exists; use --force to overwrite")


def check_output_dir(
    path: str | os.PathLike[str], names: Iterable[str] = (), force: bool = False
) -> None:
    """Refuse an output folder the way :class:`OutputDir` would, without creating it.

    Lets a command fail on its outputs before slow work (loading a map) and before anything
    exists on disk.
    """
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise OutputError(f"{p} exists and is not a folder")
    if p.is_dir():
        refuse_overwrite((p / n for n in names), force)


@contextlib.contextmanager
def signals_deferred(redeliver: bool = True) -> Iterator[list[int]]:
    """Hold SIGINT/SIGTERM until the block ends; yields the list of signals that came.

    Renaming a set of outputs into place takes milliseconds; an impatient second Ctrl-C in
    the middle must not leave half the new set beside half the old one. Python runs signal
    handlers in the main thread only, so swapping the handler (not the thread's signal mask,
    which other threads would escape) catches every press. At the end each held signal goes
    to the handler that was there before (``redeliver``), or is dropped. Outside the main
    thread this is a no-op.
    """
    import signal
    import threading

    pending: list[int] = []
    if threading.current_thread() is not threading.main_thread():
        yield pending
        return
    held = (signal.SIGINT, signal.SIGTERM)
    old = {sig: signal.signal(sig, lambda n, _f: pending.append(n)) for sig in held}
    try:
        yield pending
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)
        if redeliver:
            for n in pending:
                previous = old[signal.Signals(n)]
                if callable(previous):
                    previous(n, None)


class OutputDir:
    """An output folder held by one run: locked, and checked for outputs it would overwrite.

    Use as a context manager. ``names`` are the files the run will write; if any exists and
    ``force`` is false the run is refused before any work starts. The lock is an advisory
    ``flock`` on ``.luojia.lock``: the kernel drops it when its process dies, so a crash (or
    a reboot that reuses its PID) never leaves the folder locked, while a second live run is
    refused. Files written through :meth:`staged` go in together at :meth:`commit`, so a
    failure or a Ctrl-C while saving leaves the earlier set whole. A run that fails leaves no
    folder behind that it created and did not fill.
    """

    def __init__(
        self, path: str | os.PathLike[str], names: Iterable[str] = (), force: bool = False
    ):
        self.path = Path(path)
        self.names = list(names)
        self.force = force
        self._lock: Path | None = None
        self._fd: int | None = None
        self._staged: dict[Path, Path] = {}
        self._created: list[Path] = []  # the folders this run made, outermost first

    def file(self, name: str) -> Path:
        return self.path / name

    def staged(self, name: str) -> Path:
        """A hidden path to write ``name`` to; it takes its final name at :meth:`commit`."""
        final = self.file(name)
        tmp = final.with_name(f".{final.stem}.staged.tmp{final.suffix}")
        self._staged[final] = tmp
        return tmp

    def commit(self) -> list[Path]:
        """Rename every staged file into place (signals held so the set goes in whole)."""
        done = []
        with signals_deferred():
            for final, tmp in self._staged.items():
                if tmp.exists():
                    os.replace(tmp, final)
                    done.append(final)
            self._staged.clear()
        return done

    def __enter__(self) -> OutputDir:
        check_output_dir(self.path, self.names, self.force)
        self._created = [p for p in (self.path, *self.path.parents) if not p.exists()][::-1]
        try:
            self.path.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            self._remove_created()
            raise OutputError(f"cannot create {self.path}: {exc.strerror or exc}") from None
        try:
            self._acquire()
            refuse_overwrite((self.path / n for n in self.names), self.force)
        except BaseException:
            self._release()
            self._remove_created()
            raise
        return self

    def __exit__(self, exc_type: type[BaseException] | None, *exc: object) -> None:
        for tmp in self._staged.values():
            with contextlib.suppress(FileNotFoundError):
                tmp.unlink()
        self._staged.clear()
        self._release()
        if exc_type is not None:
            self._remove_created()

    def _remove_created(self) -> None:
        """Remove the folders this run made, innermost first, while they are empty."""
        for folder in reversed(self._created):
            try:
                folder.rmdir()
            except OSError:  # not empty (outputs were kept), or already gone
                break
        self._created = []

    def _acquire(self) -> None:
        import fcntl

        lock = self.path / LOCK_NAME
        for _ in range(5):
            try:
                fd = os.open(lock, os.O_CREAT | os.O_RDWR, 0o644)
            except OSError as exc:
                raise OutputError(f"cannot write in {self.path}: {exc.strerror or exc}") from None
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                owner = os.read(fd, 32).decode(errors="replace").strip() or "?"
                os.close(fd)
                raise OutputError(
                    f"{self.path} is in use by another luojia run (pid {owner}); wait for it"
                ) from None
            # The holder we waited on may have unlinked the file: lock the one on disk.
            try:
                same = os.stat(lock).st_ino == os.fstat(fd).st_ino
            except FileNotFoundError:
                same = False
            if not same:
                os.close(fd)
                continue
            os.ftruncate(fd, 0)
            os.write(fd, str(os.getpid()).encode())
            self._lock, self._fd = lock, fd
            return
        raise OutputError(f"could not lock {self.path}")

    def _release(self) -> None:
        if self._fd is not None:
            with contextlib.suppress(FileNotFoundError):
                if self._lock is not None:
                    self._lock.unlink()
            os.close(self._fd)
        self._lock, self._fd = None, None
