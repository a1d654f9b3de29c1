"""ATE and RPE computed the way evo computes them, so our figures are the field's figures.

Conventions (anchors §F.1, evo 1.38 ``core/sync.py``, ``core/metrics.py``, ``core/filters.py``):

* association: nearest stamp within ``max_diff`` (0.01 s), walking the shorter trajectory and
  bisecting the longer one, ties to the earlier stamp, as ``evo.core.sync.associate_trajectories``;
* ATE: SE(3) Umeyama alignment of the estimate onto the reference positions (Umeyama, PAMI
  1991), then ``e_i = ‖p_ref,i − (R p_est,i + t)‖``, reported as RMSE (``evo_ape -a``);
  ``align="sim3"`` adds the scale (``evo_ape -as``; the RPE then uses the scaled estimate),
  ``align="none"`` compares the frames as they are (``evo_ape`` without ``-a``);
* RPE over distance: consecutive pairs (i, j) where j is the first pose whose travelled path
  from i reaches Δ metres (evo ``filter_pairs_by_path``, ``delta_unit=m``), the relative error
  ``E = (Q_i⁻¹Q_j)⁻¹(P_i⁻¹P_j)`` (Sturm et al., TUM RGB-D benchmark, IROS 2012), per pair
  ``‖t(E)‖`` in metres and ``|angle(R(E))|`` in degrees. Summaries divide the mean by Δ:
  translation in % and rotation in deg/m, the KITTI-style units.

By default the pairs are chosen on the **reference** path (evo's ``--pairs_from_reference``),
so every method is scored on the same segments of true travel; evo's CLI default picks them on
the estimate, available here as ``pairs_from="estimate"``.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field

import numpy as np

from luojia_map.errors import InputError
from luojia_map.geometry import invert_pose, make_pose, quat_to_matrix, so3_log, umeyama
from luojia_map.types import Trajectory

DEFAULT_MAX_DIFF = 0.01
DEFAULT_RPE_DELTA_M = 1.0
#: How the estimate is aligned onto the reference before the ATE (evo_ape's -a / -as).
ALIGNMENTS = ("none", "se3", "sim3")


def poses_se3(traj: Trajectory) -> np.ndarray:
    """(N, 4, 4) homogeneous poses of a trajectory."""
    return make_pose(quat_to_matrix(traj.quaternions), traj.positions)


def subset(traj: Trajectory, idx: np.ndarray) -> Trajectory:
    """The poses of ``traj`` at indices ``idx`` (repeats allowed, as evo allows)."""
    return Trajectory(traj.stamps[idx], traj.positions[idx], traj.quaternions[idx], dict(traj.meta))


def _match_sorted(short: np.ndarray, long: np.ndarray, max_diff: float) -> tuple[np.ndarray, ...]:
    """Indices into ``short`` and ``long`` of nearest-stamp matches (evo's binary search path)."""
    inside = (short >= long[0] - max_diff) & (short <= long[-1] + max_diff)
    i_short = np.nonzero(inside)[0]
    s = short[i_short]
    ub = np.minimum(np.searchsorted(long, s, side="right"), len(long) - 1)
    lb = ub - 1
    diff_ub = long[ub] - s
    diff_lb = np.where(lb >= 0, s - long[np.maximum(lb, 0)], np.inf)
    take_ub = (diff_ub <= max_diff) & (diff_ub < diff_lb)
    take_lb = ~take_ub & (diff_lb <= max_diff) & (diff_lb <= diff_ub)
    keep = take_ub | take_lb
    best = np.where(take_ub, ub, lb)
    return i_short[keep], best[keep]


def associate(
    ref: Trajectory, est: Trajectory, max_diff: float = DEFAULT_MAX_DIFF, offset: float = 0.0
) -> tuple[Trajectory, Trajectory]:
    """Reference and estimate reduced to pairs of poses at (nearly) equal stamps.

    ``offset`` is added to the estimate's stamps before matching (evo ``offset_2``).
    """
    if len(ref) == 0 or len(est) == 0:
        raise InputError("cannot associate an empty trajectory")
    t_ref = np.asarray(ref.stamps, dtype=float)
    t_est = np.asarray(est.stamps, dtype=float) + offset
    est_longer = len(est) > len(ref)
    if est_longer:
        i_ref, i_est = _match_sorted(t_ref, t_est, max_diff)
    else:
        i_est, i_ref = _match_sorted(t_est, t_ref, max_diff)
    if len(i_ref) == 0:
        raise InputError(
            f"no matching stamps between reference ({t_ref[0]:.3f}..{t_ref[-1]:.3f} s) and "
            f"estimate ({t_est[0]:.3f}..{t_est[-1]:.3f} s) within {max_diff} s"
        )
    return subset(ref, i_ref), subset(est, i_est)


@dataclass
class AteResult:
    """Absolute trajectory error after SE(3) alignment (evo APE, translation part)."""

    errors: np.ndarray  # (N,) metres
    stamps: np.ndarray  # (N,) reference stamps
    aligned_positions: np.ndarray  # (N, 3) estimate after alignment
    reference_positions: np.ndarray  # (N, 3)
    rotation: np.ndarray  # 3×3 alignment rotation
    translation: np.ndarray  # (3,)
    scale: float = 1.0  # of a sim3 alignment (1 otherwise)

    @property
    def rmse(self) -> float:
        return float(np.sqrt(np.mean(self.errors**2)))

    def stats(self) -> dict[str, float]:
        e = self.errors
        return {
            "rmse": self.rmse,
            "mean": float(e.mean()),
            "median": float(np.median(e)),
            "std": float(e.std()),
            "min": float(e.min()),
            "max": float(e.max()),
        }


def ate(ref: Trajectory, est: Trajectory, align: bool | str = True) -> AteResult:
    """ATE of already-associated trajectories (same length, pose i ↔ pose i).

    ``align``: one of :data:`ALIGNMENTS` (True is "se3", False "none").
    """
    mode = ("se3" if align else "none") if isinstance(align, bool) else align
    if mode not in ALIGNMENTS:
        raise InputError(f"align must be one of {', '.join(ALIGNMENTS)}, got {align!r}")
    if len(ref) != len(est):
        raise InputError("ATE needs associated trajectories of equal length")
    p_ref = np.asarray(ref.positions, dtype=float)
    p_est = np.asarray(est.positions, dtype=float)
    if mode == "none":
        R, t, c = np.eye(3), np.zeros(3), 1.0
    else:
        try:
            R, t, c = umeyama(p_est, p_ref, with_scale=mode == "sim3")
        except ValueError as exc:
            raise InputError(f"cannot align the trajectories: {exc}") from None
    aligned = c * p_est @ R.T + t
    errors = np.linalg.norm(aligned - p_ref, axis=1)
    return AteResult(errors, np.asarray(ref.stamps, float), aligned, p_ref, R, t, c)


def pairs_by_path(positions: np.ndarray, delta: float) -> np.ndarray:
    """Consecutive (i, j) pairs, j the first pose whose path from i reaches ``delta`` metres.

    Mirrors evo ``filter_pairs_by_path(all_pairs=False)``: the path restarts at each j, and
    the running sum is accumulated step by step so the same float comparisons decide the same
    pairs. A loop over poses (not points): a few thousand iterations at most.
    """
    steps = np.linalg.norm(np.diff(positions, axis=0), axis=1)
    ids = [0]
    path = 0.0
    for k, step in enumerate(steps.tolist(), start=1):
        path += step
        if path >= delta:
            ids.append(k)
            path = 0.0
    return np.array(list(itertools.pairwise(ids)), dtype=int).reshape(-1, 2)


@dataclass
class RpeResult:
    """Relative pose error over segments of ``delta_m`` metres of travel."""

    delta_m: float
    pairs: np.ndarray  # (K, 2) indices into the associated trajectories
    trans_errors_m: np.ndarray  # (K,) ‖t(E)‖, evo RPE translation_part
    rot_errors_deg: np.ndarray  # (K,) |angle(E)|, evo RPE rotation_angle_deg
    stamps: np.ndarray = field(default_factory=lambda: np.zeros(0))  # (K,) stamp of pose j

    @property
    def trans_pct(self) -> float:
        """Mean translation error per metre travelled, in %."""
        if len(self.trans_errors_m) == 0:
            return float("nan")
        return float(self.trans_errors_m.mean() / self.delta_m * 100.0)

    @property
    def rot_deg_per_m(self) -> float:
        """Mean rotation error per metre travelled, in deg/m."""
        if len(self.rot_errors_deg) == 0:
            return float("nan")
        return float(self.rot_errors_deg.mean() / self.delta_m)


def rpe(
    ref: Trajectory,
    est: Trajectory,
    delta_m: float = DEFAULT_RPE_DELTA_M,
    pairs_from: str = "reference",
) -> RpeResult:
    """RPE of associated trajectories, segments on the "reference" or the "estimate" path.

    evo's CLI default is "estimate"; ours is "reference" (the same segments for every method).
    """
    if len(ref) != len(est):
        raise InputError("RPE needs associated trajectories of equal length")
    if delta_m <= 0:
        raise InputError(f"RPE delta must be positive, got {delta_m}")
    if pairs_from not in ("reference", "estimate"):
        raise InputError(f"pairs_from must be 'reference' or 'estimate', got {pairs_from!r}")
    Q = poses_se3(ref)
    P = poses_se3(est)
    basis = ref.positions if pairs_from == "reference" else est.positions
    pairs = pairs_by_path(np.asarray(basis, float), delta_m)
    if len(pairs) == 0:
        empty = np.zeros(0)
        return RpeResult(delta_m, pairs, empty, empty, empty)
    i, j = pairs[:, 0], pairs[:, 1]
    Q_rel = invert_pose(Q[i]) @ Q[j]
    P_rel = invert_pose(P[i]) @ P[j]
    E = invert_pose(Q_rel) @ P_rel
    trans = np.linalg.norm(E[:, :3, 3], axis=1)
    rot = np.degrees(np.linalg.norm(so3_log(E[:, :3, :3]), axis=1))
    return RpeResult(delta_m, pairs, trans, rot, np.asarray(ref.stamps, float)[j])


@dataclass
class Evaluation:
    """Everything one (estimate, reference) pair yields: summary numbers and plot data."""

    ate: AteResult
    rpe: RpeResult
    ref: Trajectory  # associated
    est: Trajectory  # associated
    num_estimate_poses: int
    num_reference_poses: int

    def summary(self) -> dict[str, float | int]:
        ref_t = self.ref.stamps
        return {
            "ate_rmse_m": self.ate.rmse,
            "ate_mean_m": float(self.ate.errors.mean()),
            "ate_max_m": float(self.ate.errors.max()),
            "rpe_trans_pct": self.rpe.trans_pct,
            "rpe_rot_deg_per_m": self.rpe.rot_deg_per_m,
            "rpe_delta_m": self.rpe.delta_m,
            "rpe_pairs": len(self.rpe.pairs),
            "matched_poses": len(self.ref),
            "estimate_poses": self.num_estimate_poses,
            "matched_span_s": float(ref_t[-1] - ref_t[0]) if len(ref_t) else 0.0,
            "path_length_m": path_length(self.ref.positions),
        }


def path_length(positions: np.ndarray) -> float:
    """Length of the polyline through ``positions`` (metres)."""
    if len(positions) < 2:
        return 0.0
    return float(np.linalg.norm(np.diff(positions, axis=0), axis=1).sum())


def evaluate(
    ref: Trajectory,
    est: Trajectory,
    *,
    max_diff: float = DEFAULT_MAX_DIFF,
    delta_m: float = DEFAULT_RPE_DELTA_M,
    pairs_from: str = "reference",
    offset: float = 0.0,
    align: str = "se3",
) -> Evaluation:
    """Associate, align and score an estimate against a reference, as evo_ape/evo_rpe would."""
    ref_a, est_a = associate(ref, est, max_diff=max_diff, offset=offset)
    if len(ref_a) < 3:
        raise InputError(f"only {len(ref_a)} poses matched the reference; need at least 3")
    ate_result = ate(ref_a, est_a, align=align)
    scaled = est_a
    if ate_result.scale != 1.0:  # sim3: the relative motions are compared at the fitted scale
        scaled = Trajectory(
            est_a.stamps, est_a.positions * ate_result.scale, est_a.quaternions, dict(est_a.meta)
        )
    return Evaluation(
        ate=ate_result,
        rpe=rpe(ref_a, scaled, delta_m=delta_m, pairs_from=pairs_from),
        ref=ref_a,
        est=est_a,
        num_estimate_poses=len(est),
        num_reference_poses=len(ref),
    )
