"""OctoMap files: liboctomap (via pyoctomap) must read ours and agree cell by cell."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from luojia_map.errors import InputError
from luojia_map.grid.dense import FREE, OCCUPIED, UNKNOWN, DenseGrid
from luojia_map.grid.occupancy import KEY_OFFSET, OccupancyGrid
from luojia_map.grid.octomap import bt_bytes, ot_bytes, read_bt, read_bt_leaves, write_bt, write_ot

pyoctomap = pytest.importorskip("pyoctomap")

RES = 0.1


def _mixed_grid() -> DenseGrid:
    """Random free/occupied cells around the key origin plus solid blocks (to be pruned)."""
    rng = np.random.default_rng(0)
    shape = (40, 30, 20)
    states = np.full(shape, UNKNOWN, np.int8)
    for state, n in ((FREE, 3000), (OCCUPIED, 800)):
        idx = rng.integers(0, shape, size=(n, 3))
        states[idx[:, 0], idx[:, 1], idx[:, 2]] = state
    states[8:24, 8:24, 0:16] = OCCUPIED  # keys from 32760: eight 8³ blocks, depth-13 leaves
    states[24:32, 0:8, 0:8] = FREE
    # the origin straddles key 32768 on every axis, so all eight root children are used
    return DenseGrid(origin=np.array([-1.6, -0.8, -0.8]), resolution=RES, states=states)


def _known_cells(grid: DenseGrid) -> tuple[np.ndarray, np.ndarray]:
    idx = np.argwhere(grid.states != UNKNOWN)
    return grid.center_of(idx), grid.states[idx[:, 0], idx[:, 1], idx[:, 2]]


def _octomap_leaves(tree) -> dict[tuple[int, int, int], bool]:
    """Every depth-16 cell of a pyoctomap tree (pruned leaves expanded) → occupied."""
    out: dict[tuple[int, int, int], bool] = {}
    res = tree.getResolution()
    for it in tree.begin_leafs():
        size = it.getSize()
        n = round(size / res)
        c = np.asarray(it.getCoordinate(), float)
        lo = np.floor((c - size / 2) / res + 0.5).astype(int)
        occ = bool(tree.isNodeOccupied(it))
        for i in range(n):
            for j in range(n):
                for k in range(n):
                    out[(lo[0] + i, lo[1] + j, lo[2] + k)] = occ
    return out


def _our_cells(grid: DenseGrid) -> dict[tuple[int, int, int], bool]:
    centres, st = _known_cells(grid)
    keys = np.floor(centres / grid.resolution).astype(int)
    return {tuple(k): bool(s == OCCUPIED) for k, s in zip(keys.tolist(), st, strict=True)}


def _reference_tree(grid: DenseGrid):
    """liboctomap's own tree of the same cells (its updateNode prunes as it goes)."""
    centres, st = _known_cells(grid)
    tree = pyoctomap.OcTree(grid.resolution)
    tree.updateNodes(centres[st == OCCUPIED], True)
    tree.updateNodes(centres[st == FREE], False)
    tree.updateInnerOccupancy()
    return tree


def test_bt_is_read_by_liboctomap_with_the_same_cells(tmp_path: Path) -> None:
    grid = _mixed_grid()
    path = write_bt(grid, tmp_path / "g.bt")
    tree = pyoctomap.OcTree(RES)
    assert tree.readBinary(str(path)) is True
    ref = _reference_tree(grid)
    assert tree.size() == ref.size()
    assert tree.getNumLeafNodes() < int((grid.states != UNKNOWN).sum())  # pruning happened
    assert _octomap_leaves(tree) == _our_cells(grid)


def test_bt_is_byte_identical_to_liboctomap(tmp_path: Path) -> None:
    grid = _mixed_grid()
    assert bt_bytes(grid) == _reference_tree(grid).writeBinary()


def test_read_bt_of_a_liboctomap_file(tmp_path: Path) -> None:
    grid = _mixed_grid()
    path = tmp_path / "ref.bt"
    assert _reference_tree(grid).writeBinary(str(path))
    back = read_bt(path)
    assert back.resolution == pytest.approx(RES)
    assert _our_cells(back) == _our_cells(grid)
    _prefix, depth, _occ, res = read_bt_leaves(path)
    assert depth.min() == 13 and res == pytest.approx(RES)  # the pruned 8³ blocks


def test_occupancy_grid_bt_matches_its_cells(tmp_path: Path) -> None:
    g = OccupancyGrid(RES)
    rng = np.random.default_rng(3)
    pts = rng.uniform(-2, 2, size=(3000, 3))
    g.insert_scan(np.zeros(3), pts)
    path = write_bt(g, tmp_path / "o.bt")
    tree = pyoctomap.OcTree(RES)
    assert tree.readBinary(str(path))
    keys, lo = g.known()
    ours = {tuple(k): bool(v >= 0) for k, v in zip((keys - KEY_OFFSET).tolist(), lo, strict=True)}
    assert _octomap_leaves(tree) == ours
    assert _our_cells(read_bt(path)) == ours


def test_ot_is_read_by_liboctomap_with_our_log_odds(tmp_path: Path) -> None:
    g = OccupancyGrid(RES)
    rng = np.random.default_rng(4)
    for _ in range(3):
        g.insert_scan(rng.normal(0, 0.1, 3), rng.uniform(-1.5, 1.5, size=(2000, 3)))
    path = write_ot(g, tmp_path / "o.ot")
    tree = pyoctomap.OcTree(RES).read(str(path))
    assert tree is not None
    keys, lo = g.known()
    centres = (keys - KEY_OFFSET + 0.5) * RES
    sample = np.random.default_rng(5).choice(len(keys), 300, replace=False)
    for i in sample:
        node = tree.search(centres[i])
        assert node is not None
        assert node.getLogOdds() == pytest.approx(float(lo[i]), abs=1e-6)
        assert bool(tree.isNodeOccupied(node)) == bool(lo[i] >= 0)
    # several hits/misses per cell: values other than the first update exist
    assert len(np.unique(lo)) > 3


def test_ot_is_byte_identical_to_liboctomap_write(tmp_path: Path) -> None:
    """Same cells and log-odds: liboctomap's .ot writer gives the same bytes as ours."""
    g = OccupancyGrid(RES)
    rng = np.random.default_rng(6)
    g.insert_scan(np.zeros(3), rng.uniform(-1, 1, size=(1500, 3)))
    keys, lo = g.known()
    tree = pyoctomap.OcTree(RES)
    for k, v in zip((keys - KEY_OFFSET + 0.5) * RES, lo, strict=True):
        tree.updateNode(k, float(v), False)  # from 0, adding v sets it; prunes as it goes
    assert ot_bytes(g) == tree.write()


def test_bad_bt_files_raise_input_error(tmp_path: Path) -> None:
    bad = tmp_path / "bad.bt"
    bad.write_bytes(b"hello\n")
    with pytest.raises(InputError, match="not an OctoMap"):
        read_bt(bad)
    data = bt_bytes(_mixed_grid())
    bad.write_bytes(data[:-10])
    with pytest.raises(InputError, match=r"truncated|nodes"):
        read_bt(bad)
    with pytest.raises(InputError, match="cannot read"):
        read_bt(tmp_path / "missing.bt")
    empty = DenseGrid(np.zeros(3), RES, np.full((2, 2, 2), UNKNOWN, np.int8))
    with pytest.raises(InputError, match="empty"):
        bt_bytes(empty)


def test_read_ot_of_a_liboctomap_file_and_round_trip(tmp_path: Path) -> None:
    from luojia_map.grid.load import load_grid
    from luojia_map.grid.octomap import read_ot, read_ot_grid

    grid = _mixed_grid()
    ref = _reference_tree(grid)  # log-odds 0.847 / -0.405, pruned blocks
    path = tmp_path / "ref.ot"
    assert ref.write(str(path))
    assert _our_cells(read_ot(path)) == _our_cells(grid)
    assert _our_cells(load_grid(path, None)) == _our_cells(grid)
    og = read_ot_grid(path)
    _, lo = og.known()
    occ = lo >= 0
    assert np.allclose(lo[occ], np.log(0.7 / 0.3), atol=1e-6)
    assert np.allclose(lo[~occ], np.log(0.4 / 0.6), atol=1e-6)
    # ours → .ot → ours keeps every cell and its log-odds
    g = OccupancyGrid(RES)
    rng = np.random.default_rng(8)
    for _ in range(3):
        g.insert_scan(rng.normal(0, 0.1, 3), rng.uniform(-1.5, 1.5, size=(2000, 3)))
    back = read_ot_grid(write_ot(g, tmp_path / "ours.ot"))
    k1, l1 = g.known()
    k2, l2 = back.known()
    o1, o2 = np.lexsort(k1.T), np.lexsort(k2.T)
    assert np.array_equal(k1[o1], k2[o2]) and np.array_equal(l1[o1], l2[o2])


def test_from_dense_round_trip(tmp_path: Path) -> None:
    grid = _mixed_grid()
    og = OccupancyGrid.from_dense(grid)
    assert _our_cells(og.to_dense()) == _our_cells(grid)
    assert bt_bytes(og) == bt_bytes(grid)
