"""OccupancyGrid: OctoMap's update rule, ray casting in a box room, exploration figures."""

from __future__ import annotations

import numpy as np
import pytest

from luojia_map.grid.dense import FREE, OCCUPIED, UNKNOWN
from luojia_map.grid.occupancy import KEY_OFFSET, OccupancyGrid, logit

LO = np.array([-3.05, -2.25, -1.05])  # room walls (not on cell faces)
HI = np.array([3.15, 2.45, 1.95])


def room_scan(origin: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """Returns of rays in random directions hitting the inside of the box room."""
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1)[:, None]
    with np.errstate(divide="ignore"):
        t = np.where(d > 0, (HI - origin) / d, (LO - origin) / d).min(axis=1)
    return origin + d * t[:, None]


def test_log_odds_follow_octomap_and_clamp() -> None:
    g = OccupancyGrid(0.1)
    p = np.array([[0.55, 0.55, 0.55]])
    g.insert_occupied(p)
    _, lo = g.known()
    assert lo[0] == pytest.approx(np.log(0.7 / 0.3), abs=1e-6)  # 0.847
    for _ in range(10):
        g.insert_occupied(p)
    assert g.known()[1][0] == pytest.approx(logit(0.971), abs=1e-6)  # clamped at 3.51
    # misses from a ray through the cell: 0.7/0.4 clamps at logit(0.1192) = -2.0
    far = np.array([[2.05, 2.05, 2.05]])
    for _ in range(30):
        g.insert_scan(np.zeros(3), far)
    assert float(g.occupancy_of(p)[0]) == FREE
    keys, lo = g.known()
    cell = np.floor(p / 0.1).astype(int)[0] + KEY_OFFSET
    v = lo[(keys == cell).all(axis=1)][0]
    assert v == pytest.approx(logit(0.1192), abs=1e-6)


def test_a_hit_wins_over_a_miss_in_the_same_scan() -> None:
    g = OccupancyGrid(0.1, free_ray_voxel=0.01)
    near = np.array([0.55, 0.05, 0.05])
    far = np.array([1.55, 0.05, 0.05])  # its ray passes through near's cell
    g.insert_scan(np.array([0.05, 0.05, 0.05]), np.array([near, far]))
    st = g.occupancy_of(np.array([near, far, [1.05, 0.05, 0.05], [2.05, 0.05, 0.05]]))
    assert st.tolist() == [OCCUPIED, OCCUPIED, FREE, UNKNOWN]
    _, lo = g.known()
    # exactly one update per cell: hits are +0.847, misses -0.405, nothing else
    one = np.isclose(lo, logit(0.7), atol=1e-6) | np.isclose(lo, logit(0.4), atol=1e-6)
    assert one.all()


def test_max_range_truncates_rays_without_a_hit() -> None:
    g = OccupancyGrid(0.1, max_range=1.0, free_ray_voxel=0.01)
    g.insert_scan(np.array([0.05, 0.05, 0.05]), np.array([[5.05, 0.05, 0.05]]))
    st = g.occupancy_of(np.array([[0.55, 0.05, 0.05], [0.95, 0.05, 0.05], [5.05, 0.05, 0.05]]))
    assert st.tolist() == [FREE, FREE, UNKNOWN]
    assert (g.known()[1] < 0).all()  # only free cells


def test_box_room_free_inside_occupied_on_walls() -> None:
    rng = np.random.default_rng(0)
    g = OccupancyGrid(0.1)
    for _ in range(15):
        o = rng.uniform(-0.8, 0.8, 3) * [1, 1, 0.3]
        g.insert_scan(o, room_scan(o, 20000, rng))
    keys, lo = g.known()
    c = (keys - KEY_OFFSET + 0.5) * 0.1
    occ = lo >= 0
    # distance of each centre to the nearest wall (positive inside the room)
    dist = np.minimum(c - LO, HI - c).min(axis=1)
    assert (np.abs(dist[occ]) <= 0.1).mean() >= 0.99
    assert (dist[~occ] > -0.0867).all()  # no free cell wholly in a wall
    # interior cells (half a cell off the walls): nearly all known and free
    inner = dist > 0.1
    n_inner = np.prod(np.floor((HI - LO - 0.2) / 0.1))
    assert (inner & ~occ).sum() >= 0.97 * n_inner
    assert (inner & occ).sum() == 0
    # wall cells the returns fell in are occupied
    wall = np.unique(g.keys_of(room_scan(np.zeros(3), 5000, rng)), axis=0)
    st = g.occupancy_of((wall - KEY_OFFSET + 0.5) * 0.1)
    assert (st == OCCUPIED).mean() >= 0.97


def test_agrees_with_liboctomap_insert_point_cloud() -> None:
    pyoctomap = pytest.importorskip("pyoctomap")
    rng = np.random.default_rng(1)
    o = np.array([0.2, 0.1, 0.3])
    pts = room_scan(o, 20000, rng)
    g = OccupancyGrid(0.1, free_ray_voxel=0.1)
    g.insert_scan(o, pts)
    tree = pyoctomap.OcTree(0.1)
    tree.insertPointCloud(pts, o)
    keys, lo = g.known()
    c = (keys - KEY_OFFSET + 0.5) * 0.1
    pick = rng.choice(len(c), 4000, replace=False)
    theirs = []
    for x in c[pick]:
        node = tree.search(x)
        theirs.append(-1 if node is None else int(tree.isNodeOccupied(node)))
    theirs = np.array(theirs)
    ours = (lo[pick] >= 0).astype(int)
    # every cell we know, liboctomap (exact 3-D DDA) knows with the same state (≥ 99.5 %)
    assert (theirs == ours).mean() >= 0.995


def test_to_dense_is_key_aligned_and_bare_cloud_has_no_free() -> None:
    g = OccupancyGrid(0.2)
    pts = np.array([[-0.3, 0.1, 0.5], [0.9, -0.5, 0.1]])
    g.insert_occupied(pts)
    d = g.to_dense()
    assert np.allclose(d.origin / 0.2, np.round(d.origin / 0.2))
    assert d.occupied.sum() == 2 and (d.states == FREE).sum() == 0
    assert d.states[tuple(d.index_of(pts[0]))] == OCCUPIED
    with pytest.raises(ValueError, match="empty"):
        OccupancyGrid(0.1).to_dense()
