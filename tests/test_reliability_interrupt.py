"""SIGINT / SIGTERM in the middle of real ``luojia`` runs keeps what was done, readable.

Each test starts the installed console script, waits until its progress bar shows real work
(stderr is a pseudo-terminal, so rich draws it), signals, and then checks the folder with
real readers: one pose per reported scan, a PLY open3d opens with the reported point count,
results that parse, and no temporary or lock file under any name.
"""

from __future__ import annotations

import json
import os
import signal
import time
from pathlib import Path

import numpy as np
import pytest

from luojia_cli.main import run as cli_run
from luojia_map.geometry import umeyama

from support.cli import CliRun
from support.map_folder import check_map_folder, leftovers, read_tum_strict

LAB_SCANS = 250  # a 25 s lab flight at 10 Hz


def _stop(run: CliRun, how: str) -> int:
    """Signal a running ``luojia`` and wait for its exit code.

    "ctrl-c": SIGINT to the process group, as a terminal sends it; "sigterm": kill PID.
    """
    if how == "ctrl-c":
        run.interrupt_group(signal.SIGINT)
    else:
        run.send(signal.SIGTERM)
    return run.finish(timeout=120)


def _single_error(run: CliRun, code: int, says: str) -> str:
    """The run exited 130 with exactly one ``error:`` line, and that line contains ``says``."""
    assert code == 130, run.stderr[-2000:]
    msgs = [m for m in run.messages() if m.startswith("error:")]
    assert len(msgs) == 1 and says in msgs[0], run.messages()
    return msgs[0]


def _ate_vs_gt(tum: np.ndarray, gt_path: Path) -> float:
    """RMSE after SE(3) alignment; the stamps must be GT stamps (scan ends) exactly."""
    gt = np.loadtxt(gt_path, ndmin=2)
    idx = np.searchsorted(gt[:, 0], tum[:, 0] - 1e-7)
    assert np.allclose(gt[idx, 0], tum[:, 0], atol=1e-6), "poses not at scan-end stamps"
    R, t, _ = umeyama(tum[:, 1:4], gt[idx, 1:4])
    return float(np.sqrt(np.mean(np.sum((tum[:, 1:4] @ R.T + t - gt[idx, 1:4]) ** 2, axis=1))))


@pytest.mark.parametrize(
    "how",
    [
        "ctrl-c",  # SIGINT to the process group, as a terminal sends it
        pytest.param("sigterm", marks=pytest.mark.slow),  # kill PID (LIO's tests cover it too)
    ],
)
def test_map_interrupted_mid_run_keeps_every_reported_scan(
    lab_bag: Path, tmp_path: Path, how: str
) -> None:
    out = tmp_path / "out"
    with CliRun(["map", str(lab_bag), "--out", str(out)]) as run:
        seen = run.wait_progress(40)
        code = _stop(run, how)
    assert code == 130, run.stderr[-2000:]
    msgs = run.messages()
    assert len(msgs) == 1 and msgs[0].startswith("error: interrupted after"), msgs
    rep = check_map_folder(out)
    assert rep["interrupted"] is True
    # Every scan the progress bar had reported as done is in the outputs, and the run did
    # stop early (the signal was not simply ignored until the end).
    assert seen <= rep["scans"] < LAB_SCANS, (seen, rep["scans"])
    assert f"after {rep['scans']} scans" in msgs[0]
    assert rep["map_points"] > 1000
    tum = read_tum_strict(out / "trajectory.tum")
    assert np.allclose(tum[0, 1:4], 0.0)
    # The kept poses are the estimates themselves (same accuracy as an uninterrupted run).
    assert _ate_vs_gt(tum, lab_bag.with_name("lab.gt.tum")) < 0.02
    assert not (out / ".luojia.lock").exists()


@pytest.mark.slow
def test_map_ctrl_c_at_any_moment_leaves_nothing_half_done(lab_bag: Path, tmp_path: Path) -> None:
    """Ctrl-C swept over a run's first seconds: opening, init, the scan loop.

    Timed from the lock file's appearance (the start-up imports before it are the subject
    of test_ctrl_c_during_start_up_exits_130_without_traceback).
    """
    for k, delay in enumerate([0.0, 0.1, 0.25, 0.5, 0.8, 1.2, 2.0]):
        out = tmp_path / f"out{k}"
        with CliRun(["map", str(lab_bag), "--out", str(out)]) as run:
            run.wait_until(lambda o=out: (o / ".luojia.lock").exists(), 60, "the lock")
            time.sleep(delay)
            run.interrupt_group(signal.SIGINT)
            code = run.finish(timeout=120)
        assert code == 130, (delay, run.stderr[-2000:])
        assert "Traceback" not in run.stderr
        if not out.exists() or not list(out.iterdir()):
            continue  # stopped before anything was written
        assert not leftovers(out), (delay, leftovers(out))
        rep = check_map_folder(out)
        assert rep["interrupted"] is True and rep["scans"] < LAB_SCANS, delay


def test_ctrl_c_during_start_up_exits_130_without_traceback(tmp_path: Path) -> None:
    with CliRun(["map", str(tmp_path / "none.bag"), "--out", str(tmp_path / "o")]) as run:
        run.wait_catches(signal.SIGINT)
        run.wait_mapped("_multiarray_umath")  # the CLI runs: its imports of numpy and the rest
        run.interrupt_group(signal.SIGINT)
        code = run.finish(timeout=60)
    assert "Traceback" not in run.stderr, run.stderr[-1500:]
    assert code == 130


def test_map_second_ctrl_c_while_saving_leaves_a_consistent_set(
    lab_bag: Path, tmp_path: Path
) -> None:
    """An impatient user presses Ctrl-C again while the partial outputs are being written."""
    out = tmp_path / "out"
    with CliRun(["map", str(lab_bag), "--out", str(out)]) as run:
        run.wait_progress(30)
        run.interrupt_group(signal.SIGINT)
        # the second press lands once the first output is being written, i.e. while saving
        run.wait_until(
            lambda: any(p.name.startswith(".trajectory") for p in out.iterdir()),
            60,
            "the first output",
        )
        run.interrupt_group(signal.SIGINT)
        code = run.finish(timeout=120)
    assert code == 130, run.stderr[-2000:]
    assert "Traceback" not in run.stderr
    assert not leftovers(out), leftovers(out)  # atomic writes: never a half file
    names = {p.name for p in out.iterdir()}
    assert names & {"trajectory.tum", "map.ply"}
    # What is there is a set a user can trust: the report says it was interrupted and
    # describes the trajectory and map beside it.
    rep = check_map_folder(out)
    assert rep["interrupted"] is True
    assert any(m.startswith("error: interrupted") for m in run.messages()), run.messages()


# ----------------------------------------------------------------------------- eval


def _manifest(root: Path, bag: Path, short_scans: int) -> Path:
    gt = bag.with_name("lab.gt.tum")
    text = f"""[suite]
name = "tiny"
rpe_delta_m = 1.0

[[sequence]]
name = "short"
path = "{bag}"
ground_truth = "{gt}"
max_scans = {short_scans}

[[sequence]]
name = "long"
path = "{bag}"
ground_truth = "{gt}"
"""
    path = root / "tiny.toml"
    path.write_text(text)
    return path


def _procs_mentioning(text: str) -> list[int]:
    """PIDs whose command line contains ``text`` (to find orphaned cell processes)."""
    pids = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit() or int(d.name) == os.getpid():
            continue
        try:
            cmd = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        if text in cmd:
            pids.append(int(d.name))
    return pids


@pytest.mark.parametrize("how", ["ctrl-c", pytest.param("sigterm", marks=pytest.mark.slow)])
def test_eval_interrupted_keeps_finished_cells(lab_bag: Path, tmp_path: Path, how: str) -> None:
    """Real ``luojia`` cells: the short sequence finishes, the long one is cut."""
    manifest = _manifest(tmp_path, lab_bag, short_scans=50)
    out = tmp_path / "eval"
    cell_tmp = tmp_path / "tmp"  # the runner's per-cell work folders go here
    cell_tmp.mkdir()
    args = ["eval", str(manifest), "--methods", "luojia", "--out", str(out), "--no-plots"]
    with CliRun(args, env={"TMPDIR": str(cell_tmp)}) as run:

        def long_cell_running() -> bool:
            res = out / "results.json"
            if not res.exists():
                return False
            return "long × luojia" in run.stderr and run.progress()[0] >= 1

        run.wait_until(long_cell_running, 180, "the short cell done and the long one running")
        # while it runs, a second eval into the same folder is refused (even --resume)
        assert cli_run([*args, "--resume"]) == 2
        code = _stop(run, how)
    _single_error(run, code, "--resume")
    doc = json.loads((out / "results.json").read_text())
    assert [(c["sequence"], c["method"], c["status"]) for c in doc["cells"]] == [
        ("short", "luojia", "ok")
    ]
    cell = doc["cells"][0]
    tum = read_tum_strict(out / cell["trajectory"])
    assert len(tum) == cell["scans"] == cell["estimate_poses"] == 50
    assert 0.0 < cell["ate_rmse_m"] < 0.02
    table = (out / "results.md").read_text()
    assert f"| short | {cell['ate_rmse_m']:.3f} / " in table and "| long | not run |" in table
    assert not leftovers(out), leftovers(out)
    # The killed cell left neither its work folder nor a process computing on.
    time.sleep(1.5)
    assert not list(cell_tmp.iterdir()), list(cell_tmp.iterdir())
    assert not _procs_mentioning(str(cell_tmp)), _procs_mentioning(str(cell_tmp))


def test_eval_runner_killed_leaves_no_orphan_computing(lab_bag: Path, tmp_path: Path) -> None:
    """kill -9 of the runner alone (its cells live in their own sessions)."""
    manifest = _manifest(tmp_path, lab_bag, short_scans=50)
    out = tmp_path / "eval"
    cell_tmp = tmp_path / "tmp"
    cell_tmp.mkdir()
    args = ["eval", str(manifest), "--methods", "luojia", "--out", str(out), "--no-plots"]
    with CliRun(args, env={"TMPDIR": str(cell_tmp)}) as run:
        run.wait_until(
            lambda: bool(_procs_mentioning(str(cell_tmp))), 120, "a cell process running"
        )
        run.send(signal.SIGKILL)
        assert run.finish(timeout=30) == -signal.SIGKILL
    # the cell notices its parent is gone (its watchdog polls every second) and exits
    deadline = time.monotonic() + 10
    while _procs_mentioning(str(cell_tmp)) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not _procs_mentioning(str(cell_tmp))
    # results.json, if the first cell had finished, is whole (it is rewritten atomically)
    if (out / "results.json").exists():
        doc = json.loads((out / "results.json").read_text())
        assert all(c["status"] == "ok" for c in doc["cells"])
    assert [p for p in leftovers(out) if p != ".luojia.lock"] == []


# ----------------------------------------------------------------------------- plan


def _plan_available() -> bool:
    from luojia_cli.app import app
    from luojia_cli.main import _register_commands

    _register_commands()
    names = {c.name for c in app.registered_commands}
    return "plan" in names


@pytest.mark.skipif(not _plan_available(), reason="`luojia plan` is not registered yet")
@pytest.mark.parametrize("how", ["ctrl-c", pytest.param("sigterm", marks=pytest.mark.slow)])
def test_plan_pairs_interrupted_keeps_finished_pairs(
    lab_bag: Path, tmp_path: Path, how: str
) -> None:
    import csv

    import open3d as o3d

    mesh = o3d.io.read_triangle_mesh(str(lab_bag.with_name("lab.scene.ply")))
    cloud_path = tmp_path / "lab_cloud.ply"
    o3d.io.write_point_cloud(str(cloud_path), mesh.sample_points_uniformly(200_000))
    out = tmp_path / "plan"
    requested = 400
    args = ["plan", "--map", str(cloud_path), "--pairs", str(requested), "--out", str(out)]
    with CliRun(args) as run:
        run.wait_progress(3, timeout=300)
        assert cli_run([*args[:4], "5", "--out", str(out), "--force"]) == 2  # folder in use
        seen = run.progress()[0]
        code = _stop(run, how)
    error = _single_error(run, code, "stopped after")
    assert not leftovers(out), leftovers(out)
    with (out / "pairs.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    summary = json.loads((out / "pairs.json").read_text())
    # every pair the bar had counted is in the table, in order, and the run did stop early
    assert seen <= len(rows) < requested, (seen, len(rows))
    assert [int(r["query"]) for r in rows] == list(range(len(rows)))
    assert summary["interrupted"] is True and summary["requested"] == requested
    assert summary["done"] == len(rows)
    assert summary["succeeded"] == sum(r["success"] in ("True", "true", "1") for r in rows)
    for r in rows:
        if r["success"] in ("True", "true", "1"):
            assert float(r["length_m"]) > 0 and float(r["min_clearance_m"]) > 0, r
    assert f"stopped after {len(rows)} of {requested}" in error


# ------------------------------------------------------------------------- simulate


@pytest.mark.slow
def test_simulate_interrupted_with_force_keeps_the_earlier_recording(tmp_path: Path) -> None:
    """Ctrl-C while a recording is being replaced: the old one stays, no partial bag."""
    bag = tmp_path / "flight.bag"
    earlier = {
        bag.name: b"earlier recording",
        "flight.gt.tum": b"1.0 0 0 0 0 0 0 1\n",
        "flight.scene.ply": b"earlier mesh",
    }
    for name, data in earlier.items():
        (tmp_path / name).write_bytes(data)
    args = ["simulate", "lab", "--out", str(bag), "--duration", "60", "--force"]
    with CliRun(args) as run:
        run.wait_progress(20)
        run.interrupt_group(signal.SIGINT)
        code = run.finish(timeout=60)
    assert code == 130, run.stderr[-2000:]
    assert not leftovers(tmp_path), leftovers(tmp_path)
    assert {n: (tmp_path / n).read_bytes() for n in earlier} == earlier


def test_interrupted_command_says_so(tmp_path: Path) -> None:
    args = ["simulate", "lab", "--out", str(tmp_path / "f.bag"), "--duration", "60"]
    with CliRun(args) as run:
        run.wait_progress(5)
        run.interrupt_group(signal.SIGINT)
        code = run.finish(timeout=60)
    assert code == 130
    assert any("interrupted" in m for m in run.messages()), run.stderr[-500:]
