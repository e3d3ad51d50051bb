"""The region graph message: every submap's tree with its scores, and the submap adjacency."""
from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from atlas_flow.messages import Header
from operators.msgs import RegionGraph, RegionNode, SubmapNode

from .scoring import Forest, NodeScores
from .tree import Tree

ID_STRIDE = 1000   # region id = submap_id * ID_STRIDE + local node index

# size-free companions of the summed score (see scoring.py); filled in as soon as the message
# types carry them (proposed fields RegionNode/SubmapNode.mean_score and .max_score)
_NODE_EXTRA = bool({"mean_score", "max_score"} <= set(RegionNode.__struct_fields__))
_SUBMAP_EXTRA = bool({"mean_score", "max_score"} <= set(SubmapNode.__struct_fields__))


def region_id(submap_id: int, local: int) -> int:
    return int(submap_id) * ID_STRIDE + int(local)


def adjacency(anchors: dict[int, np.ndarray], max_distance: float) -> list[tuple[int, int]]:
    """Pairs (a < b) of submaps whose anchors are closer than ``max_distance``."""
    if len(anchors) < 2 or max_distance <= 0:
        return []
    ids = np.array(sorted(anchors))
    pts = np.array([anchors[i] for i in ids], np.float64)
    pairs = cKDTree(pts).query_pairs(max_distance, output_type="ndarray")
    # query_pairs includes distance == r; the contract is "below"
    if pairs.size:
        pairs = pairs[np.linalg.norm(pts[pairs[:, 0]] - pts[pairs[:, 1]], axis=1) < max_distance]
    out = sorted((int(min(ids[a], ids[b])), int(max(ids[a], ids[b]))) for a, b in pairs)
    return out


class NodeCache:
    """The static part of a tree's nodes as Python lists, built once per (re)clustering so a
    re-scored graph only costs the score field per node."""

    def __init__(self, tree: Tree, include_features: bool) -> None:
        sid = tree.submap_id
        n = tree.size
        kids: list[list[int]] = [[] for _ in range(n)]
        for c, p in enumerate(tree.parent.tolist()):
            if p >= 0:
                kids[p].append(region_id(sid, c))
        self.ids = [region_id(sid, i) for i in range(n)]
        self.parents = [region_id(sid, p) if p >= 0 else -1 for p in tree.parent.tolist()]
        self.children = kids
        self.levels = tree.level.tolist()
        self.positions = tree.position.astype(np.float64).tolist()
        self.extents = tree.extent.astype(np.float64).tolist()
        self.counts = tree.count.tolist()
        self.features = tree.feature.astype(np.float64).tolist() if include_features else [[] for _ in range(n)]
        self.submap_id = sid

    def nodes(self, sc: NodeScores) -> list[RegionNode]:
        sid = self.submap_id
        nodes = [RegionNode(id=i, submap_id=sid, level=lv, parent=p, children=ch, position=pos,
                            extent=ext, count=c, score=s, feature=f)
                 for i, lv, p, ch, pos, ext, c, s, f in zip(
                     self.ids, self.levels, self.parents, self.children, self.positions,
                     self.extents, self.counts, sc.score.astype(np.float64).tolist(), self.features)]
        if _NODE_EXTRA:
            for node, m, x in zip(nodes, sc.mean_score.tolist(), sc.max_score.tolist()):
                node.mean_score, node.max_score = m, x
        return nodes


def build_region_graph(forest: Forest, caches: dict[int, NodeCache], anchors: dict[int, np.ndarray],
                       adjacency_distance: float, task: str, header: Header) -> RegionGraph:
    submaps, regions = [], []
    for sid in sorted(forest.trees):
        sc = forest.scores(sid)
        node = SubmapNode(id=sid, anchor=[float(v) for v in anchors[sid]], score=float(sc.score[0]),
                          root=region_id(sid, 0))
        if _SUBMAP_EXTRA:
            node.mean_score, node.max_score = float(sc.mean_score[0]), float(sc.max_score[0])
        submaps.append(node)
        regions.extend(caches[sid].nodes(sc))
    return RegionGraph(header=header, submaps=submaps, regions=regions,
                       adjacency=adjacency(anchors, adjacency_distance), task=task)
