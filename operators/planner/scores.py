"""From a RegionGraph to per-submap relevance, utility and vantage point.

Score semantics.  The clusterer stores in ``RegionNode.score`` the *sum* over the leaves below a
node of the leaves' relevance (paper: "the similarity score of each node is the sum of the scores
of its children").  Sums grow with the number of leaves, so a big submap of floor and walls would
outscore a small one holding the object.  We therefore normalise per node:

- ``mean`` (default): ``relevance(node) = score / n_leaves(node)``, the mean leaf relevance, on the
  scale of the relevance function itself (for ``pairwise``: 0.5 = indifferent, 1 = the task);
  ``n_leaves`` is counted from the ``children`` lists (a node without children is a leaf);
- ``sum``: the raw score (use when scores are already per-node relevances).

A submap's relevance is the best relevance among its non-root nodes that are not yet visited (its
root when it has none) — the region we would go and look at, its *vantage* node.  Its utility for
the budgeted search is ``max(0, relevance - threshold)``: only submaps above the relevance
threshold pull the robot; when none does, the planner explores.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

NORMALISATIONS = ("mean", "sum")


@dataclass
class SubmapScores:
    ids: list[int]                  # submap ids, in the order of the arrays
    anchors: np.ndarray             # M×3
    relevance: np.ndarray           # M
    utility: np.ndarray             # M
    vantage: np.ndarray             # M×3 position of the vantage node (anchor when none)
    vantage_id: list[int]           # region id of the vantage node (-1 = anchor)
    regions: dict[int, list[tuple[int, np.ndarray, float]]]   # submap id -> (region id, xyz, relevance)


def _excluded(p: np.ndarray, excl: list[tuple[float, float, float]] | None) -> bool:
    return bool(excl) and any(np.hypot(p[0] - x, p[1] - y) <= r for x, y, r in excl)


def leaf_counts(regions: list) -> dict[int, int]:
    by_id = {r.id: r for r in regions}
    memo: dict[int, int] = {}

    def count(i: int, depth: int = 0) -> int:
        if i in memo:
            return memo[i]
        node = by_id[i]
        kids = [k for k in node.children if k in by_id]
        if not kids or depth > 64:
            memo[i] = 1
        else:
            memo[i] = sum(count(k, depth + 1) for k in kids)
        return memo[i]

    return {i: count(i) for i in by_id}


def submap_scores(graph, threshold: float, normalisation: str = "mean",
                  visited_regions: set[int] | None = None, scores_valid: bool = True,
                  visited_submaps: set[int] | None = None,
                  excluded_xy: list[tuple[float, float, float]] | None = None) -> SubmapScores:
    """Per-submap relevance/utility of a ``RegionGraph`` message. ``scores_valid=False`` (the graph
    was scored for another task) zeroes every utility.  Nodes within ``(x, y, radius)`` of
    ``excluded_xy`` (places already looked at, or given up) count as visited."""
    if normalisation not in NORMALISATIONS:
        raise ValueError(f"unknown score normalisation {normalisation!r} (one of {', '.join(NORMALISATIONS)})")
    visited = visited_regions or set()
    visited_sm = visited_submaps or set()
    leaves = leaf_counts(graph.regions) if normalisation == "mean" else {}
    per_submap: dict[int, list[tuple[int, np.ndarray, float, int]]] = {}
    for r in graph.regions:
        rel = r.score / max(1, leaves.get(r.id, 1)) if normalisation == "mean" else r.score
        pos = np.asarray((list(r.position) + [0.0, 0.0, 0.0])[:3], np.float64)
        per_submap.setdefault(r.submap_id, []).append((r.id, pos, float(rel), r.level))
    ids, anchors, rel, vant, vid = [], [], [], [], []
    regions_out: dict[int, list[tuple[int, np.ndarray, float]]] = {}
    for s in graph.submaps:
        a = np.asarray((list(s.anchor) + [0.0, 0.0, 0.0])[:3], np.float64)
        nodes = per_submap.get(s.id, [])
        below = [n for n in nodes if n[3] > 0]
        cand = [n for n in (below or nodes) if n[0] not in visited and not _excluded(n[1], excluded_xy)]
        regions_out[s.id] = [(n[0], n[1], n[2]) for n in (below or nodes)]
        if cand:
            best = max(cand, key=lambda n: n[2])
            r_best, p_best, id_best = best[2], best[1], best[0]
        elif nodes:                    # everything here was visited already
            r_best, p_best, id_best = -np.inf, a, -1
        else:                          # no tree: the submap's own score stands for it
            r_best, p_best, id_best = (float(s.score) if s.id not in visited_sm else -np.inf), a, -1
        ids.append(s.id); anchors.append(a); rel.append(r_best); vant.append(p_best); vid.append(id_best)
    relevance = np.asarray(rel, np.float64)
    util = np.where(np.isfinite(relevance), np.maximum(0.0, relevance - threshold), 0.0)
    if not scores_valid:
        util = np.zeros_like(util)
    return SubmapScores(ids=ids, anchors=np.asarray(anchors).reshape(-1, 3), relevance=relevance,
                        utility=util, vantage=np.asarray(vant).reshape(-1, 3), vantage_id=vid,
                        regions=regions_out)
