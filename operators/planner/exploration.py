"""Frontier exploration on the mapper's 2-D coverage grid (0 unknown, 1 free, 2 occupied).

Used whenever nothing scores above the relevance threshold, and in particular early in a mission
when the region graph is still empty (submaps are clustered only once they are offloaded).

How a frontier is scored.
- Traversable cells: known free; those within ``inflate_m`` of occupied cells cost
  ``near_wall_cost`` per metre instead of 1 (:func:`walkable`: 0.25 m cells inflated by a whole
  cell close real doors); the cells under the robot are always traversable (a stale or noisy grid
  must never trap the start).
- Frontier cells: traversable cells with an unknown 4-neighbour, grouped into 8-connected
  clusters; clusters smaller than ``min_cells`` are noise and dropped.
- Distance ``D(c)``: shortest path length from the robot through traversable cells (Dijkstra,
  8-connected), so only frontiers the robot can actually reach count, and a room behind a wall is
  as far as the way round through the door.
- Information ``I(c)``: the unknown area (m²) the robot could see from the cell: within
  ``view_radius_m``, along ``view_rays`` rays that stop at the first occupied cell (``gain:
  visible``, default) — unknown space behind a wall is not information, and a corridor frontier
  next to two unexplored rooms would otherwise beat the open door of a third; or (``gain: box``)
  the unknown area in the square of half-size ``info_radius_m`` around the cell.
- Semantic prior ``S(c)``: when the region graph has submaps, the excess relevance
  ``max(0, rel - baseline) / (1 - baseline)`` of the nearest submap within ``submap_radius_m``
  (a *frontier submap*: explored space with unexplored space next to it); 0 elsewhere.  The
  caller may pass a second prior (the planner's: the best excess relevance of the local relevance
  grid within ``submap_radius_m``, which exists before any submap is clustered); the larger counts.
- Openings: with ``door_gain_m2`` > 0, frontier cells within ``door_radius_m`` of a gap a door's
  width wide in a mapped wall, unknown beside it (:mod:`.doorways`), add that much to ``I(c)``:
  unknown space behind a wall is worth nothing to the visible gain, and a building would lose
  to any stretch of open yard.
- Score ``I(c) * exp(-D(c) / distance_scale_m) * (1 + semantic_weight * S(c))``, times
  ``min(1, D / near_m)``: from a frontier a step away the robot sees little it cannot see from
  where it stands (it has usually just looked around there), and every such step is path length.
- Remembered passages (``door_memory_m`` > 0): an opening stops being one once the robot has
  looked through it (known space on both sides), and the frontier inside — a corridor's, 2 m
  wide — then loses to the open yard.  The caller keeps the passages found
  (``FrontierChoice.passages``: gaps looked through, :func:`.doorways.passages`, each with the
  normal of its wall pointing away from the robot) and passes those the robot has not been
  through yet (``doors``): frontier cells within ``door_memory_m`` of one, on its far side, get
  ``passage_gain_m2``.  Only gaps seen free count: a tree's shadow on a wall or a fence seen in part
  leaves an unknown gap, which is an opening while it lasts but never a remembered passage.
- Going back (``back_cost`` > 0; off by default): given the way exploration has been heading
  (the caller's ``heading``, a unit vector), a frontier at angle θ from it also counts
  ``exp(-back_cost · max(0, -cos θ))``: ahead
  and to the sides 1, straight back ``exp(-back_cost)``.  Turning back leaves the frontier ahead
  to be fetched later, a second trip: on indoor-1 the robot set off east round the building
  towards its only door, then took a frontier 10 m behind it and drove the whole lap (tuning
  seeds 1 and 2, session 15).
The best cell wins, unless the current target still scores within ``hysteresis`` of it (no
dithering between two similar frontiers); cells nearer than the caller's ``min_distance`` are
skipped.  With no reachable frontier, :func:`scan_target` gives a point to look around from.
:func:`approach_path` leads towards a target the robot has seen but cannot reach on known ground
yet (through the frontier on the way that sees it).  Nearby frontiers win over far ones, which makes the
robot finish a room before it leaves through a door: room-by-room exploration.  Targets the robot
has reached, or failed to approach for a while, are blacklisted by the caller (``exclude``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import msgspec
import numpy as np
from scipy.ndimage import distance_transform_edt, label

from .doorways import doorway_mask, passages
from .grid import FREE, OCCUPIED, UNKNOWN, GridInfo, clear_lines, grid_dijkstra, grid_path, hard_mask, shortcut, walkable

_VISIBLE_CANDIDATES = 400


class ExplorationConfig(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """Frontier scoring (the global planner's ``explore`` group)."""

    inflate_m: float = 0.25
    info_radius_m: float = 2.0
    gain: str = "visible"            # visible: unknown area in line of sight | box: unknown area in a square
    view_radius_m: float = 3.0       # ... within this distance (visible)
    view_rays: int = 32
    near_m: float = 1.5              # frontiers nearer than this (path) count D/near_m of their score
    near_wall_cost: float = 4.0      # free cells within inflate_m of occupied ones cost this much per
                                     # metre (inf: not traversable at all)
    distance_scale_m: float = 8.0
    min_cells: int = 3
    semantic_weight: float = 1.0
    submap_radius_m: float = 3.0
    hysteresis: float = 0.3
    relevance_baseline: float = 0.5
    start_clear_m: float = 0.4
    door_gain_m2: float = 0.0        # extra gain of frontier cells within door_radius_m of an opening in a
    door_radius_m: float = 1.5       # mapped wall (doorways.py); 0: openings count nothing extra
    door_memory_m: float = 0.0       # a passage once looked through (doorways.passages) gives passage_gain_m2 to frontier
                                     # cells this close to it on its far side until the robot has been through it (0: off)
    passage_gain_m2: float = 50.0    # ... more than an opening's door_gain_m2: it is seen to lead somewhere, an unknown
                                     # gap may be a shadow on a wall or a fence seen in part
    back_cost: float = 0.0           # a frontier straight back the way exploration came counts exp(-back_cost); 0: off
                                     # (1.5 on indoor-1 tuning seeds, session 15: 2 / 5, SP/PL 0.12 against 2 / 5, 0.20
                                     # without; it also kept the robot from a door it had just driven past)
    back_window_m: float = 3.0       # ... that way: over the last this many metres driven towards frontiers


def information_gain(grid: np.ndarray, radius_cells: int, res: float) -> np.ndarray:
    """Unknown area (m²) in the (2k+1)² square around each cell (integral image)."""
    unk = (grid == UNKNOWN).astype(np.int64)
    ii = np.pad(unk, ((1, 0), (1, 0))).cumsum(0).cumsum(1)
    h, w = grid.shape
    r = np.arange(h)
    c = np.arange(w)
    r0, r1 = np.clip(r - radius_cells, 0, h), np.clip(r + radius_cells + 1, 0, h)
    c0, c1 = np.clip(c - radius_cells, 0, w), np.clip(c + radius_cells + 1, 0, w)
    s = ii[r1][:, c1] - ii[r0][:, c1] - ii[r1][:, c0] + ii[r0][:, c0]
    return s * res * res


def visible_gain(info: GridInfo, xy: np.ndarray, radius: float, n_rays: int = 32) -> np.ndarray:
    """Unknown area (m²) in line of sight from each point (K×2) within ``radius``: rays stop at
    the first occupied cell (or the grid's edge); area elements r·dr·dθ."""
    g = info.grid
    xy = np.asarray(xy, np.float64).reshape(-1, 2)
    step = info.res / 2
    ts = np.arange(step / 2, radius, step)
    ang = np.linspace(0.0, 2 * math.pi, n_rays, endpoint=False)
    d = np.stack([np.cos(ang), np.sin(ang)], 1)
    out = np.zeros(len(xy))
    w = ts * step * (2 * math.pi / n_rays)
    for lo in range(0, len(xy), 256):               # bounded memory: 256 × rays × samples
        p = xy[lo:lo + 256, None, None, :] + ts[None, None, :, None] * d[None, :, None, :]
        c = np.floor((p - info.origin) / info.res).astype(np.int64)
        inside = (c[..., 0] >= 0) & (c[..., 0] < g.shape[1]) & (c[..., 1] >= 0) & (c[..., 1] < g.shape[0])
        val = np.full(inside.shape, OCCUPIED, np.uint8)
        val[inside] = g[c[..., 1][inside], c[..., 0][inside]]
        open_ = np.cumsum(val == OCCUPIED, axis=2) == 0
        out[lo:lo + 256] = (((val == UNKNOWN) & open_) * w).sum(axis=(1, 2))
    return out


def frontier_mask(grid: np.ndarray, trav: np.ndarray, min_cells: int) -> np.ndarray:
    unk = grid == UNKNOWN
    nb_unknown = np.zeros_like(unk)
    nb_unknown[1:, :] |= unk[:-1, :]
    nb_unknown[:-1, :] |= unk[1:, :]
    nb_unknown[:, 1:] |= unk[:, :-1]
    nb_unknown[:, :-1] |= unk[:, 1:]
    # the outer border of the grid is unknown space too
    nb_unknown[0, :] = nb_unknown[-1, :] = True
    nb_unknown[:, 0] = nb_unknown[:, -1] = True
    fr = trav & (grid == FREE) & nb_unknown
    if min_cells > 1 and fr.any():
        lab, n = label(fr, structure=np.ones((3, 3), bool))
        sizes = np.bincount(lab.ravel())
        fr &= sizes[lab] >= min_cells
    return fr


@dataclass
class FrontierChoice:
    target: np.ndarray              # world xy
    cell: tuple[int, int]
    score: float
    distance: float
    gain: float
    semantic: float
    path: np.ndarray                # world xy waypoints from the robot to the target
    candidates: int
    passages: list[tuple[float, float, float, float]] = field(default_factory=list)  # (x, y, nx, ny), door_memory_m


def choose_frontier(info: GridInfo, robot_xy: np.ndarray, cfg: ExplorationConfig,
                    submaps_xy: np.ndarray | None = None, submap_rel: np.ndarray | None = None,
                    exclude: list[tuple[float, float, float]] | None = None,
                    current: np.ndarray | None = None, min_distance: float = 0.0,
                    prior: Callable[[np.ndarray], np.ndarray] | None = None,
                    heading: np.ndarray | None = None,
                    doors: list[tuple[float, float, float, float]] | None = None) -> FrontierChoice | None:
    """Best frontier to explore (see the module docstring); None when no frontier is reachable.
    Frontiers nearer than ``min_distance`` (path length) are skipped: standing on one, the robot
    would 'reach' it without moving or looking.  ``prior(xy)`` (K×2 -> K in [0, 1]) is a second
    semantic prior, e.g. from the local relevance grid; the larger of the two counts.
    ``heading`` (a unit 2-vector, or None): the way exploration has been going (going back costs).
    ``doors``: remembered passages (x, y, nx, ny) not yet gone through (``door_memory_m``)."""
    g = np.asarray(info.grid)
    if g.ndim != 2 or g.size == 0:
        raise ValueError(f"coverage grid must be a non-empty 2-D array, got shape {g.shape}")
    trav, cost, hard = walkable(info, robot_xy, cfg)
    start = info.cell(robot_xy)
    if not info.inside(*start):
        return None
    fr = frontier_mask(g, trav, cfg.min_cells)
    if not fr.any():
        return None
    dist, pred = grid_dijkstra(trav, start, info.res, cost)
    cand = fr & np.isfinite(dist) & (dist >= min_distance)
    rc = np.argwhere(cand)
    if rc.size == 0:
        return None
    xy = info.center(rc)
    if exclude:
        keep = np.ones(len(rc), bool)
        for ex, ey, er in exclude:
            keep &= np.hypot(xy[:, 0] - ex, xy[:, 1] - ey) > er
        rc, xy = rc[keep], xy[keep]
        if rc.size == 0:
            return None
    if cfg.gain not in ("visible", "box"):
        raise ValueError(f"exploration gain must be 'visible' or 'box', got {cfg.gain!r}")
    door = door_bonus(doorway_mask(g, info.res) if cfg.door_gain_m2 > 0 else None, info.res, rc, cfg)
    if cfg.door_memory_m > 0 and doors:
        door = np.maximum(door, remembered_door_bonus(xy, doors, cfg))
    gain = information_gain(g, max(1, int(round(cfg.info_radius_m / info.res))), info.res)[rc[:, 0], rc[:, 1]] + door
    d = dist[rc[:, 0], rc[:, 1]]
    sem = np.zeros(len(rc))
    if submaps_xy is not None and submap_rel is not None and len(submaps_xy):
        sxy = np.asarray(submaps_xy, np.float64)[:, :2]
        dd = np.linalg.norm(xy[:, None, :] - sxy[None, :, :], axis=2)
        j = np.argmin(dd, axis=1)
        near = dd[np.arange(len(rc)), j] <= cfg.submap_radius_m
        base = cfg.relevance_baseline
        rel = np.nan_to_num(np.asarray(submap_rel, np.float64), nan=0.0, neginf=0.0, posinf=0.0)
        excess = np.clip((rel[j] - base) / max(1e-9, 1.0 - base), 0.0, 1.0)
        sem = np.where(near, excess, 0.0)
    if prior is not None:
        sem = np.maximum(sem, np.clip(np.nan_to_num(np.asarray(prior(xy), np.float64)), 0.0, 1.0))
    near = np.clip(d / cfg.near_m, 0.0, 1.0) if cfg.near_m > 0 else 1.0
    near = near * back_factor(xy, robot_xy, heading, cfg.back_cost)
    score = gain * np.exp(-d / cfg.distance_scale_m) * (1.0 + cfg.semantic_weight * sem) * near
    if cfg.gain == "visible":
        # the box gain bounds the visible one from above (nearly): ray-cast the best few hundred only
        top = np.argsort(-score)[:_VISIBLE_CANDIDATES] if len(score) > _VISIBLE_CANDIDATES else np.arange(len(score))
        vis = np.zeros(len(score))
        vis[top] = visible_gain(info, xy[top], cfg.view_radius_m, cfg.view_rays)
        gain = vis + door
        score = gain * np.exp(-d / cfg.distance_scale_m) * (1.0 + cfg.semantic_weight * sem) * near
    b = int(np.argmax(score))
    if current is not None:
        near_cur = np.hypot(xy[:, 0] - current[0], xy[:, 1] - current[1]) <= 1.0
        if near_cur.any():
            k = int(np.flatnonzero(near_cur)[np.argmax(score[near_cur])])
            if score[k] * (1.0 + cfg.hysteresis) >= score[b]:
                b = k
    target_rc = (int(rc[b, 0]), int(rc[b, 1]))
    cells = shortcut(grid_path(pred, g.shape, target_rc), hard_mask(info, hard))
    path = info.center(cells)
    path[0] = np.asarray(robot_xy, np.float64)[:2]
    found = []
    if cfg.door_memory_m > 0 and cfg.passage_gain_m2 > 0:
        for r, c, dr, dc in passages(g, info.res, start):
            x, y = info.center(np.array([[r, c]]))[0]
            found.append((float(x), float(y), dc, dr))
    return FrontierChoice(target=xy[b], cell=target_rc, score=float(score[b]), distance=float(d[b]),
                          gain=float(gain[b]), semantic=float(sem[b]), path=path, candidates=len(rc),
                          passages=found)


def back_factor(xy: np.ndarray, robot_xy: np.ndarray, heading: np.ndarray | None, back_cost: float) -> np.ndarray:
    """``exp(-back_cost · max(0, -cos θ))`` per point (K×2), θ its bearing from the robot off
    ``heading``; ones without a heading."""
    if heading is None or back_cost <= 0:
        return np.ones(len(xy))
    rel = np.asarray(xy, np.float64)[:, :2] - np.asarray(robot_xy, np.float64)[None, :2]
    n = np.linalg.norm(rel, axis=1)
    cos = (rel @ np.asarray(heading, np.float64)[:2]) / np.maximum(n, 1e-9)
    return np.exp(-back_cost * np.clip(-cos, 0.0, 1.0))


def remembered_door_bonus(xy: np.ndarray, doors: list[tuple[float, float, float, float]],
                          cfg: ExplorationConfig) -> np.ndarray:
    """``passage_gain_m2`` for the points (K×2) within ``door_memory_m`` of a remembered passage on
    its far side (the normal's), else 0."""
    out = np.zeros(len(xy))
    for x, y, nx, ny in doors:
        rel = np.asarray(xy, np.float64) - (x, y)
        inside = (rel @ np.array([nx, ny]) > 0) & (np.hypot(rel[:, 0], rel[:, 1]) <= cfg.door_memory_m)
        out[inside] = cfg.passage_gain_m2
    return out


def door_bonus(doors: np.ndarray | None, res: float, rc: np.ndarray, cfg: ExplorationConfig) -> np.ndarray:
    """``cfg.door_gain_m2`` for the cells ``rc`` (K×2 row, col) within ``door_radius_m`` of an
    opening in a mapped wall (``doors``: :func:`doorways.doorway_mask` of the grid), else 0."""
    out = np.zeros(len(rc))
    if cfg.door_gain_m2 <= 0 or not len(rc) or doors is None or not doors.any():
        return out
    dist = distance_transform_edt(~doors) * res
    return np.where(dist[rc[:, 0], rc[:, 1]] <= cfg.door_radius_m, cfg.door_gain_m2, 0.0)


def approach_path(info: GridInfo, robot_xy: np.ndarray, target_xy: np.ndarray, cfg: ExplorationConfig,
                  reach_m: float, exclude: list[tuple[float, float, float]] | None = None,
                  target_margin_m: float = 0.5, passable: Callable[[np.ndarray], np.ndarray] | None = None
                  ) -> tuple[np.ndarray, bool] | None:
    """A way towards a target the robot has seen: ``(waypoints, via_frontier)``.

    When known free space gets within ``reach_m`` of the target with nothing occupied in between
    (the target's last ``target_margin_m`` and ``passable`` points — the target's own cells —
    aside), the shortest path to the traversable cell nearest it, then the target itself:
    ``via_frontier=False``.  Otherwise — seen through a door, or across a room not mapped yet — the
    nearest known cell is on the wrong side of a wall, and the way leads to the frontier cell that
    minimises path length plus the straight distance left to the target, among the frontier cells
    that see it: ``via_frontier=True``, the caller re-plans from there.  When no frontier sees it
    either, the direct way (as near as known ground gets).  None when nothing is reachable."""
    trav, cost, hard = walkable(info, robot_xy, cfg)
    start = info.cell(robot_xy)
    if not info.inside(*start):
        return None
    dist, pred = grid_dijkstra(trav, start, info.res, cost)
    # cells the start clearing made traversable may be a wall next to the robot: not a way there
    reach = np.argwhere(np.isfinite(dist) & (info.grid != OCCUPIED))
    if reach.size == 0:
        return None
    t = np.asarray(target_xy, np.float64)[:2]
    xy = info.center(reach)
    dd = np.hypot(xy[:, 0] - t[0], xy[:, 1] - t[1])
    k = int(np.argmin(dd))

    def path_to(rc: tuple[int, int]) -> np.ndarray:
        cells = shortcut(grid_path(pred, info.grid.shape, rc), hard_mask(info, hard))
        p = info.center(cells)
        p[0] = np.asarray(robot_xy, np.float64)[:2]
        return p

    direct = np.concatenate([path_to((int(reach[k, 0]), int(reach[k, 1]))), t[None]])
    if dd[k] <= reach_m and clear_lines(info, xy[k][None], t[None], target_margin_m, passable)[0]:
        return direct, False
    rc = np.argwhere(frontier_mask(info.grid, trav, cfg.min_cells) & np.isfinite(dist))
    if rc.size:
        fxy = info.center(rc)
        keep = np.ones(len(rc), bool)
        if exclude:
            for ex, ey, er in exclude:
                keep &= np.hypot(fxy[:, 0] - ex, fxy[:, 1] - ey) > er
        rc, fxy = rc[keep], fxy[keep]
        if len(rc):
            sees = clear_lines(info, fxy, np.repeat(t[None], len(fxy), 0), target_margin_m, passable)
            if sees.any():
                rc, fxy = rc[sees], fxy[sees]
                cost = dist[rc[:, 0], rc[:, 1]] + np.hypot(fxy[:, 0] - t[0], fxy[:, 1] - t[1])
                b = int(np.argmin(cost))
                return path_to((int(rc[b, 0]), int(rc[b, 1]))), True
    return direct, False


def scan_target(info: GridInfo, robot_xy: np.ndarray, heading: float, radius: float = 2.5,
                step: float = 1.0) -> np.ndarray | None:
    """Where to drive to look around when no frontier can be reached: ``step`` metres towards the
    unknown cells within ``radius`` (their mean direction; behind the robot when they surround it
    evenly); None when nothing near is unknown.  Early on, facing a wall with a forward camera, the
    known free space is a sliver with no reachable frontier — turning towards the unknown fixes it."""
    g = info.grid
    r, c = info.cell(robot_xy)
    k = int(math.ceil(radius / info.res))
    r0, r1 = max(0, r - k), min(g.shape[0], r + k + 1)
    c0, c1 = max(0, c - k), min(g.shape[1], c + k + 1)
    rows, cols = np.nonzero(g[r0:r1, c0:c1] == UNKNOWN)
    if rows.size == 0:
        return None
    xy = info.center(np.stack([rows + r0, cols + c0], 1))
    v = xy - np.asarray(robot_xy, np.float64)[:2]
    n = np.linalg.norm(v, axis=1)
    keep = (n > 1e-9) & (n <= radius)
    if not keep.any():
        return None
    d = (v[keep] / n[keep, None]).mean(axis=0)
    if np.linalg.norm(d) < 0.2:
        d = -np.array([math.cos(heading), math.sin(heading)])
    return np.asarray(robot_xy, np.float64)[:2] + step * d / np.linalg.norm(d)
