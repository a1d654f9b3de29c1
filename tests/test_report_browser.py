"""Every page type opened from disk in a real headless Chromium: no request leaves the file,
the console stays clean, every figure draws, and the 3-D view shows the map.

``LUOJIA_UPDATE_DOCS=1`` also saves each page's screenshot into ``docs/`` (the README's).
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from browser import Browser, available, local_only
from report_fixtures import mapped_flight, scored_suite

from luojia_cli.main import run
from luojia_map.outputs import write_text_atomic
from luojia_map.report import MAP_PAGE, load_map_data, map_sections
from luojia_map.report.map_page import figure_ids

pytestmark = pytest.mark.browser
DOCS = Path(__file__).resolve().parents[1] / "docs"


@pytest.fixture(scope="module")
def chromium() -> Iterator[Browser]:
    if not available():
        if os.environ.get("CI"):
            pytest.fail("chromium is missing: `make setup` installs it")
        pytest.skip("chromium is not installed (make setup installs it)")
    b = Browser()
    try:
        yield b
    finally:
        b.close()


@pytest.fixture(scope="module")
def pages(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """One page of each type: a map, a plan, a --pairs run, a suite."""
    from luojia_map.report.eval_page import suite_page_html

    root = tmp_path_factory.mktemp("pages")
    map_dir = mapped_flight(root)
    plan, pairs = root / "plan", root / "pairs"
    args = ["plan", "--map", str(map_dir), "--start", "-3,-1.5,0", "--goal", "0.5,1.0,0.5"]
    assert run([*args, "--out", str(plan)]) == 0
    assert run(["plan", "--map", str(map_dir), "--pairs", "8", "--out", str(pairs)]) == 0
    results, tables, views = scored_suite()
    suite = write_text_atomic(
        root / "eval" / "report.html", suite_page_html(results, tables, views)
    )
    return {
        "map": map_dir / MAP_PAGE,
        "plan": plan / "plan.html",
        "pairs": pairs / "plan.html",
        "eval": suite,
    }


EXPECTED = {
    "plan": ["fig-plan-3d", "fig-plan-dynamics"],
    "pairs": ["fig-pairs-histograms", "fig-pairs-3d"],
    "eval": ["fig-eval-summary"]
    + [f"fig-{k}-{i}" for i in (0, 1) for k in ("traj", "ape", "apemap", "rpe")],
}
#: The figure whose screenshot must show the data, per page type (3-D where there is one).
SHOWN = {"map": "fig-3d", "plan": "fig-plan-3d", "pairs": "fig-pairs-3d", "eval": "fig-traj-0"}


def _open(chromium: Browser, page: Path) -> list[str]:
    """Open the page, wait for every figure, and return the ids of the drawn figures."""
    chromium.open(page)
    chromium.pump(0.5)  # late requests or console errors
    drawn = chromium.eval(
        "Array.from(document.querySelectorAll('div[data-figure][data-drawn]')).map(d => d.id)"
    )
    return list(drawn)


def _coloured(pixels: np.ndarray) -> np.ndarray:
    """Pixels of a saturated colour: data (viridis points, coloured lines), not axes or text."""
    rgb = pixels.astype(int)
    return (rgb.max(axis=2) - rgb.min(axis=2)) > 60


@pytest.mark.parametrize("kind", ["map", "plan", "pairs", "eval"])
def test_page_draws_offline_without_errors(
    chromium: Browser, pages: dict[str, Path], kind: str
) -> None:
    drawn = _open(chromium, pages[kind])
    assert chromium.log.requests, "no request seen at all: the log is not recording"
    assert local_only(chromium.log.requests) == []
    assert chromium.log.errors == []
    expected = EXPECTED.get(kind) or figure_ids(map_sections(load_map_data(pages[kind].parent)))
    assert drawn == expected
    count = chromium.eval("document.querySelectorAll('div[data-figure]').length")
    assert count == len(expected)
    pixels, png = chromium.screenshot(SHOWN[kind])
    h, w, _ = pixels.shape
    assert h > 300 and w > 600
    assert len(np.unique(pixels.reshape(-1, 3), axis=0)) > 50  # not one colour
    # data pixels spread over the plot, not a corner: the map (or trajectory) is drawn
    ys, xs = np.nonzero(_coloured(pixels))
    assert len(xs) > 2000, len(xs)
    assert np.ptp(xs) > 0.3 * w and np.ptp(ys) > 0.3 * h
    if os.environ.get("LUOJIA_UPDATE_DOCS"):
        DOCS.mkdir(exist_ok=True)
        (DOCS / f"report-{kind}.png").write_bytes(png)


def test_the_3d_view_switches_colourings_in_the_browser(
    chromium: Browser, pages: dict[str, Path]
) -> None:
    """The menus' restyle (typed arrays in the button args) recolours the cloud and path."""
    _open(chromium, pages["map"])
    script = """(function () {
      var gd = document.getElementById('fig-3d');
      var menus = gd.layout.updatemenus;
      var out = [];
      [[0, 1], [1, 1]].forEach(function (mb) {
        var args = menus[mb[0]].buttons[mb[1]].args;
        Plotly.restyle(gd, args[0], args[1]);
      });
      var cloud = gd._fullData[0], path = gd._fullData[1];
      return [cloud.marker.colorbar.title.text, path.line.colorbar.title.text,
              cloud.marker.color.length, path.line.color.length, cloud.x.length];
    })()"""
    cloud_title, path_title, n_cloud, n_path, n_points = chromium.eval(script)
    assert (cloud_title, path_title) == ("intensity", "speed [m/s]")
    assert n_cloud == n_points and n_path > 10
    chromium.pump(0.3)
    assert chromium.log.errors == []
    # the slice slider shows one slice at a time
    visible = chromium.eval(
        "(function(){var gd=document.getElementById('fig-slice');"
        "var st=gd.layout.sliders[0].steps[0];Plotly.restyle(gd, st.args[0]);"
        "return gd._fullData.filter(t=>t.type==='heatmap').map(t=>t.visible===true);})()"
    )
    assert visible[0] and sum(visible) == 1
