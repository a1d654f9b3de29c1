"""The compiled occupancy caster against the numpy reference (tests/reference/occupancy.py).

Both integrate the same scans into the same OctoMap model; they may round the float32 ray
samples differently (the compiler may fuse the multiply-adds), which can put a sample that
lies within rounding of a cell face into the neighbouring cell. :func:`assert_close` holds
them to that: the same counters, and all but a stated sliver of cells the same.
"""

from __future__ import annotations

import numpy as np
import pytest

from luojia_map.grid.occupancy import OccupancyGrid, pack_keys

from reference.occupancy import ReferenceGrid

#: Share of cells allowed to differ. A float32 sample's rounding (≤ 1e-5 cell, 100 cells from
#: the box corner) changes its cell only when it lies that close to a face, and the cell set
#: only when no other sample covers that cell: far below 1e-4 of the cells. (Measured: none
#: differ on x86-64, where this build fuses no multiply-adds.)
CELL_SHARE = 1e-4


def _grids(resolution: float, **kwargs: object) -> list[OccupancyGrid]:
    return [
        ReferenceGrid(resolution, **kwargs),  # type: ignore[arg-type]
        OccupancyGrid(resolution, **kwargs),  # type: ignore[arg-type]
    ]


def assert_close(ref: OccupancyGrid, got: OccupancyGrid) -> None:
    """Same scans and points counted; known cells and their log-odds within CELL_SHARE."""
    # Which returns are finite and which scans count is exact: no rounding involved.
    assert (ref.num_scans, ref.num_points) == (got.num_scans, got.num_points)
    # One update per cell per scan: the counts differ only by the cells that differ.
    assert abs(ref.num_updates - got.num_updates) <= CELL_SHARE * ref.num_updates
    k_ref, l_ref = ref.known()
    k_got, l_got = got.known()
    p_ref, p_got = pack_keys(k_ref), pack_keys(k_got)
    only = len(np.setxor1d(p_ref, p_got))
    assert only <= CELL_SHARE * len(p_ref), f"{only} of {len(p_ref)} known cells differ"
    common, i_ref, i_got = np.intersect1d(p_ref, p_got, return_indices=True)
    # float32 log-odds are sums of the same l_hit / l_miss steps: equal unless a scan's
    # update differed, which moves a cell by at least |l_miss| = 0.405
    differ = int(np.sum(l_ref[i_ref] != l_got[i_got]))
    assert differ <= CELL_SHARE * len(common), f"{differ} of {len(common)} log-odds differ"


def _insert_all(grids: list[OccupancyGrid], origin: np.ndarray, pts: np.ndarray) -> None:
    for g in grids:
        g.insert_scan(origin, pts)
    for g in grids[1:]:
        assert_close(grids[0], g)


@pytest.mark.parametrize("resolution", [0.1, 0.25])
def test_random_scans_match(resolution: float) -> None:
    """Mixed clouds: far rays, returns at the origin, NaN/inf rows, duplicates, long rays."""
    rng = np.random.default_rng(3)
    grids = _grids(resolution, max_range=6.0)
    for _ in range(6):
        origin = rng.uniform(-1, 1, 3)
        d = rng.normal(size=(3000, 3))
        d /= np.linalg.norm(d, axis=1)[:, None]
        pts = origin + d * rng.uniform(0.0, 9.0, (3000, 1))  # a third beyond max_range
        pts[:50] = origin  # returns at the origin: a hit, no ray
        pts[50:60] = np.nan
        pts[60, 1] = np.inf
        pts[61:70] = pts[100:109]  # duplicated returns
        pts[70:80] = origin + 1e-7 * d[70:80]  # shorter than the 1e-6 cell floor of the unit
        _insert_all(grids, origin, rng.permutation(pts))


def test_dense_and_thinned_scans_match() -> None:
    """Enough rays for the distance-band thinning, free_ray_voxel of one cell, fine steps."""
    rng = np.random.default_rng(5)
    grids = _grids(0.1, free_ray_voxel=0.1, ray_step=0.03, max_range=None)
    for _ in range(3):
        origin = rng.normal(0, 0.2, 3)
        d = rng.normal(size=(20000, 3))
        d /= np.linalg.norm(d, axis=1)[:, None]
        pts = origin + d * rng.uniform(0.5, 4.0, (20000, 1))
        _insert_all(grids, origin, pts)


def test_edge_cases_match() -> None:
    grids = _grids(0.1, max_range=40.0)
    o = np.array([0.05, 0.05, 0.05])
    _insert_all(grids, o, np.zeros((0, 3)))  # empty: not counted
    _insert_all(grids, o, np.full((4, 3), np.nan))  # nothing finite: not counted
    _insert_all(grids, np.array([np.nan, 0, 0]), np.ones((3, 3)))  # no origin: not counted
    _insert_all(grids, o, o[None])  # the origin only
    _insert_all(grids, o, np.array([[100.0, 0.05, 0.05]]))  # one truncated ray, no hit
    _insert_all(grids, o, np.array([[-0.35, -0.05, 0.65]], np.float32))  # float32 input
    pts = np.array([[3.05, 1.0, -2.0], [3.05, 1.0, -2.0], [0.0, 0.0, 0.0]])
    _insert_all(grids, o, pts[:, ::-1].copy()[:, ::-1])  # non-contiguous input
    before = [(g.num_scans, g.num_points, g.num_updates) for g in grids]
    # an origin beyond the ±3276.7 m keys: the scan is left out, no cell changes
    _insert_all(grids, np.array([3300.0, 0.0, 0.0]), np.array([[3270.0, 0.0, 0.0]]))
    assert [(g.num_scans, g.num_points, g.num_updates) for g in grids] == before
    # returns beyond the keys are dropped, the rest of the scan goes in
    far = np.array([[5000.0, 0.05, 0.05], [0.05, -1e9, 0.05], [1.05, 0.05, 0.05]])
    _insert_all(grids, o, far)
    assert [g.num_points for g in grids] == [n + 1 for _, n, _ in before]


def test_simulated_lab_scans_match() -> None:
    """Consecutive MID-360 scans of the simulator's lab from ground-truth poses."""
    from luojia_map.sim import simulate

    sim = simulate("lab", "gentle", 0.8, 0)
    grids = _grids(0.1, max_range=40.0)
    coarse = _grids(0.2, max_range=3.0)  # many truncated rays
    n = 0
    for origin, pts in sim.world_scans():
        _insert_all(grids, origin, pts)
        _insert_all(coarse, origin, pts)
        n += 1
    assert n >= 5
    assert grids[0].num_known > 10000


def test_compiled_core_releases_the_gil() -> None:
    """A Python thread keeps running while the core casts: the point of the compiled core."""
    import threading
    import time

    rng = np.random.default_rng(0)
    d = rng.normal(size=(50000, 3))
    pts = d / np.linalg.norm(d, axis=1)[:, None] * 4.0
    g = OccupancyGrid(0.05, free_ray_voxel=0.05, ray_step=0.02, max_range=None)
    ticks = 0
    done = threading.Event()

    def count() -> None:
        nonlocal ticks
        while not done.is_set():
            ticks += 1

    t = threading.Thread(target=count)
    t.start()
    time.sleep(0.01)
    before = ticks
    w = time.perf_counter()
    g.insert_scan(np.zeros(3), pts)
    spent = time.perf_counter() - w
    seen = ticks - before
    done.set()
    t.join()
    # Holding the GIL the whole time would leave the counter a few switch intervals (5 ms).
    assert spent > 0.02
    assert seen > 1000


def test_parallel_insertion_is_sequential_insertion() -> None:
    """insert_scans (casting ahead on threads, blocks allocated meanwhile) builds the grid
    insert_scan builds one scan at a time, to the bit; without evidence counts, the same
    log-odds."""
    from luojia_map.sim import simulate

    sim = simulate("cave", "aggressive", 1.5, 2)
    scans = [(o, p) for o, p in sim.world_scans()]
    assert len(scans) >= 10
    one, many = OccupancyGrid(0.1, max_range=40.0), OccupancyGrid(0.1, max_range=40.0)
    bare = OccupancyGrid(0.1, max_range=40.0, evidence=False)
    for o, p in scans:
        one.insert_scan(o, p)
    many.insert_scans(iter(scans), threads=3)
    bare.insert_scans(scans, threads=2)
    for g in (many, bare):
        assert (g.num_scans, g.num_points, g.num_updates) == (
            one.num_scans,
            one.num_points,
            one.num_updates,
        )
        k1, l1 = one.known()
        k2, l2 = g.known()
        order1, order2 = np.argsort(pack_keys(k1)), np.argsort(pack_keys(k2))
        np.testing.assert_array_equal(k1[order1], k2[order2])
        np.testing.assert_array_equal(l1[order1], l2[order2])
    (k1, v1, h1), (k2, v2, h2) = one.evidence(), many.evidence()
    o1, o2 = np.argsort(pack_keys(k1)), np.argsort(pack_keys(k2))
    np.testing.assert_array_equal(k1[o1], k2[o2])
    np.testing.assert_array_equal(v1[o1], v2[o2])
    np.testing.assert_array_equal(h1[o1], h2[o2])
    assert v1.sum() > 0 and h1.sum() > 0
    # the evidence of given cells, without gathering every known cell; 0 where never updated
    probe = np.concatenate([k2[::7], [[1, 2, 3]]])
    v, h = many.evidence_at(probe)
    np.testing.assert_array_equal(v[:-1], v2[::7])
    np.testing.assert_array_equal(h[:-1], h2[::7])
    assert (v[-1], h[-1]) == (0, 0)
    assert not bare.keeps_evidence
    with pytest.raises(ValueError, match="evidence"):
        bare.evidence()
