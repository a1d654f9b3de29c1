"""``luojia map`` and ``luojia info`` as a new user runs them (issue 16, items 5, 7 and 9).

A map folder is told from a recording; the default output goes in the working folder (so a
read-only data drive is no obstacle); report.json says which luojia made it, when and how,
and its figures mean what they say on a short recording.
"""

from __future__ import annotations

import json
import math
import shlex
from pathlib import Path

import pytest
from conftest import SimBags

from support.cli import error_line, luojia, read_only, tree

NO_OVERVIEW = "[output]\noverview = false\n"


# ------------------------------------------------------------ item 5: a map folder is one


def test_info_on_a_map_folder_summarises_it(lab_map: Path, tmp_path: Path) -> None:
    proc = luojia(["info", str(lab_map)], cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    out = proc.stdout
    assert "a luojia map folder: 80 scans, 8.000 s" in out and "ply-folder" not in out
    assert "free space (plan start/goal inside): x " in out
    files = next(line for line in out.splitlines() if line.startswith("files: "))
    listed = files.removeprefix("files: ").split(", ")
    assert {"trajectory.tum", "odometry.tum", "map.ply", "occupancy.bt"} <= set(listed) and {
        "report.json",
        "report.html",
    } <= set(listed), files
    assert f"--map {lab_map} --start first-pose --goal last-pose" in out
    doc = json.loads(luojia(["info", str(lab_map), "--json"], cwd=tmp_path).stdout)
    assert doc["container"] == "luojia-map-folder" and doc["scans"] == 80
    assert doc["poses"] == 80 and doc["first_pose"] == pytest.approx([0, 0, 0], abs=1e-6)
    lo, hi = doc["free_space"]["min"], doc["free_space"]["max"]
    elo, ehi = doc["extent"]["min"], doc["extent"]["max"]
    # the free cells lie inside the known ones, and the lab (6.28 × 4.74 m) fits its box
    assert all(a <= b for a, b in zip(elo, lo, strict=True))
    assert all(a <= b for a, b in zip(hi, ehi, strict=True))
    assert 5.5 < ehi[0] - elo[0] < 7.5 and 4.0 < ehi[1] - elo[1] < 5.5


def test_map_refuses_a_map_folder_in_one_line(lab_map: Path, tmp_path: Path) -> None:
    proc = luojia(["map", str(lab_map), "--out", "again"], cwd=tmp_path)
    assert proc.returncode == 2
    line = error_line(proc)
    assert "a luojia map folder" in line and "not a recording" in line, line
    assert tree(tmp_path) == set()


# -------------------------------------------------- item 9: outputs in the working folder


def test_map_writes_into_the_working_folder_not_beside_a_read_only_recording(
    sim_bags: SimBags, tmp_path: Path
) -> None:
    data = tmp_path / "drive"
    data.mkdir()
    (data / "flight.bag").write_bytes(sim_bags("lab", 3.0).read_bytes())
    (tmp_path / "c.toml").write_text(NO_OVERVIEW)
    work = tmp_path / "work"
    work.mkdir()
    with read_only(data) as prefix:
        proc = luojia(
            ["map", str(data / "flight.bag"), "--config", "../c.toml"], cwd=work, prefix=prefix
        )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip().endswith("-> flight.luojia")
    assert (work / "flight.luojia" / "report.json").is_file()
    assert tree(data) == {"flight.bag"}


def test_the_survey_is_asked_for_with_survey(sim_bags: SimBags, tmp_path: Path) -> None:
    """survey.ply and the cleaning only with --survey (its memory grows with the site)."""
    bag = sim_bags("lab", 3.0)
    (tmp_path / "c.toml").write_text(NO_OVERVIEW)
    for extra, out in (([], "plain"), (["--survey"], "surveyed")):
        argv = ["map", str(bag), "--config", "c.toml", "--out", out, *extra]
        proc = luojia(argv, cwd=tmp_path)
        assert proc.returncode == 0, proc.stderr
    plain = json.loads((tmp_path / "plain" / "report.json").read_text())
    surveyed = json.loads((tmp_path / "surveyed" / "report.json").read_text())
    assert "cleaning" not in plain and not (tmp_path / "plain" / "survey.ply").exists()
    assert surveyed["cleaning"]["survey_points"] > 1000
    assert (tmp_path / "surveyed" / "survey.ply").stat().st_size > 20 * 1000
    assert [p.name for p in (tmp_path / "surveyed").iterdir() if p.name.startswith(".")] == []


# ------------------------------------------------------------ item 7: report.json honest


@pytest.fixture(scope="module")
def one_second_report(sim_bags: SimBags, tmp_path_factory: pytest.TempPathFactory) -> dict:
    """report.json of a 1 s recording (shorter than the 2 s rest window)."""
    work = tmp_path_factory.mktemp("one-second")
    (work / "c.toml").write_text(NO_OVERVIEW)
    bag = sim_bags("lab", 1.0)
    proc = luojia(["map", str(bag), "--out", "m", "--config", "c.toml"], cwd=work)
    assert proc.returncode == 0, proc.stderr
    return {"argv": ["luojia", "map", str(bag), "--out", "m", "--config", "c.toml"]} | json.loads(
        (work / "m" / "report.json").read_text()
    )


def test_the_rest_window_is_no_longer_than_the_recording(one_second_report: dict) -> None:
    rep = one_second_report
    assert rep["duration_s"] < 1.05
    assert 0 < rep["init"]["window_s"] <= rep["duration_s"]


def test_the_report_says_which_luojia_made_it_when_and_how(one_second_report: dict) -> None:
    import datetime

    from luojia_map import __version__

    rep = one_second_report
    assert rep["luojia_version"] == __version__
    assert rep["command_line"] == rep["argv"], shlex.join(rep["command_line"])
    started = datetime.datetime.fromisoformat(rep["started_utc"])
    age = datetime.datetime.now(datetime.timezone.utc) - started
    assert datetime.timedelta(0) <= age < datetime.timedelta(hours=1)


def test_counts_list_every_counter(one_second_report: dict) -> None:
    from luojia_map.map_report import COUNT_KEYS

    counts = one_second_report["counts"]
    assert set(COUNT_KEYS) <= set(counts)
    assert counts["state_jumps"] == 0 and counts["imu_out_of_range"] == 0
    assert all(isinstance(v, int) and v >= 0 for v in counts.values())


def test_the_grid_share_of_mapping_is_a_share(lab_map: Path, one_second_report: dict) -> None:
    for rep in (json.loads((lab_map / "report.json").read_text()), one_second_report):
        ex = rep["exploration"]
        share = ex["occupancy_share_of_mapping"]
        assert 0 <= share <= 1
        assert share == pytest.approx(min(ex["occupancy_time_s"] / rep["wall_s"], 1.0))
        assert math.isfinite(ex["occupancy_added_share"])


# --------------------------------------------------- --imu-units on map, as on info


def test_map_takes_imu_units(sim_bags: SimBags, tmp_path: Path) -> None:
    (tmp_path / "c.toml").write_text(NO_OVERVIEW)
    bag = sim_bags("lab", 3.0)
    for units, expect in (("g", "g"), ("mps2", "mps2")):
        proc = luojia(
            ["map", str(bag), "--out", units, "--imu-units", units, "--config", "c.toml"],
            cwd=tmp_path,
        )
        assert proc.returncode == 0, proc.stderr
        rep = json.loads((tmp_path / units / "report.json").read_text())
        assert rep["init"]["imu_units"] == expect
    # the simulator writes g: read as m/s², rest reads 1 m/s² and the filter says so
    rep = json.loads((tmp_path / "mps2" / "report.json").read_text())
    assert rep["init"]["gravity_magnitude_measured"] == pytest.approx(1.0, abs=0.05)
