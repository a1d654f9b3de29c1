"""Edits of a message stream that make degenerate input: an IMU gap, blind scans, one sensor.

The degenerate-input tests feed these edited streams to the estimator and to the writers.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterable, Iterator

import numpy as np

from luojia_map.types import ImuSample, LidarScan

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
