"""Grid primitives on the mapper's 2-D coverage grid (0 unknown, 1 free, 2 occupied): cell
geometry (:class:`GridInfo`), traversable cells with the clearance of a config, shortest paths
over them (Dijkstra, 8-connected, no corner cutting), line-of-sight shortcuts and segment checks.
Frontier scoring on top of these lives in :mod:`operators.planner.exploration`."""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Protocol

import numpy as np
from scipy.ndimage import binary_dilation
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

UNKNOWN, FREE, OCCUPIED = 0, 1, 2
_NB8 = [(-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)]


class Clearance(Protocol):
    """What the traversable cells depend on (``ExplorationConfig`` has these)."""

    @property
    def inflate_m(self) -> float: ...
    @property
    def near_wall_cost(self) -> float: ...
    @property
    def start_clear_m(self) -> float: ...


@dataclass
class GridInfo:
    grid: np.ndarray
    origin: np.ndarray          # world xy of the corner of cell (0, 0)
    res: float

    def cell(self, xy: np.ndarray) -> tuple[int, int]:
        c = np.floor((np.asarray(xy, np.float64)[:2] - self.origin) / self.res).astype(int)
        return int(c[1]), int(c[0])                      # row, col

    def center(self, rc: np.ndarray) -> np.ndarray:
        rc = np.asarray(rc)
        return np.stack([self.origin[0] + (rc[..., 1] + 0.5) * self.res,
                         self.origin[1] + (rc[..., 0] + 0.5) * self.res], axis=-1)

    def inside(self, r: int, c: int) -> bool:
        return 0 <= r < self.grid.shape[0] and 0 <= c < self.grid.shape[1]


def _disk(radius_cells: int) -> np.ndarray:
    k = np.arange(-radius_cells, radius_cells + 1)
    return (k[:, None] ** 2 + k[None, :] ** 2) <= radius_cells ** 2 + 1e-9


def traversable(info: GridInfo, robot_xy: np.ndarray, cfg: Clearance,
                clear_start: bool = True) -> np.ndarray:
    g = info.grid
    occ = g == OCCUPIED
    k = int(math.ceil(cfg.inflate_m / info.res))
    if k > 0 and occ.any():
        occ = binary_dilation(occ, structure=_disk(k))
    trav = (g == FREE) & ~occ
    if not clear_start:
        return trav
    r, c = info.cell(robot_xy)
    kk = int(math.ceil(cfg.start_clear_m / info.res))
    r0, r1 = max(0, r - kk), min(g.shape[0], r + kk + 1)
    c0, c1 = max(0, c - kk), min(g.shape[1], c + kk + 1)
    if r0 < r1 and c0 < c1:
        trav[r0:r1, c0:c1] = True
    return trav


def walkable(info: GridInfo, robot_xy: np.ndarray, cfg: Clearance
             ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:
    """(cells a path may use, their cost per metre or None, the inflated traversable mask).

    The coverage cells are 0.25 m and a door frame or an open door leaf marks a cell occupied:
    inflating by a whole cell closed a 1.3 m door of the simulated building in the grid (two free
    cells wide) while the local planner passes it.  So free cells near occupied ones are not
    forbidden but ``near_wall_cost`` times dearer: paths keep to the middle, and a narrow door is
    still a way (the local planner's chance constraint decides whether the robot fits)."""
    hard = traversable(info, robot_xy, cfg)
    if not math.isfinite(cfg.near_wall_cost):
        return hard, None, hard
    soft = hard | (info.grid == FREE)
    cost = np.where(hard, 1.0, max(1.0, float(cfg.near_wall_cost)))
    return soft, cost, hard


def shortcut(cells: np.ndarray, hard: np.ndarray) -> np.ndarray:
    """Line-of-sight shortcuts over the inflated mask, plus the cells of the path itself (a path
    through a narrow door keeps its cells there, shortcuts do not graze walls elsewhere)."""
    allowed = hard.copy()
    allowed[cells[:, 0], cells[:, 1]] = True
    return simplify_path(cells, allowed)


def hard_mask(info: GridInfo, hard: np.ndarray) -> np.ndarray:
    """The inflated mask without the occupied cells the start clearing let in (a wall next to the
    robot): shortcuts must not cut a door frame's corner."""
    return hard & (info.grid != OCCUPIED)


def grid_dijkstra(trav: np.ndarray, start: tuple[int, int], res: float,
                  cost: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Path lengths (m, times the mean ``cost`` of the two cells of each step when given) and
    predecessors (flat indices, -9999 none) from ``start`` over traversable cells, 8-connected
    (diagonals only between two traversable side cells: no corner cutting)."""
    h, w = trav.shape
    idx = np.arange(h * w).reshape(h, w)
    rows, cols, wts = [], [], []
    for dr, dc in _NB8:
        r0, r1 = max(0, -dr), min(h, h - dr)
        c0, c1 = max(0, -dc), min(w, w - dc)
        a = trav[r0:r1, c0:c1] & trav[r0 + dr:r1 + dr, c0 + dc:c1 + dc]
        if dr and dc:
            a &= trav[r0 + dr:r1 + dr, c0:c1] & trav[r0:r1, c0 + dc:c1 + dc]
        src = idx[r0:r1, c0:c1][a]
        dst = idx[r0 + dr:r1 + dr, c0 + dc:c1 + dc][a]
        rows.append(src); cols.append(dst)
        step = res * (math.sqrt(2.0) if dr and dc else 1.0)
        if cost is None:
            wts.append(np.full(src.shape, step))
        else:
            cf = cost.reshape(-1)
            wts.append(step * 0.5 * (cf[src] + cf[dst]))
    m = coo_matrix((np.concatenate(wts), (np.concatenate(rows), np.concatenate(cols))), shape=(h * w, h * w)).tocsr()
    s = start[0] * w + start[1]
    d, pred = dijkstra(m, directed=True, indices=s, return_predecessors=True)
    return d.reshape(h, w), pred


def grid_path(pred: np.ndarray, shape: tuple[int, int], target: tuple[int, int]) -> np.ndarray:
    """Cells (K×2 row, col) from the Dijkstra source to ``target``."""
    w = shape[1]
    i = target[0] * w + target[1]
    out = []
    while i >= 0:
        out.append((i // w, i % w))
        i = int(pred[i])
    return np.asarray(out[::-1])


def simplify_path(cells: np.ndarray, trav: np.ndarray, max_step_cells: int = 40) -> np.ndarray:
    """Greedy line-of-sight shortcutting of a cell path (keeps it inside traversable cells)."""
    if len(cells) <= 2:
        return cells
    keep = [0]
    i = 0
    while i < len(cells) - 1:
        j = min(len(cells) - 1, i + max_step_cells)
        while j > i + 1 and not _line_free(cells[i], cells[j], trav):
            j -= 1
        keep.append(j)
        i = j
    return cells[keep]


def _line_free(a: np.ndarray, b: np.ndarray, trav: np.ndarray) -> bool:
    n = int(max(abs(b[0] - a[0]), abs(b[1] - a[1]))) * 2 + 1
    t = np.linspace(0.0, 1.0, n)
    rr = np.round(a[0] + t * (b[0] - a[0])).astype(int)
    cc = np.round(a[1] + t * (b[1] - a[1])).astype(int)
    return bool(trav[rr, cc].all())


def path_on_grid(info: GridInfo, robot_xy: np.ndarray, target_xy: np.ndarray, cfg: Clearance,
                 max_snap_m: float = 2.0) -> np.ndarray | None:
    """Shortest traversable path from the robot to the traversable cell nearest ``target_xy``
    (within ``max_snap_m``), as world waypoints; None when unreachable."""
    trav, cost, hard = walkable(info, robot_xy, cfg)
    start = info.cell(robot_xy)
    if not info.inside(*start):
        return None
    dist, pred = grid_dijkstra(trav, start, info.res, cost)
    reach = np.argwhere(np.isfinite(dist))
    if reach.size == 0:
        return None
    xy = info.center(reach)
    dd = np.hypot(xy[:, 0] - target_xy[0], xy[:, 1] - target_xy[1])
    k = int(np.argmin(dd))
    if dd[k] > max_snap_m:
        return None
    cells = shortcut(grid_path(pred, info.grid.shape, (int(reach[k, 0]), int(reach[k, 1]))), hard_mask(info, hard))
    path = info.center(cells)
    path[0] = np.asarray(robot_xy, np.float64)[:2]
    return np.concatenate([path, np.asarray(target_xy, np.float64)[None, :2]])


def clear_lines(info: GridInfo, a: np.ndarray, b: np.ndarray, stop_short: float = 0.0,
                passable: Callable[[np.ndarray], np.ndarray] | None = None) -> np.ndarray:
    """For each pair of rows of ``a`` and ``b`` (K×2): no occupied cell on the segment from a to
    ``stop_short`` metres before b (unknown cells count as clear: they may be free).  Occupied
    points where ``passable(xy)`` (M×2 -> M bool) holds do not block: the target's own cells."""
    a = np.asarray(a, np.float64).reshape(-1, 2)
    b = np.asarray(b, np.float64).reshape(-1, 2)
    v = b - a
    n = np.linalg.norm(v, axis=1)
    end = np.clip(1.0 - stop_short / np.maximum(n, 1e-9), 0.0, 1.0)
    m = max(2, int(np.ceil(n.max() / (info.res / 2))) + 1) if len(n) else 2
    t = np.linspace(0.0, 1.0, m)[None, :] * end[:, None]
    pts = a[:, None, :] + t[..., None] * v[:, None, :]
    c = np.floor((pts - info.origin) / info.res).astype(np.int64)
    g = info.grid
    inside = (c[..., 0] >= 0) & (c[..., 0] < g.shape[1]) & (c[..., 1] >= 0) & (c[..., 1] < g.shape[0])
    occ = np.zeros(inside.shape, bool)
    occ[inside] = g[c[..., 1][inside], c[..., 0][inside]] == OCCUPIED
    if passable is not None and occ.any():
        occ[occ] = ~np.asarray(passable(pts[occ]), bool)
    return ~occ.any(axis=1)


def detour_length(info: GridInfo, a: np.ndarray, b: np.ndarray, limit_m: float) -> float | None:
    """Length (m) of the shortest 8-connected way from ``a`` to ``b`` over cells not seen occupied
    (unknown counts as passable, as for :func:`clear_lines`), when it is at most ``limit_m``; else None.
    Searched only within the ellipse's bounding box that any such way lies in."""
    a = np.asarray(a, np.float64)[:2]
    b = np.asarray(b, np.float64)[:2]
    d = float(np.linalg.norm(b - a))
    if limit_m < d:
        return None
    pad = 0.5 * math.sqrt(max(limit_m ** 2 - d ** 2, 0.0)) + info.res
    lo = info.cell(np.minimum(a, b) - pad)
    hi = info.cell(np.maximum(a, b) + pad)
    h, w = info.grid.shape
    r0, c0 = max(0, lo[0]), max(0, lo[1])
    r1, c1 = min(h, hi[0] + 1), min(w, hi[1] + 1)
    ra, ca = info.cell(a)
    rb, cb = info.cell(b)
    if not (r0 <= ra < r1 and c0 <= ca < c1 and r0 <= rb < r1 and c0 <= cb < c1):
        return None
    trav = info.grid[r0:r1, c0:c1] != OCCUPIED
    if not (trav[ra - r0, ca - c0] and trav[rb - r0, cb - c0]):
        return None
    dist, _ = grid_dijkstra(trav, (ra - r0, ca - c0), info.res)
    out = float(dist[rb - r0, cb - c0])
    return out if out <= limit_m else None
