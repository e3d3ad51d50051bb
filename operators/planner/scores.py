"""From a RegionGraph to per-submap relevance, utility and vantage point.

Score semantics.  The clusterer stores in ``RegionNode.score`` the *sum* over the leaves below a
node of the leaves' relevance (paper: "the similarity score of each node is the sum of the scores
of its children").  Sums grow with the number of leaves, so a big submap of floor and walls would
outscore a small one holding the object.  We therefore normalise per node:

- ``mean`` (default): the node's ``mean_score`` — the clusterer's sample-count-weighted mean leaf
  relevance — when the producer fills it in, else ``score / n_leaves(node)``, the unweighted mean
  leaf relevance (``n_leaves`` counted from the ``children`` lists; a node without children is a
  leaf).  Either is on the scale of the relevance function itself (for ``pairwise``: 0.5 =
  indifferent, 1 = the task), so one threshold fits every level;
- ``leaf_mean``: always ``score / n_leaves`` (ignores ``mean_score``);
- ``sum``: the raw score (use when scores are already per-node relevances).

A submap's relevance is the best relevance among its non-root nodes (regions and leaves: one
relevant object among many indifferent ones would vanish in its region's mean) that are not yet
visited — a visited node takes everything below it along — (its
root when it has none; for a submap sent without its tree, its own ``mean_score`` or ``score``) — the region
we would go and look at, its *vantage* node.  Its utility for the budgeted search is
``max(0, relevance - threshold)``: only submaps above the relevance threshold pull the robot; when
none does, the planner explores.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

NORMALISATIONS = ("mean", "leaf_mean", "sum")


@dataclass
class SubmapScores:
    ids: list[int]                  # submap ids, in the order of the arrays
    anchors: np.ndarray             # M×3
    relevance: np.ndarray           # M (-inf: nothing left to look at)
    utility: np.ndarray             # M
    vantage: np.ndarray             # M×3 position of the vantage node (anchor when none)
    vantage_id: list[int]           # region id of the vantage node (-1 = anchor)
    regions: "_BySubmap"            # .get(submap id) -> [(region id, xyz, relevance)]


def leaf_counts(regions: list) -> dict[int, int]:
    """Leaves below each inner node, from the children lists, deepest levels first (a node that is
    not in the result is a leaf: 1)."""
    ids = {r.id for r in regions}
    counts: dict[int, int] = {}
    for r in sorted((r for r in regions if r.children), key=lambda r: -r.level):
        kids = [k for k in r.children if k in ids]
        counts[r.id] = sum(counts.get(k, 1) for k in kids) if kids else 1
    return counts


class _BySubmap:
    """Region nodes of each submap, on demand (only the submaps of a plan are ever asked for)."""

    def __init__(self, table: "RegionTable") -> None:
        self._t = table
        self._order = np.argsort(table.reg_sub, kind="stable")
        self._bounds = np.searchsorted(table.reg_sub[self._order], np.arange(len(table.sub_ids) + 1))
        self._index = {sid: i for i, sid in enumerate(table.sub_ids)}

    def get(self, sid: int, default=None) -> list[tuple[int, np.ndarray, float]]:
        i = self._index.get(sid)
        if i is None:
            return [] if default is None else default
        t = self._t
        ks = self._order[self._bounds[i]:self._bounds[i + 1]]
        return [(int(t.reg_ids[k]), t.reg_pos[k], float(t.reg_rel[k])) for k in ks]


def _xyz(vals: list) -> np.ndarray:
    try:
        return np.array(vals, np.float64).reshape(-1, 3)
    except ValueError:                       # ragged: pad or cut each to 3
        return np.array([(list(v) + [0.0, 0.0, 0.0])[:3] for v in vals], np.float64).reshape(-1, 3)


class RegionTable:
    """The parts of a RegionGraph the planner needs, as arrays, computed once per message."""

    def __init__(self, graph, normalisation: str = "mean") -> None:
        if normalisation not in NORMALISATIONS:
            raise ValueError(f"unknown score normalisation {normalisation!r} (one of {', '.join(NORMALISATIONS)})")
        self.graph = graph
        self.normalisation = normalisation
        self.sub_ids = [s.id for s in graph.submaps]
        sub_index = {sid: i for i, sid in enumerate(self.sub_ids)}
        self.anchors = _xyz([s.anchor for s in graph.submaps])
        regions = graph.regions
        # the producer's count-weighted means, when it sends them
        weighted = normalisation == "mean" and any(getattr(r, "mean_score", 0.0) or getattr(r, "max_score", 0.0)
                                                   for r in regions)
        self.sub_score = np.array([float(getattr(s, "mean_score", 0.0) if weighted else s.score)
                                   for s in graph.submaps], np.float64)
        self._kids = {r.id: r.children for r in regions}
        leaves = leaf_counts(regions) if normalisation == "leaf_mean" or (normalisation == "mean" and not weighted) else {}
        has_below = set(r.submap_id for r in regions if r.level > 0)
        # candidate vantage nodes: non-root nodes, or the root when a submap has nothing below it
        cand = [r for r in regions if r.submap_id in sub_index and (r.level > 0 or r.submap_id not in has_below)]
        self.reg_ids = np.array([r.id for r in cand], np.int64)
        self.reg_sub = np.array([sub_index[r.submap_id] for r in cand], np.int64)
        self.reg_pos = _xyz([r.position for r in cand])
        if weighted:
            sc = np.array([float(r.mean_score) for r in cand], np.float64)
        else:
            sc = np.array([float(r.score) for r in cand], np.float64)
            if normalisation != "sum":
                sc = sc / np.maximum(1, np.array([leaves.get(r.id, 1) for r in cand], np.float64))
        self.weighted = weighted
        self.reg_rel = sc
        self.has_tree = np.zeros(len(self.sub_ids), bool)
        self.has_tree[self.reg_sub] = True
        self.regions = _BySubmap(self)

    def below(self, rid: int) -> list[int]:
        """Every node under ``rid`` (looking at a region means looking at what it holds)."""
        out, stack, seen = [], list(self._kids.get(rid, ())), set()
        while stack:
            k = stack.pop()
            if k in seen:
                continue
            seen.add(k)
            out.append(k)
            stack.extend(self._kids.get(k, ()))
        return out

    def scores(self, threshold: float, visited_regions: set[int] | None = None, scores_valid: bool = True,
               visited_submaps: set[int] | None = None,
               excluded_xy: list[tuple] | None = None, target_threshold: float | None = None,
               target_bonus: float = 0.0) -> SubmapScores:
        """Per-submap relevance and utility.  ``scores_valid=False`` (the graph was scored for
        another task) zeroes every utility.  Nodes within ``(x, y, radius)`` of ``excluded_xy``
        (places already looked at, or given up) count as visited; an entry ``(x, y, radius,
        keep_above)`` spares the nodes scoring ``keep_above`` or more (the robot looked at the
        couch, not yet at the cushion on it).  A submap whose relevance reaches
        ``target_threshold`` (the thing itself, not an association) gets ``target_bonus`` on top
        of its utility."""
        m = len(self.sub_ids)
        rel = np.where(self.reg_rel == self.reg_rel, self.reg_rel, -np.inf)    # NaN -> -inf
        if visited_regions:
            vis = set(visited_regions)
            for v in visited_regions:
                vis.update(self.below(v))
            rel = np.where(np.isin(self.reg_ids, np.fromiter(vis, np.int64)), -np.inf, rel)
        if excluded_xy:
            for e in excluded_xy:
                x, y, r = e[:3]
                hit = np.hypot(self.reg_pos[:, 0] - x, self.reg_pos[:, 1] - y) <= r
                if len(e) > 3:
                    hit &= ~(rel >= e[3])
                rel = np.where(hit, -np.inf, rel)
        best = np.full(m, -np.inf)
        np.maximum.at(best, self.reg_sub, rel)
        vantage = self.anchors.copy()
        vid = [-1] * m
        if len(rel):
            # the argmax within each submap: sort by (submap, relevance) and take each last
            order = np.lexsort((rel, self.reg_sub))
            last = np.r_[self.reg_sub[order][1:] != self.reg_sub[order][:-1], True]
            for k in order[last]:
                if np.isfinite(rel[k]):
                    s = int(self.reg_sub[k])
                    vantage[s] = self.reg_pos[k]
                    vid[s] = int(self.reg_ids[k])
        # submaps without a tree: their own score stands for them
        bare = ~self.has_tree
        if bare.any():
            vs = visited_submaps or set()
            for s in np.flatnonzero(bare):
                ok = self.sub_ids[s] not in vs and not _excluded(self.anchors[s], excluded_xy)
                best[s] = self.sub_score[s] if ok else -np.inf
        util = np.where(np.isfinite(best), np.maximum(0.0, best - threshold), 0.0)
        if target_threshold is not None and target_bonus:
            util = util + np.where(np.isfinite(best) & (best >= target_threshold) & (util > 0), target_bonus, 0.0)
        if not scores_valid:
            util = np.zeros_like(util)
        return SubmapScores(ids=list(self.sub_ids), anchors=self.anchors, relevance=best, utility=util,
                            vantage=vantage, vantage_id=vid, regions=self.regions)


def _excluded(p: np.ndarray, excl: list[tuple] | None) -> bool:
    return bool(excl) and any(np.hypot(p[0] - e[0], p[1] - e[1]) <= e[2] for e in excl)


def submap_scores(graph, threshold: float, normalisation: str = "mean",
                  visited_regions: set[int] | None = None, scores_valid: bool = True,
                  visited_submaps: set[int] | None = None,
                  excluded_xy: list[tuple] | None = None, target_threshold: float | None = None,
                  target_bonus: float = 0.0) -> SubmapScores:
    """One-shot :meth:`RegionTable.scores` of a ``RegionGraph`` message."""
    return RegionTable(graph, normalisation).scores(threshold, visited_regions, scores_valid,
                                                    visited_submaps, excluded_xy, target_threshold, target_bonus)
