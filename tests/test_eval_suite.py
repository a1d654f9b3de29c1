"""End to end: a tiny generated suite × (luojia, kiss-icp), locally and on a Dask cluster."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from test_eval_fakes import accuracy_section

from luojia_cli.main import run
from luojia_map.evaluation.manifest import load_manifest
from luojia_map.evaluation.reporting import RESULTS_MD
from luojia_map.evaluation.results import RESULTS_JSON

pytest.importorskip("kiss_icp")
pytest.importorskip("luojia_map.pipeline")

PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def tiny_suite(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Two 5 s gentle flights (lab seeds 0 and 1) made by `luojia datasets make synthetic`."""
    root = tmp_path_factory.mktemp("tiny")
    args = ["datasets", "make", "synthetic", "--out", str(root), "--duration", "5"]
    args += ["--scenes", "lab", "--profiles", "gentle", "--seeds", "0,1"]
    assert run(args) == 0
    assert (root / "synthetic" / ".gitignore").read_text().splitlines()[-1] == "*"
    return root / "synthetic.toml"


def _cells(out: Path) -> dict:
    doc = json.loads((out / RESULTS_JSON).read_text())
    return {(c["sequence"], c["method"]): c for c in doc["cells"]}


def test_tiny_suite_local_and_dask_give_identical_tables(tiny_suite: Path, tmp_path: Path) -> None:
    distributed = pytest.importorskip("distributed")
    suite = load_manifest(tiny_suite)
    assert [s.name for s in suite.sequences] == ["lab-gentle-s0", "lab-gentle-s1"]
    common = ["eval", str(tiny_suite), "--methods", "luojia,kiss-icp", "--workers", "2"]
    assert run([*common, "--out", str(tmp_path / "local")]) == 0
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None
    ) as cluster:
        dask_args = ["--executor", "dask", "--scheduler", cluster.scheduler_address]
        assert run([*common, "--out", str(tmp_path / "dask"), *dask_args]) == 0
    local, dask = _cells(tmp_path / "local"), _cells(tmp_path / "dask")
    assert len(local) == 4 and local.keys() == dask.keys()
    for key, cell in local.items():
        assert cell["status"] == "ok", cell.get("error")
        # Both methods track a gentle 5 s lab flight to a few cm; the IESKF to about 1 cm.
        assert cell["ate_rmse_m"] < (0.03 if key[1] == "luojia" else 0.06), key
        assert cell["scans"] >= 40 and cell["scans_per_s"] > 1 and cell["peak_memory_mb"] > 30
        assert cell["ate_rmse_m"] == dask[key]["ate_rmse_m"]
        assert cell["rpe_trans_pct"] == dask[key]["rpe_trans_pct"]
    md_local = (tmp_path / "local" / RESULTS_MD).read_text()
    md_dask = (tmp_path / "dask" / RESULTS_MD).read_text()
    assert accuracy_section(md_local) == accuracy_section(md_dask)
    for name in (
        "summary.png",
        "plots/lab-gentle-s0_overlay.png",
        "plots/lab-gentle-s1_errors.png",
    ):
        assert (tmp_path / "local" / name).read_bytes()[:8] == PNG


def test_lidar_poses_convert_to_body_poses() -> None:
    """A LiDAR-frame odometry of a known body motion comes back as that body motion."""
    import numpy as np
    from test_eval_metrics import _flight

    from luojia_map.evaluation.manifest import Sequence
    from luojia_map.evaluation.methods import lidar_poses_to_body, lidar_to_body
    from luojia_map.evaluation.metrics import poses_se3
    from luojia_map.geometry import invert_pose

    body = _flight(2, duration=5.0, rate=10.0)
    seq = Sequence(name="s", path=Path("x"), extrinsic_q_li=(0.0, 0.0, 0.3826834, 0.9238795))
    T_IL = lidar_to_body(seq)
    B = poses_se3(body)
    B = invert_pose(B[0]) @ B  # body odometry starts at identity
    L = invert_pose(T_IL) @ B @ T_IL  # what a LiDAR odometry reports: T_{L0,Lk}
    back = lidar_poses_to_body(body.stamps, L, seq, "peer")
    assert np.abs(poses_se3(back) - B).max() < 1e-9
    # The LiDAR origin is NOT the body origin: scoring L as if it were the body is wrong.
    assert np.abs(L[:, :3, 3] - B[:, :3, 3]).max() > 0.005


@pytest.mark.slow
@pytest.mark.parametrize("method", ["kiss-icp", "genz-icp", "rko-lio"])
def test_peer_stamps_and_frames_score_best_at_zero_shift(
    tiny_suite: Path, tmp_path: Path, method: str
) -> None:
    """peers.md: each peer's poses, stamped as we stamp them, fit the GT best unshifted."""
    from luojia_map.evaluation.methods import METHODS
    from luojia_map.evaluation.metrics import evaluate
    from luojia_map.evaluation.runner import EvalOptions, run_suite
    from luojia_map.evaluation.trajectory_io import read_tum

    ok, why = METHODS[method].available()
    if not ok:
        pytest.skip(why)
    suite = load_manifest(tiny_suite)
    opts = EvalOptions(methods=[method], sequences=["lab-gentle-s0"], plots=False)
    doc = run_suite(suite, tmp_path / "out", opts)
    cell = doc.cells[0]
    assert cell.status == "ok" and cell.scores is not None, cell.error
    assert cell.scores.ate_rmse_m < 0.05
    gt = read_tum(suite.sequences[0].ground_truth)
    est = read_tum(tmp_path / "out" / cell.trajectory)
    at = {dt: evaluate(gt, est, offset=dt).ate.rmse for dt in (-0.05, 0.0, 0.05)}
    assert at[0.0] < at[-0.05] and at[0.0] < at[0.05], at
