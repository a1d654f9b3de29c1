"""Test doubles for ``luojia eval``: methods loaded as ``test_eval_fakes:<Class>`` in the cells.

They read the sequence's ground truth instead of the recording and return it perturbed, so
the runner, the executors, resume and failure handling can be tested in seconds with known
answers. Each run appends "<sequence> <method> start|end" to ``config["calls_log"]`` so a test
can count what was computed.
"""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import numpy as np

from luojia_map.evaluation.manifest import Sequence
from luojia_map.evaluation.methods import Method
from luojia_map.evaluation.trajectory_io import read_trajectory
from luojia_map.geometry import make_pose, matrix_to_quat, quat_to_matrix, so3_exp
from luojia_map.types import Trajectory


def _log(seq: Sequence, name: str, what: str) -> None:
    log = seq.config.get("calls_log")
    if log:
        with open(log, "a") as fh:
            fh.write(f"{seq.name} {name} {what}\n")


def noisy_copy(gt: Trajectory, key: str, sigma: float) -> Trajectory:
    """Every 20th GT pose, with noise seeded by ``key``, in a rotated and shifted world."""
    seed = sum(key.encode())
    rng = np.random.default_rng(seed)
    idx = np.arange(0, len(gt), 20)
    T = make_pose(quat_to_matrix(gt.quaternions[idx]), gt.positions[idx])
    D = make_pose(so3_exp(rng.normal(0, sigma, (len(idx), 3))), rng.normal(0, sigma, (len(idx), 3)))
    W = make_pose(so3_exp(np.array([0.0, 0.0, 1.0])), np.array([2.0, -1.0, 0.5]))
    P = W @ T @ D
    return Trajectory(gt.stamps[idx], P[:, :3, 3].copy(), matrix_to_quat(P[:, :3, :3]))


class Replay(Method):
    """Ground truth plus 1 cm / 10 mrad noise: a well-behaved method."""

    name = "replay"
    sigma = 0.01

    def _run(self, sequence, progress):
        _log(sequence, self.name, "start")
        gt = read_trajectory(sequence.ground_truth, sequence.gt_format)
        if sequence.config.get("slow_on") == sequence.name:
            time.sleep(float(sequence.config.get("sleep_s", 60)))
        traj = noisy_copy(gt, sequence.name + self.name, self.sigma)
        _log(sequence, self.name, "end")
        return traj, len(traj), float(gt.stamps[-1] - gt.stamps[0])


class Noisy(Replay):
    """A worse method (5 cm noise)."""

    name = "noisy"
    sigma = 0.05


class RaisesOnBad(Replay):
    """Raises on sequences whose name contains "bad", works elsewhere."""

    name = "raises"

    def _run(self, sequence, progress):
        if "bad" in sequence.name:
            raise RuntimeError(f"cannot handle {sequence.name}")
        return super()._run(sequence, progress)


class Hangs(Replay):
    """Never finishes on sequences whose name contains "bad"."""

    name = "hangs"

    def _run(self, sequence, progress):
        if "bad" in sequence.name:
            time.sleep(3600)
        return super()._run(sequence, progress)


class Crashes(Replay):
    """Dies by SIGKILL (like a segfaulting C++ peer) on sequences named "bad"."""

    name = "crashes"

    def _run(self, sequence, progress):
        if "bad" in sequence.name:
            os.kill(os.getpid(), signal.SIGKILL)
        return super()._run(sequence, progress)


def accuracy_section(md: str) -> str:
    """The accuracy table of a results.md (the part that must not depend on the executor)."""
    return md[md.index("<!-- accuracy -->") : md.index("<!-- /accuracy -->")]


def write_suite(root: Path, names: list[str], extra: str = "") -> Path:
    """A manifest with one GT flight per name (and a dummy recording file), for runner tests."""
    from test_eval_metrics import _flight

    from luojia_map.evaluation.trajectory_io import write_tum

    lines = ['[suite]\nname = "fake"\nrpe_delta_m = 1.0\n']
    for k, name in enumerate(names):
        write_tum(root / f"{name}.gt.tum", _flight(k, duration=12.0, rate=100.0))
        (root / f"{name}.bag").write_bytes(b"not read by the fake methods")
        lines.append(
            f'[[sequence]]\nname = "{name}"\npath = "{name}.bag"\n'
            f'ground_truth = "{name}.gt.tum"\ngt_format = "tum"\n'
            f'config = {{ calls_log = "{root / "calls.log"}" {extra} }}\n'
        )
    path = root / "suite.toml"
    path.write_text("\n".join(lines))
    return path
