"""The survey cloud and the cleaning (issue 14): the store, survey.ply, the compiled voxels
against their numpy oracle, the free-space evidence, and the accuracy, rejection and
preservation figures on short seeded flights."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from luojia_map.config import MapConfig
from luojia_map.errors import InputError
from luojia_map.grid.occupancy import OccupancyGrid
from luojia_map.native import grid_core
from luojia_map.survey import ScanStore, SurveyCloud, read_survey, write_survey

from reference.surface import onto_surface
from support import survey_eval as ev


def test_scan_store_gives_back_each_scan_in_its_body_frame(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    store = ScanStore(tmp_path)
    R = np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]])
    p = np.array([1.0, 2.0, 3.0])
    body = rng.uniform(-5, 5, (100, 3))
    times = 10.0 - rng.uniform(0, 0.1, 100)
    store.append(10.0, R, p, body @ R.T + p, times, np.arange(100, dtype=np.float32))
    store.append(10.1, np.eye(3), p, np.zeros((0, 3)), np.zeros(0), np.zeros(0, np.float32))
    scans = list(store.scans())
    assert [s.index for s in scans] == [0, 1] and len(scans[1].points) == 0
    assert np.allclose(scans[0].points, body, atol=1e-5)
    assert np.allclose(scans[0].times, times, atol=1e-6)
    assert np.allclose(scans[0].world(R, p), body @ R.T + p, atol=1e-5)
    assert store.disk_bytes == 100 * 20 and np.isclose(
        store.reach[0], np.linalg.norm(body, axis=1).max(), atol=1e-5
    )
    assert list(tmp_path.iterdir()) == []  # an unnamed file: nothing to leave behind
    store.close()
    assert list(tmp_path.iterdir()) == []


def test_survey_ply_round_trip_keeps_times_scans_and_far_coordinates(tmp_path: Path) -> None:
    xyz = np.array([[500000.123, 4000000.456, 12.0], [500001.5, 4000002.25, 13.0]])
    cloud = SurveyCloud(xyz, np.array([10, 200], np.float32), np.array([1.7e9 + 0.25, 1.7e9 + 0.5]),
                        np.array([3, 70000]))  # fmt: skip
    write_survey(tmp_path / "s.ply", cloud)
    back = read_survey(tmp_path / "s.ply")
    assert np.abs(back.xyz - xyz).max() < 1e-3  # float32 relative to the stated offset
    assert np.array_equal(back.time, cloud.time) and np.array_equal(back.scan, cloud.scan)
    assert b"comment offset 500000 4000000 12" in (tmp_path / "s.ply").read_bytes()[:400]


def test_voxel_cloud_means_first_times_and_scan_counts() -> None:
    vc = grid_core.VoxelCloud(0.1)
    pts = np.array([[0.01, 0.01, 0.01], [0.03, 0.05, 0.07], [0.51, 0.5, 0.5]])
    vc.add(
        pts, np.array([10, 20, 30], np.float32), np.array([5.0, 4.0, 6.0]), 0, np.zeros(3, np.uint8)
    )
    vc.add(pts[:1] + 0.02, np.array([30], np.float32), np.array([7.0]), 1, np.zeros(1, np.uint8))
    xyz, inten, t, scan, count, scans = vc.voxels(1)
    assert len(xyz) == 2 and vc.points_below(2) == 1
    assert np.allclose(xyz[0], (pts[0] + pts[1] + pts[0] + 0.02) / 3)
    assert inten[0] == pytest.approx(20.0) and t[0] == 4.0 and scan[0] == 0
    assert count.tolist() == [3, 1] and scans.tolist() == [2, 1]
    assert vc.scans_at(np.array([[0.05, 0.05, 0.05], [3.0, 3, 3]])).tolist() == [2, 0]


def test_two_scan_confirmation_read_off_the_voxels_is_the_confirm_cells() -> None:
    """A 5 cm voxel's 10 cm cell hit by two scans, from the voxels alone (no second cloud),
    is what a 10 cm cloud counts: sparse returns of several scans, some cells hit once."""
    rng = np.random.default_rng(3)
    fine, coarse = grid_core.VoxelCloud(0.05), grid_core.VoxelCloud(0.1)
    pts = [rng.uniform(-1.0, 1.0, (400, 3)) for _ in range(6)]
    scans = np.concatenate([np.full(len(p), k, np.int32) for k, p in enumerate(pts)])
    xyz = np.concatenate(pts)
    for cloud in (fine, coarse):
        cloud.add_scans(xyz, np.zeros(len(xyz), np.float32), np.zeros(len(xyz)), scans)
    expected = coarse.scans_at(fine.centres()) >= 2
    got = fine.confirmed_by_two(0.1).astype(bool)
    assert np.array_equal(got, expected) and 0.2 < expected.mean() < 0.8
    assert fine.counts().sum() == len(xyz) and (fine.voxels(1)[5] >= 1).all()


def test_every_point_survey_streams_tile_by_tile(tmp_path: Path) -> None:
    """survey.voxel = 0: every confirmed point, written tile by tile, none twice: the same
    points small tiles or one large tile keep."""
    from luojia_map.survey import final_pass

    cfg = MapConfig().with_overrides(
        {"survey": {"enabled": True, "voxel": 0.0}, "occupancy": {"enabled": False}}
    )
    with ScanStore(tmp_path / "s") as store:
        _corridor_store(store, 40)
        small = final_pass(store, cfg.with_overrides({"survey": {"tile": 0.5}}))
        whole = final_pass(store, cfg.with_overrides({"survey": {"tile": 1000.0}}))
    assert small.report.tiles > 100 and small.report.tile_halo_m == 0
    a, b = _sorted(small.cloud), _sorted(whole.cloud)  # type: ignore[arg-type]
    # all but the corridor's two ends, seen by a scan or two
    assert len(a) == len(b) == small.report.survey.after > 0.97 * store.num_points
    assert np.array_equal(a.xyz, b.xyz) and np.array_equal(a.time, b.time)
    assert len(np.unique(a.xyz, axis=0)) == len(a)  # no point written by two tiles
    assert small.report.survey == whole.report.survey and len(small.map_points) == len(
        whole.map_points
    )


def test_compiled_smoothing_matches_its_numpy_oracle() -> None:
    rng = np.random.default_rng(1)
    xy = rng.uniform(0, 1.0, (20000, 2))
    pts = np.column_stack([xy, 0.3 * xy[:, 0] + rng.normal(0, 0.02, len(xy))])
    vc = grid_core.VoxelCloud(0.05)
    vc.add(pts, np.zeros(len(pts), np.float32), np.zeros(len(pts)), 0, np.zeros(len(pts), np.uint8))
    raw, _, _, _, count, _ = vc.voxels(1, 0.0)
    smooth = vc.voxels(1, 0.2)[0]
    assert np.abs(smooth - onto_surface(raw, count, 0.05, 0.2)).max() < 1e-9
    off = lambda x: np.abs(x[:, 2] - 0.3 * x[:, 0]) / np.hypot(1, 0.3)  # noqa: E731
    assert np.percentile(off(smooth), 95) < 0.5 * np.percentile(off(raw), 95)


def test_free_space_evidence_counts_seen_through_cells_not_the_surface() -> None:
    g = OccupancyGrid(0.1, void_margin=1.0)
    y, z = np.meshgrid(np.linspace(-0.5, 0.5, 21), np.linspace(-0.5, 0.5, 21))
    wall = np.column_stack([np.full(y.size, 3.05), y.ravel(), z.ravel()])
    for _ in range(3):
        g.insert_scan(np.zeros(3), wall)
    keys, voids, hits = g.evidence()
    centre_x = (keys[:, 0] - 32768 + 0.5) * 0.1
    mid = (np.abs((keys[:, 1] - 32768 + 0.5) * 0.1) < 0.2) & (
        np.abs((keys[:, 2] - 32768 + 0.5) * 0.1) < 0.2
    )
    assert np.all(voids[mid & (centre_x < 2.8)] == 3)  # the air in front: seen through thrice
    assert np.all(voids[mid & (centre_x > 2.9)] == 0)  # the wall and the cell before it
    assert np.all(hits[mid & (centre_x > 3.0)] == 3)
    dyn = g.dynamic_cells(1, 1.0, 4.0)
    assert dyn.at(np.array([[1.5, 0.0, 0.0]]))[0] and not dyn.at(np.array([[3.05, 0.0, 0.0]]))[0]


def _store(store: ScanStore, r: Any) -> None:
    store.append(r.stamp, r.R, r.p, r.points_world, r.point_times, r.intensity)


def _map(bag: Path, out: Path, **survey: object) -> dict[str, object]:
    from luojia_map.pipeline import run_mapping

    cfg = MapConfig().with_overrides({"survey": {"enabled": True, **survey}})
    run_mapping(bag, out, cfg, force=True)
    return json.loads((out / "report.json").read_text())


@pytest.fixture(scope="module")
def stray_lab(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from luojia_map.sim import SimOptions, simulate_to_file

    bag = tmp_path_factory.mktemp("survey") / "lab.bag"
    opts = SimOptions(emit_missing=True, stray_rate=0.001, noise_rate=0.002)
    simulate_to_file("lab", bag, "gentle", 8.0, 0, force=True, options=opts)
    return bag


def test_lab_survey_map_and_grid_meet_the_survey_bounds(stray_lab: Path, tmp_path: Path) -> None:
    from luojia_map.grid import read_bt
    from luojia_map.grid.load import load_cloud
    from luojia_map.sim import get_scene

    report = _map(stray_lab, tmp_path / "out")
    scene = get_scene("lab")
    survey = read_survey(tmp_path / "out" / "survey.ply")
    fig = ev.cloud_figures(scene, survey.xyz)
    assert fig["p95"] <= 0.03 and fig["within_10cm"] >= 0.99
    assert ev.coverage(ev.seen_surface("lab", 8.0), survey.xyz) >= 0.95
    assert np.all(np.diff(np.unique(survey.scan)) > 0) and survey.time.min() >= 1.7e9
    thinned, _ = load_cloud(tmp_path / "out" / "map.ply")
    assert ev.cloud_figures(scene, thinned)["within_10cm"] >= 0.99
    grid = read_bt(tmp_path / "out" / "occupancy.bt")
    centres = grid.center_of(np.argwhere(grid.occupied))
    assert ev.grid_on_surface(scene, centres, grid.resolution) >= 0.97
    cleaning = report["cleaning"]
    assert isinstance(cleaning, dict)
    assert cleaning["tagged_points"] > 1000  # noise_rate 0.2 % of ~1.6 M returns
    for key in ("survey", "map", "occupancy"):
        c = cleaning[key]
        assert c["before"] - c["noise"] - c["dynamic"] == c["after"] and c["noise"] > 0
    assert report["map_points"] == len(thinned) == cleaning["map"]["after"]
    assert not (tmp_path / "out" / ".scan-store.tmp").exists()


def test_without_the_survey_the_run_is_as_before(stray_lab: Path, tmp_path: Path) -> None:
    report = _map(stray_lab, tmp_path / "plain", enabled=False)
    assert "cleaning" not in report and not (tmp_path / "plain" / "survey.ply").exists()


def test_people_are_removed_and_the_site_kept(tmp_path: Path) -> None:
    """ERASOR's rates on 0.2 m voxels, and no occupied cell left on a walker's path."""
    from luojia_map.grid.exploration import get_occupancy_builder
    from luojia_map.pipeline import MessageStream, run_odometry
    from luojia_map.sim import SimOptions, simulate
    from luojia_map.survey.final_pass import DYNAMIC, KEPT, clean_grid, point_labels

    sim = simulate("lab", "gentle", 12.0, 0, options=SimOptions(people=3, stray_rate=0.001))
    cfg = MapConfig()
    grid = get_occupancy_builder(cfg.occupancy).grid
    with ScanStore(tmp_path / "store") as store:

        def keep(r: Any) -> None:
            _store(store, r)
            grid.insert_scan(r.origin, r.points_world)

        run_odometry(MessageStream.of(sim.messages(), sim.num_scans), cfg, on_scan=keep)
        parts = list(point_labels(store, cfg, grid))
        world = np.concatenate([w for _, w, _ in parts])
        times = np.concatenate([s.times for s, _, _ in parts])
        labels = np.concatenate([k for _, _, k in parts])
        rates = ev.people_rates(sim, world, times, labels != DYNAMIC)
        kept = labels == KEPT
        assert rates.preservation >= 0.99 and rates.rejection >= 0.95
        assert rates.person_points_removed >= 0.98 and rates.static_points_kept >= 0.99
        from luojia_map.survey.final_pass import Poses

        sv = cfg.survey
        dyn = grid.dynamic_cells(sv.min_void, sv.void_ratio, sv.surface_guard, sv.surface_floor)
        occupied = int((grid.known()[1] >= 0).sum())
        cells = clean_grid(grid, world[kept], dyn, store, Poses(*store.odometry_poses()), cfg)
    keys, lo = grid.known()
    centres = (keys[lo >= 0] - 32768 + 0.5) * grid.resolution
    assert cells is not None and cells.dynamic > 50 and cells.after == len(centres) < occupied
    assert ev.occupied_on_paths(sim, centres, grid.resolution) == 0


def test_las_export_carries_gps_time_scans_and_the_crs(stray_lab: Path, tmp_path: Path) -> None:
    import laspy

    from luojia_map.export import export_map

    _map(stray_lab, tmp_path / "out")
    survey = read_survey(tmp_path / "out" / "survey.ply")
    res = export_map(tmp_path / "out", tmp_path / "s.laz", crs="EPSG:32650")
    las = laspy.read(tmp_path / "s.laz")
    assert res.count == len(survey) == len(las.points)
    assert las.header.parse_crs().to_epsg() == 32650
    assert np.allclose(np.asarray(las.gps_time), survey.time, atol=1e-6)
    assert np.array_equal(np.asarray(las.point_source_id), survey.scan % 65536)
    assert np.abs(np.asarray(las.x) - survey.xyz[:, 0]).max() < 1e-3
    thinned = export_map(tmp_path / "out", tmp_path / "m.las", cloud="thinned")
    assert thinned.count == json.loads((tmp_path / "out" / "report.json").read_text())["map_points"]
    for bad in ({"cloud": "survey", "out": "g.bt"}, {"crs": "EPSG:32650", "out": "x.ply"},
                {"crs": "EPSG:0", "out": "x.las"}):  # fmt: skip
        out = tmp_path / str(bad.pop("out"))
        with pytest.raises(InputError):
            export_map(tmp_path / "out", out, **bad)  # type: ignore[arg-type]


def _sorted(c: SurveyCloud) -> SurveyCloud:
    order = np.lexsort((c.xyz[:, 2], c.xyz[:, 1], c.xyz[:, 0], c.time, c.scan))
    return SurveyCloud(c.xyz[order], c.intensity[order], c.time[order], c.scan[order])


def test_tiles_give_the_cloud_the_whole_flight_gives(tmp_path: Path) -> None:
    """Small tiles (0.4 m: most voxels near a face, many in three tiles' halos) give the
    cloud, the map and the cleaning of one tile holding the whole flight: the halo is wide
    enough for the confirm cell and the smoothing, and no map voxel is split."""
    from luojia_map.grid.exploration import get_occupancy_builder
    from luojia_map.pipeline import MessageStream, run_odometry
    from luojia_map.sim import SimOptions, simulate
    from luojia_map.survey import SurveyFeed, final_pass

    sim = simulate("lab", "gentle", 6.0, 0, options=SimOptions(people=2, stray_rate=0.001))
    cfg = MapConfig().with_overrides({"survey": {"enabled": True}})
    grid = get_occupancy_builder(cfg.occupancy).grid
    registered = []
    with ScanStore(tmp_path / "store") as store:
        feed = SurveyFeed(store, cfg)

        def keep(r: Any) -> None:
            feed.add(r.stamp, r.R, r.p, r.points_world, r.point_times, r.intensity, r.rest)
            grid.insert_scan(r.origin, r.points_world)
            registered.append(len(r.points_world))

        run_odometry(MessageStream.of(sim.messages(), sim.num_scans), cfg, on_scan=keep)
        # the store also keeps the returns beyond 3 m the estimator skips (every second)
        assert 1.1 * sum(registered) < store.num_points < 2 * sum(registered)
        whole = final_pass(store, cfg.with_overrides({"survey": {"tile": 1000.0}}), grid=grid)
        small = final_pass(store, cfg.with_overrides({"survey": {"tile": 0.4}}), grid=grid)
    assert whole.report.tiles <= 8 and small.report.tiles > 50  # 8: the octants at 0
    assert small.report.tile_m == pytest.approx(0.4) and small.report.tile_halo_m > 0
    assert whole.report.survey.dynamic > 1000  # the walkers were there to be left out
    assert whole.report.survey.noise > 0
    a, b = _sorted(whole.cloud), _sorted(small.cloud)  # type: ignore[arg-type]
    assert len(a) == len(b) > 10000
    assert np.abs(a.xyz - b.xyz).max() < 1e-9
    assert np.array_equal(a.time, b.time) and np.array_equal(a.scan, b.scan)
    assert whole.report.survey == small.report.survey and whole.report.map == small.report.map
    occ_whole, occ_small = whole.report.occupancy, small.report.occupancy
    assert occ_whole is not None and occ_small is not None  # the second cleans a cleaned grid:
    assert occ_small.after == occ_whole.after  # the same cells are left
    ma = whole.map_points[np.lexsort(whole.map_points.T)]
    mb = small.map_points[np.lexsort(small.map_points.T)]
    assert len(ma) == len(mb) and np.abs(ma - mb).max() < 1e-9
    assert small.report.largest_tile_points < whole.report.largest_tile_points / 10


def _corridor_store(store: ScanStore, scans: int, seed: int = 0) -> None:
    """A sensor flying down a 2 m wide, 3 m high corridor at 1 m/s, 10 scans/s, each scan
    6,000 returns on the walls, floor and roof within 10 m of it."""
    rng = np.random.default_rng(seed)
    for k in range(scans):
        x0 = 0.1 * k
        n = 6000
        x = x0 + rng.uniform(-10, 10, n)
        side = rng.integers(0, 4, n)
        u = rng.uniform(0, 1, n)
        y = np.where(side == 0, -1.0, np.where(side == 1, 1.0, -1.0 + 2.0 * u))
        z = np.where(side == 2, 0.0, np.where(side == 3, 3.0, 3.0 * u))
        pts = np.stack([x, y, z], axis=1) + rng.normal(0, 0.01, (n, 3))
        stamp = 1.7e9 + 0.1 * k
        times = stamp - 0.1 + np.sort(rng.uniform(0, 0.1, n))
        store.append(
            stamp, np.eye(3), np.array([x0, 0.0, 1.5]), pts.astype(np.float32), times,
            rng.uniform(0, 100, n).astype(np.float32),
        )  # fmt: skip


def test_final_pass_memory_is_set_by_the_tile_not_the_flight(tmp_path: Path) -> None:
    """A flight twice as long (twice the corridor, twice the points) costs the final pass
    the same memory: the largest tile, the spill's buffer and the 0.2 m map; the voxels of
    the whole corridor are never held (they would be 2.5 times the largest tile's)."""
    import tracemalloc

    from luojia_map.survey import final_pass

    cfg = MapConfig().with_overrides({"survey": {"enabled": True}, "occupancy": {"enabled": False}})
    peaks, reports = [], []
    for scans in (300, 600):
        with ScanStore(tmp_path / f"s{scans}") as store:
            _corridor_store(store, scans)
            tracemalloc.start()
            out = final_pass(store, cfg, survey_path=tmp_path / f"s{scans}.ply")
            peaks.append(tracemalloc.get_traced_memory()[1])
            tracemalloc.stop()
            reports.append(out.report)
            assert out.cloud is None and len(read_survey(tmp_path / f"s{scans}.ply")) == (
                out.report.survey_points
            )
    short, long = reports
    # the corridor seen: 30 + 2 x 10 m against 60 + 2 x 10 m, 1.6 times the surface ...
    assert long.store_points == 2 * short.store_points and long.tiles > 1.5 * short.tiles
    assert long.survey_points > 1.5 * short.survey_points
    assert long.voxels_mb < 1.1 * short.voxels_mb  # ... but no bigger a tile
    assert long.largest_tile_points < 1.1 * short.largest_tile_points
    assert peaks[1] < 1.25 * peaks[0] < 200e6  # numpy's share: buffers, a tile's records
    whole_voxels_mb = long.survey_points * 120 / 1e6
    assert long.voxels_mb < whole_voxels_mb / 2.5


def test_moved_final_poses_rebuild_the_grid(stray_lab: Path, tmp_path: Path) -> None:
    from luojia_map.grid.exploration import get_occupancy_builder
    from luojia_map.io import open_recording
    from luojia_map.pipeline import run_odometry
    from luojia_map.survey import Poses, final_pass

    cfg = MapConfig()
    grid = get_occupancy_builder(cfg.occupancy).grid
    with ScanStore(tmp_path / "store") as store, open_recording(stray_lab) as rec:
        run_odometry(rec, cfg, on_scan=lambda r: _store(store, r), max_scans=40)
        R, p = store.odometry_poses()
        same = final_pass(store, cfg, grid=grid, final_poses=Poses(R, p))
        assert not same.report.grid_rebuilt
        shifted = final_pass(store, cfg, grid=grid, final_poses=Poses(R, p + [0.2, 0, 0]))
        assert shifted.report.grid_rebuilt and shifted.grid is not grid
        assert shifted.cloud is not None and same.cloud is not None
        assert np.isclose(
            np.median(shifted.cloud.xyz[:, 0]) - np.median(same.cloud.xyz[:, 0]), 0.2, atol=0.02
        )


def test_tiles_filled_while_mapping_give_the_cloud_the_store_gives(tmp_path: Path) -> None:
    """The tiles the store fills as it stores (odometry poses) and the final pass's own read
    of the store give the same survey.ply, map and grid, people removed the same way."""
    import copy

    from luojia_map.grid.exploration import get_occupancy_builder
    from luojia_map.pipeline import MessageStream, run_odometry
    from luojia_map.sim import SimOptions, simulate
    from luojia_map.survey import final_pass

    sim = simulate("lab", "gentle", 6.0, 0, options=SimOptions(people=3, stray_rate=0.001))
    cfg = MapConfig().with_overrides({"survey": {"enabled": True}})
    grid = get_occupancy_builder(cfg.occupancy).grid
    with ScanStore(tmp_path / "a") as live, ScanStore(tmp_path / "b") as read:
        live.fill_tiles(cfg)

        def keep(r: Any) -> None:
            _store(live, r)
            _store(read, r)
            grid.insert_scan(r.origin, r.points_world)

        run_odometry(MessageStream.of(sim.messages(), sim.num_scans), cfg, on_scan=keep)
        a = final_pass(live, cfg, grid=copy.deepcopy(grid), survey_path=tmp_path / "a.ply")
        b = final_pass(read, cfg, grid=copy.deepcopy(grid), survey_path=tmp_path / "b.ply")
    assert a.report.tiles_while_mapping and not b.report.tiles_while_mapping
    assert a.report.survey == b.report.survey and a.report.survey.dynamic > 1000
    assert a.report.map == b.report.map and a.report.occupancy == b.report.occupancy
    ca, cb = read_survey(tmp_path / "a.ply"), read_survey(tmp_path / "b.ply")
    assert len(ca) == len(cb) > 10000 and np.array_equal(ca.xyz, cb.xyz)
    assert np.array_equal(ca.scan, cb.scan) and np.array_equal(ca.time, cb.time)
    assert np.array_equal(a.map_points, b.map_points)
