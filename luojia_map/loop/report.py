"""``report.json["loop_closure"]``: the submaps, every closure tried and what the graph did."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any


@dataclass(frozen=True)
class ClosureRecord:
    """One verified (or refused) loop candidate.

    ``translation_m`` and ``rotation_deg`` are the correction the registration asks for: how
    far it moves the query from where the graph's prior put it relative to the match.
    ``relative_pose`` is the query's IMU body pose in the match's (x y z qx qy qz qw), what a
    ground truth checks; ``reason`` says why a closure was refused (None when accepted).
    """

    t_query: float
    t_match: float
    translation_m: float | None
    rotation_deg: float | None
    overlap: float | None
    accepted: bool
    reason: str | None = None
    rmse_m: float | None = None
    relative_pose: list[float] | None = None


@dataclass(frozen=True)
class LoopClosureReport:
    """What the loop closure stage did (``enabled`` false: ``--no-loop-closure``)."""

    enabled: bool
    submaps: int = 0
    closures: list[ClosureRecord] = field(default_factory=list)
    max_correction_m: float = 0.0
    optimisation_s: float = 0.0
    search_s: float = 0.0  # candidate search and verification
    submap_mb: float = 0.0  # the submaps' points held in memory at the end
    unconstrained_submaps: int = 0  # queries not searched: their planes leave a direction free
    skipped: str | None = None  # why the stage did not run although enabled

    @property
    def accepted(self) -> list[ClosureRecord]:
        return [c for c in self.closures if c.accepted]

    @property
    def rejected(self) -> int:
        return sum(not c.accepted for c in self.closures)

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "enabled": self.enabled,
            "submaps": self.submaps,
            "closures": [dataclasses.asdict(c) for c in self.closures],
            "rejected": self.rejected,
            "max_correction_m": self.max_correction_m,
            "optimisation_s": self.optimisation_s,
            "search_s": self.search_s,
            "submap_mb": self.submap_mb,
            "unconstrained_submaps": self.unconstrained_submaps,
        }
        if self.skipped is not None:
            out["skipped"] = self.skipped
        return out
