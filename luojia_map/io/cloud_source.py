"""Point-cloud folders: one .pcd or .ply scan per frame, stamped from names or point times."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np

from luojia_map.errors import RecordingError
from luojia_map.io.clouds import read_cloud_file
from luojia_map.io.codec import cloud_to_scan
from luojia_map.io.source import Raw, Source, TopicInfo
from luojia_map.types import LidarScan

#: Spacing of scans whose file names are not stamps and whose points carry no absolute time.
FALLBACK_SCAN_PERIOD_S = 0.1


def _stamp_from_name(stem: str) -> float | None:
    """File-name stamp in seconds: integer ns/µs/ms or float seconds, told by magnitude."""
    try:
        v = float(stem)
    except ValueError:
        return None
    if not np.isfinite(v) or v < 0:
        return None
    if "." not in stem:
        for lim, s in ((1e17, 1e-9), (1e14, 1e-6), (1e11, 1e-3)):
            if v >= lim:
                iv = int(stem)
                return (iv // round(1 / s)) + (iv % round(1 / s)) * s
    return v


class CloudFolderSource(Source):
    """A folder of .pcd/.ply scans, one per frame, stamped from names or point times."""

    container = "pcd-folder"

    def __init__(self, path: Path, files: list[Path]) -> None:
        super().__init__(path)
        stamps = [_stamp_from_name(f.stem) for f in files]
        if all(s is not None for s in stamps):
            order = sorted(range(len(files)), key=lambda k: stamps[k] or 0.0)
        else:
            order = sorted(range(len(files)), key=lambda k: files[k].name)
            stamps = [None] * len(files)
        self.files = [files[k] for k in order]
        self.stamps: list[float | None] = [stamps[k] for k in order]
        if files[0].suffix.lower() == ".ply":
            self.container = "ply-folder"
        self.topics = [TopicInfo("scans", "pointcloud", len(files), "cloud")]
        known = [s for s in self.stamps if s is not None]
        if known:
            self.start_ns = round(known[0] * 1e9)
            self.end_ns = round(known[-1] * 1e9)

    def raw(self, topics: set[str]) -> Iterator[Raw]:
        return iter(())

    def scans(self) -> Iterator[LidarScan]:
        spaced = 0
        for k, (fp, stamp) in enumerate(zip(self.files, self.stamps, strict=True)):
            arr = read_cloud_file(fp)
            t = FALLBACK_SCAN_PERIOD_S * k if stamp is None else stamp
            try:
                scan = cloud_to_scan(arr, t, fp.stem)
            except RecordingError as exc:
                raise RecordingError(f"{fp}: {exc}") from None
            # without a stamp in the name, absolute point times (epoch-like) place the scan
            if stamp is None and not (scan.has_point_times and abs(scan.t0 - t) > 1.0):
                spaced += 1
            yield scan
        if spaced:
            self.warn(
                f"{self.path.name}: {spaced} scan file name(s) are not stamps and hold no "
                "absolute point times; those scans were spaced "
                f"{FALLBACK_SCAN_PERIOD_S} s apart in name order"
            )
