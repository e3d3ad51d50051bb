"""A per-voxel cap on the number of Gaussians densification may put in one place.

The silhouette / depth test of :meth:`GaussianMapper._densify` decides *where* a frame is not
yet explained; this cap bounds *how many* Gaussians any world-fixed voxel can hold, so the map's
size is bounded by the space seen (occupied voxels × cap) however often a place is revisited.
Voxels are keyed in the world frame (submap anchors would give every submap its own grid).
The cap holds at insertion: optimisation later moves means by millimetres to centimetres, and
submaps outside the local map are not counted, so a few voxels end above it (on the soak's
poses, 2 passes: 53 of 56,815 voxels, at most 159 for a cap of 64).
"""

from __future__ import annotations

import torch
from torch import Tensor

_BITS = 21  # per axis: 2^21 voxels of 5 cm span ±52 km
_OFFSET = 1 << (_BITS - 1)


def voxel_keys(points: Tensor, size: float) -> Tensor:
    """One int64 per point: the world-fixed voxel of edge ``size`` that holds it. The grid is
    shifted by half a voxel: built worlds put floors and walls at round coordinates, which
    would otherwise lie on voxel faces, where rounding splits one surface over two voxels."""
    q = (torch.floor(points / size + 0.5).long() + _OFFSET).clamp_(0, (1 << _BITS) - 1)
    return (q[:, 0] << (2 * _BITS)) | (q[:, 1] << _BITS) | q[:, 2]


def under_cap(new: Tensor, old: Tensor, size: float, cap: int, priority: Tensor) -> Tensor:
    """Which of the candidate points ``new`` (M×3) fit: a voxel that already holds ``h`` of the
    points ``old`` (N×3) takes at most ``cap - h`` candidates, those of lowest ``priority`` (M)."""
    kn = voxel_keys(new, size)
    ko = torch.sort(voxel_keys(old, size)).values
    have = torch.searchsorted(ko, kn, right=True) - torch.searchsorted(ko, kn)
    # rank of each candidate among the candidates of its voxel, in priority order
    order = torch.argsort(priority, stable=True)
    ks, perm = torch.sort(kn[order], stable=True)
    rank_sorted = torch.arange(ks.numel(), device=ks.device) - torch.searchsorted(ks, ks)
    rank = torch.empty_like(rank_sorted)
    rank[order[perm]] = rank_sorted
    return have + rank < cap
