"""The clusterer's ``LocalRelevance`` grid as the global planner reads it.

One :class:`RelevanceGrid` per message: the relevance of each 0.1 m cell as the planner uses it
(``filter``), the cell centres, and three questions asked of it — where the candidates are
(:meth:`values`), how much a frontier "smells of the task" (:meth:`prior`), and whether an occupied
coverage cell is part of a relevant thing rather than a wall in front of it (:meth:`passable`).

Filters.  ``max`` (default): the cell's own relevance.  ``second``: the second-largest value of its
3×3 neighbourhood ("at least two cells here are this relevant").  ``mean``: the 3×3 mean.  Small
things are few cells: in the simulated missions a pillow on a bed seen from 3 m was one cell at
0.78 (calibrated scale) whose 3×3 mean was 0.6, and a cushion standing against a wall is one cell
thick — a false high cell costs a short approach that the judge settles, a missed target costs the
search.  Cells with fewer than ``min_cells`` neighbours (3×3, itself included) with features: -inf.
"""
from __future__ import annotations

import math
from typing import Callable

import numpy as np
from scipy.ndimage import maximum_filter, rank_filter, uniform_filter

FILTERS = ("max", "second", "mean")


class RelevanceGrid:
    def __init__(self, score: np.ndarray, origin: tuple[float, float], resolution: float,
                 filter: str = "max", min_cells: int = 3) -> None:
        if filter not in FILTERS:
            raise ValueError(f"local relevance filter must be one of {', '.join(FILTERS)}, got {filter!r}")
        s = np.asarray(score, np.float64)
        if s.ndim != 2:
            raise ValueError(f"local relevance must be H×W, got shape {s.shape}")
        valid = np.isfinite(s)
        cnt = uniform_filter(valid.astype(np.float64), 3, mode="constant") * 9.0
        if filter == "mean":
            rel = uniform_filter(np.where(valid, s, 0.0), 3, mode="constant") * 9.0 / np.maximum(cnt, 1e-9)
        elif filter == "second":
            rel = rank_filter(np.where(valid, s, -np.inf), rank=-2, size=3, mode="constant", cval=-np.inf)
        else:
            rel = np.where(valid, s, -np.inf)
        rel[(cnt + 1e-6 < min_cells) | ~valid] = -np.inf
        self.rel = rel
        self.origin = (float(origin[0]), float(origin[1]))
        self.res = float(resolution)
        rows, cols = np.indices(s.shape)
        self.x = self.origin[0] + (cols + 0.5) * self.res
        self.y = self.origin[1] + (rows + 0.5) * self.res

    @classmethod
    def of(cls, lr, task: str, filter: str = "max", min_cells: int = 3) -> "RelevanceGrid | None":
        """From a ``LocalRelevance`` message; None when there is none, it is empty, or it was
        scored for another task."""
        if lr is None or (lr.task and task and lr.task != task):
            return None
        s = np.asarray(lr.score.array())
        if s.ndim != 2 or s.size == 0:
            return None
        return cls(s, (lr.origin[0], lr.origin[1]), lr.resolution, filter, min_cells)

    def at(self, xy: np.ndarray) -> np.ndarray:
        """Relevance at world points (K×2); -inf outside the grid or where nothing was seen."""
        xy = np.asarray(xy, np.float64).reshape(-1, 2)
        c = np.floor((xy[:, 0] - self.origin[0]) / self.res).astype(int)
        r = np.floor((xy[:, 1] - self.origin[1]) / self.res).astype(int)
        h, w = self.rel.shape
        ok = (r >= 0) & (r < h) & (c >= 0) & (c < w)
        out = np.full(len(xy), -np.inf)
        out[ok] = self.rel[r[ok], c[ok]]
        return out

    def passable(self, threshold: float) -> Callable[[np.ndarray], np.ndarray]:
        """Points that are part of a relevant thing (relevance above ``threshold``): an occupied
        coverage cell there is the thing itself — the couch under the cushions, the bed — not a
        wall hiding it."""
        return lambda xy: self.at(xy) > threshold

    def prior(self, baseline: float, radius: float) -> Callable[[np.ndarray], np.ndarray] | None:
        """Frontier prior: the best excess relevance ``clip((rel - baseline) / (1 - baseline), 0, 1)``
        within ``radius`` of a point (max-pooled to ~0.5 m blocks first, so the window filter stays
        cheap); None when no cell exceeds the baseline."""
        rel = self.rel
        exc = np.clip((np.where(np.isfinite(rel), rel, baseline) - baseline) / max(1e-9, 1.0 - baseline), 0.0, 1.0)
        if not exc.any():
            return None
        b = max(1, int(round(0.5 / self.res)))
        h, w = exc.shape
        H, W = -(-h // b), -(-w // b)
        pad = np.zeros((H * b, W * b))
        pad[:h, :w] = exc
        pooled = pad.reshape(H, b, W, b).max(axis=(1, 3))
        k = 2 * int(math.ceil(radius / (b * self.res))) + 1
        field = maximum_filter(pooled, size=k, mode="constant", cval=0.0)
        cell = b * self.res
        ox, oy = self.origin

        def prior(xy: np.ndarray) -> np.ndarray:
            xy = np.asarray(xy, np.float64).reshape(-1, 2)
            c = np.floor((xy[:, 0] - ox) / cell).astype(int)
            r = np.floor((xy[:, 1] - oy) / cell).astype(int)
            inside = (r >= 0) & (r < H) & (c >= 0) & (c < W)
            out = np.zeros(len(xy))
            out[inside] = field[r[inside], c[inside]]
            return out

        return prior
