"""The metric-semantic tree of one submap (paper: "Metric-semantic clustering").

Gaussians are clustered with average linkage under

    d(x, x') = ‖x − x'‖₂ + λ (1 − cos(f(x), f(x')))

on their positions and PCA-compressed features, and the dendrogram is cut into ``max_depth``
nested levels: level 0 is the submap (root), the last level holds at most ``max_leaves``
objects, level 1 at most ``root_degree`` regions (intermediate levels, for depth > 3, grow
geometrically between the two).

Two ways to build the dendrogram (``method``):

- ``micro`` (default): average linkage on a few hundred micro-clusters (see ``micro.py``),
  size-weighted so it approximates point-level average linkage; ~10× cheaper.
- ``exact``: point-level average linkage on the dense pairwise matrix (scipy), the reference.

Nodes are stored level by level (root first), each level ordered by parent, so children of a
node are contiguous: that is what lets the scorer sum up a whole forest with ``reduceat``.
"""
from __future__ import annotations

from dataclasses import dataclass

import msgspec
import numpy as np
from scipy.cluster.hierarchy import linkage as scipy_linkage
from scipy.spatial.distance import pdist

from .linkage import average_linkage, cut_levels
from .micro import micro_clusters, unit_distances, unit_rows

METHODS = ("micro", "exact")


class TreeParams(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """The tree's settings, defined once: the clusterer operator's Params extend this struct."""

    samples: int = 5000              # Gaussians sampled per submap for clustering
    lambda_sem: float = 1.0          # λ: metres per unit of (1 - cos) in the distance
    max_depth: int = 3               # levels: root, regions, objects
    max_leaves: int = 100
    root_degree: int = 4
    method: str = "micro"            # micro | exact (dense point-level average linkage)
    micro_clusters: int = 600        # units for the micro method
    feature_codes: int = 16          # feature k-means codes that split micro-clusters
    min_unit_samples: int = 3        # smaller micro-clusters are absorbed (floaters)
    seed: int = 0

    def validate(self) -> None:
        if self.samples < 1:
            raise ValueError(f"samples must be >= 1, got {self.samples}")
        if self.lambda_sem < 0:
            raise ValueError(f"lambda_sem must be >= 0 (paper: λ ≥ 0), got {self.lambda_sem}")
        if self.max_depth < 1:
            raise ValueError(f"max_depth must be >= 1, got {self.max_depth}")
        if self.max_leaves < 1 or self.root_degree < 1:
            raise ValueError("max_leaves and root_degree must be >= 1")
        if self.method not in METHODS:
            raise ValueError(f"unknown clustering method {self.method!r} (one of {', '.join(METHODS)})")
        if self.micro_clusters < 1:
            raise ValueError(f"micro_clusters must be >= 1, got {self.micro_clusters}")

    def level_sizes(self, units: int) -> list[int]:
        """Clusters per level for a dendrogram over ``units`` units (non-decreasing, nested)."""
        if self.max_depth == 1 or units == 0:
            return [1]
        leaves = min(self.max_leaves, units)
        if self.max_depth == 2:
            return [1, min(leaves, self.root_degree)]
        first = min(self.root_degree, leaves)
        inner = self.max_depth - 2
        mids = [int(round(first * (leaves / first) ** (i / inner))) for i in range(1, inner)]
        return [1, first, *mids, leaves]


@dataclass(frozen=True)
class Tree:
    """One submap's hierarchy. Arrays are indexed by local node index (root = 0)."""

    submap_id: int
    level: np.ndarray        # n int8
    parent: np.ndarray       # n int32, -1 for the root
    count: np.ndarray        # n int64: sampled Gaussians under the node
    position: np.ndarray     # n×3 float32: centroid (world frame)
    extent: np.ndarray       # n×3 float32: axis-aligned bounding-box size of the members
    feature: np.ndarray      # n×d float32: mean compressed feature
    sample_index: np.ndarray  # S int64: which input Gaussians were sampled
    sample_leaf: np.ndarray  # S int32: leaf node of each sample

    @property
    def size(self) -> int:
        return int(self.level.shape[0])

    @property
    def depth(self) -> int:
        return int(self.level.max()) + 1

    def children(self, node: int) -> np.ndarray:
        return np.flatnonzero(self.parent == node)

    def leaves(self) -> np.ndarray:
        """Nodes without children (all on the deepest level, or the root of an empty submap)."""
        has_child = np.zeros(self.size, bool)
        has_child[self.parent[self.parent >= 0]] = True
        return np.flatnonzero(~has_child)


def sample_indices(n: int, samples: int, seed: int) -> np.ndarray:
    if n <= samples:
        return np.arange(n)
    return np.sort(np.random.default_rng(seed).choice(n, samples, replace=False))


def dendrogram(positions: np.ndarray, unit: np.ndarray, params: TreeParams) -> tuple[np.ndarray, np.ndarray]:
    """Linkage matrix and the unit of each sample (units = micro-clusters or the samples)."""
    n = positions.shape[0]
    if params.method == "exact" or n <= 1:
        if n <= 1:
            return np.zeros((0, 4)), np.zeros(n, np.int64)
        d = pdist(positions)
        if params.lambda_sem:
            # for unit vectors 1 - cos = ½‖u - u'‖², and sqeuclidean is much faster than cosine
            d += params.lambda_sem * 0.5 * pdist(unit, "sqeuclidean")
        return scipy_linkage(d, "average"), np.arange(n)
    # any λ > 0 asks for meaning to separate Gaussians, so groups never straddle feature codes
    codes = params.feature_codes if params.lambda_sem > 0 else 0
    mc = micro_clusters(positions, unit, params.micro_clusters, codes=codes, seed=params.seed,
                        min_count=params.min_unit_samples, lam=params.lambda_sem)
    z = average_linkage(unit_distances(mc, params.lambda_sem), mc.count)
    return z, mc.labels


def build_tree(positions: np.ndarray, features: np.ndarray, params: TreeParams = TreeParams(),
               submap_id: int = 0) -> Tree:
    """Cluster one submap's Gaussians (positions N×3 world, compressed features N×d)."""
    params.validate()
    pos_all = np.asarray(positions)
    feat_all = np.asarray(features)
    if pos_all.ndim != 2 or pos_all.shape[1] != 3:
        raise ValueError(f"positions must be N×3, got shape {pos_all.shape}")
    if feat_all.ndim != 2 or feat_all.shape[0] != pos_all.shape[0]:
        raise ValueError(f"features must be N×d with N = {pos_all.shape[0]}, got shape {feat_all.shape}")
    idx = sample_indices(pos_all.shape[0], params.samples, params.seed + int(submap_id))
    pos = pos_all[idx].astype(np.float64)
    feat = feat_all[idx].astype(np.float32)
    if not (np.all(np.isfinite(pos)) and np.all(np.isfinite(feat))):
        raise ValueError("positions and features must be finite")
    n = pos.shape[0]
    # centring keeps the Gram-matrix distances exact far from the world origin
    z, unit_of = dendrogram(pos - pos.mean(axis=0) if n else pos, unit_rows(feat), params)
    m = int(unit_of.max()) + 1 if n else 0
    sizes = params.level_sizes(m)
    cuts = [lab[unit_of] for lab in cut_levels(z, m, sizes)] if n else [np.zeros(0, np.int64)]
    return _assemble(int(submap_id), pos, feat, idx, cuts)


def _assemble(submap_id: int, pos: np.ndarray, feat: np.ndarray, idx: np.ndarray,
              cuts: list[np.ndarray]) -> Tree:
    """Nodes of all levels from the per-level sample labels (cuts[0] is all zeros)."""
    n = pos.shape[0]
    levels, parents, stats = [], [], []
    offset = 0
    prev_node = np.zeros(n, np.int64)        # node index of each sample at the previous level
    sample_node = np.zeros(n, np.int64)
    for lvl, lab in enumerate(cuts):
        k = int(lab.max()) + 1 if n else 1
        # parent (previous-level node) of each cluster; reorder clusters by parent so siblings
        # are contiguous, largest first inside each family
        par = np.full(k, -1, np.int64)
        if lvl:
            par[lab] = prev_node
        size = np.bincount(lab, minlength=k)
        order = np.lexsort((np.arange(k), -size, par))
        rank = np.empty(k, np.int64)
        rank[order] = np.arange(k)
        sample_node = offset + rank[lab] if n else np.zeros(0, np.int64)
        levels.append(np.full(k, lvl, np.int8))
        parents.append(par[order])
        stats.append(_node_stats(pos, feat, rank[lab], k))
        prev_node = sample_node
        offset += k
    count, position, extent, feature = (np.concatenate(s) for s in zip(*stats))
    return Tree(submap_id=submap_id, level=np.concatenate(levels),
                parent=np.concatenate(parents).astype(np.int32), count=count,
                position=position.astype(np.float32), extent=extent.astype(np.float32),
                feature=feature.astype(np.float32), sample_index=idx,
                sample_leaf=sample_node.astype(np.int32))


def _node_stats(pos: np.ndarray, feat: np.ndarray, lab: np.ndarray, k: int):
    d = feat.shape[1]
    if pos.shape[0] == 0:
        return np.zeros(1, np.int64), np.zeros((1, 3)), np.zeros((1, 3)), np.zeros((1, d))
    order = np.argsort(lab, kind="stable")
    sl, sp, sf = lab[order], pos[order], feat[order].astype(np.float64)
    starts = np.flatnonzero(np.r_[True, sl[1:] != sl[:-1]])
    count = np.diff(np.r_[starts, sl.size])
    position = np.add.reduceat(sp, starts, axis=0) / count[:, None]
    extent = np.maximum.reduceat(sp, starts, axis=0) - np.minimum.reduceat(sp, starts, axis=0)
    feature = np.add.reduceat(sf, starts, axis=0) / count[:, None]
    assert starts.size == k, "every cluster of a cut has members"
    return count.astype(np.int64), position, extent, feature
