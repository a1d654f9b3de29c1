"""Open a recording and stream its scans and IMU samples in time order, in SI units.

Everything downstream sees one iterator of :class:`LidarScan` and :class:`ImuSample` in
time order (by message stamp) with accelerations in m/s², whatever the container, the LiDAR
message flavour or the IMU's units. Decoding is per message, so memory stays bounded by the
small reorder buffer (:mod:`~luojia_map.io.merge`), not by the recording. The container is
read by a source (:mod:`~luojia_map.io.sources`), the topics chosen by
:mod:`~luojia_map.io.topics`, the units by :mod:`~luojia_map.io.imu_units`.
"""

from __future__ import annotations

import contextlib
import math
import os
from collections.abc import Generator, Iterator
from pathlib import Path

import numpy as np

from luojia_map.errors import InputError, RecordingError
from luojia_map.io.codec import (
    DecodeError,
    ImpossibleStamp,
    decode_cloud,
    decode_custom,
    decode_imu,
)
from luojia_map.io.imu_units import IMU_UNITS, accel_norms, units_from_norms
from luojia_map.io.info import RecordingInfo, StampSample, topic_rows
from luojia_map.io.merge import Message, StreamCounts, in_time_order
from luojia_map.io.scan_filter import ScanFilter
from luojia_map.io.source import Raw, Source
from luojia_map.io.sources import open_source
from luojia_map.io.topics import choose_topics, likely_cause
from luojia_map.sensors import (
    MAX_POINT_RANGE,
    MAX_SWEEP_S,
    MID360_IMU_ACCEL_RANGE,
    MID360_IMU_GYRO_RANGE,
)
from luojia_map.types import STANDARD_GRAVITY, ImuSample, LidarScan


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
        #: Physically impossible samples the last pass dropped, by kind (report.json counts).
        self.counts: dict[str, int] = StreamCounts().dropped()
        self._info: RecordingInfo | None = None
        self.imu_units: str | None = None
        self._imu_scale = 1.0
        if imu_topic is not None:
            self.imu_units = self._detect_units(imu_topic) if imu_units == "auto" else imu_units
            self._imu_scale = STANDARD_GRAVITY if self.imu_units == "g" else 1.0

    # -- metadata --------------------------------------------------------------------------

    @property
    def num_scans(self) -> int:
        """LiDAR messages in the recording (from the index/metadata; for progress bars)."""
        t = next((t for t in self._src.topics if t.name == self.lidar_topic), None)
        return t.count if t else 0

    @property
    def duration_s(self) -> float:
        s, e = self._src.start_ns, self._src.end_ns
        return (e - s) * 1e-9 if s is not None and e is not None else 0.0

    def _warn(self, text: str | None) -> None:
        if text and text not in self.warnings:
            self.warnings.append(text)

    def _detect_units(self, imu_topic: str) -> str:
        """g or m/s² from the median |accel| of the first samples (≈1 g at rest either way)."""
        try:
            norms = accel_norms(self._src.raw({imu_topic}))
        except RecordingError:
            raise
        except Exception as exc:
            raise RecordingError(f"{self.path}: cannot read IMU messages: {exc}") from exc
        units, warning = units_from_norms(norms, imu_topic)
        self._warn(warning)
        return units

    # -- streaming -------------------------------------------------------------------------

    def _decoded(self, counts: StreamCounts) -> Iterator[Message]:
        """Decoded items in file order, without bad messages and empty scans (counted)."""
        direct = self._src.scans()
        if direct is not None:
            for scan in direct:
                kept = self._kept(scan, counts)
                if kept is not None:
                    yield kept
            return
        topics = {self.lidar_topic} | ({self.imu_topic} if self.imu_topic else set())
        for raw in self._src.raw(topics):
            try:
                item = self._decode(raw)
            except ImpossibleStamp:
                counts.impossible_stamps += 1
                continue
            except DecodeError as exc:
                counts.undecodable(f"{raw.topic}: {exc}")
                continue
            if isinstance(item, LidarScan):
                item = self._kept(item, counts)
            elif isinstance(item, ImuSample) and not _within_imu_range(item):
                counts.imu_out_of_range += 1
                continue
            if item is not None:
                yield item

    def _decode(self, raw: Raw) -> Message | None:
        """The scan or IMU sample ``raw`` holds (None: not of our two topics)."""
        if raw.kind == "imu":
            if raw.topic != self.imu_topic:
                return None
            t, gyro, acc = decode_imu(raw.data, raw.cdr)
            if not (np.isfinite(gyro).all() and np.isfinite(acc).all() and math.isfinite(t)):
                raise DecodeError("IMU sample holds NaN/inf values")
            return ImuSample(t=t, gyro=gyro, accel=acc * self._imu_scale)
        if raw.topic != self.lidar_topic:
            return None
        scan = (decode_custom if raw.kind == "custom" else decode_cloud)(raw.data, raw.cdr)
        if not math.isfinite(scan.t0):
            raise DecodeError("scan stamp is not finite")
        return scan

    def _kept(self, scan: LidarScan, counts: StreamCounts) -> LidarScan | None:
        """``scan`` without impossible points, through the scan filter; None if it is empty
        or left empty (counted)."""
        impossible = _impossible_points(scan)
        if impossible.any():
            counts.impossible_points += int(impossible.sum())
            scan = scan.select(~impossible)
        if scan.num_points == 0:
            counts.empty += 1
            return None
        if self.scan_filter is None:
            return scan
        scan = self.scan_filter.apply(scan)
        if scan.num_points == 0:
            counts.filtered_empty += 1
            return None
        return scan

    def messages(self) -> Generator[Message, None, None]:
        """Scans and IMU samples merged in time order (LiDAR by ``t0``, IMU by ``t``)."""
        counts = StreamCounts()
        try:
            yield from in_time_order(self._decoded(counts), counts)
        except RecordingError:
            raise
        except (MemoryError, Exception) as exc:  # never let a reader library's error escape
            raise RecordingError(
                f"{self.path}: reading failed: {type(exc).__name__}: {exc}"
            ) from exc
        finally:
            for text in counts.warnings():
                self._warn(text)
            self.counts = counts.dropped()
        if counts.scans_out == 0:
            raise self._no_scan_error(counts)

    def _no_scan_error(self, counts: StreamCounts) -> RecordingError:
        if counts.empty or counts.filtered_empty:
            return RecordingError(
                f"{self.path}: all {counts.empty + counts.filtered_empty} LiDAR "
                f"scans on {self.lidar_topic} are empty (no valid points"
                f"{' after filtering' if counts.filtered_empty else ''})"
            )
        why = counts.bad_reason or likely_cause(self.warnings)
        return RecordingError(
            f"{self.path}: no readable LiDAR scan on {self.lidar_topic}"
            + (f" ({why})" if why else "")
        )

    # -- summary ---------------------------------------------------------------------------

    def info(self) -> RecordingInfo:
        """What ``luojia info`` shows (decodes up to the first 50 scans, unfiltered)."""
        if self._info is not None:
            return self._info
        saved = self.scan_filter
        self.scan_filter = None
        try:
            # closed right after the sample, so the stream's warnings are in what info shows
            with contextlib.closing(self.messages()) as stream:
                sample = StampSample.read(stream)
        finally:
            self.scan_filter = saved
        dur = self.duration_s
        self._info = RecordingInfo(
            path=str(self.path),
            container=self.container,
            duration_s=round(dur, 6),
            topics=topic_rows(self._src.topics, dur, sample, self.lidar_topic, self.imu_topic),
            lidar_topic=self.lidar_topic,
            imu_topic=self.imu_topic,
            num_scans=self.num_scans,
            points_per_scan_median=sample.points_median,
            has_point_times=bool(sample.has_point_times),
            imu_units=self.imu_units,
            clock_offset_s=sample.clock_offset_s,
            warnings=list(self.warnings),
        )
        return self._info

    def close(self) -> None:
        self._src.close()

    def __enter__(self) -> Recording:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _within_imu_range(s: ImuSample) -> bool:
    """Whether a sample (SI units) is within the MID-360 IMU's full scale on every axis."""
    return bool(
        np.abs(s.accel).max() <= MID360_IMU_ACCEL_RANGE
        and np.abs(s.gyro).max() <= MID360_IMU_GYRO_RANGE
    )


def _impossible_points(scan: LidarScan) -> np.ndarray:
    """Mask of points no LiDAR returns: beyond :data:`MAX_POINT_RANGE` on an axis, or timed
    more than :data:`MAX_SWEEP_S` after the scan's stamp."""
    if scan.num_points == 0:
        return np.zeros(0, bool)
    far = (np.abs(scan.points) > MAX_POINT_RANGE).any(axis=1)
    return far | (scan.offsets > MAX_SWEEP_S)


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
    lidar, imu = choose_topics(p, src, lidar_topic, imu_topic)
    try:
        return Recording(p, src, lidar, imu, imu_units, scan_filter)
    except RecordingError:
        raise
    except (MemoryError, Exception) as exc:
        raise RecordingError(f"{p}: cannot read recording: {type(exc).__name__}: {exc}") from exc
