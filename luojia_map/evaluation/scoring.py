"""Scoring a suite's trajectories: each sequence's ground truth, its frame, the cell's figures.

Every cell is scored in the runner's process from the trajectory file it wrote, so local and
Dask runs, and a ``--resume`` that re-scores kept cells, compute the figures with the same
code from the same bytes.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from luojia_map.errors import InputError
from luojia_map.evaluation.manifest import Sequence
from luojia_map.evaluation.metrics import Evaluation, evaluate, poses_se3
from luojia_map.evaluation.results import CellScores
from luojia_map.evaluation.trajectory_io import read_trajectory
from luojia_map.geometry import make_pose, matrix_to_quat, quat_to_matrix
from luojia_map.types import Trajectory


def to_gt_frame(est: Trajectory, seq: Sequence) -> Trajectory:
    """Body (IMU) poses moved to the frame the ground truth tracks: P_G = P_I · T_IG.

    Public datasets give ground truth for a prism, a base link or the LiDAR rather than the
    IMU; a lever arm of centimetres would otherwise be counted as the method's error.
    """
    if seq.gt_frame_t_i is None and seq.gt_frame_q_i is None:
        return est
    q = np.asarray(seq.gt_frame_q_i or (0.0, 0.0, 0.0, 1.0), float)
    t = np.asarray(seq.gt_frame_t_i or (0.0, 0.0, 0.0), float)
    P = poses_se3(est) @ make_pose(quat_to_matrix(q), t)
    return Trajectory(est.stamps, P[:, :3, 3].copy(), matrix_to_quat(P[:, :3, :3]), est.meta)


def cell_scores(ev: Evaluation) -> CellScores:
    """The figures a results.json cell keeps of an evaluation."""
    summary = ev.summary()
    return CellScores(
        ate_rmse_m=float(summary["ate_rmse_m"]),
        rpe_trans_pct=float(summary["rpe_trans_pct"]),
        rpe_rot_deg_per_m=float(summary["rpe_rot_deg_per_m"]),
        ate_max_m=float(summary["ate_max_m"]),
        rpe_pairs=int(summary["rpe_pairs"]),
        matched_poses=int(summary["matched_poses"]),
        estimate_poses=int(summary["estimate_poses"]),
        path_length_m=float(summary["path_length_m"]),
    )


class Scorer:
    """Scores trajectories against their sequences' ground truth, each file read once."""

    def __init__(self, max_diff: float, delta_m: float) -> None:
        self.max_diff = max_diff
        self.delta_m = delta_m
        self._gt: dict[str, Trajectory] = {}

    def ground_truth(self, seq: Sequence) -> Trajectory | None:
        """The sequence's ground truth (None when it has none); InputError if unreadable."""
        if seq.ground_truth is None:
            return None
        if seq.name not in self._gt:
            self._gt[seq.name] = read_trajectory(
                seq.ground_truth, seq.gt_format, stamps=seq.gt_stamps
            )
        return self._gt[seq.name]

    def check_ground_truth(self, seqs: Iterable[Sequence]) -> None:
        """Read every sequence's ground truth now, so a malformed file fails before any work."""
        for seq in seqs:
            try:
                self.ground_truth(seq)
            except InputError as exc:
                raise InputError(f"ground truth of sequence {seq.name!r}: {exc}") from None

    def evaluate(self, seq: Sequence, est: Trajectory) -> Evaluation | None:
        """The evo-equal evaluation of a body trajectory (None without ground truth)."""
        gt = self.ground_truth(seq)
        if gt is None:
            return None
        return evaluate(gt, to_gt_frame(est, seq), max_diff=self.max_diff, delta_m=self.delta_m)
