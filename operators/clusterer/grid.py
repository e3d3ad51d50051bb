"""Task relevance of the local map on a 2-D grid (paper: rather than re-clustering the local
map whenever a submap changes, its Gaussians are binned on a 0.1 m grid and relevance is
computed on the aggregated features).

Grid convention (world frame, z up): cell ``(row, col)`` covers
``x ∈ [origin_x + col·res, origin_x + (col+1)·res)`` and ``y ∈ [origin_y + row·res, …)``;
``origin`` is the lower-left *corner* of cell (0, 0) and is snapped to a multiple of ``res``,
so successive grids share cell boundaries. Only Gaussians inside a height band count (floor
and ceiling would otherwise swamp every cell). A cell's feature is the opacity-weighted mean
compressed feature of its Gaussians; empty cells score NaN.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from operators.common.relevance import ClassCap, TaskSpace, relevance


@dataclass(frozen=True)
class GridFeatures:
    origin: tuple[float, float]
    resolution: float
    shape: tuple[int, int]       # rows (y), cols (x)
    cells: np.ndarray            # K int64 flat indices (row * cols + col) of occupied cells
    features: np.ndarray         # K×d float32 weighted mean compressed features
    weight: np.ndarray           # K float32 summed opacity
    count: np.ndarray            # K int64 Gaussians per cell


def bin_features(positions: np.ndarray, features: np.ndarray, opacity: np.ndarray | None = None, *,
                 resolution: float = 0.1, z_band: tuple[float, float] = (0.05, 2.0),
                 center: tuple[float, float] | None = None, radius: float = 0.0,
                 max_cells: int = 4_000_000) -> GridFeatures:
    """Aggregate Gaussians (positions N×3, compressed features N×d, opacity N) per grid cell.

    ``radius`` > 0 keeps only Gaussians within that xy distance of ``center`` (guards the grid
    size against stray far-away Gaussians).
    """
    if resolution <= 0:
        raise ValueError(f"grid resolution must be > 0, got {resolution}")
    if z_band[0] >= z_band[1]:
        raise ValueError(f"height band must have z_min < z_max, got {z_band}")
    p = np.asarray(positions, np.float32)
    f = np.asarray(features)
    if p.ndim != 2 or p.shape[1] != 3 or f.ndim != 2 or f.shape[0] != p.shape[0]:
        raise ValueError(f"positions must be N×3 and features N×d, got {p.shape} and {f.shape}")
    w = np.ones(p.shape[0], np.float32) if opacity is None else np.asarray(opacity, np.float32).reshape(-1)
    if w.shape[0] != p.shape[0]:
        raise ValueError(f"opacity has {w.shape[0]} entries for {p.shape[0]} Gaussians")
    keep = (p[:, 2] >= z_band[0]) & (p[:, 2] <= z_band[1]) & (w > 0) & np.all(np.isfinite(p), axis=1)
    if radius > 0 and center is not None:
        dx, dy = p[:, 0] - center[0], p[:, 1] - center[1]
        keep &= dx * dx + dy * dy <= radius * radius
    p, f, w = p[keep], f[keep], w[keep]
    d = f.shape[1]
    if p.shape[0] == 0:
        o = (0.0, 0.0) if center is None else (float(center[0]), float(center[1]))
        return GridFeatures(o, resolution, (0, 0), np.zeros(0, np.int64), np.zeros((0, d), np.float32),
                            np.zeros(0, np.float32), np.zeros(0, np.int64))
    lo = np.floor(p[:, :2].min(axis=0) / resolution) * resolution
    ij = np.floor((p[:, :2] - lo) / resolution).astype(np.int64)
    cols, rows = int(ij[:, 0].max()) + 1, int(ij[:, 1].max()) + 1
    if rows * cols > max_cells:
        raise ValueError(f"local grid of {rows}×{cols} cells exceeds max_cells={max_cells}; "
                         "use a coarser resolution or a radius")
    flat = ij[:, 1] * cols + ij[:, 0]
    cells, inv, count = np.unique(flat, return_inverse=True, return_counts=True)
    inv = inv.reshape(-1)
    k = cells.size
    wsum = np.bincount(inv, w, k)
    # one weighted scatter per feature channel: bincount is far faster than np.add.at here
    fw = f.astype(np.float32) * w[:, None]
    agg = np.stack([np.bincount(inv, fw[:, c], k) for c in range(d)], axis=1)
    agg /= np.maximum(wsum, 1e-12)[:, None]
    return GridFeatures((float(lo[0]), float(lo[1])), float(resolution), (rows, cols), cells,
                        agg.astype(np.float32), wsum.astype(np.float32), count.astype(np.int64))


def score_grid(grid: GridFeatures, task: TaskSpace, mode: str = "pairwise", cap: ClassCap | None = None) -> np.ndarray:
    """Relevance per cell, rows×cols float32, NaN where no Gaussian fell; capped by ``cap`` when given."""
    out = np.full(grid.shape[0] * grid.shape[1], np.nan, np.float32)
    if grid.cells.size:
        r = relevance(grid.features, task, mode)
        out[grid.cells] = cap.apply(r, grid.features) if cap is not None else r
    return out.reshape(grid.shape)
