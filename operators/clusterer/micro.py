"""Micro-clusters: a few hundred tight groups of Gaussians that average linkage then treats as
unsplittable units.

Point-level average linkage on 5 000 samples costs a dense 12.5 M-pair distance matrix. Almost
all of those merges join Gaussians a few centimetres apart with the same feature, which is
work the tree's 100-leaf cut never looks at. We therefore pre-group the samples by a voxel
grid (its size found by bisection so that about ``target`` groups come out) crossed with a
feature code (spherical k-means on the unit features), so a group never mixes Gaussians that
differ in space *or* in meaning. Linkage then runs on the groups with distances that stand in
for the mean pairwise metric-semantic distance between their members:

- semantic part, exact: the mean of ``1 - cos`` over member pairs is ``1 - ū_a·ū_b`` with ``ū``
  the mean *unit* feature of a group;
- spatial part, approximated by the root-mean-square distance
  ``sqrt(|c_a - c_b|² + s_a² + s_b²)`` (``c`` centroid, ``s²`` mean squared spread), which is
  exact in the mean of squares and tends to the centroid distance for far-apart groups.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class MicroClusters:
    labels: np.ndarray       # N int64: group of each sample
    count: np.ndarray        # M int64
    centroid: np.ndarray     # M×3 float64
    spread2: np.ndarray      # M float64: mean squared distance of members to the centroid
    mean_unit: np.ndarray    # M×d float64: mean unit feature

    @property
    def size(self) -> int:
        return int(self.count.shape[0])


def unit_rows(x: np.ndarray) -> np.ndarray:
    """Rows scaled to unit length; all-zero rows stay zero (they are then equally far from all)."""
    x = np.asarray(x, np.float64)
    n = np.linalg.norm(x, axis=-1, keepdims=True)
    return np.divide(x, n, out=np.zeros_like(x), where=n > 1e-12)


def feature_codes(unit: np.ndarray, k: int, seed: int = 0, iters: int = 8) -> np.ndarray:
    """Spherical k-means codes (0..k-1) of unit features; farthest-point initialisation so rare
    but distinct features (a small object) get a code of their own."""
    n = unit.shape[0]
    k = max(1, min(int(k), n))
    if n == 0:
        return np.zeros(0, np.int64)
    rng = np.random.default_rng(seed)
    centres = [unit[rng.integers(n)]]
    best = unit @ centres[0]
    for _ in range(1, k):
        far = int(np.argmin(best))
        centres.append(unit[far])
        best = np.maximum(best, unit @ unit[far])
    c = np.stack(centres)
    code = np.argmax(unit @ c.T, axis=1)
    for _ in range(iters):
        sums = np.zeros_like(c)
        np.add.at(sums, code, unit)
        c = np.where(np.linalg.norm(sums, axis=1, keepdims=True) > 1e-12, unit_rows(sums), c)
        new = np.argmax(unit @ c.T, axis=1)
        if np.array_equal(new, code):
            break
        code = new
    return code


def _group(positions: np.ndarray, code: np.ndarray, ncode: int, voxel: float) -> tuple[np.ndarray, int]:
    cell = np.floor((positions - positions.min(axis=0)) / voxel).astype(np.int64)
    dims = cell.max(axis=0) + 1
    key = ((cell[:, 0] * dims[1] + cell[:, 1]) * dims[2] + cell[:, 2]) * ncode + code
    uniq, inv = np.unique(key, return_inverse=True)
    return inv.reshape(-1), int(uniq.size)


def micro_clusters(positions: np.ndarray, unit: np.ndarray, target: int, *, codes: int = 16,
                   seed: int = 0, min_count: int = 1, lam: float = 0.0) -> MicroClusters:
    """Group ``N`` samples (positions N×3, unit features N×d) into at most ``target`` groups.

    ``codes`` = 0 (or 1) groups by space only (what λ = 0 asks for). With ``N <= target`` every
    sample is its own group. Groups of fewer than ``min_count`` samples are absorbed into the
    nearest larger group (distance with weight ``lam``), see ``absorb_small``.
    """
    p = np.asarray(positions, np.float64)
    n = p.shape[0]
    if target < 1:
        raise ValueError(f"micro-cluster target must be >= 1, got {target}")
    if n <= target:
        labels = np.arange(n)
    else:
        ncode = max(1, min(int(codes), target))
        code = feature_codes(unit, ncode, seed) if ncode > 1 else np.zeros(n, np.int64)
        extent = float(np.max(np.ptp(p, axis=0))) if n else 0.0
        # The group count falls (roughly monotonically) as voxels grow: bisect on log voxel size
        # for the smallest voxel that gives at most `target` groups.
        hi = max(extent, 1e-6) * 1.001
        lo = hi * 1e-4
        labels, m = _group(p, code, ncode, hi)
        for _ in range(18):
            mid = float(np.sqrt(lo * hi))
            lab, m = _group(p, code, ncode, mid)
            if m <= target:
                hi, labels = mid, lab
            else:
                lo = mid
            if hi / lo < 1.02:
                break
        if min_count > 1:
            return absorb_small(summarise(p, unit, labels), p, unit, min_count, lam)
    return summarise(p, unit, labels)


def absorb_small(mc: MicroClusters, positions: np.ndarray, unit: np.ndarray, min_count: int,
                 lam: float) -> MicroClusters:
    """Fold groups of fewer than ``min_count`` samples into their nearest larger group.

    Isolated Gaussians (floaters, stray features) are far from everything, so average linkage
    keeps them apart until the very last merges and each one would take a leaf of its own: on
    a room with 2 % floaters about 70 of the 100 leaves were single floaters. A group that
    small is not an object the planner could visit, so it joins its neighbour instead.
    """
    small = mc.count < min_count
    if not small.any() or small.all():
        return mc
    big = np.flatnonzero(~small)
    s = np.flatnonzero(small)
    d = np.sqrt(np.maximum(((mc.centroid[s, None, :] - mc.centroid[None, big, :]) ** 2).sum(-1), 0.0))
    if lam:
        d += lam * (1.0 - mc.mean_unit[s] @ mc.mean_unit[big].T)
    target = np.arange(mc.size)
    target[s] = big[np.argmin(d, axis=1)]
    _, labels = np.unique(target[mc.labels], return_inverse=True)
    return summarise(positions, unit, labels.reshape(-1))


def summarise(positions: np.ndarray, unit: np.ndarray, labels: np.ndarray) -> MicroClusters:
    m = int(labels.max()) + 1 if labels.size else 0
    count = np.bincount(labels, minlength=m)
    cnt = np.maximum(count, 1)[:, None]
    centroid = np.stack([np.bincount(labels, positions[:, a], m) for a in range(3)], 1) / cnt
    sq = np.bincount(labels, np.einsum("ij,ij->i", positions, positions), m) / cnt[:, 0]
    spread2 = np.maximum(sq - np.einsum("ij,ij->i", centroid, centroid), 0.0)
    mean_unit = np.zeros((m, unit.shape[1]))
    np.add.at(mean_unit, labels, unit)
    return MicroClusters(labels, count, centroid, spread2, mean_unit / cnt)


def unit_distances(mc: MicroClusters, lam: float) -> np.ndarray:
    """M×M stand-in for the mean pairwise metric-semantic distance between groups."""
    c = mc.centroid
    g = c @ c.T
    sq = np.diag(g)
    d2 = sq[:, None] + sq[None, :] - 2.0 * g + mc.spread2[:, None] + mc.spread2[None, :]
    d = np.sqrt(np.maximum(d2, 0.0))
    if lam:
        d += lam * (1.0 - mc.mean_unit @ mc.mean_unit.T)
    return d
