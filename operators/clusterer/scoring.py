"""Task relevance of every node of every submap tree, re-computed in one pass per task.

Scores (paper: "Computing task similarity in the map using the agglomerative tree"):

- a leaf's ``score`` is the shared relevance (``operators.common.relevance``) of its mean
  compressed feature, decoded by inverse PCA — the same as the mean of its Gaussians' decoded
  features, because decoding is affine;
- an inner node's ``score`` is the sum of its children's, so the root's is the submap's utility.
  Being a sum over leaves, it grows with the number of leaves; two companions are kept for
  consumers that want a size-free number:
- ``mean_score``: sample-count-weighted mean leaf relevance under the node (how relevant an
  average Gaussian there is), and
- ``max_score``: the best leaf under the node (is there one relevant object in there?).
Empty leaves (an empty submap's root) score 0.

Speed: all trees' leaf features sit in one stacked array, so a task is one relevance call and
one ``reduceat`` per level (children are contiguous, see ``tree.py``). The relevance call runs
in a compact task space (``compact_task_space``) that gives the same numbers as the full one.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from operators.common.relevance import MODES, ClassCap, TaskSpace, relevance

from .tree import Tree


def compact_task_space(task: TaskSpace) -> TaskSpace:
    """An equivalent TaskSpace of dimension ≤ d + 2 + K instead of D.

    Decoded features ``c·C + m`` all lie in the span of the PCA rows and the mean, and the
    relevance only takes norms and dot products with the task and negative embeddings. Writing
    everything in an orthonormal basis Q of span(C, m, t, negatives) keeps all those norms and
    dot products (Q is an isometry on that span), so ``relevance(c, compact(task))`` equals
    ``relevance(c, task)`` to float rounding, while decoding costs d×(d+2+K) instead of d×D.
    """
    d, full = task.components.shape
    basis = np.vstack([task.components, task.mean[None], task.embedding[None],
                       task.negatives.reshape(-1, full)]).astype(np.float64)
    q, r = np.linalg.qr(basis.T)                           # full × r, orthonormal columns
    keep = np.abs(np.diag(r)) > 1e-9 * max(1.0, float(np.abs(np.diag(r)).max()))
    q = q[:, keep]

    def proj(a: np.ndarray) -> np.ndarray:
        return (np.asarray(a, np.float64) @ q).astype(np.float32)
    return TaskSpace(embedding=proj(task.embedding), negatives=proj(task.negatives.reshape(-1, full)),
                     mean=proj(task.mean), components=proj(task.components), scale=task.scale)


@dataclass(frozen=True)
class NodeScores:
    score: np.ndarray        # n float32: sum of children (leaves: relevance)
    mean_score: np.ndarray   # n float32: count-weighted mean leaf relevance
    max_score: np.ndarray    # n float32: best leaf relevance


class Forest:
    """All submap trees, stacked for re-scoring. Trees are added or replaced by submap id."""

    def __init__(self, mode: str = "pairwise") -> None:
        if mode not in MODES:
            raise ValueError(f"unknown relevance mode {mode!r} (one of {', '.join(MODES)})")
        self.mode = mode
        self.trees: dict[int, Tree] = {}
        self._stack: _Stack | None = None
        self._scores: np.ndarray | None = None    # 3×total (score, mean, max)
        self._task: TaskSpace | None = None
        self._cap: ClassCap | None = None

    def __len__(self) -> int:
        return len(self.trees)

    def put(self, tree: Tree) -> None:
        """Add or replace the tree of ``tree.submap_id``; scores stay valid for the others."""
        if self.trees and tree.feature.shape[1] != next(iter(self.trees.values())).feature.shape[1]:
            raise ValueError(f"submap {tree.submap_id}: feature dim {tree.feature.shape[1]} differs from the forest's")
        self.trees[tree.submap_id] = tree
        self._stack = None
        self._scores = None

    def remove(self, submap_id: int) -> None:
        if self.trees.pop(submap_id, None) is not None:
            self._stack = None
            self._scores = None

    @property
    def task(self) -> TaskSpace | None:
        return self._task

    def set_task(self, task: TaskSpace | None, compact: bool = True, cap: ClassCap | None = None) -> None:
        """Score every tree for ``task`` (None: clear), leaves capped by ``cap`` when given. Only
        scores change, never the trees."""
        if task is not None and compact:
            task = compact_task_space(task)
        self._task, self._cap = task, cap
        self._scores = None
        if task is not None:
            self.rescore()

    def rescore(self) -> None:
        if self._task is None:
            self._scores = None
            return
        if self._stack is None:
            self._stack = _Stack.build(list(self.trees.values()))
        self._scores = self._stack.score(self._task, self.mode, self._cap)

    def scores(self, submap_id: int) -> NodeScores:
        """Scores of one tree's nodes (zeros before any task)."""
        tree = self.trees[submap_id]
        if self._task is None:
            z = np.zeros(tree.size, np.float32)
            return NodeScores(z, z, z)
        if self._scores is None:
            self.rescore()
        assert self._stack is not None and self._scores is not None
        lo = self._stack.offset[submap_id]
        s = self._scores[:, lo:lo + tree.size]
        return NodeScores(s[0], s[1], s[2])


@dataclass(frozen=True)
class _Stack:
    """The forest as flat arrays: nodes of all trees concatenated, tree by tree."""

    offset: dict[int, int]           # submap id -> first global node index
    leaf: np.ndarray                 # L global indices of leaves
    leaf_feature: np.ndarray         # L×d float32
    leaf_count: np.ndarray           # L float64
    count: np.ndarray                # total float64
    levels: list[tuple[np.ndarray, np.ndarray, np.ndarray]]  # deepest first: (children, starts, parents)
    total: int

    @classmethod
    def build(cls, trees: list[Tree]) -> "_Stack":
        offset, off = {}, 0
        parents, levels, counts = [], [], []
        for t in trees:
            offset[t.submap_id] = off
            parents.append(np.where(t.parent >= 0, t.parent + off, -1))
            levels.append(t.level)
            counts.append(t.count)
            off += t.size
        total = off
        if not trees:
            e = np.zeros(0, np.int64)
            return cls({}, e, np.zeros((0, 0), np.float32), np.zeros(0), np.zeros(0), [], 0)
        parent = np.concatenate(parents)
        level = np.concatenate(levels)
        count = np.concatenate(counts).astype(np.float64)
        has_child = np.zeros(total, bool)
        has_child[parent[parent >= 0]] = True
        leaf = np.flatnonzero(~has_child)
        feature = np.concatenate([t.feature for t in trees]).astype(np.float32)
        steps = []
        for lvl in range(int(level.max()), 0, -1):
            # children of one parent are contiguous and parents increase along each level
            children = np.flatnonzero(level == lvl)
            p = parent[children]
            starts = np.flatnonzero(np.r_[True, p[1:] != p[:-1]])
            steps.append((children, starts, p[starts]))
        return cls(offset, leaf, feature[leaf], count[leaf], count, steps, total)

    def score(self, task: TaskSpace, mode: str, cap: ClassCap | None = None) -> np.ndarray:
        out = np.zeros((3, self.total), np.float64)
        if self.total == 0:
            return out.astype(np.float32)
        r = relevance(self.leaf_feature, task, mode).astype(np.float64)
        if cap is not None:
            r = cap.apply(r, self.leaf_feature)
        r[self.leaf_count == 0] = 0.0
        s, wsum, mx = out[0], out[1], out[2]          # wsum: Σ count·relevance, then the mean
        s[self.leaf] = r
        wsum[self.leaf] = r * self.leaf_count
        mx[self.leaf] = r
        for children, starts, parents in self.levels:
            s[parents] = np.add.reduceat(s[children], starts)
            wsum[parents] = np.add.reduceat(wsum[children], starts)
            mx[parents] = np.maximum.reduceat(mx[children], starts)
        np.divide(wsum, self.count, out=wsum, where=self.count > 0)
        return out.astype(np.float32)
