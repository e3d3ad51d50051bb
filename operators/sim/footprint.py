"""2-D footprints of geoms: rasterising onto a grid, distances, and robot-circle collisions.

Shapes are oriented rounded rectangles ``(cx, cy, hx, hy, yaw, round)`` — the points within
``round`` of the rectangle; ``round`` 0 is a plain rectangle, ``hy`` 0 a capsule (a stadium) —
and circles ``(cx, cy, r)``. The collision test is exact for a circular robot against these
shapes (no grid involved), so the counted collisions do not depend on the occupancy grid's
resolution.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class GridSpec:
    """A 2-D grid over the world: cell (row, col) has its centre at origin + (col+.5, row+.5)·res."""

    origin: tuple[float, float]
    resolution: float
    shape: tuple[int, int]          # rows (y), cols (x)

    def centers(self) -> tuple[np.ndarray, np.ndarray]:
        xs = self.origin[0] + (np.arange(self.shape[1]) + 0.5) * self.resolution
        ys = self.origin[1] + (np.arange(self.shape[0]) + 0.5) * self.resolution
        return xs, ys

    def cell_of(self, x: float, y: float) -> tuple[int, int]:
        return (int(np.floor((y - self.origin[1]) / self.resolution)),
                int(np.floor((x - self.origin[0]) / self.resolution)))

    def center_of(self, row: int, col: int) -> tuple[float, float]:
        return (self.origin[0] + (col + 0.5) * self.resolution, self.origin[1] + (row + 0.5) * self.resolution)

    def inside(self, row: int, col: int) -> bool:
        return 0 <= row < self.shape[0] and 0 <= col < self.shape[1]


def _rounded_rects(rects) -> np.ndarray:
    """N×6 ``(cx, cy, hx, hy, yaw, round)`` from N×5 (round 0) or N×6 rows."""
    r = np.asarray(rects, np.float64)
    if r.size == 0:
        return np.zeros((0, 6))
    r = r.reshape(-1, r.shape[-1])
    if r.shape[1] == 5:
        r = np.concatenate([r, np.zeros((len(r), 1))], axis=1)
    if r.shape[1] != 6:
        raise ValueError(f"rectangles are (cx, cy, hx, hy, yaw[, round]) rows, got {r.shape[1]} columns")
    return r


class Shapes:
    """A set of rounded rectangles and circles, each tagged with an owner id (a geom id)."""

    def __init__(self, rects: np.ndarray | None = None, rect_ids: np.ndarray | None = None,
                 circles: np.ndarray | None = None, circle_ids: np.ndarray | None = None) -> None:
        self.rects = np.zeros((0, 6)) if rects is None else _rounded_rects(rects)
        self.rect_ids = np.zeros(0, np.int64) if rect_ids is None else np.asarray(rect_ids, np.int64)
        self.circles = np.zeros((0, 3)) if circles is None else np.asarray(circles, np.float64).reshape(-1, 3)
        self.circle_ids = np.zeros(0, np.int64) if circle_ids is None else np.asarray(circle_ids, np.int64)

    @classmethod
    def of(cls, items: list[tuple[int, tuple[str, tuple[float, ...]]]]) -> "Shapes":
        rects = [(i, s) for i, (k, s) in items if k == "rect"]
        circles = [(i, s) for i, (k, s) in items if k == "circle"]
        return cls(np.array([s for _, s in rects]) if rects else None, np.array([i for i, _ in rects], np.int64),
                   np.array([s for _, s in circles]) if circles else None, np.array([i for i, _ in circles], np.int64))

    def __len__(self) -> int:
        return len(self.rects) + len(self.circles)

    def bounds(self) -> np.ndarray:
        """Per shape (rects first, then circles): xmin, ymin, xmax, ymax."""
        r = self.rects
        c, s = np.abs(np.cos(r[:, 4])), np.abs(np.sin(r[:, 4]))
        ex = r[:, 2] * c + r[:, 3] * s + r[:, 5]
        ey = r[:, 2] * s + r[:, 3] * c + r[:, 5]
        rb = np.stack([r[:, 0] - ex, r[:, 1] - ey, r[:, 0] + ex, r[:, 1] + ey], axis=1)
        cc = self.circles
        cb = np.stack([cc[:, 0] - cc[:, 2], cc[:, 1] - cc[:, 2], cc[:, 0] + cc[:, 2], cc[:, 1] + cc[:, 2]], axis=1)
        return np.concatenate([rb, cb], axis=0)

    # ---- distances from points (N×2) to every shape: (N, n_shapes), 0 inside
    def distances(self, pts: np.ndarray) -> np.ndarray:
        pts = np.asarray(pts, np.float64).reshape(-1, 2)
        out = []
        if len(self.rects):
            r = self.rects
            dx = pts[:, None, 0] - r[None, :, 0]
            dy = pts[:, None, 1] - r[None, :, 1]
            c, s = np.cos(r[:, 4]), np.sin(r[:, 4])
            lx = np.abs(dx * c + dy * s) - r[:, 2]
            ly = np.abs(-dx * s + dy * c) - r[:, 3]
            out.append(np.maximum(np.hypot(np.maximum(lx, 0), np.maximum(ly, 0)) - r[:, 5], 0))
        if len(self.circles):
            cc = self.circles
            d = np.hypot(pts[:, None, 0] - cc[:, 0], pts[:, None, 1] - cc[:, 1]) - cc[:, 2]
            out.append(np.maximum(d, 0))
        if not out:
            return np.full((len(pts), 0), np.inf)
        return np.concatenate(out, axis=1)

    def ids(self) -> np.ndarray:
        return np.concatenate([self.rect_ids, self.circle_ids])

    def subset(self, mask: np.ndarray) -> "Shapes":
        """Shapes selected by a mask over ``ids()`` order (rects then circles)."""
        nr = len(self.rects)
        return Shapes(self.rects[mask[:nr]], self.rect_ids[mask[:nr]],
                      self.circles[mask[nr:]], self.circle_ids[mask[nr:]])

    # ---- rasterising: cells whose centre lies inside (or within ``grow`` of) a shape
    def rasterize(self, spec: GridSpec, grow: float = 0.0, out: np.ndarray | None = None) -> np.ndarray:
        grid = np.zeros(spec.shape, bool) if out is None else out
        if not len(self):
            return grid
        xs, ys = spec.centers()
        res = spec.resolution
        b = self.bounds()
        for k, (x0, y0, x1, y1) in enumerate(b):
            c0 = max(0, int(np.floor((x0 - grow - spec.origin[0]) / res)))
            c1 = min(spec.shape[1], int(np.ceil((x1 + grow - spec.origin[0]) / res)) + 1)
            r0 = max(0, int(np.floor((y0 - grow - spec.origin[1]) / res)))
            r1 = min(spec.shape[0], int(np.ceil((y1 + grow - spec.origin[1]) / res)) + 1)
            if c0 >= c1 or r0 >= r1:
                continue
            px, py = np.meshgrid(xs[c0:c1], ys[r0:r1])
            if k < len(self.rects):
                cx, cy, hx, hy, yaw, rnd = self.rects[k]
                dx, dy = px - cx, py - cy
                c, s = np.cos(yaw), np.sin(yaw)
                lx = np.maximum(np.abs(dx * c + dy * s) - hx, 0)
                ly = np.maximum(np.abs(-dx * s + dy * c) - hy, 0)
                inside = lx * lx + ly * ly <= (grow + rnd) ** 2 + 1e-12
            else:
                cx, cy, r = self.circles[k - len(self.rects)]
                inside = (px - cx) ** 2 + (py - cy) ** 2 <= (r + grow) ** 2
            grid[r0:r1, c0:c1] |= inside
        return grid


class CollisionIndex:
    """Exact circle-vs-shapes queries, with a uniform bucket grid so a query looks at few shapes."""

    def __init__(self, shapes: Shapes, bucket: float = 2.0) -> None:
        self.shapes = shapes
        self.bucket = bucket
        self._ids = shapes.ids()
        b = shapes.bounds() if len(shapes) else np.zeros((0, 4))
        self._buckets: dict[tuple[int, int], list[int]] = {}
        for k, (x0, y0, x1, y1) in enumerate(b):
            for i in range(int(np.floor(x0 / bucket)), int(np.floor(x1 / bucket)) + 1):
                for j in range(int(np.floor(y0 / bucket)), int(np.floor(y1 / bucket)) + 1):
                    self._buckets.setdefault((i, j), []).append(k)
        self._nr = len(shapes.rects)

    def _candidates(self, x: float, y: float, r: float) -> list[int]:
        b = self.bucket
        found: set[int] = set()
        for i in range(int(np.floor((x - r) / b)), int(np.floor((x + r) / b)) + 1):
            for j in range(int(np.floor((y - r) / b)), int(np.floor((y + r) / b)) + 1):
                found.update(self._buckets.get((i, j), ()))
        return sorted(found)

    def hit(self, x: float, y: float, r: float) -> int:
        """Owner id of a shape the circle (x, y, r) overlaps (the nearest one), or -1."""
        cand = self._candidates(x, y, r)
        if not cand:
            return -1
        best, best_d = -1, np.inf
        for k in cand:
            if k < self._nr:
                cx, cy, hx, hy, yaw, rnd = self.shapes.rects[k]
                dx, dy = x - cx, y - cy
                c, s = np.cos(yaw), np.sin(yaw)
                lx = max(abs(dx * c + dy * s) - hx, 0.0)
                ly = max(abs(-dx * s + dy * c) - hy, 0.0)
                d = max(float(np.hypot(lx, ly)) - rnd, 0.0)
            else:
                cx, cy, cr = self.shapes.circles[k - self._nr]
                d = max(float(np.hypot(x - cx, y - cy)) - cr, 0.0)
            if d < r and d < best_d:
                best, best_d = int(self._ids[k]), d
        return best

    def contains(self, x: float, y: float) -> int:
        """Owner id of a shape containing the point, or -1."""
        return self.hit(x, y, 1e-9)
