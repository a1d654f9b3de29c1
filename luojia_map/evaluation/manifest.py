"""Evaluation suites as TOML manifests: which recordings, which ground truth, in which convention.

A manifest is meant to be edited by hand (fix the paths to where the dataset lives), so every
path is relative to the manifest file and every unknown key is an error: a typo such as
``ground_truht`` must not silently turn a sequence into one without ground truth (KISS-ICP's
config ignores nested typos; peers.md).
"""

from __future__ import annotations

import os
import sys
from collections.abc import Iterable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from luojia_map.errors import InputError
from luojia_map.evaluation.metrics import DEFAULT_MAX_DIFF, DEFAULT_RPE_DELTA_M
from luojia_map.evaluation.trajectory_io import FORMATS
from luojia_map.sensors import MID360_T_LI

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - 3.10
    import tomli as tomllib

PathLike = str | os.PathLike[str]
Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]
IDENTITY_Q: Quat = (0.0, 0.0, 0.0, 1.0)


def _vec3(values: Iterable[float]) -> Vec3:
    x, y, z = (float(v) for v in values)
    return (x, y, z)


def _quat(values: Iterable[float]) -> Quat:
    x, y, z, w = (float(v) for v in values)
    return (x, y, z, w)


_SEQ_KEYS = {
    "name",
    "path",
    "ground_truth",
    "gt_format",
    "gt_stamps",
    "lidar_topic",
    "imu_topic",
    "imu_units",
    "config",
    "extrinsic_t_li",
    "extrinsic_q_li",
    "gt_frame_t_i",
    "gt_frame_q_i",
    "max_scans",
    "sim",
    "notes",
}
_SUITE_KEYS = {"name", "description", "rpe_delta_m", "max_diff", "source", "notes", "licence"}


@dataclass
class Sequence:
    """One recording of a suite, with everything a method and the scorer need."""

    name: str
    path: Path
    ground_truth: Path | None = None
    gt_format: str = "tum"
    gt_stamps: Path | None = None
    lidar_topic: str | None = None
    imu_topic: str | None = None
    imu_units: str = "auto"
    config: dict[str, Any] = field(default_factory=dict)
    #: LiDAR origin in the IMU (body) frame and the LiDAR→IMU rotation (qx, qy, qz, qw), used
    #: to bring LiDAR-only peers' poses into the body frame the ground truth is given in.
    extrinsic_t_li: Vec3 = field(default_factory=lambda: _vec3(MID360_T_LI))
    extrinsic_q_li: Quat = IDENTITY_Q
    #: The frame the ground truth tracks, as a pose in the IMU frame (T_IG; None: the IMU
    #: itself). Estimates are moved there before scoring: P_G = P_I · T_IG.
    gt_frame_t_i: Vec3 | None = None
    gt_frame_q_i: Quat | None = None
    max_scans: int | None = None
    sim: dict[str, Any] | None = None

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-able form (paths as strings) to hand to a worker process."""
        d = asdict(self)
        for k in ("path", "ground_truth", "gt_stamps"):
            d[k] = None if d[k] is None else str(d[k])
        return d

    @staticmethod
    def from_dict(d: dict[str, Any]) -> Sequence:
        d = dict(d)
        for k in ("path", "ground_truth", "gt_stamps"):
            d[k] = None if d.get(k) is None else Path(d[k])
        d["extrinsic_t_li"] = _vec3(d.get("extrinsic_t_li", MID360_T_LI))
        d["extrinsic_q_li"] = _quat(d.get("extrinsic_q_li", IDENTITY_Q))
        d["gt_frame_t_i"] = None if d.get("gt_frame_t_i") is None else _vec3(d["gt_frame_t_i"])
        d["gt_frame_q_i"] = None if d.get("gt_frame_q_i") is None else _quat(d["gt_frame_q_i"])
        return Sequence(**d)


@dataclass
class Suite:
    """A named list of sequences plus scoring settings."""

    name: str
    path: Path | None
    sequences: list[Sequence]
    rpe_delta_m: float = DEFAULT_RPE_DELTA_M
    max_diff: float = DEFAULT_MAX_DIFF

    def sequence(self, name: str) -> Sequence:
        for s in self.sequences:
            if s.name == name:
                return s
        raise InputError(f"suite {self.name!r} has no sequence {name!r}")


def _numbers(where: str, key: str, value: object, n: int) -> list[float]:
    if not isinstance(value, list) or len(value) != n:
        raise InputError(f"{where}: {key} must be a list of {n} numbers")
    try:
        return [float(v) for v in value]
    except (TypeError, ValueError):
        raise InputError(f"{where}: {key} must be a list of {n} numbers") from None


def _parse_sequence(where: str, raw: Any, base: Path) -> Sequence:
    if not isinstance(raw, dict):
        raise InputError(f"{where}: each [[sequence]] must be a table")
    unknown = set(raw) - _SEQ_KEYS
    if unknown:
        raise InputError(
            f"{where}: unknown key(s) {', '.join(sorted(unknown))} "
            f"(allowed: {', '.join(sorted(_SEQ_KEYS))})"
        )
    for key in ("name", "path"):
        if not isinstance(raw.get(key), str) or not raw[key]:
            raise InputError(f"{where}: '{key}' (a string) is required")
    name = raw["name"]
    where = f"{where} ({name})"
    gt_format = str(raw.get("gt_format", "tum")).lower()
    if gt_format not in FORMATS:
        raise InputError(f"{where}: gt_format must be one of {', '.join(FORMATS)}")

    def rel(key: str) -> Path | None:
        v = raw.get(key)
        if v is None:
            return None
        if not isinstance(v, str):
            raise InputError(f"{where}: {key} must be a path string")
        p = Path(os.path.expanduser(v))
        return p if p.is_absolute() else (base / p).resolve()

    config = raw.get("config", {})
    if not isinstance(config, dict):
        raise InputError(f"{where}: config must be a table of overrides")
    imu_units = str(raw.get("imu_units", "auto"))
    if imu_units not in ("auto", "g", "mps2"):
        raise InputError(f"{where}: imu_units must be auto, g or mps2")
    max_scans = raw.get("max_scans")
    if max_scans is not None and (not isinstance(max_scans, int) or max_scans <= 0):
        raise InputError(f"{where}: max_scans must be a positive integer")
    path = rel("path")
    assert path is not None  # a required string: checked above
    seq = Sequence(
        name=name,
        path=path,
        ground_truth=rel("ground_truth"),
        gt_format=gt_format,
        gt_stamps=rel("gt_stamps"),
        lidar_topic=raw.get("lidar_topic"),
        imu_topic=raw.get("imu_topic"),
        imu_units=imu_units,
        config=config,
        max_scans=max_scans,
        sim=raw.get("sim"),
    )
    if "extrinsic_t_li" in raw:
        seq.extrinsic_t_li = _vec3(_numbers(where, "extrinsic_t_li", raw["extrinsic_t_li"], 3))
    if "extrinsic_q_li" in raw:
        seq.extrinsic_q_li = _quat(_numbers(where, "extrinsic_q_li", raw["extrinsic_q_li"], 4))
    if "gt_frame_t_i" in raw:
        seq.gt_frame_t_i = _vec3(_numbers(where, "gt_frame_t_i", raw["gt_frame_t_i"], 3))
    if "gt_frame_q_i" in raw:
        seq.gt_frame_q_i = _quat(_numbers(where, "gt_frame_q_i", raw["gt_frame_q_i"], 4))
    return seq


def parse_manifest(text: str, base: Path, where: str = "manifest") -> Suite:
    """Parse manifest TOML ``text``; relative paths resolve against ``base``."""
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{where}: not valid TOML ({exc})") from None
    unknown = set(doc) - {"suite", "sequence"}
    if unknown:
        raise InputError(f"{where}: unknown table(s) {', '.join(sorted(unknown))}")
    suite_raw = doc.get("suite", {})
    if not isinstance(suite_raw, dict):
        raise InputError(f"{where}: [suite] must be a table")
    bad = set(suite_raw) - _SUITE_KEYS
    if bad:
        raise InputError(f"{where}: unknown [suite] key(s) {', '.join(sorted(bad))}")
    seq_raw = doc.get("sequence", [])
    if not isinstance(seq_raw, list) or not seq_raw:
        raise InputError(f"{where}: no [[sequence]] entries")
    seqs = [_parse_sequence(f"{where}: sequence {i + 1}", r, base) for i, r in enumerate(seq_raw)]
    names = [s.name for s in seqs]
    dup = {n for n in names if names.count(n) > 1}
    if dup:
        raise InputError(f"{where}: duplicate sequence name(s) {', '.join(sorted(dup))}")
    try:
        delta = float(suite_raw.get("rpe_delta_m", DEFAULT_RPE_DELTA_M))
        max_diff = float(suite_raw.get("max_diff", DEFAULT_MAX_DIFF))
    except (TypeError, ValueError):
        raise InputError(f"{where}: rpe_delta_m and max_diff must be numbers") from None
    if delta <= 0 or max_diff <= 0:
        raise InputError(f"{where}: rpe_delta_m and max_diff must be positive")
    return Suite(
        name=str(suite_raw.get("name", Path(where).stem)),
        path=None,
        sequences=seqs,
        rpe_delta_m=delta,
        max_diff=max_diff,
    )


def load_manifest(path: PathLike) -> Suite:
    """Read a suite manifest from a TOML file."""
    p = Path(path)
    if not p.is_file():
        raise InputError(f"{p}: manifest not found")
    suite = parse_manifest(p.read_text(encoding="utf-8"), p.resolve().parent, where=str(p))
    suite.path = p.resolve()
    return suite


#: Laps of a generated mine flight: the second lap revisits what the first mapped.
MINE_LAPS = 2


def synthetic_manifest_text(
    scenes: tuple[str, ...],
    profiles: tuple[str, ...],
    seeds: tuple[int, ...],
    subdir: str = "synthetic",
    suffix: str = ".bag",
) -> str:
    """The manifest of a generated suite (scenes × profiles × seeds) as TOML text.

    ``luojia datasets make synthetic`` writes exactly this next to the recordings it makes,
    and ``datasets/synthetic.toml`` in the repository is this text for the defaults.
    """
    lines = [
        "# Generated suite: the simulator's scenes x profiles x seeds (Livox MID-360 model).",
        "# Make the recordings with `luojia datasets make synthetic` (see README), then run",
        "# `luojia eval datasets/synthetic.toml`. Ground truth: IMU body pose at every IMU stamp",
        "# and every scan end time, first pose = identity, world z up (TUM, %.9f stamps).",
        "",
        "[suite]",
        'name = "synthetic"',
        "rpe_delta_m = 1.0",
        "",
    ]
    for scene in scenes:
        for profile in profiles:
            for seed in seeds:
                name = f"{scene}-{profile}-s{seed}"
                # a mine flight is two laps of its ring (its length follows the seed)
                laps = f", laps = {MINE_LAPS}" if scene == "mine" else ""
                lines += [
                    "[[sequence]]",
                    f'name = "{name}"',
                    f'path = "{subdir}/{name}{suffix}"',
                    f'ground_truth = "{subdir}/{name}.gt.tum"',
                    'gt_format = "tum"',
                    'lidar_topic = "/livox/lidar"',
                    'imu_topic = "/livox/imu"',
                    f'sim = {{ scene = "{scene}", profile = "{profile}", seed = {seed}{laps} }}',
                    "",
                ]
    return "\n".join(lines)
