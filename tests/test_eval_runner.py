"""`luojia eval` runner: cells, failures, timeouts, resume, interruption, Dask, CLI, manifests."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from test_eval_fakes import accuracy_section, noisy_copy, write_suite

from luojia_cli.main import run
from luojia_map.errors import InputError, Interrupted, OutputError
from luojia_map.evaluation.manifest import load_manifest, parse_manifest
from luojia_map.evaluation.metrics import evaluate
from luojia_map.evaluation.reporting import RESULTS_MD, accuracy_table, markdown_table
from luojia_map.evaluation.results import RESULTS_JSON
from luojia_map.evaluation.runner import EvalOptions, run_suite
from luojia_map.evaluation.trajectory_io import read_tum, write_tum

from support.paths import REPO

REPLAY, NOISY = "test_eval_fakes:Replay", "test_eval_fakes:Noisy"
PNG = b"\x89PNG\r\n\x1a\n"


def _cells(out: Path) -> dict[tuple[str, str], dict]:
    doc = json.loads((out / RESULTS_JSON).read_text())
    return {(c["sequence"], c["method"]): c for c in doc["cells"]}


def _calls(root: Path) -> list[str]:
    log = root / "calls.log"
    return log.read_text().splitlines() if log.exists() else []


def test_suite_scores_cells_and_isolates_a_raising_method(tmp_path: Path) -> None:
    suite = load_manifest(write_suite(tmp_path, ["lab", "bad-room"]))
    opts = EvalOptions(methods=[REPLAY, "test_eval_fakes:RaisesOnBad"], workers=2, timeout_s=120)
    doc = run_suite(suite, tmp_path / "out", opts)
    cells = _cells(tmp_path / "out")
    assert [c.status for c in doc.cells] == ["ok", "ok", "ok", "failed"]
    bad = cells[("bad-room", "raises")]
    assert "RuntimeError: cannot handle bad-room" in bad["error"]
    assert bad["ate_rmse_m"] is None and bad["trajectory"] is None
    # The figures in the table are what evaluating the method's own output gives.
    gt = read_tum(tmp_path / "lab.gt.tum")
    expected = evaluate(gt, noisy_copy(gt, "labreplay", 0.01), delta_m=1.0)
    got = cells[("lab", "replay")]
    assert abs(got["ate_rmse_m"] - expected.ate.rmse) < 1e-7
    assert abs(got["rpe_trans_pct"] - expected.rpe.trans_pct) < 1e-5
    assert 0.005 < got["ate_rmse_m"] < 0.03  # 1 cm noise per axis, 1.7 cm per pose
    assert got["peak_memory_mb"] > 10 and got["scans_per_s"] > 0
    traj = read_tum(tmp_path / "out" / got["trajectory"])
    assert len(traj) == got["scans"] == got["estimate_poses"]
    md = (tmp_path / "out" / RESULTS_MD).read_text()
    table = accuracy_section(md)
    assert "| bad-room | " in table and "| failed |" in table
    assert f"| lab | {got['ate_rmse_m']:.3f} / " in table
    # The table as data is what results.md shows; the best cell of a row is its lowest ATE.
    data = accuracy_table(doc)
    assert markdown_table(data) in md
    assert data.columns == ["sequence", "replay", "raises"]
    assert [r.label for r in data.rows] == ["lab", "bad-room"]
    assert data.rows[0].cells[0] == f"{got['ate_rmse_m']:.3f} / {got['rpe_trans_pct']:.2f} / " + (
        f"{got['rpe_rot_deg_per_m']:.3f}"
    )
    assert data.rows[1].cells[1] == "failed" and data.rows[1].best is None
    lab_ates = [cells[("lab", m)]["ate_rmse_m"] for m in ("replay", "raises")]
    assert data.rows[0].best == int(np.argmin(lab_ates))
    for png in ("summary.png", "plots/lab_overlay.png", "plots/bad-room_errors.png"):
        assert (tmp_path / "out" / png).read_bytes()[:8] == PNG


def test_timeout_and_crash_are_recorded_and_the_batch_goes_on(tmp_path: Path) -> None:
    suite = load_manifest(write_suite(tmp_path, ["bad", "good"]))
    opts = EvalOptions(
        methods=["test_eval_fakes:Hangs", "test_eval_fakes:Crashes"], workers=2, timeout_s=4
    )
    t0 = time.monotonic()
    run_suite(suite, tmp_path / "out", opts)
    assert time.monotonic() - t0 < 60
    cells = _cells(tmp_path / "out")
    assert cells[("bad", "hangs")]["status"] == "timeout"
    assert cells[("bad", "crashes")]["status"] == "failed"
    assert "signal 9" in cells[("bad", "crashes")]["error"]
    assert cells[("good", "hangs")]["status"] == cells[("good", "crashes")]["status"] == "ok"


def test_resume_recomputes_nothing_finished(tmp_path: Path) -> None:
    suite = load_manifest(write_suite(tmp_path, ["a", "b"]))
    out = tmp_path / "out"
    run_suite(suite, out, EvalOptions(methods=[REPLAY], sequences=["a"]))
    assert _calls(tmp_path) == ["a replay start", "a replay end"]
    first = _cells(out)[("a", "replay")]
    with pytest.raises(OutputError, match="--resume"):
        run_suite(suite, out, EvalOptions(methods=[REPLAY, NOISY]))
    run_suite(suite, out, EvalOptions(methods=[REPLAY, NOISY], resume=True))
    calls = [c for c in _calls(tmp_path) if c.endswith("start")]
    assert sorted(calls) == ["a noisy start", "a replay start", "b noisy start", "b replay start"]
    cells = _cells(out)
    assert cells[("a", "replay")] == first
    assert len(cells) == 4 and all(c["status"] == "ok" for c in cells.values())
    before = (out / RESULTS_JSON).read_bytes()
    run_suite(suite, out, EvalOptions(methods=[REPLAY, NOISY], resume=True))
    assert len(_calls(tmp_path)) == 8  # nothing ran again
    assert (out / RESULTS_JSON).read_bytes() == before  # cells read back and written unchanged
    # Asking for one method with another RPE segment: nothing runs, nothing is dropped, and
    # the kept cells are re-scored from their trajectories with the new setting.
    doc = run_suite(suite, out, EvalOptions(methods=[NOISY], resume=True, rpe_delta_m=2.0))
    assert len(_calls(tmp_path)) == 8
    assert doc.methods == ["replay", "noisy"] and len(doc.cells) == 4
    cell = _cells(out)[("a", "replay")]
    gt = read_tum(tmp_path / "a.gt.tum")
    est = read_tum(out / cell["trajectory"])
    assert abs(cell["rpe_trans_pct"] - evaluate(gt, est, delta_m=2.0).rpe.trans_pct) < 1e-9
    assert cell["rpe_trans_pct"] != first["rpe_trans_pct"]
    assert cell["ate_rmse_m"] == first["ate_rmse_m"] and cell["wall_s"] == first["wall_s"]


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_signal_keeps_finished_cells_then_resume(tmp_path: Path, sig: int) -> None:
    manifest = write_suite(tmp_path, ["fast", "slow"], extra=', slow_on = "slow", sleep_s = 120')
    out = tmp_path / "out"
    cmd = [str(Path(sys.executable).parent / "luojia"), "eval", str(manifest)]
    cmd += ["--methods", REPLAY, "--out", str(out)]
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(Path(__file__).parent), *sys.path]))
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        if "slow replay start" in _calls(tmp_path) and (out / RESULTS_JSON).exists():
            if ("fast", "replay") in _cells(out):
                break
        time.sleep(0.2)
    assert "fast replay end" in _calls(tmp_path)
    assert ("fast", "replay") in _cells(out)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 130, err
    assert b"--resume" in err
    cells = _cells(out)
    assert list(cells) == [("fast", "replay")] and cells[("fast", "replay")]["status"] == "ok"
    assert not (out / ".luojia.lock").exists()
    time.sleep(1.5)  # the killed cell's process must be gone, not still writing
    assert _calls(tmp_path)[-1] == "slow replay start"
    # Resume: the slow cell is no longer slow; only it runs.
    text = manifest.read_text().replace('slow_on = "slow"', 'slow_on = "none"')
    manifest.write_text(text)
    assert run(["eval", str(manifest), "--methods", REPLAY, "--out", str(out), "--resume"]) == 0
    starts = [c for c in _calls(tmp_path) if c.endswith("start")]
    assert starts == ["fast replay start", "slow replay start", "slow replay start"]
    assert {k: c["status"] for k, c in _cells(out).items()} == {
        ("fast", "replay"): "ok",
        ("slow", "replay"): "ok",
    }


def test_dask_local_cluster_gives_the_same_table(tmp_path: Path) -> None:
    distributed = pytest.importorskip("distributed")
    suite = load_manifest(write_suite(tmp_path, ["lab", "bad-cave"]))
    methods = [REPLAY, NOISY, "test_eval_fakes:RaisesOnBad"]
    run_suite(suite, tmp_path / "local", EvalOptions(methods=methods, workers=2))
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None
    ) as cluster:
        opts = EvalOptions(methods=methods, executor="dask", scheduler=cluster.scheduler_address)
        run_suite(suite, tmp_path / "dask", opts)
    md_local = (tmp_path / "local" / RESULTS_MD).read_text()
    md_dask = (tmp_path / "dask" / RESULTS_MD).read_text()
    assert accuracy_section(md_local) == accuracy_section(md_dask)
    local, dask = _cells(tmp_path / "local"), _cells(tmp_path / "dask")
    assert local.keys() == dask.keys()
    for k in local:
        assert local[k]["status"] == dask[k]["status"]
        assert local[k]["ate_rmse_m"] == dask[k]["ate_rmse_m"]
    assert dask[("bad-cave", "raises")]["status"] == "failed"


def test_unknown_method_and_missing_files_fail_before_any_work(tmp_path: Path) -> None:
    suite = load_manifest(write_suite(tmp_path, ["a"]))
    with pytest.raises(InputError, match="unknown method"):
        run_suite(suite, tmp_path / "o", EvalOptions(methods=["nope"]))
    (tmp_path / "a.bag").unlink()
    with pytest.raises(InputError, match="missing input"):
        run_suite(suite, tmp_path / "o", EvalOptions(methods=[REPLAY]))
    assert not (tmp_path / "o" / RESULTS_JSON).exists()


def test_manifest_shape_paths_and_typos(tmp_path: Path) -> None:
    text = """
[suite]
name = "lab-and-cave"
[[sequence]]
name = "lab"
path = "lab.bag"
ground_truth = "lab.gt.tum"
gt_format = "tum"
lidar_topic = "/livox/lidar"
imu_topic = "/livox/imu"
[[sequence]]
name = "kitti"
path = "/data/k.mcap"
ground_truth = "gt/poses.txt"
gt_format = "kitti"
gt_stamps = "gt/times.txt"
config = { map = { voxel = 0.3 } }
"""
    suite = parse_manifest(text, tmp_path)
    assert suite.name == "lab-and-cave" and [s.name for s in suite.sequences] == ["lab", "kitti"]
    lab, kitti = suite.sequences
    assert lab.path == tmp_path / "lab.bag" and lab.lidar_topic == "/livox/lidar"
    assert kitti.path == Path("/data/k.mcap") and kitti.gt_stamps == tmp_path / "gt/times.txt"
    assert kitti.config == {"map": {"voxel": 0.3}}
    assert np.allclose(lab.extrinsic_t_li, [-0.011, -0.02329, 0.04412])
    with pytest.raises(InputError, match="ground_truht"):
        parse_manifest(text.replace('ground_truth = "lab', 'ground_truht = "lab'), tmp_path)
    with pytest.raises(InputError, match="gt_format"):
        parse_manifest(text.replace('"kitti"\ngt_stamps', '"g2o"\ngt_stamps'), tmp_path)
    with pytest.raises(InputError, match="duplicate"):
        parse_manifest(text.replace('name = "kitti"', 'name = "lab"'), tmp_path)
    with pytest.raises(InputError, match="TOML"):
        parse_manifest("[suite", tmp_path)


def test_checked_in_manifests_load() -> None:
    from luojia_map.evaluation.synthetic import default_manifest_text

    paths = sorted((REPO / "datasets").glob("*.toml"))
    assert len(paths) >= 4
    for p in paths:
        suite = load_manifest(p)
        assert suite.sequences and all(s.ground_truth for s in suite.sequences), p
    synth = (REPO / "datasets" / "synthetic.toml").read_text()
    assert synth == default_manifest_text()  # what `luojia datasets make synthetic` writes


def test_evaluate_command_single_pair(tmp_path: Path) -> None:
    from test_eval_metrics import _estimate, _flight

    gt, est = _flight(1), None
    est = _estimate(gt, 1)
    write_tum(tmp_path / "gt.tum", gt)
    write_tum(tmp_path / "est.tum", est)
    out = tmp_path / "ev"
    args = ["evaluate", str(tmp_path / "est.tum"), str(tmp_path / "gt.tum"), "--out", str(out)]
    assert run(args) == 0
    res = json.loads((out / "evaluation.json").read_text())
    ref = evaluate(read_tum(tmp_path / "gt.tum"), read_tum(tmp_path / "est.tum"))
    assert abs(res["ate_rmse_m"] - ref.ate.rmse) < 1e-12
    assert abs(res["rpe_trans_pct"] - ref.rpe.trans_pct) < 1e-9
    assert abs(res["ate_rmse_m"] - evaluate(gt, est).ate.rmse) < 1e-8  # %.9f file round trip
    assert (out / "overlay.png").read_bytes()[:8] == PNG
    assert (out / "errors.png").read_bytes()[:8] == PNG
    assert run(args) == 2  # refuses to overwrite without --force
    assert run([*args, "--force"]) == 0
    (tmp_path / "bad.tum").write_text("1 2 3\n")
    assert run(["evaluate", str(tmp_path / "bad.tum"), str(tmp_path / "gt.tum")]) == 2


def test_bad_inputs_give_one_line_errors_and_exit_2(tmp_path: Path, capsys) -> None:
    """Missing manifest, unknown method, bad GT format or file: exit 2, one line, no work."""
    manifest = write_suite(tmp_path, ["a"])
    gt = tmp_path / "a.gt.tum"
    calls = [
        (["eval", str(tmp_path / "none.toml")], "manifest not found"),
        (["eval", str(manifest), "--methods", "nope", "--out", str(tmp_path / "o")], "nope"),
        (["evaluate", str(gt), str(gt), "--gt-format", "xyz"], "'--gt-format'"),
        (["datasets", "list", str(tmp_path / "none")], "no such folder"),
        (["datasets", "make", "synthetic", "--out", str(tmp_path), "--scenes", "moon"], "moon"),
    ]
    for args, match in calls:
        capsys.readouterr()
        assert run(args) == 2, args
        err = capsys.readouterr().err.strip()
        assert match in err and len(err.splitlines()) == 1 and "Traceback" not in err, err
    gt.write_text("0 1 2 3\n")  # a malformed ground truth fails before any cell runs
    assert run(["eval", str(manifest), "--methods", REPLAY, "--out", str(tmp_path / "o")]) == 2
    assert "ground truth of sequence 'a'" in capsys.readouterr().err
    assert not (tmp_path / "o" / RESULTS_JSON).exists() and _calls(tmp_path) == []


def test_interrupt_in_process_raises_interrupted(tmp_path: Path, monkeypatch) -> None:
    import luojia_map.evaluation.runner as runner

    suite = load_manifest(write_suite(tmp_path, ["a", "b"]))
    real_finish = runner._SuiteRun.finish

    def finish_then_interrupt(self, task, outcome):
        cell = real_finish(self, task, outcome)
        if task.sequence.name == "a":
            self.add(cell)
            raise KeyboardInterrupt
        return cell

    monkeypatch.setattr(runner._SuiteRun, "finish", finish_then_interrupt)
    with pytest.raises(Interrupted, match="1 finished"):
        run_suite(suite, tmp_path / "out", EvalOptions(methods=[REPLAY]))
    assert list(_cells(tmp_path / "out")) == [("a", "replay")]
    assert "| b | not run |" in (tmp_path / "out" / RESULTS_MD).read_text()


def test_gt_frame_lever_arm_is_not_counted_as_error() -> None:
    """GT of a prism 10 cm from the IMU: scored in the GT frame, a perfect estimate scores 0."""
    from test_eval_metrics import _flight

    from luojia_map.evaluation.manifest import Sequence
    from luojia_map.evaluation.metrics import poses_se3
    from luojia_map.evaluation.scoring import to_gt_frame
    from luojia_map.geometry import make_pose, matrix_to_quat, quat_to_matrix, so3_exp
    from luojia_map.types import Trajectory

    body = _flight(7, duration=15.0, rate=20.0)  # IMU poses: what a method returns
    q_ig = matrix_to_quat(so3_exp(np.array([0.0, 0.0, 0.4])))
    T_IG = make_pose(quat_to_matrix(q_ig), np.array([0.1, 0.0, -0.05]))
    G = poses_se3(body) @ T_IG
    gt = Trajectory(body.stamps, G[:, :3, 3], matrix_to_quat(G[:, :3, :3]))
    seq = Sequence(name="s", path=Path("x"))
    assert evaluate(gt, to_gt_frame(body, seq)).ate.rmse > 0.02
    seq.gt_frame_t_i, seq.gt_frame_q_i = (0.1, 0.0, -0.05), tuple(q_ig.tolist())
    ev = evaluate(gt, to_gt_frame(body, seq))
    assert ev.ate.rmse < 1e-9 and ev.rpe.trans_errors_m.max() < 1e-9
    back = Sequence.from_dict(json.loads(json.dumps(seq.to_dict())))
    assert back.gt_frame_t_i == seq.gt_frame_t_i and back.path == seq.path


def test_dask_without_scheduler_starts_a_local_cluster(tmp_path: Path) -> None:
    """No --scheduler: a LocalCluster of worker processes (daemonic, so cells use subprocess)."""
    pytest.importorskip("distributed")
    suite = load_manifest(write_suite(tmp_path, ["a"]))
    opts = EvalOptions(methods=[REPLAY, "test_eval_fakes:Crashes"], executor="dask", workers=1)
    doc = run_suite(suite, tmp_path / "out", opts)
    assert [c.status for c in doc.cells] == ["ok", "ok"]
    assert doc.settings.executor == "dask"
    gt = read_tum(tmp_path / "a.gt.tum")
    expected = evaluate(gt, noisy_copy(gt, "areplay", 0.01)).ate.rmse
    assert doc.cells[0].scores is not None
    assert abs(doc.cells[0].scores.ate_rmse_m - expected) < 1e-7


def test_make_synthetic_refuses_to_replace_another_manifest(tmp_path: Path) -> None:
    from luojia_map.evaluation.synthetic import make_synthetic

    (tmp_path / "synthetic.toml").write_text("[suite]\nname = 'mine'\n")
    with pytest.raises(OutputError, match="--force"):
        make_synthetic(tmp_path, duration=1.0, scenes=("lab",), profiles=("gentle",))
    with pytest.raises(InputError, match="unknown scene"):
        make_synthetic(tmp_path / "x", scenes=("moon",))
    assert not (tmp_path / "synthetic").exists()
