"""Average linkage (UPGMA) on weighted units, and nested cuts of the resulting dendrogram.

scipy's ``linkage`` treats every observation as one point. The clusterer links *micro-clusters*
of different sizes, and average linkage between two clusters is the mean distance over all
pairs of their points, so a unit of 40 points must pull 40 times as hard as a unit of one.
Given the exact mean pairwise distances between units, the size-weighted Lance–Williams update
``d(k, i∪j) = (n_i d(k, i) + n_j d(k, j)) / (n_i + n_j)`` reproduces point-level average linkage
exactly (constrained to never split a unit).

The linkage matrix follows scipy's format (rows ``a, b, distance, units``; the cluster made by
row ``s`` has id ``m + s``; ``units`` counts units, not their sizes) so scipy's
``cophenet``/``dendrogram`` work on it.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np


def average_linkage(dist: np.ndarray, sizes: np.ndarray | None = None) -> np.ndarray:
    """UPGMA on an ``m×m`` matrix of mean pairwise distances between units of ``sizes`` points.

    Returns the ``(m-1)×4`` linkage matrix (scipy format). The diagonal is ignored.
    """
    d = np.array(dist, dtype=np.float64)
    if d.ndim != 2 or d.shape[0] != d.shape[1]:
        raise ValueError(f"average_linkage needs a square distance matrix, got shape {d.shape}")
    m = d.shape[0]
    w = np.ones(m) if sizes is None else np.asarray(sizes, dtype=np.float64).copy()
    if w.shape != (m,) or np.any(w <= 0):
        raise ValueError("sizes must be a positive vector with one entry per unit")
    if not np.all(np.isfinite(d)):
        raise ValueError("distance matrix has non-finite entries")
    z = np.zeros((max(m - 1, 0), 4))
    if m < 2:
        return z
    np.fill_diagonal(d, np.inf)
    nn = np.argmin(d, axis=1)
    nd = d[np.arange(m), nn]
    cid = np.arange(m)                       # scipy cluster id living in each slot
    units = np.ones(m, np.int64)             # scipy's count column counts units, not weight
    for step in range(m - 1):
        i = int(np.argmin(nd))
        j = int(nn[i])
        z[step] = (min(cid[i], cid[j]), max(cid[i], cid[j]), nd[i], units[i] + units[j])
        merged = (w[i] * d[i] + w[j] * d[j]) / (w[i] + w[j])
        merged[i] = merged[j] = np.inf
        d[i, :] = merged
        d[:, i] = merged
        d[j, :] = np.inf
        d[:, j] = np.inf
        w[i] += w[j]
        units[i] += units[j]
        cid[i] = m + step
        nd[j] = np.inf
        nn[j] = j
        # Average linkage is reducible: a merged distance is never below both old ones, so only
        # rows whose nearest neighbour was i or j can change their nearest neighbour.
        stale = np.flatnonzero((nn == i) | (nn == j))
        stale = stale[stale != j]
        stale = np.union1d(stale, [i])
        if stale.size:
            rows = d[stale]
            nn[stale] = np.argmin(rows, axis=1)
            nd[stale] = rows[np.arange(stale.size), nn[stale]]
    return z


def cut_levels(z: np.ndarray, m: int, ks: Sequence[int]) -> list[np.ndarray]:
    """Labels of the ``m`` units for each cut of the dendrogram into ``k`` clusters.

    Cuts are taken after ``m - k`` merges, so cuts of one dendrogram are nested (every cluster of
    a finer cut lies inside one cluster of a coarser cut). Labels are ``0..k-1``, largest
    cluster first (ties: lowest unit index first). ``k`` is clamped to ``1..m``.
    """
    if m == 0:
        return [np.zeros(0, np.int64) for _ in ks]
    if z.shape[0] != m - 1:
        raise ValueError(f"linkage has {z.shape[0]} merges, expected {m - 1} for {m} units")
    want = sorted({min(max(int(k), 1), m) for k in ks}, reverse=True)
    members: dict[int, list[int]] = {u: [u] for u in range(m)}
    snapshots: dict[int, np.ndarray] = {}
    merges_done = 0
    for k in want:
        while m - merges_done > k:
            a, b = int(z[merges_done, 0]), int(z[merges_done, 1])
            members[m + merges_done] = members.pop(a) + members.pop(b)
            merges_done += 1
        groups = sorted(members.values(), key=lambda g: (-len(g), min(g)))
        lab = np.empty(m, np.int64)
        for idx, g in enumerate(groups):
            lab[g] = idx
        snapshots[k] = lab
    return [snapshots[min(max(int(k), 1), m)] for k in ks]
