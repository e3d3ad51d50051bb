"""Small synthetic floor plans for planner tests and benchmarks: walls and boxes on a floor, the
Gaussians a mapper would put on them (and on the floor, which must not count as obstacles), and
the ground-truth occupancy grid."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class FloorPlan:
    segments: np.ndarray                                 # W×4 walls (x0, y0, x1, y1)
    boxes: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))   # B×4 (xmin, ymin, xmax, ymax)
    extent: tuple[float, float, float, float] = (0.0, 0.0, 10.0, 10.0)   # xmin, ymin, xmax, ymax

    def distance(self, xy: np.ndarray) -> np.ndarray:
        """Distance from points (N×2) to the nearest wall or box (0 inside a box)."""
        p = np.asarray(xy, np.float64).reshape(-1, 2)
        d = np.full(p.shape[0], np.inf)
        if len(self.segments):
            a, b = self.segments[:, :2], self.segments[:, 2:]
            ab = b - a
            t = np.clip(np.einsum("nwk,wk->nw", p[:, None, :] - a[None], ab) / np.maximum((ab ** 2).sum(1), 1e-12), 0, 1)
            q = a[None] + t[..., None] * ab[None]
            d = np.minimum(d, np.linalg.norm(p[:, None, :] - q, axis=2).min(axis=1))
        for x0, y0, x1, y1 in self.boxes:
            dx = np.maximum.reduce([x0 - p[:, 0], np.zeros(len(p)), p[:, 0] - x1])
            dy = np.maximum.reduce([y0 - p[:, 1], np.zeros(len(p)), p[:, 1] - y1])
            d = np.minimum(d, np.hypot(dx, dy))
        return d

    def occupancy(self, res: float, thickness: float = 0.1) -> tuple[np.ndarray, np.ndarray]:
        """Ground truth (H×W bool occupied, origin xy of cell (0,0)'s corner)."""
        x0, y0, x1, y1 = self.extent
        w = int(np.ceil((x1 - x0) / res))
        h = int(np.ceil((y1 - y0) / res))
        cols, rows = np.meshgrid(np.arange(w), np.arange(h))
        cx = x0 + (cols + 0.5) * res
        cy = y0 + (rows + 0.5) * res
        d = self.distance(np.stack([cx.ravel(), cy.ravel()], 1)).reshape(h, w)
        return d <= max(thickness / 2, res / 2), np.array([x0, y0])


def surface_gaussians(world: FloorPlan, rng: np.random.Generator, spacing: float = 0.05,
                      height: float = 1.2, sigma: tuple[float, float] = (0.02, 0.05),
                      floor_density: float = 20.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Gaussians on the walls/boxes (z in [0, height]) plus floor Gaussians (z ≈ 0)."""
    pts = []
    zs = np.arange(0.0, height + 1e-9, spacing * 2)
    for x0, y0, x1, y1 in world.segments:
        n = max(2, int(np.hypot(x1 - x0, y1 - y0) / spacing) + 1)
        t = np.linspace(0, 1, n)
        xy = np.stack([x0 + t * (x1 - x0), y0 + t * (y1 - y0)], 1)
        pts.append(np.concatenate([np.repeat(xy, len(zs), 0), np.tile(zs, len(xy))[:, None]], 1))
    for x0, y0, x1, y1 in world.boxes:
        per = np.concatenate([
            np.stack([np.arange(x0, x1 + 1e-9, spacing), np.full_like(np.arange(x0, x1 + 1e-9, spacing), y0)], 1),
            np.stack([np.arange(x0, x1 + 1e-9, spacing), np.full_like(np.arange(x0, x1 + 1e-9, spacing), y1)], 1),
            np.stack([np.full_like(np.arange(y0, y1 + 1e-9, spacing), x0), np.arange(y0, y1 + 1e-9, spacing)], 1),
            np.stack([np.full_like(np.arange(y0, y1 + 1e-9, spacing), x1), np.arange(y0, y1 + 1e-9, spacing)], 1)])
        zb = np.arange(0.0, 0.8 + 1e-9, spacing * 2)
        pts.append(np.concatenate([np.repeat(per, len(zb), 0), np.tile(zb, len(per))[:, None]], 1))
    wall = np.concatenate(pts) if pts else np.zeros((0, 3))
    wall[:, :2] += rng.normal(0.0, 0.01, size=(len(wall), 2))
    x0, y0, x1, y1 = world.extent
    n_floor = int(floor_density * (x1 - x0) * (y1 - y0))
    floor = np.stack([rng.uniform(x0, x1, n_floor), rng.uniform(y0, y1, n_floor),
                      rng.normal(0.0, 0.01, n_floor)], 1)
    pos = np.concatenate([wall, floor]).astype(np.float32)
    sig = rng.uniform(sigma[0], sigma[1], len(pos)).astype(np.float32)
    op = rng.uniform(0.5, 1.0, len(pos)).astype(np.float32)
    return pos, sig, op


def _rect(x0: float, y0: float, x1: float, y1: float) -> list[list[float]]:
    return [[x0, y0, x1, y0], [x1, y0, x1, y1], [x1, y1, x0, y1], [x0, y1, x0, y0]]


def wall_with_door(x: float, y0: float, y1: float, door_c: float, door_w: float) -> list[list[float]]:
    """A vertical wall at ``x`` from ``y0`` to ``y1`` with a door of width ``door_w`` at ``door_c``."""
    return [[x, y0, x, door_c - door_w / 2], [x, door_c + door_w / 2, x, y1]]


def two_rooms(door_width: float = 1.2) -> FloorPlan:
    """Rooms [0,6]×[0,5] and [6,12]×[0,5] joined by a door in the wall x = 6 (centre y = 2.5),
    a table in room B."""
    segs = _rect(0, 0, 12, 5) + wall_with_door(6.0, 0.0, 5.0, 2.5, door_width)
    return FloorPlan(np.asarray(segs, np.float64), np.array([[9.0, 3.5, 10.0, 4.2]]), (-0.5, -0.5, 12.5, 5.5))


def three_rooms(door_width: float = 1.2) -> FloorPlan:
    """Three rooms in a row, [0,5], [5,10], [10,15] × [0,5], doors at y = 1.0 and y = 4.0; a box
    in the first room and a table in the last."""
    segs = _rect(0, 0, 15, 5) + wall_with_door(5.0, 0.0, 5.0, 1.0, door_width) + \
        wall_with_door(10.0, 0.0, 5.0, 4.0, door_width)
    return FloorPlan(np.asarray(segs, np.float64), np.array([[2.0, 3.2, 3.0, 4.0], [12.5, 1.0, 13.5, 1.8]]),
                 (-0.5, -0.5, 15.5, 5.5))


def scatter_gaussians(n: int, rng: np.random.Generator, density_xy: float = 500.0,
                      clear_halfwidth: float = 1.0, length: float = 5.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``n`` Gaussians at a constant area density (per m², in a slab 0–2 m high; 500/m² is the
    paper's 10 M Gaussians over 20 000 m²) over a square that grows with ``n`` (at least
    ``length`` + 3 m wide); a straight corridor of half-width ``clear_halfwidth`` along the x axis
    from 0 to ``length`` is kept free (the path a planner would have found): the Gaussians that
    fell in it are moved onto its walls."""
    side = max(float(np.sqrt(n / density_xy)), length + 3.0)
    xy = rng.uniform(-side / 2, side / 2, size=(n, 2))
    xy[:, 0] += length / 2
    in_corr = (np.abs(xy[:, 1]) < clear_halfwidth) & (xy[:, 0] > -clear_halfwidth) & (xy[:, 0] < length + clear_halfwidth)
    # push corridor points just outside its walls, where a planned path runs past them
    xy[in_corr, 1] = np.sign(xy[in_corr, 1] + 1e-12) * (clear_halfwidth + rng.uniform(0, 0.2, in_corr.sum()))
    z = rng.uniform(0.0, 2.0, n)
    pos = np.concatenate([xy, z[:, None]], 1).astype(np.float32)
    sig = rng.uniform(0.01, 0.08, n).astype(np.float32)
    op = rng.uniform(0.2, 1.0, n).astype(np.float32)
    return pos, sig, op
