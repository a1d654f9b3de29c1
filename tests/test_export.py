"""Export: files real readers (open3d, laspy, pyoctomap) accept, slices, transforms, CLI."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from test_grid_occupancy import HI, LO, room_scan

from luojia_cli.main import run
from luojia_map.errors import InputError, OutputError
from luojia_map.export import export_map, fit_control_points, load_transform, slice_image
from luojia_map.export.clouds import write_las, write_pcd, write_ply
from luojia_map.export.slices import PGM_FREE, PGM_OCCUPIED, PGM_UNKNOWN
from luojia_map.geometry import so3_exp
from luojia_map.grid.dense import FREE, OCCUPIED, UNKNOWN, DenseGrid
from luojia_map.grid.exploration import exploration_stats
from luojia_map.grid.load import load_cloud, load_grid
from luojia_map.grid.occupancy import OccupancyGrid
from luojia_map.grid.octomap import read_bt, write_bt

from support.paths import REAL_DATA as REAL


@pytest.fixture(scope="module")
def cloud() -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(0)
    pts = rng.uniform(-5, 5, size=(5000, 3))
    return pts, rng.integers(0, 256, 5000).astype(np.float32)


@pytest.fixture(scope="module")
def map_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A luojia-map-like folder: occupancy.bt from ray casting in the box room, map.ply."""
    d = tmp_path_factory.mktemp("run")
    rng = np.random.default_rng(1)
    g = OccupancyGrid(0.1)
    pts = []
    for _ in range(6):
        o = rng.uniform(-0.5, 0.5, 3)
        p = room_scan(o, 20000, rng)
        g.insert_scan(o, p)
        pts.append(p[::20])
    write_bt(g, d / "occupancy.bt")
    cloud = np.vstack(pts)
    write_ply(d / "map.ply", cloud, np.full(len(cloud), 7.0))
    return d


def test_ply_binary_and_ascii_read_by_open3d(tmp_path: Path, cloud) -> None:
    import open3d as o3d

    pts, inten = cloud
    for ascii in (False, True):
        path = write_ply(tmp_path / f"c{int(ascii)}.ply", pts, inten, ascii=ascii)
        head = path.read_bytes()[:80]
        assert (b"format ascii" in head) == ascii
        assert (b"binary_little_endian" in head) != ascii
        back = o3d.t.io.read_point_cloud(str(path))
        xyz = back.point.positions.numpy()
        assert xyz.dtype == np.float32 and len(xyz) == len(pts)
        assert np.abs(xyz - pts).max() < 1e-6  # float32 of values below 5 m
        assert np.array_equal(back.point.intensity.numpy().ravel(), inten)
        got, gi = load_cloud(path)
        assert np.allclose(got, pts, atol=1e-6) and np.array_equal(gi, inten)


def test_pcd_read_by_open3d(tmp_path: Path, cloud) -> None:
    import open3d as o3d

    pts, inten = cloud
    path = write_pcd(tmp_path / "c.pcd", pts, inten)
    assert b"DATA binary" in path.read_bytes()[:400]
    back = o3d.t.io.read_point_cloud(str(path))
    assert np.abs(back.point.positions.numpy() - pts).max() < 1e-6
    assert np.array_equal(back.point.intensity.numpy().ravel(), inten)


def test_survey_frame_coordinates_keep_millimetres(tmp_path: Path, cloud) -> None:
    """UTM-sized coordinates: PLY/PCD switch to float64, LAS keeps mm with its offset."""
    import laspy
    import open3d as o3d

    pts, inten = cloud
    utm = pts + np.array([500123.456, 3400567.891, 35.0])
    ply = write_ply(tmp_path / "u.ply", utm, inten)
    assert b"property double x" in ply.read_bytes()[:300]
    assert np.abs(load_cloud(ply)[0] - utm).max() < 1e-6
    pcd = write_pcd(tmp_path / "u.pcd", utm, inten)
    assert np.abs(o3d.t.io.read_point_cloud(str(pcd)).point.positions.numpy() - utm).max() < 1e-6
    las = laspy.read(str(write_las(tmp_path / "u.las", utm, inten)))
    assert np.abs(np.stack([las.x, las.y, las.z], 1) - utm).max() <= 0.0005 + 1e-9


@pytest.mark.parametrize("suffix", [".las", ".laz"])
def test_las_laz_read_by_laspy(tmp_path: Path, cloud, suffix: str) -> None:
    import laspy

    pts, inten = cloud
    path = write_las(tmp_path / f"c{suffix}", pts, inten)
    las = laspy.read(str(path))
    assert las.header.point_count == len(pts)
    assert np.allclose(las.header.scales, 0.001)
    xyz = np.stack([np.asarray(las.x), np.asarray(las.y), np.asarray(las.z)], axis=1)
    assert np.abs(xyz - pts).max() <= 0.0005 + 1e-9  # half the 1 mm scale
    assert las.intensity.dtype == np.uint16 and np.array_equal(
        las.intensity, inten.astype(np.uint16)
    )
    with laspy.open(str(path)) as fh:
        assert fh.header.are_points_compressed == (suffix == ".laz")


def _slice_grid() -> DenseGrid:
    states = np.full((5, 4, 3), UNKNOWN, np.int8)
    states[:, :, 1] = FREE
    states[0, 3, 1] = OCCUPIED  # x min, y max -> top-left pixel
    states[4, 0, 1] = OCCUPIED  # x max, y min -> bottom-right pixel
    states[2, 2, 1] = UNKNOWN
    return DenseGrid(origin=np.array([1.0, 2.0, 0.0]), resolution=0.5, states=states)


def test_pgm_yaml_follow_map_server(tmp_path: Path) -> None:
    grid = _slice_grid()
    path = tmp_path / "g.bt"
    write_bt(grid, path)
    res = export_map(path, tmp_path / "slice.pgm", height=0.7)
    assert [p.name for p in res.paths] == ["slice.pgm", "slice.yaml"]
    data = (tmp_path / "slice.pgm").read_bytes()
    assert data.startswith(b"P5\n5 4\n255\n")
    img = np.frombuffer(data[len(b"P5\n5 4\n255\n") :], np.uint8).reshape(4, 5)
    expect = np.full((4, 5), PGM_FREE, np.uint8)
    expect[0, 0] = PGM_OCCUPIED  # row 0 is max y
    expect[3, 4] = PGM_OCCUPIED
    expect[1, 2] = PGM_UNKNOWN  # j=2 of 4 rows counted from the top: row 4-1-2 = 1
    assert np.array_equal(img, expect)
    assert (PGM_OCCUPIED, PGM_FREE, PGM_UNKNOWN) == (0, 254, 205)
    yaml = (tmp_path / "slice.yaml").read_text().splitlines()
    assert "image: slice.pgm" in yaml
    assert "resolution: 0.5" in yaml
    assert "origin: [1.000000, 2.000000, 0.0]" in yaml
    assert {"negate: 0", "occupied_thresh: 0.65", "free_thresh: 0.196"} <= set(yaml)


def test_slice_height_outside_the_map_is_an_input_error() -> None:
    with pytest.raises(InputError, match="outside the map"):
        slice_image(_slice_grid(), 1.6)  # z spans 0 .. 1.5
    assert slice_image(_slice_grid(), 0.0).z_index == 0


def test_png_slice(tmp_path: Path, map_dir: Path) -> None:
    res = export_map(map_dir, tmp_path / "s.png", height=0.3)
    data = (tmp_path / "s.png").read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    w, h = int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")
    assert w > 300 and h > 200
    assert res.slice.pixels.shape == (
        round((HI[1] - LO[1]) / 0.1) + 1,
        round((HI[0] - LO[0]) / 0.1) + 1,
    )


def test_export_from_a_map_folder_uses_occupancy_and_cloud(tmp_path: Path, map_dir: Path) -> None:
    import pyoctomap

    res = export_map(map_dir, tmp_path / "m.bt")
    assert res.warnings == []  # ray-cast occupancy: free cells known
    assert (read_bt(tmp_path / "m.bt").states == FREE).sum() > 50000
    tree = pyoctomap.OcTree(0.1)
    assert tree.readBinary(str(tmp_path / "m.bt"))
    res = export_map(map_dir, tmp_path / "m.ot")
    assert pyoctomap.OcTree(0.1).read(str(tmp_path / "m.ot")) is not None
    res = export_map(map_dir, tmp_path / "m.pcd")
    assert res.count == len(load_cloud(map_dir / "map.ply")[0])
    res = export_map(map_dir / "map.ply", tmp_path / "c.bt", resolution=0.2)
    assert res.warnings == ["a bare cloud has no rays: only occupied cells"]
    grid = load_grid(tmp_path / "c.bt", 0.2)
    assert (grid.states == FREE).sum() == 0 and grid.occupied.sum() > 100


def test_load_grid_prefers_occupancy_and_resamples(map_dir: Path) -> None:
    g = load_grid(map_dir, 0.1)
    assert (g.states == FREE).any()
    coarse = load_grid(map_dir, 0.2)
    assert coarse.resolution == 0.2
    # every occupied fine cell lies in an occupied coarse cell
    occ = g.center_of(np.argwhere(g.occupied))
    idx = coarse.index_of(occ)
    assert (coarse.states[idx[:, 0], idx[:, 1], idx[:, 2]] == OCCUPIED).all()


def test_transform_fit_recovers_similarity(tmp_path: Path, cloud) -> None:
    rng = np.random.default_rng(2)
    R = so3_exp(np.array([0.1, -0.2, 1.3]))
    t = np.array([500000.0, 3400000.0, 30.0])
    c = 1.002
    m = rng.uniform(-10, 10, size=(6, 3))
    s = c * m @ R.T + t + rng.normal(0, 0.003, size=m.shape)
    csv = tmp_path / "gcp.csv"
    rows = ["name,map_x,map_y,map_z,survey_x,survey_y,survey_z"]
    rows += [
        f"P{i},{a[0]},{a[1]},{a[2]},{b[0]:.4f},{b[1]:.4f},{b[2]:.4f}"
        for i, (a, b) in enumerate(zip(m, s, strict=True))
    ]
    csv.write_text("\n".join(rows) + "\n")
    tr = load_transform(csv)
    assert tr.scale == pytest.approx(c, abs=5e-4)
    assert np.allclose(tr.matrix[:3, :3] / tr.scale, R, atol=1e-3)
    assert np.allclose(tr.matrix[:3, 3], t, atol=0.05)
    assert tr.names == [f"P{i}" for i in range(6)]
    assert len(tr.residuals) == 6 and tr.rms < 0.01
    exact = fit_control_points(m, c * m @ R.T + t)
    assert exact.rms < 1e-6
    # applied on export: LAS in the survey frame
    import laspy

    pts, inten = cloud
    src = write_ply(tmp_path / "src.ply", pts, inten)
    export_map(src, tmp_path / "s.las", transform=csv)
    las = laspy.read(str(tmp_path / "s.las"))
    got = np.stack([las.x, las.y, las.z], 1)
    assert np.abs(got - tr.apply(pts)).max() <= 0.0006


def test_transform_matrix_files(tmp_path: Path) -> None:
    T = np.eye(4)
    T[:3, :3] = so3_exp(np.array([0, 0, np.pi / 2]))
    T[:3, 3] = [1, 2, 3]
    np.save(tmp_path / "t.npy", T)
    np.savetxt(tmp_path / "t.txt", T)
    for f in ("t.npy", "t.txt"):
        tr = load_transform(tmp_path / f)
        assert np.allclose(tr.apply(np.array([[1.0, 0, 0]])), [[1, 3, 3]])
        assert tr.residuals is None
    (tmp_path / "bad.txt").write_text("1 2 3\n")
    with pytest.raises(InputError, match="4×4"):
        load_transform(tmp_path / "bad.txt")
    (tmp_path / "few.csv").write_text("map_x,map_y,map_z,survey_x,survey_y,survey_z\n0,0,0,1,1,1\n")
    with pytest.raises(InputError, match="at least 3"):
        load_transform(tmp_path / "few.csv")


def test_nothing_is_overwritten_without_force(tmp_path: Path, map_dir: Path) -> None:
    out = tmp_path / "m.ply"
    out.write_text("precious")
    with pytest.raises(OutputError):
        export_map(map_dir, out)
    assert out.read_text() == "precious"
    (tmp_path / "s.yaml").write_text("keep")
    with pytest.raises(OutputError):
        export_map(map_dir, tmp_path / "s.pgm")  # its YAML exists
    assert not (tmp_path / "s.pgm").exists()
    export_map(map_dir, out, force=True)
    assert out.read_bytes().startswith(b"ply")


def test_cli_export_and_grid(tmp_path: Path, map_dir: Path, capsys) -> None:
    assert run(["export", str(map_dir), "--to", str(tmp_path / "a.laz")]) == 0
    assert "points" in capsys.readouterr().out
    assert (
        run(
            [
                "grid",
                str(map_dir / "map.ply"),
                "--resolution",
                "0.2",
                "--out",
                str(tmp_path / "g.bt"),
            ]
        )
        == 0
    )
    cap = capsys.readouterr()
    assert "a bare cloud has no rays: only occupied cells" in cap.err
    assert read_bt(tmp_path / "g.bt").resolution == pytest.approx(0.2)
    csv = tmp_path / "gcp.csv"
    csv.write_text(
        "map_x,map_y,map_z,survey_x,survey_y,survey_z\n"
        "0,0,0,10,20,1\n1,0,0,11,20,1\n0,1,0,10,21,1\n0,0,1,10,20,2.01\n"
    )
    assert (
        run(["export", str(map_dir), "--to", str(tmp_path / "t.ply"), "--transform", str(csv)]) == 0
    )
    out = capsys.readouterr().out
    assert "control-point fit" in out and "residual" in out


@pytest.mark.parametrize(
    "args, message",
    [
        (["--to", "{t}/x.xyz"], "unknown output type .xyz"),
        (["--to", "{t}/s.pgm", "--height", "9"], "outside the map"),
    ],
)
def test_cli_errors_are_one_line_exit_2(
    tmp_path: Path, map_dir: Path, capsys, args, message
) -> None:
    argv = ["export", str(map_dir)] + [a.format(t=tmp_path) for a in args]
    assert run(argv) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1
    assert not list(tmp_path.iterdir())  # nothing written


def test_cli_unreadable_and_empty_inputs(tmp_path: Path, capsys) -> None:
    junk = tmp_path / "junk.ply"
    junk.write_bytes(b"not a ply at all")
    empty = tmp_path / "empty.ply"
    write_ply(tmp_path / "one.ply", np.zeros((1, 3)))
    empty.write_bytes(
        (tmp_path / "one.ply").read_bytes().replace(b"element vertex 1", b"element vertex 0")[:-16]
    )
    for src, msg in ((junk, "not a valid PLY"), (empty, "empty"), (tmp_path / "nope", "no such")):
        assert run(["export", str(src), "--to", str(tmp_path / "o.pcd")]) == 2
        err = capsys.readouterr().err.strip()
        assert msg in err and len(err.splitlines()) == 1
    assert run(["grid", str(junk), "--out", str(tmp_path / "o.pgm")]) == 2
    assert "use .bt or .ot" in capsys.readouterr().err
    assert not (tmp_path / "o.pcd").exists()


def test_real_vlp16_scan_to_grid_and_las(tmp_path: Path) -> None:
    """A real driver's binary PCD (extra fields, WIDTH 0): read, ray-cast, exported."""
    files = sorted((REAL / "vlp16_room").glob("*.pcd")) if REAL.is_dir() else []
    if not files:
        pytest.skip(f"real recordings not found in {REAL}")
    import laspy
    import pyoctomap

    pts, inten = load_cloud(files[0])
    assert len(pts) > 10000 and inten is not None and inten.max() > 0
    g = OccupancyGrid(0.1, max_range=40.0)
    g.insert_scan(np.zeros(3), pts)  # points are in the sensor frame
    stats = exploration_stats(g, 0.1, 1.0)
    assert stats["free_cells"] > stats["occupied_cells"] > 1000
    bt = write_bt(g, tmp_path / "vlp.bt")
    tree = pyoctomap.OcTree(0.1)
    assert tree.readBinary(str(bt))
    las = laspy.read(str(write_las(tmp_path / "vlp.laz", pts, inten)))
    assert np.abs(np.stack([las.x, las.y, las.z], 1) - pts).max() <= 0.0005 + 1e-9


def test_transform_applies_to_grids(tmp_path: Path) -> None:
    """A translation by whole cells moves every known cell by the same number of cells."""
    grid = _slice_grid()
    src = write_bt(grid, tmp_path / "g.bt")
    T = np.eye(4)
    T[:3, 3] = [10.0, -5.0, 1.5]
    np.savetxt(tmp_path / "T.txt", T)
    export_map(src, tmp_path / "moved.bt", transform=tmp_path / "T.txt")
    moved = read_bt(tmp_path / "moved.bt")
    before = grid.center_of(np.argwhere(grid.occupied))
    after = moved.center_of(np.argwhere(moved.occupied))
    assert np.allclose(np.sort(after, axis=0), np.sort(before + T[:3, 3], axis=0))
    assert (moved.states == FREE).sum() == (grid.states == FREE).sum()


def test_resample_to_a_finer_grid_keeps_states() -> None:
    from luojia_map.grid.load import resample

    grid = _slice_grid()  # 0.5 m cells
    fine = resample(grid, 0.25)
    assert fine.resolution == 0.25
    assert fine.occupied.sum() == 8 * grid.occupied.sum()
    assert (fine.states == FREE).sum() == 8 * (grid.states == FREE).sum()
