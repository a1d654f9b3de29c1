"""The results of a suite run as typed data, and their ``results.json`` form.

A cell is built once, from what its process reported and what scoring gave, and never edited
afterwards: a re-scored cell is a new one. ``to_json`` writes exactly the keys (and the key
order) earlier versions wrote, and ``from_json`` reads their files, so ``--resume`` continues
a folder an older luojia left.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal, TypeAlias

from luojia_map.errors import OutputError

RESULTS_JSON = "results.json"

CellStatus = Literal["ok", "failed", "timeout"]
STATUSES: tuple[CellStatus, ...] = ("ok", "failed", "timeout")

#: A value ``json.loads`` can return (and ``write_json_atomic`` can write).
JsonValue: TypeAlias = "bool | int | float | str | list[JsonValue] | dict[str, JsonValue] | None"
JsonObject: TypeAlias = "dict[str, JsonValue]"

#: (sequence, method label): one cell of the table.
CellKey = tuple[str, str]


def _float(value: object) -> float | None:
    """A number read from JSON (null stays None: a figure that was not finite or not measured)."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        return None
    return float(value)


def _int(value: object) -> int | None:
    if isinstance(value, bool) or not isinstance(value, int | float):
        return None
    return int(value)


def _nan(value: object) -> float:
    """A figure that is NaN when not finite (written as null)."""
    number = _float(value)
    return math.nan if number is None else number


def _str(value: object) -> str | None:
    return value if isinstance(value, str) else None


def _strings(value: object) -> list[str]:
    return [v for v in value if isinstance(v, str)] if isinstance(value, list) else []


def with_failure(obj: JsonObject, error: str | None, traceback: str | None) -> JsonObject:
    """``obj`` with the failure's "error" and "traceback" keys, each only when there is one."""
    if error is not None:
        obj["error"] = error
    if traceback is not None:
        obj["traceback"] = traceback
    return obj


@dataclass(frozen=True)
class CellSpeed:
    """How fast a method ran on a sequence (measured in the method's own process)."""

    scans_per_s: float | None = None
    realtime_factor: float | None = None
    peak_memory_mb: float | None = None
    wall_s: float | None = None
    scans: int | None = None

    @staticmethod
    def from_stats(stats: Mapping[str, object]) -> CellSpeed:
        """The speed figures among a method's run statistics (or a results.json cell)."""
        return CellSpeed(
            scans_per_s=_float(stats.get("scans_per_s")),
            realtime_factor=_float(stats.get("realtime_factor")),
            peak_memory_mb=_float(stats.get("peak_memory_mb")),
            wall_s=_float(stats.get("wall_s")),
            scans=_int(stats.get("scans")),
        )


@dataclass(frozen=True)
class CellScores:
    """The evo-equal figures of a trajectory against its sequence's ground truth.

    RPE figures are NaN when the matched path is shorter than one segment (null in JSON).
    """

    ate_rmse_m: float
    rpe_trans_pct: float
    rpe_rot_deg_per_m: float
    ate_max_m: float
    rpe_pairs: int
    matched_poses: int
    estimate_poses: int
    path_length_m: float

    @staticmethod
    def from_json(obj: Mapping[str, object]) -> CellScores | None:
        """The scores of a results.json cell; None when it was not scored (no ground truth)."""
        ate = _float(obj.get("ate_rmse_m"))
        if ate is None or "ate_max_m" not in obj:
            return None
        return CellScores(
            ate_rmse_m=ate,
            rpe_trans_pct=_nan(obj.get("rpe_trans_pct")),
            rpe_rot_deg_per_m=_nan(obj.get("rpe_rot_deg_per_m")),
            ate_max_m=_nan(obj.get("ate_max_m")),
            rpe_pairs=_int(obj.get("rpe_pairs")) or 0,
            matched_poses=_int(obj.get("matched_poses")) or 0,
            estimate_poses=_int(obj.get("estimate_poses")) or 0,
            path_length_m=_nan(obj.get("path_length_m")),
        )


@dataclass(frozen=True)
class EvalCell:
    """One (sequence, method) cell of a suite: its status, figures and trajectory file."""

    sequence: str
    method: str
    status: CellStatus
    speed: CellSpeed = field(default_factory=CellSpeed)
    scores: CellScores | None = None  # None: failed, timed out, or no ground truth
    trajectory: str | None = None  # relative to the output folder, POSIX separators
    error: str | None = None
    traceback: str | None = None

    @property
    def key(self) -> CellKey:
        return (self.sequence, self.method)

    @property
    def ok(self) -> bool:
        return self.status == "ok"

    def to_json(self) -> JsonObject:
        """The results.json object: the table's keys always, the rest only when they apply."""
        s, sc = self.speed, self.scores
        obj: JsonObject = {
            "sequence": self.sequence,
            "method": self.method,
            "status": self.status,
            "ate_rmse_m": sc.ate_rmse_m if sc else None,
            "rpe_trans_pct": sc.rpe_trans_pct if sc else None,
            "rpe_rot_deg_per_m": sc.rpe_rot_deg_per_m if sc else None,
            "scans_per_s": s.scans_per_s,
            "realtime_factor": s.realtime_factor,
            "peak_memory_mb": s.peak_memory_mb,
            "wall_s": s.wall_s,
            "scans": s.scans,
            "trajectory": self.trajectory,
        }
        if sc is not None:
            obj.update(
                ate_max_m=sc.ate_max_m,
                rpe_pairs=sc.rpe_pairs,
                matched_poses=sc.matched_poses,
                estimate_poses=sc.estimate_poses,
                path_length_m=sc.path_length_m,
            )
        return with_failure(obj, self.error, self.traceback)

    @staticmethod
    def from_json(obj: Mapping[str, object]) -> EvalCell | None:
        """A cell of a results.json; None for an entry that is not a finished cell."""
        sequence, method, status = obj.get("sequence"), obj.get("method"), obj.get("status")
        if not isinstance(sequence, str) or not isinstance(method, str) or status not in STATUSES:
            return None
        return EvalCell(
            sequence=sequence,
            method=method,
            status=status,
            speed=CellSpeed.from_stats(obj),
            scores=CellScores.from_json(obj),
            trajectory=_str(obj.get("trajectory")),
            error=_str(obj.get("error")),
            traceback=_str(obj.get("traceback")),
        )


@dataclass(frozen=True)
class SuiteSettings:
    """How the cells were scored and run (the ``settings`` of results.json)."""

    rpe_delta_m: float
    max_diff: float
    timeout_s: float | None
    executor: str
    pairs_from: str = "reference"  # RPE segments on the ground truth's path (evo's flag)
    alignment: str = "se3"

    def to_json(self) -> JsonObject:
        return {
            "rpe_delta_m": self.rpe_delta_m,
            "max_diff": self.max_diff,
            "pairs_from": self.pairs_from,
            "alignment": self.alignment,
            "timeout_s": self.timeout_s,
            "executor": self.executor,
        }


@dataclass
class SuiteResults:
    """A suite run's results document: what was asked, how it was scored, every cell."""

    suite: str
    manifest: str | None
    luojia_version: str
    settings: SuiteSettings
    methods: list[str]
    method_setup: dict[str, str]
    sequences: list[str]
    cells: list[EvalCell] = field(default_factory=list)

    def keys(self) -> list[CellKey]:
        """Every (sequence, method) of the table, in table order."""
        return [(s, m) for s in self.sequences for m in self.methods]

    def cell_map(self) -> dict[CellKey, EvalCell]:
        return {c.key: c for c in self.cells}

    def put(self, cell: EvalCell) -> None:
        """Add a cell (replacing one with the same key) and keep the cells in table order."""
        rank = {k: i for i, k in enumerate(self.keys())}
        cells = [c for c in self.cells if c.key != cell.key] + [cell]
        self.cells = sorted(cells, key=lambda c: rank.get(c.key, len(rank)))

    def to_json(self) -> JsonObject:
        return {
            "suite": self.suite,
            "manifest": self.manifest,
            "luojia_version": self.luojia_version,
            "settings": self.settings.to_json(),
            "methods": list(self.methods),
            "method_setup": dict(self.method_setup),
            "sequences": list(self.sequences),
            "cells": [c.to_json() for c in self.cells],
        }


@dataclass(frozen=True)
class PreviousResults:
    """What an earlier run left in the output folder, as far as ``--resume`` uses it."""

    methods: list[str]
    sequences: list[str]
    method_setup: dict[str, str]
    rpe_delta_m: float | None  # None: not recorded (then taken as unchanged)
    max_diff: float | None
    cells: list[EvalCell]


def read_previous(path: Path) -> PreviousResults:
    """Read a results.json for ``--resume``; OutputError if it is not one."""
    try:
        doc = json.loads(path.read_text())
        raw_cells = doc["cells"]
        if not isinstance(doc, dict) or not isinstance(raw_cells, list):
            raise TypeError("no list of cells")
    except (ValueError, KeyError, TypeError) as exc:
        raise OutputError(f"{path} is not a luojia results file ({exc}); use --force") from None
    settings = doc.get("settings")
    settings = settings if isinstance(settings, dict) else {}
    setup = doc.get("method_setup")
    cells = [EvalCell.from_json(c) for c in raw_cells if isinstance(c, dict)]
    return PreviousResults(
        methods=_strings(doc.get("methods")),
        sequences=_strings(doc.get("sequences")),
        method_setup={
            k: v
            for k, v in (setup if isinstance(setup, dict) else {}).items()
            if isinstance(v, str)
        },
        rpe_delta_m=_float(settings.get("rpe_delta_m")),
        max_diff=_float(settings.get("max_diff")),
        cells=[c for c in cells if c is not None],
    )
