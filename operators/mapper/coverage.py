"""2-D explored-space grid for frontier exploration, built from depth back-projection.

World frame z-up, the robot drives on z = 0. Per keyframe, valid depth pixels (subsampled)
are back-projected; a point between ``z_min`` and ``z_max`` above the floor is an obstacle
hit in its cell; a point below ``z_min`` is floor seen, its cell free, and so is every cell
the camera's ray to it crosses (in 2-D): such a ray descends from the camera through the
obstacle band to the floor. Rays to points higher up clear nothing, since one ray above a
low obstacle proves nothing about the band beneath it. A point below ``z_drop`` (under the
floor: water, a ditch, steps down) is a hit too — the robot cannot drive there — and frees
nothing: outdoor-1 report seed 7 touched the river beside the pier twice, its water 0.35 m
below the bank read as floor. Evidence is
kept as clamped log-odds, once per cell per frame, so a single stray point cannot outvote
many observations. Cells: 0 unknown, 1 free, 2 occupied.
"""
from __future__ import annotations

import numpy as np

from operators.msgs import COVERAGE_FREE as FREE, COVERAGE_OCCUPIED as OCCUPIED


class CoverageGrid:
    def __init__(self, resolution: float = 0.25, z_min: float = 0.1, z_max: float = 1.5, l_hit: float = 0.85,
                 l_free: float = 0.4, l_clamp: float = 4.0, grow_margin: int = 16, z_drop: float = -0.15) -> None:
        if resolution <= 0:
            raise ValueError("coverage resolution must be positive")
        self.res = float(resolution)
        if not z_drop < z_min:
            raise ValueError(f"coverage z_drop ({z_drop}) must lie below z_min ({z_min})")
        self.z_min, self.z_max, self.z_drop = float(z_min), float(z_max), float(z_drop)
        self.l_hit, self.l_free, self.l_clamp = float(l_hit), float(l_free), float(l_clamp)
        self.margin = int(grow_margin)
        self.origin = np.zeros(2)          # world xy of cell (0, 0)'s corner
        self.logodds = np.zeros((0, 0), np.float32)
        self.seen = np.zeros((0, 0), bool)

    def _ensure(self, lo: np.ndarray, hi: np.ndarray) -> None:
        """Grow the grid (by whole cells, with a margin) to cover world xy box [lo, hi]."""
        H, W = self.logodds.shape
        if H and W:
            c_lo = np.floor((lo - self.origin) / self.res).astype(int)
            c_hi = np.floor((hi - self.origin) / self.res).astype(int)
            if c_lo.min() >= 0 and c_hi[0] < W and c_hi[1] < H:
                return
            lo = np.minimum(lo, self.origin)
            hi = np.maximum(hi, self.origin + self.res * np.array([W, H]) - 1e-9)
        new_origin = (np.floor(lo / self.res) - self.margin) * self.res
        size = (np.floor((hi - new_origin) / self.res).astype(int) + 1 + self.margin)
        L = np.zeros((size[1], size[0]), np.float32)
        S = np.zeros((size[1], size[0]), bool)
        if H and W:
            off = np.round((self.origin - new_origin) / self.res).astype(int)
            L[off[1]:off[1] + H, off[0]:off[0] + W] = self.logodds
            S[off[1]:off[1] + H, off[0]:off[0] + W] = self.seen
        self.origin, self.logodds, self.seen = new_origin, L, S

    def integrate(self, points_w: np.ndarray, camera_w: np.ndarray) -> None:
        """Add one frame's world points (M×3) seen from camera position ``camera_w``."""
        pts = np.asarray(points_w, np.float64).reshape(-1, 3)
        if pts.size == 0:
            return
        cam = np.asarray(camera_w, np.float64)[:2]
        lo = np.minimum(pts[:, :2].min(0), cam)
        hi = np.maximum(pts[:, :2].max(0), cam)
        self._ensure(lo, hi)
        H, W = self.logodds.shape
        z = pts[:, 2]
        hit = ((z >= self.z_min) & (z <= self.z_max)) | (z < self.z_drop)
        floor = (z < self.z_min) & (z >= self.z_drop)
        # free cells along 2-D rays to floor points, sampled at half a cell
        ray = pts[floor, :2]
        free_cells = np.zeros(0, np.int64)
        if len(ray):
            d = ray - cam
            steps = np.maximum(1, np.ceil(np.linalg.norm(d, axis=1) / (0.5 * self.res)).astype(int))
            n = int(steps.sum())
            rid = np.repeat(np.arange(len(ray)), steps)
            frac = (np.arange(n) - np.repeat(np.cumsum(steps) - steps, steps)) / np.repeat(steps, steps)
            samp = cam + d[rid] * frac[:, None]
            free_cells = self._cells(samp, W, H)
        floor_cells = self._cells(pts[floor, :2], W, H)
        hit_cells = np.unique(self._cells(pts[hit, :2], W, H))
        free_all = np.setdiff1d(np.unique(np.concatenate([free_cells, floor_cells])), hit_cells)
        L = self.logodds.reshape(-1)
        S = self.seen.reshape(-1)
        L[free_all] -= self.l_free
        L[hit_cells] += self.l_hit
        np.clip(L, -self.l_clamp, self.l_clamp, out=L)
        S[free_all] = True
        S[hit_cells] = True

    def _cells(self, xy: np.ndarray, W: int, H: int) -> np.ndarray:
        c = np.floor((xy - self.origin) / self.res).astype(np.int64)
        ok = (c[:, 0] >= 0) & (c[:, 0] < W) & (c[:, 1] >= 0) & (c[:, 1] < H)
        return c[ok, 1] * W + c[ok, 0]

    def grid(self) -> np.ndarray:
        """H×W uint8 (row = y, col = x): 0 unknown, 1 free, 2 occupied."""
        g = np.zeros(self.logodds.shape, np.uint8)
        g[self.seen] = FREE
        g[self.seen & (self.logodds > 0)] = OCCUPIED
        return g

    def state(self) -> dict[str, np.ndarray]:
        return {"coverage_origin": self.origin.copy(), "coverage_logodds": self.logodds.copy(),
                "coverage_seen": self.seen.copy(), "coverage_res": np.array([self.res])}

    def restore(self, arrays: dict[str, np.ndarray]) -> None:
        if "coverage_logodds" not in arrays:
            return
        self.res = float(arrays["coverage_res"][0])
        self.origin = np.array(arrays["coverage_origin"], np.float64)
        self.logodds = np.array(arrays["coverage_logodds"], np.float32)
        self.seen = np.array(arrays["coverage_seen"], bool)
