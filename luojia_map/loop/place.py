"""Place recognition: where, and how unambiguously, a submap fits another, from above.

Our own descriptor, for gates too wide to seed ICP with the odometry's guess. A submap seen
from above (its level frame) becomes a *wall image*: per ``cell`` column, the points beyond
the two a floor and a ceiling leave (walls, pillars and furniture stand out, open floor does
not). Matching a query image against a candidate's is a search over heading and position:
for each heading on a ``yaw_step`` grid the query's points are turned and rasterised, and
one FFT cross-correlation scores every shift at once. Only placements inside the covariance
gate count. The answer is the best placement and the best one at a *different* place
(more than ``PLACE_SEP`` away or ``YAW_SEP`` turned): a symmetric room, a corridor without
features or a ring of identical corners score a second place almost as high. The stage then
registers both, and refuses the closure as ambiguous when both fit, rather than pick one.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import fft, ndimage

from luojia_map.loop.se3 import rot_z

CELL = 0.5  # m; the image's column size
YAW_STEP = np.radians(5.0)
PLACE_SEP = 2.0  # m; a placement this far from the best is another place ...
YAW_SEP = np.radians(20.0)  # ... and so is one turned this much
_FLOOR_AND_CEILING = 2.0  # points a column of open space holds at the submap voxel
_WALL_CAP = 10.0


@dataclass(frozen=True)
class WallImage:
    """A submap's wall image: column values on a square grid centred on its frame."""

    values: np.ndarray  # (n, n) float32
    half: float  # m; the grid covers [-half, half)² around the frame's origin

    @property
    def n(self) -> int:
        return int(self.values.shape[0])


@dataclass(frozen=True)
class Placement:
    """A 2-D placement of a query in a candidate's frame and its correlation score (0..1)."""

    T: np.ndarray  # 4×4 query frame → candidate frame (z taken from the prior)
    score: float


@dataclass(frozen=True)
class Placements:
    """The best placement inside the gate and the best one at another place, if any."""

    best: Placement
    runner_up: Placement | None

    @property
    def ratio(self) -> float:
        """The runner-up's score over the best's: near 1, the two places look alike."""
        if self.runner_up is None or self.best.score <= 0:
            return 0.0
        return self.runner_up.score / self.best.score


def wall_counts(xy: np.ndarray, half: float, n: int) -> np.ndarray:
    """Column values of points (N, 2) on the n×n grid over [-half, half)²."""
    ij = np.floor((xy + half) / CELL).astype(np.int64)
    inside = np.all((ij >= 0) & (ij < n), axis=1)
    flat = ij[inside, 0] * n + ij[inside, 1]
    counts = np.bincount(flat, minlength=n * n).reshape(n, n).astype(np.float32)
    return np.clip(counts - _FLOOR_AND_CEILING, 0.0, _WALL_CAP)


def wall_image(points: np.ndarray, half: float) -> WallImage:
    """The wall image of a submap's points (its level frame)."""
    n = int(np.ceil(2 * half / CELL))
    return WallImage(wall_counts(np.asarray(points)[:, :2], half, n), half)


def search(
    query: np.ndarray,
    match: WallImage,
    prior: np.ndarray,
    cov_xy: np.ndarray,
    yaw_std: float,
    gate: float,
) -> Placements | None:
    """Best placement of the ``query`` points in ``match``'s frame inside the prior's gate.

    ``prior`` is the odometry's guess (query frame → candidate frame), ``cov_xy`` its 2×2
    position covariance in the candidate frame and ``yaw_std`` its heading σ; placements
    whose Mahalanobis² from it exceeds ``gate`` are not considered. None if the query has no
    wall or nothing lies inside the gate.
    """
    q = np.asarray(query, float)[:, :2]
    n = match.n
    size = fft.next_fast_len(2 * n)
    spec_match = fft.rfft2(match.values, s=(size, size))
    norm_match = float(np.sqrt(np.sum(match.values.astype(float) ** 2)))
    yaw0 = float(np.arctan2(prior[1, 0], prior[0, 0]))
    lags = np.arange(size)
    lags = np.where(lags < size // 2, lags, lags - size)  # cyclic lag → signed cells
    grid_t = np.stack(np.meshgrid(lags, lags, indexing="ij"), -1) * CELL
    inv_xy = np.linalg.inv(cov_xy + np.eye(2) * CELL**2 / 12)  # a cell's own spread
    d = grid_t - prior[:2, 3]
    m2 = np.einsum("...i,ij,...j->...", d, inv_xy, d)
    best: list[tuple[float, float, np.ndarray]] = []  # per heading: score, yaw, shift map
    for yaw in _headings(yaw0, yaw_std, gate):
        d_yaw = _wrap(yaw - yaw0) / max(yaw_std, 1e-9)
        budget = gate - d_yaw**2
        if budget < 0:
            continue
        image = wall_counts(q @ rot_z(yaw)[:2, :2].T, match.half, n)
        norm = float(np.sqrt(np.sum(image.astype(float) ** 2)))
        if norm == 0 or norm_match == 0:
            continue
        corr = fft.irfft2(spec_match * np.conj(fft.rfft2(image, s=(size, size))), s=(size, size))
        score = np.where(m2 <= budget, corr / (norm * norm_match), -np.inf)
        best.append((float(score.max()), yaw, score))
    if not best or max(b[0] for b in best) <= 0:
        return None
    top, yaw_best, smap = max(best, key=lambda b: b[0])
    t_best = grid_t[np.unravel_index(int(np.argmax(smap)), smap.shape)]
    runner: tuple[float, float, np.ndarray] | None = None
    for peak, yaw, shift_map in sorted(best, key=lambda b: -b[0]):
        if runner is not None and peak <= runner[0]:
            break  # no later heading can beat the runner-up found
        same_heading = abs(_wrap(yaw - yaw_best)) <= YAW_SEP
        found = _other_peak(shift_map, grid_t, t_best if same_heading else None)
        if found is not None and (runner is None or found[0] > runner[0]):
            runner = (found[0], yaw, found[1])
    second = None if runner is None else _placement(runner[1], runner[2], prior, runner[0])
    return Placements(_placement(yaw_best, t_best, prior, top), second)


def _other_peak(
    score: np.ndarray, grid_t: np.ndarray, avoid: np.ndarray | None
) -> tuple[float, np.ndarray] | None:
    """The best local maximum of a heading's scores (farther than PLACE_SEP from ``avoid``).

    Local maxima over a PLACE_SEP neighbourhood, so the shoulder of one broad peak (a
    tunnel's correlation runs along its axis) is not taken for a second place.
    """
    size = 2 * int(np.ceil(PLACE_SEP / CELL)) + 1
    peaks = (score == ndimage.maximum_filter(score, size=size, mode="wrap")) & (score > 0)
    if avoid is not None:
        peaks &= np.linalg.norm(grid_t - avoid, axis=-1) > PLACE_SEP
    if not peaks.any():
        return None
    k = np.unravel_index(int(np.argmax(np.where(peaks, score, -np.inf))), score.shape)
    return float(score[k]), grid_t[k]


def _placement(yaw: float, t: np.ndarray, prior: np.ndarray, score: float) -> Placement:
    T = np.eye(4)
    T[:3, :3] = rot_z(yaw)
    T[:2, 3] = t
    T[2, 3] = prior[2, 3]
    return Placement(T, score)


def _headings(yaw0: float, yaw_std: float, gate: float) -> np.ndarray:
    """The headings to try: the whole circle, or the gate's span around the prior's."""
    span = np.sqrt(gate) * yaw_std
    if span >= np.pi:
        return np.arange(0.0, 2 * np.pi, YAW_STEP)
    k = int(np.ceil(span / YAW_STEP))
    return yaw0 + YAW_STEP * np.arange(-k, k + 1)


def _wrap(a: float) -> float:
    return float((a + np.pi) % (2 * np.pi) - np.pi)
