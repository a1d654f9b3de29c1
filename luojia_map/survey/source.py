"""The recording as ``luojia map`` reads it, less the returns the Livox tag marks as noise.

The MID-360 flags returns it trusts little (dust, rain, near-range crosstalk) in its tag's
confidence bits; the estimator's own filter only reads the return-number bits (FAST-LIO2's
rule), so without this the dust would reach the registration, the grid and every map.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator

from luojia_map.io.scan_filter import noise_tagged
from luojia_map.types import ImuSample, LidarScan


class TaggedNoiseDropped:
    """A message source (``pipeline.MessageSource``) with tagged noise removed and counted."""

    def __init__(self, source: object) -> None:
        self.source = source
        self.dropped = 0  # returns removed so far

    def __getattr__(self, name: str) -> object:  # imu_topic, imu_units, num_scans, warnings
        return getattr(self.source, name)

    def messages(self) -> Iterable[LidarScan | ImuSample]:
        return self._filtered(self.source.messages())  # type: ignore[attr-defined]

    def _filtered(self, stream: Iterable[LidarScan | ImuSample]) -> Iterator[LidarScan | ImuSample]:
        for msg in stream:
            if isinstance(msg, LidarScan) and msg.num_points:
                noise = noise_tagged(msg.tag)
                if noise.any():
                    self.dropped += int(noise.sum())
                    msg = msg.select(~noise)
            yield msg
