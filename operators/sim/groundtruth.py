"""Ground truth for evaluation: targets, distances, shortest paths, and the task catalogue.

For evaluation code only — never for the robot. This module is the sim's declared evaluation
interface: the mission node's scoring, the judge's ``sim-oracle`` backend, the teleop that builds
maps, the viewer's evaluation-only plot and the ``eval_*`` tools read ground truth through it
(:func:`world_for` gives the world the sim operator generates, :func:`sim_world_from_params` and
its kin the world a recorded run's sim ran with), never through the sim's other modules. A *target* is a class name (every instance of
it counts) or a region name of the world ("outside", "parking lot", a room kind, ...). A
target is reached from any cell within ``reach`` of its footprint (inside counts as 0).

Shortest paths are computed on the world's occupancy grid inflated by the robot radius:
Dijkstra over the 8-connected free cells, then the grid path is pulled taut by line-of-sight
shortcuts, which brings the length within about a percent of the Euclidean shortest path
(plain 8-connected lengths overestimate by up to 8 %).
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass

import numpy as np
from scipy import ndimage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from .classes import CLASS_ID
from .footprint import Shapes
from .world import World

DEFAULT_REACH = 1.0


def world_for(kind: str, seed: int, scale: float = 1.0) -> World:
    """The world the sim operator generates for ``world``/``seed``/``scale`` (the evaluation side's copy)."""
    from .world import generate

    return generate(kind, seed, scale=scale)

# every region name a generator may emit; one missing from a given world is simply absent there
REGION_NAMES = frozenset({
    "outside", "corridor", "building", "kitchen", "office", "lounge", "dining room", "bedroom", "living room",
    "river", "parking lot", "boardwalk", "pier", "pier entrance", "road blockage", "park",
})


# ---------------------------------------------------------------- task catalogue

@dataclass(frozen=True)
class CatalogueTask:
    """One task of the catalogue: its prompt, what counts as its target, the worlds it is set in."""

    prompt: str
    targets: tuple[str, ...]
    worlds: tuple[str, ...]
    success_radius: float = 1.5      # metres from the target's footprint


TASKS: tuple[CatalogueTask, ...] = (
    CatalogueTask("find cushions", ("cushion",), ("indoor",)),
    CatalogueTask("find plants", ("plant",), ("indoor",)),
    CatalogueTask("exit the building", ("outside",), ("indoor",), 0.0),
    CatalogueTask("find the tv", ("tv",), ("indoor",)),
    CatalogueTask("find the refrigerator", ("refrigerator",), ("indoor",)),
    CatalogueTask("find a bed", ("bed",), ("indoor",)),
    CatalogueTask("find a couch", ("couch",), ("indoor",)),
    CatalogueTask("find a chair", ("chair",), ("indoor",)),
    CatalogueTask("find a table", ("table",), ("indoor",)),
    CatalogueTask("find a shelf", ("shelf",), ("indoor",)),
    CatalogueTask("find the kitchen", ("kitchen",), ("indoor",), 0.0),
    CatalogueTask("find the parking lot", ("parking lot",), ("outdoor",), 0.0),
    CatalogueTask("navigate to the entrance of the pier", ("pier entrance",), ("outdoor",)),
    CatalogueTask("inspect road blockage", ("traffic cone", "barrier"), ("outdoor",), 2.0),
    CatalogueTask("find white minivan", ("minivan",), ("outdoor",), 2.0),
    CatalogueTask("find river near road", ("river",), ("outdoor",), 2.0),
    CatalogueTask("find boardwalk near road", ("boardwalk",), ("outdoor",), 0.0),
    CatalogueTask("find a bench", ("bench",), ("outdoor",)),
    CatalogueTask("find the entrance of a building", ("entrance",), ("outdoor",), 2.0),
    CatalogueTask("find a tree", ("tree",), ("outdoor",)),
)

SYNONYMS: dict[str, str] = {
    "cushion": "cushion", "cushions": "cushion", "pillow": "cushion", "pillows": "cushion",
    "plant": "plant", "plants": "plant", "couch": "couch", "couches": "couch", "sofa": "couch",
    "chair": "chair", "chairs": "chair", "table": "table", "tables": "table", "tv": "tv",
    "television": "tv", "refrigerator": "refrigerator", "fridge": "refrigerator", "bed": "bed",
    "beds": "bed", "shelf": "shelf", "shelves": "shelf", "bookshelf": "shelf", "door": "door",
    "kitchen": "kitchen", "bedroom": "bedroom", "office": "office", "corridor": "corridor",
    "outside": "outside", "exit": "outside", "parking lot": "parking lot", "parking": "parking lot",
    "pier entrance": "pier entrance", "entrance of the pier": "pier entrance", "pier": "pier",
    "minivan": "minivan", "van": "minivan", "car": "car", "cars": "car", "river": "river",
    "boardwalk": "boardwalk", "bench": "bench", "benches": "bench", "tree": "tree", "trees": "tree",
    "traffic cone": "traffic cone", "cones": "traffic cone", "barrier": "barrier", "barriers": "barrier",
    "road blockage": "road blockage", "bush": "bush", "bushes": "bush", "road": "road",
    "pavement": "pavement", "sidewalk": "pavement", "grass": "grass", "building": "building",
    "entrance": "entrance", "lamp post": "lamp post", "fence": "fence",
}


def normalize_prompt(text: str) -> str:
    words = re.sub(r"[^a-z0-9 ]+", " ", text.lower()).split()
    return " ".join(w for w in words if w not in ("the", "a", "an", "please"))


_BY_PROMPT = {normalize_prompt(t.prompt): t for t in TASKS}


def task_for(prompt: str) -> CatalogueTask | None:
    return _BY_PROMPT.get(normalize_prompt(prompt))


def targets_for(prompt: str) -> tuple[str, ...]:
    """Target names of a task prompt: the catalogue entry, else the object words in it.

    Raises ``KeyError`` when the prompt names nothing the worlds contain.
    """
    task = task_for(prompt)
    if task is not None:
        return task.targets
    text = " " + normalize_prompt(prompt) + " "
    found: list[str] = []
    # longest phrases first, so "pier entrance" wins over "pier" and "entrance"
    for phrase in sorted(SYNONYMS, key=len, reverse=True):
        if f" {phrase} " in text:
            name = SYNONYMS[phrase]
            if name not in found:
                found.append(name)
            text = text.replace(f" {phrase} ", " | ")
    if not found:
        raise KeyError(f"no known target in task prompt {prompt!r}")
    if found == ["road blockage"]:
        return ("traffic cone", "barrier")
    return tuple(found)


# ---------------------------------------------------------------- targets in a world

def _target_parts(world: World, targets) -> tuple[Shapes, Shapes]:
    """(object footprints of the target classes, rects of the target regions)."""
    targets = (targets,) if isinstance(targets, str) else tuple(targets)
    geom_ids: list[int] = []
    rects: list[tuple[float, float, float, float, float]] = []
    for name in targets:
        if name in CLASS_ID and world.instances_of(name):
            for inst in world.instances_of(name):
                geom_ids += inst.geoms
        elif name in world.regions:
            for x0, y0, x1, y1 in world.regions[name]:
                rects.append(((x0 + x1) / 2, (y0 + y1) / 2, (x1 - x0) / 2, (y1 - y0) / 2, 0.0))
        elif name not in CLASS_ID and name not in REGION_NAMES:
            raise KeyError(f"{name!r} is neither a class nor a region name (regions of this world: "
                           f"{sorted(world.regions)})")
    regions = Shapes(np.array(rects) if rects else None, np.full(len(rects), -1, np.int64))
    return world.shapes_of(geom_ids), regions


def target_shapes(world: World, targets) -> Shapes:
    """Footprints of every instance of the target classes and every rect of the target regions."""
    objects, regions = _target_parts(world, targets)
    return Shapes(np.concatenate([objects.rects, regions.rects]),
                  np.concatenate([objects.rect_ids, regions.rect_ids]), objects.circles, objects.circle_ids)


_WALL_CLASSES = ("wall", "building", "fence", "door")


def _walls(world: World) -> np.ndarray:
    cache = world.__dict__.setdefault("_gt_walls", [])
    if not cache:
        ids = [i for i in world.solid_ids if world.classes[world.geoms[i].cls] in _WALL_CLASSES]
        cache.append(world.shapes_of(ids).rasterize(world.grid))
    return cache[0]


def _goal_mask(world: World, targets, free: np.ndarray, reach: float) -> np.ndarray:
    """Free cells from which a target is reached: inside a target region, or within ``reach``
    of a target object with no wall between (reaching through a wall is not reaching)."""
    spec = world.grid
    objects, regions = _target_parts(world, targets)
    goal = regions.rasterize(spec) & free
    if not len(objects):
        return goal
    near = objects.rasterize(spec, grow=reach) & free & ~goal
    rr, cc = np.nonzero(near)
    if not len(rr):
        return goal
    pts = np.stack([spec.origin[0] + (cc + 0.5) * spec.resolution, spec.origin[1] + (rr + 0.5) * spec.resolution], 1)
    walls = _walls(world)
    ok = np.zeros(len(pts), bool)
    for lo in range(0, len(pts), 4096):
        p = pts[lo:lo + 4096]
        q = _closest_points(objects, p)
        n = max(2, int(math.ceil(reach / (spec.resolution * 0.5))) + 1)
        t = np.linspace(0.0, 1.0, n)[None, :, None]
        seg = p[:, None, :] * (1 - t) + q[:, None, :] * t
        sc = np.clip(np.floor((seg[..., 0] - spec.origin[0]) / spec.resolution).astype(int), 0, spec.shape[1] - 1)
        sr = np.clip(np.floor((seg[..., 1] - spec.origin[1]) / spec.resolution).astype(int), 0, spec.shape[0] - 1)
        ok[lo:lo + 4096] = ~walls[sr, sc].any(axis=1)
    goal[rr[ok], cc[ok]] = True
    return goal


def _closest_points(shapes: Shapes, pts: np.ndarray) -> np.ndarray:
    """For each point, the nearest point on the nearest shape."""
    d = shapes.distances(pts)
    k = np.argmin(d, axis=1)
    out = np.empty_like(pts)
    nr = len(shapes.rects)
    isr = k < nr
    if isr.any():
        r = shapes.rects[k[isr]]
        p = pts[isr]
        c, s = np.cos(r[:, 4]), np.sin(r[:, 4])
        dx, dy = p[:, 0] - r[:, 0], p[:, 1] - r[:, 1]
        lx = np.clip(dx * c + dy * s, -r[:, 2], r[:, 2])
        ly = np.clip(-dx * s + dy * c, -r[:, 3], r[:, 3])
        out[isr] = np.stack([r[:, 0] + lx * c - ly * s, r[:, 1] + lx * s + ly * c], 1)
    if (~isr).any():
        cc = shapes.circles[k[~isr] - nr]
        p = pts[~isr]
        v = p - cc[:, :2]
        n = np.maximum(np.hypot(v[:, 0], v[:, 1]), 1e-9)
        scale = np.minimum(1.0, cc[:, 2] / n)
        out[~isr] = cc[:, :2] + v * scale[:, None]
    return out


def distance_to_target(world: World, xy, targets) -> float:
    """Euclidean distance from xy to the nearest target footprint (0 inside; inf if none)."""
    shapes = target_shapes(world, targets)
    if not len(shapes):
        return math.inf
    return float(shapes.distances(np.asarray(xy, np.float64)[None, :2]).min())


def target_class_ids(targets) -> list[int]:
    targets = (targets,) if isinstance(targets, str) else tuple(targets)
    return [CLASS_ID[t] for t in targets if t in CLASS_ID]


def visible_fraction(labels: np.ndarray, targets) -> float | None:
    """Fraction of a label image showing a target class; None for region-only targets."""
    ids = target_class_ids(targets)
    if not ids:
        return None
    return float(np.isin(np.asarray(labels), ids).mean())


def target_reached(world: World, xy, targets, radius: float = 1.5, labels: np.ndarray | None = None,
                   min_fraction: float = 0.005) -> bool:
    """Within ``radius`` of a target and (given a label image, for class targets) seeing it."""
    if distance_to_target(world, xy, targets) > radius:
        return False
    if labels is None:
        return True
    frac = visible_fraction(labels, targets)
    return frac is None or frac >= min_fraction


# ---------------------------------------------------------------- shortest paths

@dataclass
class PathResult:
    length: float                  # metres; inf when no path
    points: np.ndarray             # N×2 world xy, start to goal (taut)
    grid_length: float             # length of the raw 8-connected grid path


def _free_inflated(world: World, robot_radius: float) -> np.ndarray:
    cache = world.__dict__.setdefault("_gt_free", {})
    key = round(float(robot_radius), 4)
    if key not in cache:
        dist = ndimage.distance_transform_edt(~world.occupancy) * world.grid.resolution
        cache[key] = dist > robot_radius
    return cache[key]


def _graph(world: World, free: np.ndarray, key: float):
    cache = world.__dict__.setdefault("_gt_graph", {})
    if key in cache:
        return cache[key]
    rows, cols = free.shape
    index = np.full(free.shape, -1, np.int64)
    index[free] = np.arange(int(free.sum()))
    res = world.grid.resolution
    src, dst, wts = [], [], []
    for dr, dc in ((0, 1), (1, 0), (1, 1), (1, -1)):
        # pairs (r, c) -> (r + dr, c + dc), both inside the grid
        a = index[max(0, -dr):rows - max(0, dr), max(0, -dc):cols - max(0, dc)]
        b = index[max(0, dr):rows + min(0, dr), max(0, dc):cols + min(0, dc)]
        ok = (a >= 0) & (b >= 0)
        if dr and dc:  # no cutting corners between two blocked cells
            side1 = index[max(0, dr):rows + min(0, dr), max(0, -dc):cols - max(0, dc)] >= 0
            side2 = index[max(0, -dr):rows - max(0, dr), max(0, dc):cols + min(0, dc)] >= 0
            ok &= side1 & side2
        src.append(a[ok])
        dst.append(b[ok])
        wts.append(np.full(int(ok.sum()), res * (math.sqrt(2) if dr and dc else 1.0)))
    n = int(free.sum())
    g = coo_matrix((np.concatenate(wts), (np.concatenate(src), np.concatenate(dst))), shape=(n, n)).tocsr()
    cache[key] = (g, index, np.argwhere(index >= 0))   # node id -> (row, col), row-major like index
    return cache[key]


def _segment_free(free: np.ndarray, world: World, p: np.ndarray, q: np.ndarray) -> bool:
    spec = world.grid
    n = max(2, int(math.ceil(np.hypot(*(q - p)) / (spec.resolution * 0.5))) + 1)
    t = np.linspace(0.0, 1.0, n)[:, None]
    pts = p[None] * (1 - t) + q[None] * t
    c = np.floor((pts[:, 0] - spec.origin[0]) / spec.resolution).astype(int)
    r = np.floor((pts[:, 1] - spec.origin[1]) / spec.resolution).astype(int)
    if (r < 0).any() or (c < 0).any() or (r >= spec.shape[0]).any() or (c >= spec.shape[1]).any():
        return False
    return bool(free[r, c].all())


def _taut(free: np.ndarray, world: World, pts: np.ndarray) -> np.ndarray:
    """Greedy string pulling: keep a point only where the straight line from the last kept fails."""
    if len(pts) <= 2:
        return pts
    out = [pts[0]]
    anchor = 0
    k = anchor + 1
    while k < len(pts):
        if not _segment_free(free, world, pts[anchor], pts[k]):
            anchor = k - 1
            out.append(pts[anchor])
        k += 1
    out.append(pts[-1])
    return np.array(out)


def shortest_path(world: World, start_xy, targets, robot_radius: float = 0.3,
                  reach: float = DEFAULT_REACH) -> PathResult:
    """Collision-free shortest path for a disc robot from ``start_xy`` to the nearest target."""
    free = _free_inflated(world, robot_radius)
    return _path_to_mask(world, start_xy, _goal_mask(world, targets, free, reach), robot_radius)


def _path_to_mask(world: World, start_xy, goal: np.ndarray, robot_radius: float) -> PathResult:
    free = _free_inflated(world, robot_radius)
    spec = world.grid
    none = PathResult(math.inf, np.zeros((0, 2)), math.inf)
    if not goal.any():
        return none
    start = np.asarray(start_xy, np.float64)[:2]
    r, c = spec.cell_of(*start)
    if not spec.inside(r, c) or not free[r, c]:
        # the start cell may be just inside the inflated margin: take the nearest free cell close by
        rr, cc = np.nonzero(free[max(0, r - 5):r + 6, max(0, c - 5):c + 6])
        if not len(rr):
            return none
        k = int(np.argmin((rr + max(0, r - 5) - r) ** 2 + (cc + max(0, c - 5) - c) ** 2))
        r, c = int(rr[k] + max(0, r - 5)), int(cc[k] + max(0, c - 5))
    key = round(float(robot_radius), 4)
    g, index, node_rc = _graph(world, free, key)
    s = int(index[r, c])
    dist, pred = dijkstra(g, directed=False, indices=s, return_predecessors=True)
    goal_idx = index[goal]
    gd = dist[goal_idx]
    if not np.isfinite(gd).any():
        return none
    end = int(goal_idx[int(np.argmin(gd))])
    cells = []
    node = end
    while node >= 0:
        cells.append(node_rc[node])
        if node == s:
            break
        node = int(pred[node])
    cells = np.array(cells[::-1])
    pts = np.stack([spec.origin[0] + (cells[:, 1] + 0.5) * spec.resolution,
                    spec.origin[1] + (cells[:, 0] + 0.5) * spec.resolution], axis=1)
    sr, sc = spec.cell_of(*start)
    if spec.inside(sr, sc) and free[sr, sc]:
        pts[0] = start
    taut = _taut(free, world, pts)
    length = float(np.hypot(*np.diff(taut, axis=0).T).sum()) if len(taut) > 1 else 0.0
    return PathResult(length, taut, float(gd.min()))


def shortest_path_length(world: World, start_xy, target_classes, robot_radius: float = 0.3,
                         reach: float = DEFAULT_REACH) -> float:
    """Length (m) of the shortest collision-free path to the nearest target; inf if unreachable."""
    return shortest_path(world, start_xy, target_classes, robot_radius, reach).length


def view_pose(world: World, targets, distance: float = 3.0, robot_radius: float = 0.3,
              instance: int = 0) -> tuple[float, float, float] | None:
    """A free base pose about ``distance`` from a target object, facing it, with no wall between.

    ``instance`` picks among the target's instances (in id order). For montages and tests.
    """
    objects, _ = _target_parts(world, targets)
    names = (targets,) if isinstance(targets, str) else tuple(targets)
    insts = [i for n in names if n in CLASS_ID for i in world.instances_of(n)]
    if not insts:
        return None
    inst = insts[instance % len(insts)]
    shapes = world.shapes_of(inst.geoms)
    b = shapes.bounds()
    cx, cy = float((b[:, 0].min() + b[:, 2].max()) / 2), float((b[:, 1].min() + b[:, 3].max()) / 2)
    free = _free_inflated(world, robot_radius)
    walls = _walls(world)
    spec = world.grid
    best = None
    for d in (distance, distance * 0.75, distance * 1.3, distance * 0.5, distance * 1.7):
        for k in range(24):
            a = 2 * math.pi * k / 24
            x, y = cx + d * math.cos(a), cy + d * math.sin(a)
            r, c = spec.cell_of(x, y)
            if not spec.inside(r, c) or not free[r, c] or not world.free(x, y, robot_radius):
                continue
            n = int(d / (spec.resolution * 0.5)) + 2
            t = np.linspace(0, 1, n)
            sc = np.floor((x + (cx - x) * t - spec.origin[0]) / spec.resolution).astype(int)
            sr = np.floor((y + (cy - y) * t - spec.origin[1]) / spec.resolution).astype(int)
            if walls[sr, sc].any():
                continue
            # prefer views from open space: count free cells around the spot
            score = float(free[max(0, r - 8):r + 9, max(0, c - 8):c + 9].mean())
            if best is None or score > best[0]:
                best = (score, x, y, math.atan2(cy - y, cx - x))
        if best is not None and best[0] > 0.6:
            break
    return None if best is None else (best[1], best[2], best[3])


# the name the mission operator uses
distance_to_nearest = distance_to_target


# ---------------------------------------------------------------- one target region per task

@dataclass
class TargetRegion:
    """Where a task counts as done: inside a target region, or within the task's ``radius`` of a
    target instance with no wall between (line of sight). The same cells give the shortest path
    (``sp_mask``: the free cells of the region, inflated by the robot radius) and success
    (``success_mask``: the region shrunk by one cell, so a robot scored as inside has crossed a
    cell the shortest path could end in — a successful run is never shorter than its SP)."""

    task: str
    targets: tuple[str, ...]
    radius: float
    robot_radius: float
    sp_mask: np.ndarray
    success_mask: np.ndarray

    def contains(self, world: World, xy) -> bool:
        spec = world.grid
        r, c = spec.cell_of(float(xy[0]), float(xy[1]))
        return bool(spec.inside(r, c) and self.success_mask[r, c])


def task_radius(prompt: str) -> float:
    """The catalogue's success radius of a task (metres from the target's footprint)."""
    task = task_for(prompt)
    return task.success_radius if task is not None else CatalogueTask("", (), ()).success_radius


def target_region(world: World, prompt: str, robot_radius: float = 0.3,
                  radius: float | None = None) -> TargetRegion:
    """The task's target region in ``world``. Raises ``KeyError`` when the prompt names no known
    target and ``ValueError`` when none of its targets exist in this world (or none is reachable
    by a robot of ``robot_radius``)."""
    targets = targets_for(prompt)
    radius = task_radius(prompt) if radius is None or radius < 0 else float(radius)
    free = _free_inflated(world, robot_radius)
    anywhere = np.ones_like(free)
    region = _goal_mask(world, targets, anywhere, max(radius, 1e-6))
    if not region.any():
        raise ValueError(f"task {prompt!r}: none of its targets {list(targets)} exist in the "
                         f"{world.kind} world (seed {world.seed})")
    sp_mask = region & free
    if not sp_mask.any():
        raise ValueError(f"task {prompt!r}: its targets {list(targets)} cannot be reached by a robot "
                         f"of radius {robot_radius} m")
    success = ndimage.binary_erosion(region, structure=np.ones((3, 3), bool), border_value=0)
    return TargetRegion(prompt, tuple(targets), radius, float(robot_radius), sp_mask, success)


def region_shortest_path(world: World, start_xy, region: TargetRegion) -> PathResult:
    """Ground-truth shortest path from ``start_xy`` into ``region`` (taut, for a disc robot)."""
    return _path_to_mask(world, start_xy, region.sp_mask, region.robot_radius)


def distance_field(world: World, region: TargetRegion) -> np.ndarray:
    """Grid path length (m, 8-connected, not pulled taut: up to 8 % long) from every cell into the
    region; inf where the region cannot be reached. For choosing start poses by their SP."""
    free = _free_inflated(world, region.robot_radius)
    g, index, _ = _graph(world, free, round(float(region.robot_radius), 4))
    goal_idx = index[region.sp_mask]
    dist = dijkstra(g, directed=False, indices=goal_idx, min_only=True)
    out = np.full(free.shape, np.inf)
    out[free] = dist
    return out


def nearest_inside(world: World, region: TargetRegion, xy) -> tuple[float, float]:
    """Centre of the success cell of ``region`` nearest to ``xy`` (straight-line; for tests and
    scripted drivers that must end a path inside the region)."""
    spec = world.grid
    rr, cc = np.nonzero(region.success_mask & _free_inflated(world, region.robot_radius))
    if not len(rr):
        rr, cc = np.nonzero(region.success_mask)
    px = spec.origin[0] + (cc + 0.5) * spec.resolution
    py = spec.origin[1] + (rr + 0.5) * spec.resolution
    k = int(np.argmin((px - xy[0]) ** 2 + (py - xy[1]) ** 2))
    return float(px[k]), float(py[k])


# ---------------------------------------------------------------- the world a run's sim ran with
# For evaluation code that holds a run (a recording, its logs, its graph file) rather than a
# world: the viewer's ``plots/eval/distance_to_target`` (``atlas-flow view RUN/mission.mcap``).

SIM_OPERATOR = "operators.sim.operator:Sim"   # the sim node's ``operator:`` in a graph file


def sim_world_from_params(p: dict) -> dict:
    """The world of a sim node's params (``world``/``seed``/``scale``, the sim's defaults where unset)."""
    from .operator import Sim   # its Params hold the defaults; loaded only here (it pulls in the sim)

    d = Sim.Params()
    return {"kind": str(p.get("world", d.world)), "seed": int(p.get("seed", d.seed)),
            "scale": float(p.get("scale", d.scale))}


def sim_world_from_log(text: str) -> dict | None:
    """The world a sim process generated, from its own log line ``sim world {...}`` (the
    parameters it really ran with, ``--set`` overrides included); None without one."""
    pat = re.compile(r"sim world \{.*?'kind': '(\w+)', 'seed': (-?\d+), 'scale': ([-+.\deE]+)")
    for line in text.splitlines():
        m = pat.search(line)
        if m:
            return {"kind": m.group(1), "seed": int(m.group(2)), "scale": float(m.group(3))}
    return None


def sim_node(graph_text: str) -> dict | None:
    """The graph file's (first) sim node as written, ``id`` and ``params`` included; None when
    the text is no graph or has no sim node."""
    import yaml

    try:
        doc = yaml.safe_load(graph_text) or {}
    except yaml.YAMLError:
        return None
    for node in (doc.get("nodes") or []) if isinstance(doc, dict) else []:
        if isinstance(node, dict) and node.get("operator") == SIM_OPERATOR:
            return node
    return None


def sim_world_from_graph(graph_text: str) -> dict | None:
    """The world of the graph file's sim node (its ``world``/``seed``/``scale`` params, defaults
    where unset); None when the graph has no sim node. ``--set`` overrides are not in the file."""
    node = sim_node(graph_text)
    return None if node is None else sim_world_from_params(node.get("params") or {})


class TargetDistance:
    """The distance from the robot's TRUE position (the simulator's ``Odometry.true_x/true_y``)
    to the nearest target of the current task in the simulator's world. Scoring code, like the
    mission node's; never fed to the robot."""

    def __init__(self, world_kind: str, seed: int, scale: float) -> None:
        self.world = world_for(world_kind, seed, scale=scale)
        self.label = f"{world_kind} seed {seed} scale {scale:g}"
        self.targets: tuple[str, ...] = ()

    def set_task(self, prompt: str) -> bool:
        """Targets of ``prompt`` (or of its first part, for ``a -> b``); False when none is known."""
        try:
            self.targets = tuple(targets_for(prompt.split(" -> ")[0]))
        except (KeyError, ValueError):
            self.targets = ()
        return bool(self.targets)

    def __call__(self, x: float, y: float) -> float:
        return distance_to_target(self.world, (x, y), self.targets) if self.targets else float("nan")

    def fits(self, path_xy: list[tuple[float, float]], max_blocked: float = 0.1) -> bool:
        """Whether a recorded true path fits this world: inside its grid and (nearly) never in an
        occupied cell. A wrong world (another seed) fails this, so its distances are not shown."""
        if not path_xy:
            return False
        spec = self.world.grid
        occ = np.asarray(self.world.occupancy)
        blocked = 0
        for x, y in path_xy:
            r, c = spec.cell_of(float(x), float(y))
            if not spec.inside(r, c):
                return False
            blocked += bool(occ[r, c] > 0.5)
        return blocked <= max_blocked * len(path_xy)
