"""The walk over the submaps in time order: candidates, registrations and their verdicts.

For each query submap: the graph's priors to every earlier submap (:mod:`.search`), the
candidates inside their gate, ICP's starting poses (the prior, or the place search of
:mod:`.place` where the prior is too wide), the registrations and their tests
(:mod:`.verify`), the pairwise check between closures of one query; accepted closures join
the graph at once, so the next queries' priors run through them.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import replace

import numpy as np

from luojia_map.config import LoopClosureConfig
from luojia_map.geometry import invert_pose, matrix_to_quat
from luojia_map.loop.edges import Edge
from luojia_map.loop.graph import optimise
from luojia_map.loop.place import WallImage, search, wall_image
from luojia_map.loop.report import ClosureRecord
from luojia_map.loop.se3 import pose_error
from luojia_map.loop.search import (
    GraphPriors,
    Priors,
    candidates,
    consistent_with_prior,
    pairwise_chi2,
)
from luojia_map.loop.submaps import Submap
from luojia_map.loop.verify import Fit, Surface, register, why_rejected

#: Submaps whose normals stay computed between queries (a revisit matches a few, many times).
_SURFACES_KEPT = 64


def refused(rec: ClosureRecord, reason: str) -> ClosureRecord:
    """The record of a closure refused for ``reason``."""
    return replace(rec, accepted=False, reason=reason)


class ClosureSearch:
    """The walk over the submaps in time order (see :meth:`run`)."""

    def __init__(
        self, cfg: LoopClosureConfig, submaps: list[Submap], frames: np.ndarray, chain: list[Edge]
    ) -> None:
        self.cfg = cfg
        self.submaps = submaps
        self.graph = GraphPriors(frames, chain) if len(submaps) > 1 else None
        self.chain = chain
        self.travel = np.array([s.travel for s in submaps])
        self._images: dict[int, WallImage] = {}
        self._surfaces: OrderedDict[int, Surface] = OrderedDict()
        self.unconstrained = 0  # query submaps skipped: their planes leave a direction free

    def run(self) -> tuple[list[ClosureRecord], list[Edge], list[int]]:
        """Every closure tried, the loop edges accepted, and each edge's record index."""
        records: list[ClosureRecord] = []
        loops: list[Edge] = []
        record_of: list[int] = []
        if self.graph is None:
            return records, loops, record_of
        for q in range(len(self.submaps)):
            priors = self.graph.from_node(q)
            found = candidates(q, priors, self.travel, self.cfg)
            if found and self._surface(q).constraint < self.cfg.min_constraint:
                self.unconstrained += 1  # a plain gallery: no registration can place it
                continue
            tried = [
                self._verify(q, j, priors, starts) for j, starts in self._places(q, found, priors)
            ]
            fits = [(len(records) + n, edge) for n, (_, edge) in enumerate(tried) if edge]
            records.extend(rec for rec, _ in tried)
            if not self._pairwise_consistent([edge for _, edge in fits]):
                for i, _ in fits:
                    records[i] = refused(records[i], "inconsistent")
                continue
            if not fits:
                continue
            loops += [edge for _, edge in fits]
            record_of += [i for i, _ in fits]
            kept = self._prune(q, loops)
            for i, ok in zip(record_of, kept, strict=True):
                if not ok:
                    records[i] = refused(records[i], "pruned")
            loops = [e for e, ok in zip(loops, kept, strict=True) if ok]
            record_of = [i for i, ok in zip(record_of, kept, strict=True) if ok]
            self.graph.set_loops(loops)
        return records, loops, record_of

    def _prune(self, q: int, loops: list[Edge]) -> list[bool]:
        """Which closures survive the line process on the graph so far (nodes 0..q).

        Run after every query that adds closures, so a closure the rest of the graph
        refutes leaves at once and never routes a later query's prior.
        """
        assert self.graph is not None
        _, kept = optimise(self.graph.frames[: q + 1], self.chain[:q], loops, self.cfg.prune_chi2)
        return kept

    def _surface(self, j: int) -> Surface:
        """Submap j's cloud with normals, kept for the next queries (a bounded cache)."""
        if j in self._surfaces:
            self._surfaces.move_to_end(j)
        else:
            self._surfaces[j] = Surface.of(self.submaps[j].points, self.cfg.submap_voxel)
            if len(self._surfaces) > _SURFACES_KEPT:
                self._surfaces.popitem(last=False)
        return self._surfaces[j]

    def _image(self, j: int) -> WallImage:
        if j not in self._images:
            half = self.cfg.submap_range + self.cfg.submap_travel
            self._images[j] = wall_image(self.submaps[j].points, half)
        return self._images[j]

    def _places(
        self, q: int, found: list[int], priors: Priors
    ) -> list[tuple[int, list[np.ndarray]]]:
        """The candidates worth registering with their starting poses: those the place
        search ranks below ``place_keep`` of the query's best place are dropped unverified."""
        starts = [(j, *self._starts(q, j, priors)) for j in found]
        scores = [score for _, _, score in starts if score is not None]
        floor = self.cfg.place_keep * max(scores) if scores else 0.0
        return [(j, s) for j, s, score in starts if s and (score is None or score >= floor)]

    def _starts(self, q: int, j: int, priors: Priors) -> tuple[list[np.ndarray], float | None]:
        """ICP's starting poses: the prior where it is sure enough, else the place search's
        best placement, and the runner-up when it scores nearly as well (both are tried);
        with the place search's score (None: the prior is used)."""
        cfg = self.cfg
        cov_t = priors.position_cov(j)
        yaw_std = float(np.sqrt(max(priors.cov[j, 2, 2], 0.0)))
        sure = 3 * np.sqrt(np.linalg.eigvalsh(cov_t)[-1]) <= cfg.icp_reach
        if sure and 3 * yaw_std <= np.radians(cfg.icp_reach_deg):
            return [priors.T[j]], None
        query = self.submaps[q].points
        found = search(query, self._image(j), priors.T[j], cov_t[:2, :2], yaw_std, cfg.gate_chi2)
        if found is None:
            return [], None
        if found.runner_up is not None and found.ratio >= cfg.ambiguity:
            return [found.best.T, found.runner_up.T], found.best.score
        return [found.best.T], found.best.score

    def _fit(
        self, q: int, j: int, start: np.ndarray, priors: Priors
    ) -> tuple[Fit | None, str | None]:
        """One registration from ``start`` and the first test it fails (None: it passes)."""
        fit = register(self.submaps[q].points, self._surface(j), start, self.cfg)
        reason = why_rejected(fit, self.cfg)
        if fit is not None and reason is None:
            c2 = consistent_with_prior(priors.T[j], priors.cov[j], fit.T, fit.cov)
            reason = "prior" if c2 > self.cfg.prune_chi2 else None
        return fit, reason

    def _verify(
        self, q: int, j: int, priors: Priors, starts: list[np.ndarray]
    ) -> tuple[ClosureRecord, Edge | None]:
        """Register query q onto candidate j from each start and judge the fits; the record,
        and the edge if kept.

        Two starting poses that both end in an acceptable fit at different places make the
        closure ambiguous: the two visits could be either, so neither is believed.
        """
        tried = [self._fit(q, j, start, priors) for start in starts]
        good = [fit for fit, why in tried if fit is not None and why is None]
        fit, reason = tried[0]
        if good:
            fit, reason = good[0], None
            if len(good) > 1 and _apart(good[0].T, good[1].T):
                reason = "ambiguous"
        T = fit.T if fit is not None else starts[0]
        return self._record(q, j, priors, fit, T, reason), (
            Edge(q, j, fit.T, fit.cov) if fit is not None and reason is None else None
        )

    def _record(
        self,
        q: int,
        j: int,
        priors: Priors,
        fit: Fit | None,
        T: np.ndarray | None,
        reason: str | None,
    ) -> ClosureRecord:
        """The report's entry for one candidate (T: the fit, or the start it came from)."""
        query, match = self.submaps[q], self.submaps[j]
        err = pose_error(priors.T[j], T) if T is not None else None
        return ClosureRecord(
            t_query=query.stamp,
            t_match=match.stamp,
            translation_m=float(np.linalg.norm(err[3:])) if err is not None else None,
            rotation_deg=float(np.degrees(np.linalg.norm(err[:3]))) if err is not None else None,
            overlap=fit.overlap if fit is not None else None,
            accepted=reason is None,
            reason=reason,
            rmse_m=fit.rmse if fit is not None else None,
            relative_pose=_body_relative(match, query, T) if T is not None else None,
        )

    def _pairwise_consistent(self, edges: list[Edge]) -> bool:
        """Whether every two closures of one query agree with the graph between their matches."""
        assert self.graph is not None
        for a in range(len(edges)):
            for b in range(a + 1, len(edges)):
                e1, e2 = edges[a], edges[b]
                pri = self.graph.from_node(e2.target)
                c2 = pairwise_chi2(pri.T[e1.target], pri.cov[e1.target], e1, e2)
                if c2 > self.cfg.prune_chi2:
                    return False
        return True


def _apart(A: np.ndarray, B: np.ndarray) -> bool:
    """Whether two fits put the query at different places (not one place found twice)."""
    e = pose_error(A, B)
    return bool(np.linalg.norm(e[3:]) > 0.5 or np.degrees(np.linalg.norm(e[:3])) > 5.0)


def _body_relative(match: Submap, query: Submap, T: np.ndarray) -> list[float]:
    """The query's body pose in the match's body frame, as the closure ``T`` has it."""
    tilt_m = invert_pose(match.frame) @ match.body
    tilt_q = invert_pose(query.frame) @ query.body
    rel = invert_pose(tilt_m) @ T @ tilt_q
    return [*rel[:3, 3].tolist(), *matrix_to_quat(rel[:3, :3]).tolist()]
