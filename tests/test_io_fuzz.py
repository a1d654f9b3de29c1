"""Fuzzed and truncated recordings: every case ends in a result or our own typed error.

Seeded and bounded (a few hundred cases) so it runs in CI; ``tests/fuzz/long_run.py`` and
``benchmarks/bench_fuzz.py`` (time-boxed, simulator recordings and ROS2 db3 included) run the
same harness for many more cases and print the figures.
"""

from __future__ import annotations

import itertools
import re
import struct
import tempfile
import tracemalloc
from collections import Counter
from datetime import timedelta
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from luojia_map.errors import LuojiaError
from luojia_map.io import open_recording, write_recording
from luojia_map.io.codec import encode_custom_ros1
from luojia_map.types import LidarScan

from support.io_streams import random_mid360_messages, write_scan_pcd
from support.mutations import mutate
from support.paths import REAL_DATA as REAL


def read_outcome(path: Path, messages: Counter | None = None) -> tuple[int, str | None]:
    """(scans read, None) or (0, error class name) for a LuojiaError; anything else raises.

    ``messages`` (optional) counts the distinct error texts, digits masked.
    """
    try:
        with open_recording(path) as rec:
            n = sum(isinstance(m, LidarScan) for m in rec.messages())
            rec.info()
        return n, None
    except LuojiaError as exc:
        if messages is not None:
            messages[re.sub(r"\d+", "#", str(exc).replace(str(path), "FILE"))] += 1
        assert str(path.name) in str(exc) or str(path) in str(exc), (
            f"error does not name the file: {exc}"
        )
        return 0, type(exc).__name__


_OPS = st.lists(
    st.tuples(
        st.sampled_from(["flip", "cut", "insert", "word"]),  # the reader-level kinds
        st.floats(0.0, 1.0, allow_nan=False),
        st.integers(0, 2**31 - 1),
    ),
    min_size=1,
    max_size=4,
)

_DIR = Path(tempfile.mkdtemp(prefix="luojia-fuzz-"))
_SEEDS: dict[str, bytes] = {}


def seed_bytes(messages: list, kind: str, folder: Path) -> bytes:
    """The bytes of ``messages`` written as a ``kind`` ("bag", "mcap", "db3", "pcd") file.

    "pcd" is the first scan alone; "db3" is the sqlite file of the ROS2 bag folder, which
    :func:`_run_case` reads back as a bare ``.db3``.
    """
    if kind == "pcd":
        p = folder / "seed.pcd"
        write_scan_pcd(p, next(m for m in messages if isinstance(m, LidarScan)))
    else:
        p = write_recording(folder / f"seed.{kind}", iter(messages))
        if p.is_dir():
            p = next(p.glob("*.db3"))
    return p.read_bytes()


def _seed(name: str) -> bytes:
    """Small recordings to mutate, written once per session."""
    if name not in _SEEDS:
        msgs = list(random_mid360_messages(0.5, 300, seed=7, zero_fraction=0.1))
        _SEEDS[name] = seed_bytes(msgs, name, _DIR)
    return _SEEDS[name]


def _run_case(data: bytes, suffix: str, messages: Counter | None = None) -> tuple[int, str | None]:
    p = _DIR / f"case{suffix}"
    if suffix == ".pcd":
        folder = _DIR / "pcdcase"
        folder.mkdir(exist_ok=True)
        p = folder / "1700000000000000000.pcd"
    p.write_bytes(data)
    return read_outcome(p.parent if suffix == ".pcd" else p, messages)


_FUZZ = settings(
    max_examples=120,
    deadline=timedelta(seconds=20),  # a hang fails the case (generous: the machine is shared)
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)


@pytest.mark.parametrize("kind", ["bag", "mcap", "db3", "pcd"])
def test_fuzzed_synthetic_recordings(kind: str) -> None:
    seed = _seed(kind)

    @_FUZZ
    @given(ops=_OPS)
    def check(ops: list) -> None:
        _run_case(mutate(seed, ops), "." + kind)

    check()


@pytest.mark.skipif(not REAL.is_dir(), reason=f"real recordings not found at {REAL}")
@pytest.mark.parametrize(
    ("name", "examples"),
    [
        ("luminar_highway.bag", 25),
        ("ouster_os1_imu.mcap", 12),
        ("vlp16_room/1673400472138016708.pcd", 25),
    ],
)
def test_fuzzed_real_recordings(name: str, examples: int) -> None:
    seed = (REAL / name).read_bytes()
    suffix = Path(name).suffix

    @settings(_FUZZ, max_examples=examples)
    @given(ops=_OPS)
    def check(ops: list) -> None:
        _run_case(mutate(seed, ops), suffix)

    check()


def test_absurd_custommsg_point_count_refused_before_allocating(tmp_path: Path) -> None:
    """The "word" mutation aimed: a bag's 3rd livox CustomMsg claims 2^31 points.

    (PointCloud2 claiming 2^31 points: tests/test_io_errors.py and
    tests/test_reliability_degenerate.py.)
    """
    data = bytearray(_seed("bag"))
    scans = [
        m
        for m in random_mid360_messages(0.5, 300, seed=7, zero_fraction=0.1)
        if isinstance(m, LidarScan)
    ]
    head = encode_custom_ros1(scans[2])[:47][4:]  # the message up to its point array, no seq
    at = bytes(data).index(head) + len(head)  # the uncompressed chunk holds it verbatim
    data[at - 4 : at] = struct.pack("<I", 2**31)  # the array length (point_num is ignored)
    bag = tmp_path / "absurd.bag"
    bag.write_bytes(bytes(data))
    tracemalloc.start()
    try:
        with open_recording(bag) as rec:
            n = sum(isinstance(m, LidarScan) for m in rec.messages())
            warnings = list(rec.warnings)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert n == len(scans) - 1
    assert any("2147483648" in w for w in warnings), warnings
    assert peak < 64 * 2**20, peak  # 2^31 points × 19 B would be 38 GiB


def _sweep(tmp_path: Path, suffix: str, step: int) -> list[int]:
    src = list(random_mid360_messages(2.0, 3000, seed=11))
    ref = [m for m in src if isinstance(m, LidarScan)]
    data = write_recording(tmp_path / f"full{suffix}", iter(src)).read_bytes()
    counts = []
    for pct in range(0, 101, step):
        cut = tmp_path / f"cut{suffix}"
        cut.write_bytes(data[: len(data) * pct // 100])
        try:
            with open_recording(cut) as rec:
                scans = [m for m in rec.messages() if isinstance(m, LidarScan)]
            if pct < 100:
                assert any("cut short" in w or "no index" in w for w in rec.warnings), (
                    pct,
                    rec.warnings,
                )
            for a, b in zip(ref, scans, strict=False):  # the scans before the cut, intact
                assert a.t0 == pytest.approx(b.t0, abs=1e-6)
                np.testing.assert_array_equal(a.points, b.points)
            counts.append(len(scans))
        except LuojiaError as exc:
            assert cut.name in str(exc)
            counts.append(0)
    assert counts[-1] == len(ref)
    assert all(b >= a for a, b in itertools.pairwise(counts)), counts
    return counts


@pytest.mark.parametrize("suffix", [".bag", ".mcap"])
def test_truncation_sweep_5_percent(tmp_path: Path, suffix: str) -> None:
    counts = _sweep(tmp_path, suffix, 5)
    # cut inside chunks too: nearly every 5 % step adds scans, not only chunk boundaries
    assert len(set(counts)) >= 12, counts


@pytest.mark.slow
@pytest.mark.parametrize("suffix", [".bag", ".mcap"])
def test_truncation_sweep_1_percent(tmp_path: Path, suffix: str) -> None:
    _sweep(tmp_path, suffix, 1)
