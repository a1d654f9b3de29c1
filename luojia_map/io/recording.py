"""The streaming reader: topics by type, IMU units detected, scans and IMU merged in time.

Everything downstream sees one iterator of :class:`LidarScan` and :class:`ImuSample` in
time order (by message stamp) with accelerations in m/s², whatever the container, the LiDAR
message flavour or the IMU's units. Decoding is per message, so memory stays bounded by the
small reorder buffer, not by the recording.
"""

from __future__ import annotations

import heapq
import math
import os
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from luojia_map.errors import InputError, RecordingError
from luojia_map.io.codec import DecodeError, decode_cloud, decode_custom, decode_imu
from luojia_map.io.source import Source, TopicInfo
from luojia_map.io.sources import open_source
from luojia_map.types import STANDARD_GRAVITY, ImuSample, LidarScan

#: Items are held this long (in stamp time) so LiDAR published after its IMU sorts in.
REORDER_WINDOW_S = 2.0
#: IMU samples looked at for the unit decision (the recording starts at rest, usually).
UNIT_SAMPLES = 200
#: Scans decoded for the info() statistics.
INFO_SCANS = 50
IMU_UNITS = ("auto", "g", "mps2")


@dataclass
class ScanFilter:
    """Per-scan point filter: blind range, max range, Livox noise tags, every Nth point.

    Livox tag bits 0-1 (spatial) and 2-3 (intensity) equal to 01 mark high-confidence noise
    (dust, rain, near-range crosstalk) in the livox_ros_driver2 point format; those go when
    ``drop_noise_tags``. Non-finite and all-zero points (missing returns) always go.
    """

    blind: float = 0.5
    max_range: float | None = None
    drop_noise_tags: bool = True
    every_nth: int = 1

    def apply(self, scan: LidarScan) -> LidarScan:
        p = scan.points
        r2 = np.einsum("ij,ij->i", p, p, dtype=np.float64) if len(p) else np.zeros(0)
        keep = np.isfinite(r2) & (r2 > 0) & (r2 >= self.blind * self.blind)
        if self.max_range is not None:
            keep &= r2 <= self.max_range * self.max_range
        if self.drop_noise_tags:
            t = scan.tag
            keep &= ((t & 0x03) != 0x01) & ((t & 0x0C) != 0x04)
        if self.every_nth > 1:
            idx = np.flatnonzero(keep)[:: self.every_nth]
            return scan.select(idx)
        return scan if keep.all() else scan.select(keep)


class Recording:
    """An opened recording; see :func:`open_recording`."""

    def __init__(
        self,
        path: Path,
        source: Source,
        lidar_topic: str,
        imu_topic: str | None,
        imu_units: str,
        scan_filter: ScanFilter | None,
    ) -> None:
        self.path = path
        self._src = source
        self.container = source.container
        self.lidar_topic = lidar_topic
        self.imu_topic = imu_topic
        self.scan_filter = scan_filter
        self.warnings: list[str] = source.warnings
        self._info: dict | None = None
        self.imu_units: str | None = None
        self._imu_scale = 1.0
        if imu_topic is not None:
            self.imu_units = self._detect_units() if imu_units == "auto" else imu_units
            self._imu_scale = STANDARD_GRAVITY if self.imu_units == "g" else 1.0

    # -- metadata --------------------------------------------------------------------------

    def _topic(self, name: str | None) -> TopicInfo | None:
        return next((t for t in self._src.topics if t.name == name), None)

    @property
    def num_scans(self) -> int:
        """LiDAR messages in the recording (from the index/metadata; for progress bars)."""
        t = self._topic(self.lidar_topic)
        return t.count if t else 0

    @property
    def duration_s(self) -> float:
        s, e = self._src.start_ns, self._src.end_ns
        return (e - s) * 1e-9 if s is not None and e is not None else 0.0

    def _warn(self, text: str) -> None:
        if text not in self.warnings:
            self.warnings.append(text)

    def _detect_units(self) -> str:
        """g or m/s² from the median |accel| of the first samples (≈1 g at rest either way)."""
        norms = []
        try:
            for raw in self._src.raw({self.imu_topic}):  # type: ignore[arg-type]
                try:
                    _, _, acc = decode_imu(raw.data, raw.cdr)
                except DecodeError:
                    continue
                if np.isfinite(acc).all() and np.abs(acc).max() < 1e6:
                    norms.append(float(np.linalg.norm(acc)))
                if len(norms) >= UNIT_SAMPLES:
                    break
        except RecordingError:
            raise
        except Exception as exc:
            raise RecordingError(f"{self.path}: cannot read IMU messages: {exc}") from exc
        if not norms:
            self._warn(f"IMU topic {self.imu_topic} has no readable sample; assuming m/s²")
            return "mps2"
        m = float(np.median(norms))
        if 0.5 <= m <= 2.0:
            return "g"
        if 5.0 <= m <= 20.0:
            return "mps2"
        guess = (
            "g"
            if abs(math.log(max(m, 1e-9))) < abs(math.log(max(m, 1e-9) / STANDARD_GRAVITY))
            else "mps2"
        )
        self._warn(
            f"IMU |accel| at the start is {m:.3g}, neither ≈1 (g) nor ≈9.8 (m/s²); assuming "
            f"{guess} (override with --imu-units)"
        )
        return guess

    # -- streaming -------------------------------------------------------------------------

    def _decoded(self, counters: dict) -> Iterator[LidarScan | ImuSample]:
        """Decoded items in file order (bad messages skipped and counted)."""
        direct = self._src.scans()
        if direct is not None:
            yield from direct
            return
        topics = {self.lidar_topic} | ({self.imu_topic} if self.imu_topic else set())
        for raw in self._src.raw(topics):
            try:
                if raw.kind == "imu":
                    if raw.topic != self.imu_topic:
                        continue
                    t, gyro, acc = decode_imu(raw.data, raw.cdr)
                    if not (_sane(gyro) and _sane(acc) and math.isfinite(t)):
                        raise DecodeError("IMU sample holds NaN/inf or absurd values")
                    yield ImuSample(t=t, gyro=gyro, accel=acc * self._imu_scale)
                elif raw.topic == self.lidar_topic:
                    dec = decode_custom if raw.kind == "custom" else decode_cloud
                    scan = dec(raw.data, raw.cdr)
                    if not math.isfinite(scan.t0):
                        raise DecodeError("scan stamp is not finite")
                    yield scan
            except DecodeError as exc:
                counters["bad"] += 1
                counters.setdefault("bad_reason", f"{raw.topic}: {exc}")

    def messages(self) -> Iterator[LidarScan | ImuSample]:
        """Scans and IMU samples merged in time order (LiDAR by ``t0``, IMU by ``t``)."""
        counters = {"bad": 0, "empty": 0, "filtered_empty": 0, "backwards": 0, "late": 0}
        last: dict[str, float] = {}
        heap: list[tuple[float, int, LidarScan | ImuSample]] = []
        newest = -math.inf
        emitted = -math.inf
        seq = 0
        scans_out = 0
        try:
            for item in self._decoded(counters):
                if isinstance(item, LidarScan):
                    key, stream = item.t0, "lidar"
                    if item.num_points == 0:
                        counters["empty"] += 1
                        continue
                    if self.scan_filter is not None:
                        item = self.scan_filter.apply(item)
                        if item.num_points == 0:
                            counters["filtered_empty"] += 1
                            continue
                else:
                    key, stream = item.t, "imu"
                if key < last.get(stream, -math.inf):
                    counters["backwards"] += 1
                    continue
                last[stream] = key
                counters.setdefault("first_" + stream, key)
                heapq.heappush(heap, (key, seq, item))
                seq += 1
                newest = max(newest, key)
                while heap and newest - heap[0][0] > REORDER_WINDOW_S:
                    k, _, it = heapq.heappop(heap)
                    if k < emitted:  # the other sensor's clock is far ahead: keep, but say so
                        counters["late"] += 1
                    emitted = max(emitted, k)
                    scans_out += isinstance(it, LidarScan)
                    yield it
            while heap:
                k, _, it = heapq.heappop(heap)
                if k < emitted:
                    counters["late"] += 1
                emitted = max(emitted, k)
                scans_out += isinstance(it, LidarScan)
                yield it
        except RecordingError:
            raise
        except (MemoryError, Exception) as exc:  # never let a reader library's error escape
            raise RecordingError(
                f"{self.path}: reading failed: {type(exc).__name__}: {exc}"
            ) from exc
        finally:
            self._summarize(counters)
        if scans_out == 0:
            if counters["empty"] or counters["filtered_empty"]:
                raise RecordingError(
                    f"{self.path}: all {counters['empty'] + counters['filtered_empty']} LiDAR "
                    f"scans on {self.lidar_topic} are empty (no valid points"
                    f"{' after filtering' if counters['filtered_empty'] else ''})"
                )
            why = counters.get("bad_reason") or _cause(self.warnings)
            raise RecordingError(
                f"{self.path}: no readable LiDAR scan on {self.lidar_topic}"
                + (f" ({why})" if why else "")
            )

    def _summarize(self, c: dict) -> None:
        if "first_lidar" in c and "first_imu" in c:
            off = c["first_imu"] - c["first_lidar"]
            if abs(off) > 1.0:
                self._warn(
                    f"the first IMU stamp is {off:+.3f} s from the first LiDAR stamp: the two "
                    "clocks are not synchronised"
                )
        if c["bad"]:
            self._warn(f"skipped {c['bad']} undecodable message(s) (first: {c['bad_reason']})")
        if c["empty"]:
            self._warn(f"skipped {c['empty']} LiDAR scan(s) with no valid points")
        if c["filtered_empty"]:
            self._warn(f"skipped {c['filtered_empty']} scan(s) left empty by the scan filter")
        if c["backwards"]:
            self._warn(
                f"time went backwards: dropped {c['backwards']} message(s) older than their predecessor"
            )
        if c["late"]:
            self._warn(
                f"{c['late']} message(s) are stamped more than {REORDER_WINDOW_S} s before the "
                "other sensor's: LiDAR and IMU clocks disagree, so they are not in time order"
            )

    # -- summary ---------------------------------------------------------------------------

    def info(self) -> dict:
        """The ``luojia info --json`` object (decodes up to the first 50 scans for the median)."""
        if self._info is not None:
            return self._info
        counts: list[int] = []
        stamps: dict[str, list[float]] = {"lidar": [], "imu": []}
        has_times = None
        saved = self.scan_filter
        self.scan_filter = None
        try:
            for m in self.messages():
                if isinstance(m, LidarScan):
                    counts.append(m.num_points)
                    stamps["lidar"].append(m.t0)
                    has_times = m.has_point_times if has_times is None else has_times
                    if len(counts) >= INFO_SCANS:
                        break
                else:
                    stamps["imu"].append(m.t)
        finally:
            self.scan_filter = saved
        dur = self.duration_s
        topics = []
        for t in sorted(self._src.topics, key=lambda t: t.name):
            rate = (t.count - 1) / dur if dur > 0 and t.count > 1 else 0.0
            own = {self.lidar_topic: "lidar", self.imu_topic: "imu"}.get(t.name)
            if own and len(stamps[own]) > 1:  # the sensor's own stamps, not the file's span
                st = stamps[own]
                span = max(st) - min(st)
                rate = (len(st) - 1) / span if span > 0 else rate
            topics.append(
                {"name": t.name, "type": t.msgtype, "count": t.count, "rate_hz": round(rate, 3)}
            )
        self._info = {
            "path": str(self.path),
            "container": self.container,
            "duration_s": round(dur, 6),
            "topics": topics,
            "lidar_topic": self.lidar_topic,
            "imu_topic": self.imu_topic,
            "num_scans": self.num_scans,
            "points_per_scan_median": float(np.median(counts)) if counts else 0.0,
            "has_point_times": bool(has_times),
            "imu_units": self.imu_units,
            "clock_offset_s": (
                round(stamps["imu"][0] - stamps["lidar"][0], 6)
                if stamps["imu"] and stamps["lidar"]
                else None
            ),
            "warnings": list(self.warnings),
        }
        return self._info

    def close(self) -> None:
        self._src.close()

    def __enter__(self) -> Recording:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _sane(v: np.ndarray) -> bool:
    """Finite and below 1e4 (rad/s, m/s² or g): anything else is a corrupt IMU sample."""
    return all(-1e4 < x < 1e4 for x in v.tolist())


def _cause(warnings: list[str]) -> str:
    """The warning that best explains missing data (a cut, then any damage), or ''."""
    for key in ("cut short", "reading stopped", "skipped", "CRC", "no index"):
        for w in warnings:
            if key in w:
                return w
    return warnings[0] if warnings else ""


def _pick(topics: list[TopicInfo], kinds: tuple[str, ...]) -> list[TopicInfo]:
    """Candidates of the given kinds, best first: kind order, then most messages, then name."""
    cands = [t for t in topics if t.kind in kinds]
    return sorted(cands, key=lambda t: (kinds.index(t.kind), -t.count, t.name))  # type: ignore[arg-type]


def open_recording(
    path: str | os.PathLike[str],
    *,
    lidar_topic: str | None = None,
    imu_topic: str | None = None,
    imu_units: str = "auto",
    scan_filter: ScanFilter | None = None,
) -> Recording:
    """Open a ROS1 bag, ROS2 bag folder, MCAP file or folder of .pcd/.ply scans.

    LiDAR and IMU topics are found by message type (CustomMsg before PointCloud2, then the
    busiest) unless given. Raises :class:`RecordingError` (unreadable, no LiDAR topic) or
    :class:`InputError` (bad argument).
    """
    if imu_units not in IMU_UNITS:
        raise InputError(f"imu_units must be one of {', '.join(IMU_UNITS)}, got {imu_units!r}")
    p = Path(path)
    try:
        src = open_source(p)
    except RecordingError:
        raise
    except (MemoryError, Exception) as exc:
        raise RecordingError(f"{p}: cannot open recording: {type(exc).__name__}: {exc}") from exc
    names = ", ".join(f"{t.name} ({t.msgtype})" for t in src.topics) or "none"
    if lidar_topic is not None:
        t = next((t for t in src.topics if t.name == lidar_topic), None)
        if t is None or t.kind not in ("custom", "cloud"):
            raise RecordingError(f"{p}: no LiDAR topic {lidar_topic!r} (topics: {names})")
    else:
        cands = _pick(src.topics, ("custom", "cloud"))
        if not cands:
            why = _cause(src.warnings)
            raise RecordingError(
                f"{p}: no LiDAR topic (livox CustomMsg or sensor_msgs/PointCloud2); topics: {names}"
                + (f" ({why})" if why else "")
            )
        if cands[0].count == 0:
            why = _cause(src.warnings)
            raise RecordingError(
                f"{p}: LiDAR topic {cands[0].name} holds no messages" + (f" ({why})" if why else "")
            )
        lidar_topic = cands[0].name
        if len(cands) > 1:
            src.warn(f"several LiDAR topics; using {lidar_topic} (choose with --lidar-topic)")
    if imu_topic is not None:
        t = next((t for t in src.topics if t.name == imu_topic), None)
        if t is None or t.kind != "imu":
            raise RecordingError(f"{p}: no IMU topic {imu_topic!r} (topics: {names})")
    else:
        imus = [t for t in _pick(src.topics, ("imu",)) if t.count > 0]
        imu_topic = imus[0].name if imus else None
        if len(imus) > 1:
            src.warn(f"several IMU topics; using {imu_topic} (choose with --imu-topic)")
    try:
        return Recording(p, src, lidar_topic, imu_topic, imu_units, scan_filter)
    except RecordingError:
        raise
    except (MemoryError, Exception) as exc:
        raise RecordingError(f"{p}: cannot read recording: {type(exc).__name__}: {exc}") from exc
