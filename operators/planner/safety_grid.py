"""A coarse 2-D accelerator in front of the exact :class:`~operators.planner.collision.GaussianIndex`.

Built once per local-map update over a window around the robot.  Each cell gets one of three
labels from a Euclidean distance transform of the cells that hold an obstacle Gaussian:

- SAFE: every point of the cell is farther than the index's reach from every obstacle,
- UNSAFE: every point of the cell is closer than the smallest per-Gaussian safe distance to some
  obstacle (mode ``max``: then that one Gaussian alone breaks the chance constraint; mode ``sum``:
  the sum is at least the max),
- EXACT: anything in between, and everything outside the window: asked of the index.

So the answer is always the exact one; the grid only spares the index the easy points.
"""
from __future__ import annotations

import math

import numpy as np
from scipy.ndimage import distance_transform_edt

from .collision import GaussianIndex, safe_distance

SAFE, UNSAFE, EXACT = 0, 1, 2


class SafetyGrid:
    def __init__(self, index: GaussianIndex, center: tuple[float, float], half_size: float,
                 resolution: float = 0.05) -> None:
        if not resolution > 0 or not half_size > 0:
            raise ValueError("resolution and half_size must be > 0")
        self.index = index
        self.res = float(resolution)
        self.origin = np.array([center[0] - half_size, center[1] - half_size])
        n = int(math.ceil(2 * half_size / self.res))
        self.shape = (n, n)                                   # rows = y, cols = x
        diag = self.res * math.sqrt(2.0)
        if index.n == 0:
            self.label = np.full(self.shape, SAFE, np.uint8)
            return
        m = index.model
        occ = np.zeros(self.shape, bool)
        ij = np.floor((index.xy - self.origin) / self.res).astype(np.int64)
        inside = (ij[:, 0] >= 0) & (ij[:, 0] < n) & (ij[:, 1] >= 0) & (ij[:, 1] < n)
        occ[ij[inside, 1], ij[inside, 0]] = True
        if occ.any():
            dist = distance_transform_edt(~occ) * self.res     # centre to nearest occupied centre
        else:
            dist = np.full(self.shape, np.inf)
        # Gaussians outside the window are invisible to the transform: cells nearer to the window
        # edge than the reach must ask the index
        rows, cols = np.indices(self.shape)
        cx = self.origin[0] + (cols + 0.5) * self.res
        cy = self.origin[1] + (rows + 0.5) * self.res
        edge = np.minimum.reduce([cx - self.origin[0], cy - self.origin[1],
                                  self.origin[0] + n * self.res - cx, self.origin[1] + n * self.res - cy])
        self.label = np.full(self.shape, EXACT, np.uint8)
        self.label[(dist - diag >= index.reach) & (edge - diag >= index.reach)] = SAFE
        # safe_distance is the upper end of a 1e-5 bracket: step back by more than that
        r_min = min(float(safe_distance(index.sigma.min(), m.r0, m.c, m.delta)), index.reach) - 1e-4
        self.label[dist + diag < r_min] = UNSAFE

    def lookup(self, xy: np.ndarray) -> np.ndarray:
        """Labels of points (…×2+); EXACT outside the window."""
        p = np.asarray(xy)
        ij = np.floor((p[..., :2] - self.origin) / self.res).astype(np.int64)
        n0, n1 = self.shape
        inside = (ij[..., 0] >= 0) & (ij[..., 0] < n1) & (ij[..., 1] >= 0) & (ij[..., 1] < n0)
        out = np.full(p.shape[:-1], EXACT, np.uint8)
        out[inside] = self.label[ij[..., 1][inside], ij[..., 0][inside]]
        return out

    def risk(self, xy: np.ndarray) -> np.ndarray:
        """Exact risk where asked of the index; 0 for SAFE; +inf for UNSAFE cells (known > delta)."""
        p = np.asarray(xy, np.float64)
        lab = self.lookup(p)
        out = np.zeros(p.shape[:-1])
        out[lab == UNSAFE] = np.inf
        ex = lab == EXACT
        if ex.any():
            out[ex] = self.index.risk(p[ex])
        return out

    def safe(self, xy: np.ndarray) -> np.ndarray:
        p = np.asarray(xy, np.float64)
        lab = self.lookup(p)
        out = lab == SAFE
        ex = lab == EXACT
        if ex.any():
            out[ex] = self.index.safe(p[ex])
        return out
