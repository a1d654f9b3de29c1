"""ROS2 bag folders: the storage named by metadata.yaml, sqlite3 (.db3) read directly, or MCAP."""

from __future__ import annotations

import sqlite3
from collections.abc import Iterator
from pathlib import Path

from luojia_map.errors import RecordingError
from luojia_map.io.mcap_source import McapSource
from luojia_map.io.msgdefs import message_kind
from luojia_map.io.source import Raw, Source, TopicTally


class Db3Source(Source):
    """A ROS2 bag folder (or a bare .db3) with sqlite3 storage, read with sqlite directly."""

    container = "ros2-bag-db3"

    def __init__(self, path: Path, files: list[Path]) -> None:
        super().__init__(path)
        self.files = files
        tally = TopicTally()
        for fp in files:
            try:
                with _connect(fp) as db:
                    rows = db.execute(
                        "SELECT t.name, t.type, COUNT(m.id), MIN(m.timestamp), MAX(m.timestamp) "
                        "FROM topics t LEFT JOIN messages m ON m.topic_id = t.id GROUP BY t.id"
                    ).fetchall()
            except sqlite3.Error as exc:
                raise _corrupt(fp, exc) from exc
            for name, mt, cnt, lo, hi in rows:
                tally.topic(name, mt).count += int(cnt)
                if lo is not None:
                    tally.start_ns = lo if tally.start_ns is None else min(tally.start_ns, lo)
                    tally.end_ns = hi if tally.end_ns is None else max(tally.end_ns, hi)
        self.take_tally(tally)

    def raw(self, topics: set[str]) -> Iterator[Raw]:
        for fp in self.files:
            try:
                yield from _file_messages(fp, topics)
            except sqlite3.Error as exc:
                raise _corrupt(fp, exc) from exc


def _connect(fp: Path) -> sqlite3.Connection:
    return sqlite3.connect(f"file:{fp}?mode=ro", uri=True)


def _corrupt(fp: Path, exc: sqlite3.Error) -> RecordingError:
    return RecordingError(f"{fp}: corrupt ROS2 sqlite3 bag: {exc}")


def _file_messages(fp: Path, topics: set[str]) -> Iterator[Raw]:
    """The messages of the wanted ``topics`` in one .db3 file, in time order."""
    db = _connect(fp)
    wanted: dict[int, tuple[str, str]] = {}  # topic id -> (name, kind)
    for tid, name, mt in db.execute("SELECT id, name, type FROM topics"):
        kind = message_kind(mt)
        if name in topics and kind:
            wanted[tid] = (name, kind)
    if not wanted:
        db.close()
        return
    marks = ",".join("?" * len(wanted))
    cur = db.execute(
        f"SELECT topic_id, timestamp, data FROM messages WHERE topic_id IN ({marks}) "
        "ORDER BY timestamp",
        list(wanted),
    )
    for tid, ts, data in cur:
        name, kind = wanted[tid]
        yield Raw(name, kind, True, data, int(ts))
    db.close()


def rosbag2_folder(path: Path) -> Source:
    """Pick the storage of a ROS2 bag folder from its metadata.yaml (or its files)."""
    storage, files = _read_metadata(path)
    if not files:
        files = sorted(path.glob("*.db3")) or sorted(path.glob("*.mcap"))
    files = [f for f in files if f.exists()]
    if not files:
        raise RecordingError(f"{path}: folder holds no .db3/.mcap bag files nor .pcd/.ply scans")
    if storage == "mcap" or files[0].suffix == ".mcap":
        if len(files) > 1:
            raise RecordingError(f"{path}: split MCAP bags (several files) are not supported")
        return McapSource(files[0], container="ros2-bag-mcap")
    return Db3Source(path, files)


def _read_metadata(path: Path) -> tuple[str, list[Path]]:
    """Storage identifier and bag files listed by the folder's metadata.yaml ("", [] if none).

    A line scan, not a YAML parse: these three keys are all that is needed, and rosbag2
    writes each on a line of its own.
    """
    storage = ""
    files: list[Path] = []
    meta = path / "metadata.yaml"
    if not meta.is_file():
        return storage, files
    for line in meta.read_text(errors="replace").splitlines():
        s = line.strip()
        if s.startswith("storage_identifier:"):
            storage = _value(s)
        elif s.startswith("- ") and (s.endswith(".db3") or s.endswith(".mcap")):
            files.append(path / s[2:].strip().strip("'\""))
        elif s.startswith("compression_format:"):
            fmt = _value(s)
            if fmt:
                raise RecordingError(
                    f"{path}: compressed ROS2 bag ({fmt}) is not supported; decompress it "
                    "with `ros2 bag decompress` first"
                )
    return storage, files


def _value(line: str) -> str:
    """The unquoted value of a ``key: value`` line."""
    return line.split(":", 1)[1].strip().strip("'\"")
