"""The loop closure stage: the estimator's per-scan results in, a corrected pose per scan out.

:meth:`LoopClosure.add` takes each scan as the filter gives it (time, pose, the 6×6 pose block
of P, deskewed points) and builds the submaps (:mod:`.submaps`); :meth:`LoopClosure.finish`
composes the odometry edges (:mod:`.edges`), walks the submaps in time order looking for
closures (:mod:`.search`, :mod:`.place`, :mod:`.verify`), optimises the graph
(:mod:`.graph`) and returns every scan's corrected pose with the report. Closures are
searched with the closures already accepted in the graph, so after the first return to a
place the gate of the next submaps is tight again.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from luojia_map.config import LoopClosureConfig
from luojia_map.geometry import matrix_to_quat
from luojia_map.loop.report import LoopClosureReport
from luojia_map.loop.submaps import StageScan, SubmapBuilder
from luojia_map.types import Trajectory

if TYPE_CHECKING:
    from luojia_map.loop.rebuild import ScanSpool


@dataclass
class LoopOutcome:
    """Every scan's pose before and after the graph, the report and the closures to draw."""

    stamps: np.ndarray
    odometry: np.ndarray  # (N, 4, 4) the filter's body poses
    poses: np.ndarray  # (N, 4, 4) optimised
    report: LoopClosureReport
    segments: np.ndarray  # (K, 2, 3) each accepted closure: query and match positions

    @property
    def moved(self) -> bool:
        """Whether the graph changed any pose (otherwise the filter's outputs stand)."""
        return bool(self.report.accepted) and self.report.max_correction_m > 0

    def trajectory(self, meta: dict[str, Any]) -> Trajectory:
        quats = matrix_to_quat(self.poses[:, :3, :3]) if len(self.poses) else np.zeros((0, 4))
        return Trajectory(self.stamps.copy(), self.poses[:, :3, 3].copy(), quats, dict(meta))


class LoopClosure:
    """Collects the run's submaps, then closes its loops (see the module doc)."""

    def __init__(self, cfg: LoopClosureConfig, spool: ScanSpool | None = None) -> None:
        self.cfg = cfg
        self.spool = spool  # the kept scans the map is rebuilt from (None: poses only)
        self._builder = SubmapBuilder(cfg)

    def add(self, scan: StageScan) -> None:
        """One scan from the estimator (``run_odometry``'s ``on_scan``) or anything shaped so."""
        self._builder.add(scan)
        if self.spool is not None:
            self.spool.append(scan.R, scan.p, scan.origin, scan.points_world, scan.intensity)

    def odometry_poses(self) -> np.ndarray:
        """(N, 4, 4) the filter's body pose of every scan added so far."""
        return self._builder.track.arrays()[1]

    def finish(self) -> LoopOutcome:
        """Search, verify and optimise; every scan's corrected pose and the report."""
        # open3d and scipy load here, not when the stage is made: a Ctrl-C during the scan
        # loop must never land in the middle of an extension's import (nor may a thread's
        # import hold the GIL while the scans are mapped: tried, it cut the first second's
        # scans from ~130 to ~20 on the lab)
        from luojia_map.loop.edges import odometry_edges
        from luojia_map.loop.graph import optimise, scan_poses
        from luojia_map.loop.walk import ClosureSearch, refused

        submaps = self._builder.finish()
        stamps, poses, _, submap_of = self._builder.track.arrays()
        t0 = time.perf_counter()
        frames = np.array([s.frame for s in submaps]).reshape(-1, 4, 4)
        chain = odometry_edges(submaps, self._builder.track)
        walk = ClosureSearch(self.cfg, submaps, frames, chain)
        records, loops, record_of = walk.run()
        t1 = time.perf_counter()
        optimised = frames
        if loops:
            optimised, kept = optimise(frames, chain, loops, self.cfg.prune_chi2)
            for i, ok in zip(record_of, kept, strict=True):
                if not ok:
                    records[i] = refused(records[i], "pruned")
        t2 = time.perf_counter()
        anchors = np.array([s.anchor_scan for s in submaps], np.int64)
        corrected = scan_poses(stamps, poses, submap_of, anchors, frames, optimised)
        moved = np.linalg.norm(corrected[:, :3, 3] - poses[:, :3, 3], axis=1)
        accepted = [loops[n] for n, i in enumerate(record_of) if records[i].accepted]
        report = LoopClosureReport(
            enabled=True,
            submaps=len(submaps),
            closures=records,
            max_correction_m=float(moved.max()) if len(moved) and accepted else 0.0,
            optimisation_s=t2 - t1,
            search_s=t1 - t0,
            submap_mb=sum(s.nbytes for s in submaps) / 2**20,
            unconstrained_submaps=walk.unconstrained,
        )
        ends = [(submaps[e.source].anchor_scan, submaps[e.target].anchor_scan) for e in accepted]
        segments = np.array([corrected[list(pair), :3, 3] for pair in ends]).reshape(-1, 2, 3)
        if not accepted:
            corrected = poses.copy()
        return LoopOutcome(stamps, poses, corrected, report, segments)
