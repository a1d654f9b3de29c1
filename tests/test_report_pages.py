"""report.html, plan.html and the suite page as text: self-contained, valid figures, what an
older folder lacks said in its section, the page size of a long flight, the slice rule."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import numpy as np
import pytest
from report_fixtures import mapped_flight, scored_suite

from luojia_cli.main import run
from luojia_map.export import export_map
from luojia_map.export.slices import default_height
from luojia_map.grid.dense import FREE, OCCUPIED, UNKNOWN, DenseGrid
from luojia_map.grid.octomap import read_bt
from luojia_map.report import (
    MAP_PAGE,
    SCANS_CSV,
    MapData,
    load_map_data,
    map_page_html,
    map_sections,
    read_scans_csv,
)
from luojia_map.report.occupancy import reduced_codes, slice_heights
from luojia_map.report.page import ABSENT
from luojia_map.report.scans import SCAN_COLUMNS
from luojia_map.report.scene import MAX_CLOUD_POINTS, thin_cloud

REAL = Path(__file__).resolve().parents[2] / "shared" / "data" / "real"


@pytest.fixture(scope="module")
def map_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return mapped_flight(tmp_path_factory.mktemp("report"))


def _figures(html: str) -> dict[str, dict]:
    """Every figure's JSON in a page, by element id."""
    found = re.findall(
        r'<script type="application/json" id="([^"]+)-data">(.*?)</script>', html, re.S
    )
    return {fid: json.loads(text) for fid, text in found}


def _outside_plotly(html: str) -> str:
    """The page without the inlined plotly.js (whose source names URLs it never loads)."""
    start = html.index("<script>/**")
    end = html.index("</script>", start)
    return html[:start] + html[end:]


def _validate(fig: dict) -> None:
    """plotly's own schema check: an unknown or mistyped property raises."""
    import plotly.graph_objects as go

    go.Figure(fig)


# --------------------------------------------------------------------------------- map page


def test_luojia_map_writes_the_page_and_the_scan_table(map_dir: Path) -> None:
    rep = json.loads((map_dir / "report.json").read_text())
    scans = read_scans_csv(map_dir / SCANS_CSV)
    assert (map_dir / SCANS_CSV).read_text().splitlines()[0] == ",".join(SCAN_COLUMNS)
    assert len(scans) == rep["scans"] == 60
    tum = np.loadtxt(map_dir / "trajectory.tum", ndmin=2)
    assert np.allclose(scans.t, tum[:, 0], atol=1e-6)
    assert np.allclose(scans.position, tum[:, 1:4], atol=1e-4)
    assert np.all(scans.points > 500) and np.all(scans.wall_ms > 0)
    # the degeneracy summary of report.json is the one of the per-scan series
    lam = scans.min_eig_pos[np.isfinite(scans.min_eig_pos)]
    assert lam.min() == pytest.approx(rep["degeneracy"]["min_eig_pos_per_point"]["min"], rel=1e-5)
    html = (map_dir / MAP_PAGE).read_text()
    assert set(_figures(html)) == {
        "fig-3d",
        "fig-slice",
        "fig-timings",
        "fig-speed",
        "fig-imu",
        "fig-degeneracy",
    }


def test_the_page_is_self_contained(map_dir: Path) -> None:
    html = (map_dir / MAP_PAGE).read_text()
    assert "plotly.js v" in html  # the library is inlined, not fetched
    rest = _outside_plotly(html)
    assert not re.search(r"<(script|link|img|iframe)[^>]+(src|href)=", rest)
    assert "http://" not in rest and "https://" not in rest
    assert "MathJax" not in rest


def test_every_figure_is_valid_plotly_with_titled_axes(map_dir: Path) -> None:
    figs = _figures((map_dir / MAP_PAGE).read_text())
    for fid, fig in figs.items():
        _validate(fig)
        lay = fig["layout"]
        assert lay["title"]["text"], fid
        axes = [v for k, v in lay.items() if re.fullmatch(r"[xy]axis\d*", k)]
        axes += [lay["scene"][a] for a in ("xaxis", "yaxis", "zaxis")] if "scene" in lay else []
        assert axes and all(a["title"]["text"] for a in axes), fid
        units = [a["title"]["text"] for a in axes]
        assert all(
            "[" in u or u in ("stage", "gyroscope axis", "accelerometer axis") for u in units
        ), units


def test_the_3d_view_decimates_and_switches_colourings(map_dir: Path) -> None:
    fig = _figures((map_dir / MAP_PAGE).read_text())["fig-3d"]
    cloud, path = fig["data"][0], fig["data"][1]
    rep = json.loads((map_dir / "report.json").read_text())
    assert cloud["name"].startswith(f"map points ({rep['map_points']:,} of")  # small: all
    assert cloud["marker"]["colorbar"]["title"]["text"] == "point height z [m]"
    menus = fig["layout"]["updatemenus"]
    labels = [[b["label"] for b in m["buttons"]] for m in menus]
    assert labels == [["cloud: height", "cloud: intensity"], ["path: time", "path: speed"]]
    assert path["line"]["colorbar"]["title"]["text"] == "time [s]"
    speed = menus[1]["buttons"][1]["args"][0]
    assert speed["line.colorbar.title.text"] == "speed [m/s]"
    assert 0.0 < speed["line.cmax"] < 3.0  # a gentle flight's peak speed, m/s


def test_the_slice_slider_starts_at_the_shared_default_height(
    map_dir: Path, tmp_path: Path
) -> None:
    grid = read_bt(map_dir / "occupancy.bt")
    fig = _figures((map_dir / MAP_PAGE).read_text())["fig-slice"]
    slider = fig["layout"]["sliders"][0]
    heights, first = slice_heights(grid)
    assert slider["active"] == first and len(slider["steps"]) == len(heights) <= 15
    assert float(slider["steps"][first]["label"]) == pytest.approx(default_height(grid), abs=0.006)
    visible = [t["visible"] for t in fig["data"] if t["type"] == "heatmap"]
    assert visible.count(True) == 1 and visible.index(True) == first
    # export --to x.png and the page slice at the same height
    res = export_map(map_dir, tmp_path / "s.png")
    assert res.slice is not None and res.slice.height == pytest.approx(default_height(grid))
    ticks = fig["data"][0]["colorbar"]["ticktext"]
    assert ticks == ["unknown (no ray)", "free", "occupied"]


def test_reduced_slices_keep_thin_walls() -> None:
    pix = np.full((1000, 800), 254, np.uint8)  # free, a one-pixel wall, an unknown corner
    pix[:, 401] = 0
    pix[:100, :100] = 205
    codes, f = reduced_codes(pix, 400)
    assert f == 3 and codes.shape == (334, 267)
    assert (codes == 2).any(axis=0).sum() == 1  # the wall survives, one block wide
    assert codes[-1, 0] == 0 and codes[0, 0] == 1  # row 0 is the lowest y now


# ------------------------------------------------------------------------ an older folder


def test_a_folder_of_an_earlier_version_gets_a_page(map_dir: Path, tmp_path: Path) -> None:
    old = tmp_path / "old"
    shutil.copytree(map_dir, old)
    for name in (SCANS_CSV, MAP_PAGE, "config.toml", "occupancy.bt"):
        (old / name).unlink()
    rep = json.loads((old / "report.json").read_text())
    for key in ("stretches", "carried_scans"):  # an earlier release had no stretches
        rep["degeneracy"].pop(key, None)
    rep.pop("loop_closure", None)  # nor loop closure
    (old / "report.json").write_text(json.dumps(rep))
    assert run(["report", str(old)]) == 0
    html = (old / MAP_PAGE).read_text()
    assert set(_figures(html)) == {"fig-3d", "fig-timings", "fig-speed", "fig-imu"}
    assert "per-scan degeneracy: " + ABSENT in html
    assert "occupancy grid: " + ABSENT in html
    assert "stretches the IMU carried: " + ABSENT in html
    assert "loop closures: " + ABSENT in html
    assert (
        "Files not in the folder (their sections say so): occupancy.bt, config.toml, scans.csv"
        in html
    )


def test_a_folder_without_report_json_is_one_line_exit_2(
    map_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bare = tmp_path / "bare"
    shutil.copytree(map_dir, bare)
    (bare / "report.json").unlink()
    (bare / MAP_PAGE).unlink()
    assert run(["report", str(bare)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "report.json is missing" in err[0]
    assert not (bare / MAP_PAGE).exists() and not (bare / ".luojia.lock").exists()
    assert run(["report", str(tmp_path / "nowhere")]) == 2
    assert "no such map folder" in capsys.readouterr().err
    assert not (tmp_path / "nowhere").exists()


def test_report_out_refuses_to_overwrite(map_dir: Path, tmp_path: Path) -> None:
    target = tmp_path / "page.html"
    target.write_text("mine")
    assert run(["report", str(map_dir), "--out", str(target)]) == 2
    assert target.read_text() == "mine"
    assert run(["report", str(map_dir), "--out", str(target), "--force"]) == 0
    assert target.read_text().startswith("<!DOCTYPE html>")


def test_stretches_and_loop_closures_render_when_present(map_dir: Path) -> None:
    data = load_map_data(map_dir)
    t0 = float(data.trajectory.stamps[0])
    report = dict(data.report)
    report["degeneracy"] = {
        **report["degeneracy"],
        "stretches": [{"start_s": t0 + 1.0, "end_s": t0 + 2.5, "scans": 15, "axis": [1, 0, 0]}],
    }
    report["loop_closure"] = {"closures": [{"from_scan": 3, "to_scan": 55, "shift_m": 0.04}]}
    sections = {s.id: s for s in map_sections(MapData(**{**data.__dict__, "report": report}))}
    deg = sections["degeneracy"]
    assert 'id="stretches-table"' in deg.body and ABSENT not in deg.body
    shapes = deg.figures[0].spec["layout"]["shapes"]
    assert [(s["x0"], s["x1"]) for s in shapes] == [pytest.approx((1.0, 2.5))]
    loops = sections["loops"].body
    assert 'id="loops-table-closures"' in loops and "55" in loops and ABSENT not in loops


def test_a_ten_minute_flights_page_stays_under_30_mb(map_dir: Path) -> None:
    """The worst case: a cloud far over the cap, 6000 scans, a 60 × 60 × 12 m grid."""
    rng = np.random.default_rng(0)
    n = 3_000_000  # walls and floors of a 60 m site at ~5 cm spacing
    xy = rng.uniform(0, 60, (n, 2))
    z = np.where(rng.random(n) < 0.5, 0.0, rng.uniform(0, 12, n))
    pts = np.column_stack([xy, z])
    data = load_map_data(map_dir)
    states = rng.choice(np.array([UNKNOWN, FREE, OCCUPIED], np.int8), (600, 600, 120))
    grid = DenseGrid(np.zeros(3), 0.1, states)
    scans = data.scans
    assert scans is not None
    long = scans.of_table(np.tile(scans.table(), (100, 1)))
    html = map_page_html(
        MapData(
            report=data.report,
            trajectory=data.trajectory,
            points=pts,
            intensity=rng.uniform(0, 255, n).astype(np.float32),
            grid=grid,
            config_toml=data.config_toml,
            scans=long,
        )
    )
    size_mb = len(html.encode()) / 1e6
    assert 8 < size_mb < 30, size_mb
    shown = _figures(html)["fig-3d"]["data"][0]["name"]
    kept = int(shown.split("(")[1].split(" of")[0].replace(",", ""))
    assert MAX_CLOUD_POINTS / 4 < kept <= MAX_CLOUD_POINTS


def test_thin_cloud_keeps_one_point_per_voxel_under_the_cap() -> None:
    rng = np.random.default_rng(1)
    pts = rng.uniform(0, 10, (200_000, 3))
    keep, voxel = thin_cloud(pts, 20_000)
    assert 2_000 < len(keep) <= 20_000 and voxel > 0
    keys = np.floor((pts[keep] - pts.min(axis=0)) / voxel).astype(np.int64)
    assert len(np.unique(keys, axis=0)) == len(keep)
    assert np.ptp(pts[keep], axis=0).min() > 9.0  # the extent survives
    small, v0 = thin_cloud(pts[:100], 20_000)
    assert v0 == 0.0 and np.array_equal(small, np.arange(100))


# ----------------------------------------------------------------------- the slice rule


def test_default_height_is_the_layer_the_most_rays_crossed() -> None:
    states = np.full((10, 10, 8), UNKNOWN, np.int8)
    states[:, :, 0] = OCCUPIED  # the ground: the old mid-occupied rule slices mid-way up
    states[:, :, 7] = OCCUPIED
    states[:, :, 5] = FREE
    states[:3, :3, 2] = FREE
    grid = DenseGrid(np.array([0.0, 0.0, -1.0]), 0.5, states)
    assert default_height(grid) == pytest.approx(-1.0 + 5.5 * 0.5)
    grid.states[grid.states == FREE] = UNKNOWN  # a bare cloud: no rays, mid occupied extent
    assert default_height(grid) == pytest.approx(-1.0 + 4.0 * 0.5)


@pytest.mark.skipif(not (REAL / "luminar_highway.bag").exists(), reason="no shared real data")
def test_the_default_slice_of_an_outdoor_recording_shows_more_than_ground(tmp_path: Path) -> None:
    """The Luminar highway drive: the old rule sliced 0.45 m above the ground rings."""
    from luojia_map.config import MapConfig
    from luojia_map.pipeline import run_mapping

    out = tmp_path / "hw"
    run_mapping(REAL / "luminar_highway.bag", out, MapConfig())
    grid = read_bt(out / "occupancy.bt")
    k = int((default_height(grid) - grid.origin[2]) / grid.resolution)
    layer = grid.states[:, :, k]
    old = np.flatnonzero(grid.occupied.any(axis=(0, 1)))
    k_old = (old[0] + old[-1] + 1) // 2
    # far more of the road the rays crossed is shown (free), and obstacles are cut
    assert (layer == FREE).sum() > 2.5 * (grid.states[:, :, k_old] == FREE).sum()
    assert (layer == OCCUPIED).sum() > 100


# ------------------------------------------------------------------- plan and suite pages


def test_plan_pages_are_written_with_valid_figures(map_dir: Path, tmp_path: Path) -> None:
    out = tmp_path / "plan"
    args = ["plan", "--map", str(map_dir), "--start", "-3,-1.5,0", "--goal", "0.5,1.0,0.5"]
    assert run([*args, "--out", str(out)]) == 0
    figs = _figures((out / "plan.html").read_text())
    assert list(figs) == ["fig-plan-3d", "fig-plan-dynamics"]
    for fig in figs.values():
        _validate(fig)
    limits = [t for t in figs["fig-plan-dynamics"]["data"] if "limit" in t["name"]]
    assert [t["y"][0] for t in limits] == [2.0, 3.0]  # the CLI's default limits
    pairs = tmp_path / "pairs"
    assert run(["plan", "--map", str(map_dir), "--pairs", "6", "--out", str(pairs)]) == 0
    html = (pairs / "plan.html").read_text()
    figs = _figures(html)
    assert list(figs) == ["fig-pairs-histograms", "fig-pairs-3d"]
    for fig in figs.values():
        _validate(fig)
    summary = json.loads((pairs / "pairs.json").read_text())
    rows = html.count("<tr>", html.index('id="pairs-table"'))
    assert rows == summary["done"] + 1  # the header and one row per query


def test_suite_page_has_the_tables_side_by_side_and_evo_plots(tmp_path: Path) -> None:
    from luojia_map.report.eval_page import suite_page_html

    results, tables, views = scored_suite()
    html = suite_page_html(results, tables, views)
    figs = _figures(html)
    per_seq = ["fig-traj-{}", "fig-ape-{}", "fig-apemap-{}", "fig-rpe-{}"]
    assert list(figs) == ["fig-eval-summary"] + [f.format(i) for i in (0, 1) for f in per_seq]
    for fig in figs.values():
        _validate(fig)
    head = html[html.index('id="accuracy-table"') :]
    assert "<th>luojia</th><th>kiss-icp</th>" in head[: head.index("</thead>")]
    assert 'class="best"' in head and "failed" in head
    ape = figs["fig-ape-0"]["data"]
    rmse = [t for t in ape if "RMSE" in t["name"]]
    assert [t["y"][0] for t in rmse] == [
        pytest.approx(c.scores.ate_rmse_m) for c in results.cells[:2]
    ]
    assert "RuntimeError: diverged" in html
