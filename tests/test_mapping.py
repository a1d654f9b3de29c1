"""The thinned voxel map: one point per voxel, exact k-NN, a moving window, its factory."""

from __future__ import annotations

import numpy as np
import open3d as o3d

from luojia_map.config import MapConfig
from luojia_map.export.clouds import write_ply
from luojia_map.mapping.voxel_map import VoxelMap, get_voxel_map, voxel_downsample, voxel_keys


def test_thinning_keeps_one_point_per_voxel_nearest_centre() -> None:
    rng = np.random.default_rng(0)
    vm = VoxelMap(0.5, 200.0, "nearest", 100)
    pts = rng.uniform(-3, 3, (5000, 3))
    for chunk in np.array_split(pts, 7):
        vm.insert(chunk)
    keys = voxel_keys(vm.points, 0.5)
    assert len(np.unique(keys)) == len(vm) == len(np.unique(voxel_keys(pts, 0.5)))
    assert np.all(np.diff(vm.keys) > 0)  # sorted and unique
    # each kept point is the input point nearest its voxel centre
    centre = (np.floor(pts / 0.5) + 0.5) * 0.5
    d = np.linalg.norm(pts - centre, axis=1)
    k_all = voxel_keys(pts, 0.5)
    order = np.lexsort((d, k_all))
    first = np.ones(len(order), bool)
    first[1:] = k_all[order][1:] != k_all[order][:-1]
    best = pts[order][first]
    best = best[np.argsort(voxel_keys(best, 0.5))]
    assert np.allclose(best, vm.points)


def test_mean_rule_averages_observations() -> None:
    rng = np.random.default_rng(5)
    vm = VoxelMap(0.2, 200.0, "mean", 1000)
    true = np.array([[0.05, 0.05, 0.05], [1.05, 0.05, 0.05]])
    obs = [true + rng.normal(0, 0.01, true.shape) for _ in range(400)]
    for o in obs:
        vm.insert(o)
    assert len(vm) == 2
    assert np.allclose(vm.points, np.mean(obs, axis=0), atol=1e-12)
    assert np.max(np.abs(vm.points - true)) < 0.003  # 1 cm noise averaged down 20×


def test_knn_equals_brute_force() -> None:
    rng = np.random.default_rng(1)
    vm = VoxelMap(0.1, 200.0, "mean", 100)
    # every point in its own voxel: the searched set is exactly the map
    grid = np.stack(np.meshgrid(*[np.arange(20)] * 3, indexing="ij"), -1).reshape(-1, 3) + 0.5
    grid = grid * 0.1 + rng.uniform(-0.03, 0.03, grid.shape)
    for chunk in np.array_split(rng.permutation(grid), 37):
        vm.insert(chunk)
    q = rng.uniform(0, 2, (300, 3))
    nbrs, d2 = vm.knn(q, 5)
    brute = np.sort(((q[:, None, :] - vm.points[None]) ** 2).sum(-1), axis=1)[:, :5]
    assert np.allclose(d2, brute, atol=1e-12)  # ascending, exact
    assert np.allclose(((nbrs - q[:, None]) ** 2).sum(-1), d2)
    # points that move (averaging, replacement) are returned with their live coordinates
    vm.insert(vm.points[:50] + 0.01)
    nbrs, _ = vm.knn(q, 5)
    live = {tuple(p) for p in vm.points}
    assert all(tuple(p) in live for p in nbrs.reshape(-1, 3))


def test_factory_takes_every_setting_from_the_config() -> None:
    cfg = MapConfig().with_overrides(
        {"map": {"voxel": 0.3, "window_side": 50.0, "point_rule": "nearest", "mean_cap": 7}}
    )
    vm = get_voxel_map(cfg.map)
    assert (vm.voxel, vm.window_side, vm.rule, vm.mean_cap) == (0.3, 50.0, "nearest", 7)
    default = get_voxel_map(MapConfig().map)
    assert (default.voxel, default.rule, default.mean_cap) == (0.2, "mean", 100)


def test_knn_on_tiny_map_reports_missing_neighbours() -> None:
    vm = VoxelMap(0.2, 200.0, "mean", 100)
    vm.insert(np.array([[0.0, 0, 0], [1.0, 0, 0]]))
    _, d2 = vm.knn(np.zeros((1, 3)), 5)
    assert d2[0, 0] == 0.0 and d2[0, 1] == 1.0 and np.all(np.isinf(d2[0, 2:]))


def test_window_follows_sensor_and_archive_keeps_map() -> None:
    vm = VoxelMap(0.5, 20.0, "mean", 100)
    xs = np.arange(0, 100, 0.5)
    wall = np.stack([xs, np.full_like(xs, 2.0), np.zeros_like(xs)], 1)
    vm.follow(np.zeros(3))
    for x0 in range(0, 100, 5):
        vm.insert(wall[(xs >= x0) & (xs < x0 + 5)])
        vm.follow(np.array([x0 + 5.0, 0, 0]))
    assert len(vm) < len(wall) / 3  # only the cube around the sensor is searched
    assert np.all(np.abs(vm.points[:, 0] - 100) <= 15.0)
    pts, _ = vm.all_points()
    assert len(pts) == len(wall)  # nothing lost for map.ply


def test_voxel_downsample_centroids() -> None:
    pts = np.array([[0.1, 0.1, 0.1], [0.3, 0.1, 0.1], [1.1, 0.1, 0.1]])
    out, vals = voxel_downsample(pts, 1.0, np.array([1.0, 3.0, 5.0]))
    order = np.argsort(out[:, 0])
    assert np.allclose(out[order], [[0.2, 0.1, 0.1], [1.1, 0.1, 0.1]])
    assert np.allclose(vals[order], [2.0, 5.0])


def test_ply_is_read_by_open3d(tmp_path) -> None:
    rng = np.random.default_rng(2)
    pts = rng.normal(size=(1000, 3)).astype(np.float32)
    inten = rng.uniform(0, 255, 1000).astype(np.float32)
    path = write_ply(tmp_path / "map.ply", pts, inten)
    pc = o3d.io.read_point_cloud(str(path))
    assert np.allclose(np.asarray(pc.points), pts, atol=1e-6)
    t = o3d.t.io.read_point_cloud(str(path))
    assert np.allclose(t.point["intensity"].numpy().ravel(), inten)
    head = path.read_bytes()[:200]
    assert (
        head.startswith(b"ply\nformat binary_little_endian 1.0")
        and b"property float intensity" in head
    )


def test_empty_map_is_a_valid_zero_vertex_ply(tmp_path) -> None:
    """A run interrupted before any map point still leaves a file readers accept."""
    path = write_ply(tmp_path / "map.ply", np.zeros((0, 3)), allow_empty=True)
    assert b"element vertex 0\n" in path.read_bytes()
    assert len(o3d.t.io.read_point_cloud(str(path)).point.positions) == 0


def test_knn_of_averaged_random_points_equals_brute_force() -> None:
    rng = np.random.default_rng(3)
    vm = VoxelMap(0.1, 200.0, "mean", 100)  # several points per voxel, averaged
    for _ in range(5):
        vm.insert(rng.uniform(0, 2, (500, 3)))
    q = rng.uniform(0, 2, (200, 3))
    nbrs, d2 = vm.knn(q, 5)
    brute = np.sort(((q[:, None, :] - vm.points[None]) ** 2).sum(-1), axis=1)[:, :5]
    assert np.allclose(d2, brute, atol=1e-12)
    assert np.allclose(((nbrs - q[:, None]) ** 2).sum(-1), d2, atol=1e-12)
