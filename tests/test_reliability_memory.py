"""Peak memory does not grow with flight length beyond the map itself (slow; see
benchmarks/bench_memory.py for the 1 / 3 / 10 minute curve)."""

from __future__ import annotations

import pytest

from support.memory import measure_peak_rss

#: Generous per-point cost of the thinned map in memory: float64 xyz + intensity, the voxel
#: hash entry and the KD-tree share (the PLY on disk is 16 B/point).
MAP_BYTES_PER_POINT = 256


@pytest.mark.slow
def test_peak_rss_flattens_with_flight_length() -> None:
    short = measure_peak_rss(
        {"mode": "stream", "scene": "corridor", "duration": 40.0, "trace_every": 100}
    )
    long = measure_peak_rss(
        {"mode": "stream", "scene": "corridor", "duration": 120.0, "trace_every": 100}
    )
    assert short["scans"] == 400 and long["scans"] == 1200
    map_growth = (long["map_points"] - short["map_points"]) * MAP_BYTES_PER_POINT / 2**20
    growth = long["peak_rss_mb"] - short["peak_rss_mb"]
    # 3x the scans: the peak may grow by the map's own growth plus allocator noise, no more
    assert growth < 16.0 + map_growth, (growth, map_growth, short, long)
    # and within the long run the resident set is flat once the first pass is mapped
    rss = [v for n, v in long["rss_trace"] if n >= 400]
    assert max(rss) - min(rss) < 16.0, long["rss_trace"]
