"""The console script's failures as a user meets them: one line, exit code 2 or 3, nothing left.

Issue 16, items 2-4 and the error texts of item 6: every run here is the installed ``luojia``
in a subprocess, its output read from pipes (as a script or CI sees it) or from a terminal
(:class:`~support.cli.CliRun`, where rich draws live bars).
"""

from __future__ import annotations

from pathlib import Path

import pytest
from conftest import SimBags

from support.cli import CliRun, error_line, luojia, read_only, tree


@pytest.fixture(scope="module")
def lab_bag8(sim_bags: SimBags) -> Path:
    return sim_bags("lab", 8.0)


# ------------------------------------------------------------- item 2: no internal error


@pytest.mark.parametrize(
    "args",
    [
        ["export", "{map}", "--to", "{ro}/x.las"],
        ["export", "{map}", "--to", "{ro}/x.pcd"],
        ["export", "{map}", "--to", "{ro}/x.png"],
        ["export", "{map}", "--to", "{ro}/x.pgm"],
        ["export", "{map}", "--to", "{ro}/x.bt"],
        ["grid", "{map}", "--out", "{ro}/g.bt"],
        ["report", "{map}", "--out", "{ro}/r.html"],
        ["map", "{bag}", "--out", "{ro}/m", "--max-scans", "5"],
        [
            "plan",
            "--map",
            "{map}",
            "--start",
            "first-pose",
            "--goal",
            "last-pose",
            "--out",
            "{ro}/p",
        ],
        ["simulate", "lab", "--out", "{ro}/s.bag", "--duration", "0.5"],
    ],
    ids=lambda a: " ".join(a[:1] + [x for x in a if x.startswith("{ro}")]),
)
def test_a_read_only_folder_is_a_one_line_error(
    args: list[str], lab_map: Path, lab_bag8: Path, tmp_path: Path
) -> None:
    ro = tmp_path / "ro"
    ro.mkdir()
    argv = [a.format(map=lab_map, bag=lab_bag8, ro=ro) for a in args]
    with read_only(ro) as prefix:
        proc = luojia(argv, cwd=tmp_path, prefix=prefix)
    assert proc.returncode == 2, proc.stderr
    line = error_line(proc)
    assert str(ro) in line and ("Read-only" in line or "ermission denied" in line), line
    assert tree(ro) == set()


def test_a_non_finite_height_is_refused_naming_the_option(lab_map: Path, tmp_path: Path) -> None:
    for value in ("nan", "inf", "-inf"):
        proc = luojia(["export", str(lab_map), "--to", "h.png", "--height", value], cwd=tmp_path)
        assert proc.returncode == 2
        assert "'--height'" in error_line(proc) and value in error_line(proc)
    assert tree(tmp_path) == set()


def test_a_recording_given_as_a_manifest_is_a_one_line_error(
    lab_bag8: Path, tmp_path: Path
) -> None:
    proc = luojia(["eval", str(lab_bag8)], cwd=tmp_path)
    assert proc.returncode == 2
    line = error_line(proc)
    assert "not a suite manifest" in line and "luojia evaluate" in line, line
    assert tree(tmp_path) == set()


# ------------------------------------------------------- item 3: nothing left on failure


def test_a_missing_recording_makes_no_folder(tmp_path: Path) -> None:
    proc = luojia(["map", "nope.bag"], cwd=tmp_path)
    assert proc.returncode == 2 and "no such file" in error_line(proc)
    assert tree(tmp_path) == set()  # no nope.luojia/


def test_a_wrong_topic_makes_no_folder(lab_bag8: Path, tmp_path: Path) -> None:
    proc = luojia(["map", str(lab_bag8), "--lidar-topic", "/nope", "--out", "mx"], cwd=tmp_path)
    assert proc.returncode == 2 and "no LiDAR topic '/nope'" in error_line(proc)
    assert tree(tmp_path) == set()


def test_a_recording_that_fails_after_opening_leaves_no_folder(tmp_path: Path) -> None:
    """Opening succeeds (a bag header) but no scan can be read: the folder made is removed."""
    bad = tmp_path / "in" / "garbage.bag"
    bad.parent.mkdir()
    bad.write_bytes(b"#ROSBAG V2.0\n" + bytes(range(256)) * 400)
    work = tmp_path / "work"
    work.mkdir()
    proc = luojia(["map", str(bad), "--out", "deep/er/m"], cwd=work)
    assert proc.returncode == 2, proc.stderr
    error_line(proc)
    assert tree(work) == set()  # neither m/ nor the parents made for it


@pytest.mark.parametrize(
    "ends",
    [
        ["--start", "0.2,0.1,-0.45", "--goal", "last-pose"],  # in unknown space (under the floor)
        ["--start", "first-pose", "--goal", "40,0,1"],  # outside the map
    ],
)
def test_a_plan_with_no_answer_leaves_no_folder(
    ends: list[str], lab_map: Path, tmp_path: Path
) -> None:
    proc = luojia(["plan", "--map", str(lab_map), *ends, "--out", "p"], cwd=tmp_path)
    assert proc.returncode == 3, proc.stderr
    error_line(proc)
    assert tree(tmp_path) == set()


# --------------------------------------------------- item 4: one line, no progress bar


def test_map_and_simulate_errors_come_without_a_progress_bar(tmp_path: Path) -> None:
    for args in (["map", "nope.bag"], ["simulate", "lab", "--out", "x.txt"]):
        proc = luojia(args, cwd=tmp_path)  # pipes: rich printed the bar's last state at stop
        assert proc.returncode == 2 and "━" not in proc.stderr, proc.stderr
        error_line(proc)
        with CliRun(args, cwd=tmp_path) as run:  # a terminal: rich drew the bar live
            assert run.finish(timeout=60) == 2
        assert "━" not in run.stderr and "0/?" not in run.stderr, run.stderr
        assert len(run.messages()) == 1 and run.messages()[0].startswith("error:")


@pytest.mark.parametrize(
    ("args", "expected"),
    [
        (["map"], "Missing argument 'INPUT'. (see 'luojia map -h')"),
        (["map", "x.bag", "--force", "true"], "unexpected extra argument(s) (true)"),
        (["plan", "--map", "m", "--max-vel", "-1"], "'--max-vel': must be in [0.01, 100]"),
        (
            ["plan", "--map", "m", "--max-acc", "nan"],
            "'--max-acc': must be in [0.01, 100], got nan",
        ),
        (["nope"], "No such command 'nope'. (see 'luojia -h')"),
        (["simulate", "moon", "--out", "m.bag"], "'moon' is not one of 'lab', 'corridor', 'cave'"),
        (["map", "x.bag", "--max-scans", "0"], "'--max-scans'"),
        (["evaluate", "a", "b", "--align", "affine"], "'--align'"),
    ],
)
def test_usage_errors_are_one_line_naming_the_option(
    args: list[str], expected: str, tmp_path: Path
) -> None:
    proc = luojia(args, cwd=tmp_path)
    assert proc.returncode == 2
    line = error_line(proc)
    assert expected in line and "Value error" not in line, line
    assert tree(tmp_path) == set()


@pytest.mark.parametrize(
    ("args", "expected"),
    [
        (["mine", "--laps", "1", "--duration", "60"], "--laps sets the duration"),
        (["lab", "--laps", "1"], "--laps is a mine flight's measure, not the lab's"),
        (["mine", "--laps", "1e6"], "more than the 3600 s one run simulates"),
        (["mine", "--laps", "nan"], "'--laps': must be a finite number > 0, got nan"),
        (["mine", "--laps", "0"], "'--laps': must be a finite number > 0"),
    ],
)
def test_simulate_laps_refuses_what_it_cannot_fly(
    args: list[str], expected: str, tmp_path: Path
) -> None:
    proc = luojia(["simulate", *args, "--out", "m.bag"], cwd=tmp_path)
    assert proc.returncode == 2
    assert expected in error_line(proc)
    assert tree(tmp_path) == set()


# ---------------------------------------------- item 6: conflicts refused, grammar right


@pytest.mark.parametrize(
    ("args", "expected"),
    [
        (["--to", "x.las", "--format", "pcd"], "--format pcd contradicts --to x.las"),
        (["--to", "x.laz", "--ascii"], "--ascii is for PLY only; x.laz is written as LAZ"),
        (["--to", "x.png", "--ascii"], "--ascii is for PLY only"),
    ],
)
def test_export_refuses_conflicting_options(
    args: list[str], expected: str, lab_map: Path, tmp_path: Path
) -> None:
    proc = luojia(["export", str(lab_map), *args], cwd=tmp_path)
    assert proc.returncode == 2 and expected in error_line(proc)
    assert tree(tmp_path) == set()  # no PCD bytes in a .las file


def test_export_format_names_a_suffixless_file(lab_map: Path, tmp_path: Path) -> None:
    proc = luojia(["export", str(lab_map), "--to", "cloud", "--format", "pcd"], cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "cloud").read_bytes().startswith(b"# .PCD")


def test_a_cut_bag_says_1_complete_message(lab_bag8: Path, tmp_path: Path) -> None:
    cut = tmp_path / "cut.bag"
    cut.write_bytes(lab_bag8.read_bytes()[:21_000])  # inside the first chunk: 1 IMU sample
    proc = luojia(["info", "cut.bag"], cwd=tmp_path)
    assert proc.returncode == 2
    line = error_line(proc)
    assert "read the 1 complete message before the cut" in line, line


def test_a_manifest_without_sequences_names_the_table(tmp_path: Path) -> None:
    (tmp_path / "s.toml").write_text('[suite]\nname = "empty"\n')
    proc = luojia(["eval", "s.toml"], cwd=tmp_path)
    assert proc.returncode == 2
    assert "[[sequence]]" in error_line(proc) and "no []" not in proc.stderr


def test_a_path_too_long_for_the_file_system_is_one_line(tmp_path: Path) -> None:
    """ENAMETOOLONG from the user's path, found by the option fuzz: exit 2, not a bug."""
    long = "a" * 300
    for argv in (
        ["grid", long, "--out", "g.bt"],
        ["info", long],
        ["map", long],
        ["export", long, "--to", "x.ply"],
        ["plan", "--map", long, "--start", "0,0,0", "--goal", "1,1,1"],
    ):
        proc = luojia(argv, cwd=tmp_path)
        assert proc.returncode == 2, (argv, proc.stderr)
        line = error_line(proc)
        assert "File name too long" in line, line
        assert tree(tmp_path) == set(), argv


def test_a_coordinate_no_map_can_hold_is_refused_naming_the_option(
    sim_bags: SimBags, tmp_path: Path
) -> None:
    """--start 1e308,0,0 is finite but overflows the grid's arithmetic (the option fuzz)."""
    cloud = tmp_path / "m.ply"
    proc = luojia(
        ["map", str(sim_bags("lab", 3.0)), "--out", "m", "--no-loop-closure"], cwd=tmp_path
    )
    assert proc.returncode == 0, proc.stderr
    (tmp_path / "m" / "map.ply").rename(cloud)
    before = tree(tmp_path)
    proc = luojia(
        ["plan", "--map", str(cloud), "--start", "1e308,0,0", "--goal", "1,1,1", "--out", "p"],
        cwd=tmp_path,
    )
    assert proc.returncode == 2
    line = error_line(proc)
    assert line.startswith("error: --start must be X,Y,Z") and "1e308" in line, line
    assert tree(tmp_path) == before
