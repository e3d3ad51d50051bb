"""The indoor world: a one-storey building of rooms off a central corridor, and its yard.

Layout (full size, ``scale=1``): 5 rooms either side of a 2.0–2.4 m corridor, ~48 × 20 m
(~1,000 m²); every room opens onto the corridor through a door of 1.25–1.45 m, some rooms
also into their neighbour; the corridor's east end is the exit to a fenced yard (the region
``outside``). Furniture stands against the walls or as a group in the middle, and every
piece is placed only if the room stays drivable for a 0.35 m robot and the piece stays
reachable, so every target the catalogue can name has a path to it.
``scale`` shrinks the building (``scale=0.4`` → 2 rooms a side, ~18 × 14 m) for tests.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
from scipy import ndimage

from . import furniture as fu
from .builder import Builder
from .footprint import GridSpec, Shapes
from .furniture import Placement

WALL_T = 0.15
WALL_H = 2.8
DOOR_H = 2.1
YARD = 6.0
CHECK_RADIUS = 0.35   # the largest robot the layout promises to fit
REACH = 1.0           # a placed object must have free space within this distance


@dataclass
class Room:
    kind: str
    x0: float
    y0: float
    x1: float
    y1: float
    side: str                                  # "s" (south of corridor) or "n"
    doors: list[tuple[str, float, float, float]] = field(default_factory=list)  # axis, const, o0, o1

    @property
    def interior(self) -> tuple[float, float, float, float]:
        h = WALL_T / 2
        return self.x0 + h, self.y0 + h, self.x1 - h, self.y1 - h


ROOM_KINDS = ["kitchen", "office", "lounge", "dining room", "bedroom", "office", "living room",
              "lounge", "kitchen", "dining room"]


def build(b: Builder, rng: np.random.Generator, scale: float) -> dict:
    n_side = max(2, int(round(5 * scale)))
    full = scale >= 0.75
    depth = float(rng.uniform(8.5, 9.5) if full else rng.uniform(6.0, 7.0))
    cw = float(rng.uniform(2.0, 2.4))
    wlo, whi = (8.0, 11.0) if full else (7.0, 8.5)
    widths_s = rng.uniform(wlo, whi, n_side)
    length = float(widths_s.sum())
    frac_n = rng.uniform(0.8, 1.2, n_side)
    widths_n = frac_n / frac_n.sum() * length
    yc0, yc1 = depth, depth + cw
    height = yc1 + depth

    kinds = ["living room", "bedroom"] + list(rng.permutation(ROOM_KINDS))[: 2 * n_side - 2]
    kinds = [str(k) for k in rng.permutation(kinds)]
    rooms: list[Room] = []
    for side, widths, y0, y1 in (("s", widths_s, 0.0, yc0), ("n", widths_n, yc1, height)):
        xs = np.concatenate([[0.0], np.cumsum(widths)])
        xs[-1] = length
        for i in range(n_side):
            rooms.append(Room(kinds[len(rooms)], float(xs[i]), y0, float(xs[i + 1]), y1, side))

    # ---- doors: one onto the corridor per room, some between neighbours, one exit
    corridor_doors: dict[str, list[tuple[float, float]]] = {"s": [], "n": []}
    for r in rooms:
        dw = float(rng.uniform(1.25, 1.45))
        o0 = float(rng.uniform(r.x0 + 0.8, r.x1 - 0.8 - dw))
        wall_y = yc0 if r.side == "s" else yc1
        r.doors.append(("x", wall_y, o0, o0 + dw))
        corridor_doors[r.side].append((o0, o0 + dw))
    partition_doors: dict[tuple[str, float], list[tuple[float, float]]] = {}
    for side in ("s", "n"):
        row = [r for r in rooms if r.side == side]
        for a, c in zip(row[:-1], row[1:]):
            if rng.random() < 0.35:
                dw = float(rng.uniform(1.25, 1.4))
                lo, hi = (a.y0 + 1.0, a.y1 - 2.2 - dw) if side == "s" else (a.y0 + 2.2, a.y1 - 1.0 - dw)
                o0 = float(rng.uniform(lo, hi))
                door = ("y", a.x1, o0, o0 + dw)
                a.doors.append(door)
                c.doors.append(door)
                partition_doors.setdefault((side, a.x1), []).append((o0, o0 + dw))
    exit_w = 1.6
    exit_open = ((yc0 + yc1) / 2 - exit_w / 2, (yc0 + yc1) / 2 + exit_w / 2)

    # ---- structure
    outer = b.material("plaster", (0.85, 0.78, 0.68, 1))
    inner = b.material("plaster", (1, 1, 1, 1))
    _wall(b, "x", 0.0, 0.0, length, [], outer)
    _wall(b, "x", height, 0.0, length, [], outer)
    _wall(b, "y", 0.0, 0.0, height, [], outer)
    _wall(b, "y", length, 0.0, height, [exit_open], outer)
    _wall(b, "x", yc0, 0.0, length, corridor_doors["s"], inner)
    _wall(b, "x", yc1, 0.0, length, corridor_doors["n"], inner)
    for side, y0, y1 in (("s", 0.0, yc0), ("n", yc1, height)):
        row = [r for r in rooms if r.side == side]
        for r in row[:-1]:
            tint = _pick_tint(rng)
            _wall(b, "y", r.x1, y0, y1, partition_doors.get((side, r.x1), []), b.material("plaster", tint))

    door_wood = b.material("wood", (0.85, 0.7, 0.5, 1))
    for r in rooms:
        for axis, const, o0, o1 in r.doors:
            if axis == "x":
                into = 1.0 if r.side == "n" else -1.0
                _door(b, axis, const, o0, o1, into, door_wood, r.kind)
            elif const == r.x1:      # a partition door: hang it once, into the western room
                _door(b, axis, const, o0, o1, -1.0, door_wood, r.kind)
    _door(b, "y", length, exit_open[0], exit_open[1], 1.0, door_wood, "exit")

    # ---- floors, ceiling, yard ground
    for r in rooms:
        tex = "tiles" if r.kind in ("kitchen", "dining room") else "planks"
        fl = b.instance("floor", r.kind)
        b.slab(fl, r.x0, r.y0, r.x1, r.y1, 0.0, 0.1, b.material(tex, _pick_tint(rng, floor=True), repeat=(0.5, 0.5)))
        b.region(r.kind, *r.interior)
    fl = b.instance("floor", "corridor")
    b.slab(fl, 0.0, yc0, length, yc1, 0.0, 0.1, b.material("tiles", (0.9, 0.9, 0.88, 1), repeat=(0.5, 0.5)))
    b.region("corridor", WALL_T / 2, yc0 + WALL_T / 2, length - WALL_T / 2, yc1 - WALL_T / 2)
    b.region("building", 0.0, 0.0, length, height)
    ceil = b.instance("ceiling", "building")
    b.slab(ceil, 0.0, 0.0, length, height, WALL_H + 0.05, 0.05, b.material("ceiling", repeat=(0.4, 0.4)))

    x0, y0, x1, y1 = -YARD, -YARD, length + YARD, height + YARD
    grass = b.instance("grass", "yard")
    b.slab(grass, x0, y0, x1, y1, -0.01, 0.1, b.material("grass", repeat=(0.5, 0.5)))
    pave = b.instance("pavement", "yard")
    b.slab(pave, length + WALL_T / 2, y0, length + 4.0, y1, 0.005, 0.05, b.material("paving", repeat=(0.4, 0.4)))
    for rect in ((x0, y0, x1, -WALL_T / 2), (x0, height + WALL_T / 2, x1, y1),
                 (x0, -WALL_T / 2, -WALL_T / 2, height + WALL_T / 2),
                 (length + WALL_T / 2, -WALL_T / 2, x1, height + WALL_T / 2)):
        b.region("outside", *rect)
    _fence(b, x0 + 0.3, y0 + 0.3, x1 - 0.3, y1 - 0.3)
    _yard_scenery(b, rng, length, height)

    # ---- furniture, room by room
    for r in rooms:
        _furnish(b, rng, r)
    corner = Placement(0.5, yc1 - WALL_T / 2 - 0.45, math.pi)
    fu.plant(b, corner, rng, "corridor", big=True)

    start_x = float(rng.uniform(1.8, max(2.0, 0.35 * length)))
    start = (start_x, (yc0 + yc1) / 2, 0.0)
    return {
        "bounds": (x0, y0, x1, y1),
        "area_m2": length * height,
        "start": start,
        "sky": False,
        "ambient": 0.42,
        "zfar": 60.0,
        "info": {"rooms": [r.kind for r in rooms], "building_m": (length, height), "corridor_w": cw},
    }


# ---------------------------------------------------------------- structure helpers

def _pick_tint(rng, floor: bool = False):
    if floor:
        opts = [(1, 1, 1, 1), (0.85, 0.75, 0.65, 1), (0.95, 0.9, 0.8, 1), (0.7, 0.6, 0.5, 1)]
    else:
        opts = [(1, 1, 1, 1), (0.95, 0.92, 0.85, 1), (0.85, 0.9, 0.95, 1), (0.92, 0.95, 0.88, 1)]
    return opts[int(rng.integers(len(opts)))]


def _wall(b: Builder, axis: str, const: float, a: float, c: float, openings, mat: str) -> int:
    """A wall along ``axis`` at ``const`` from ``a`` to ``c`` with door openings (o0, o1)."""
    inst = b.instance("wall")
    h = WALL_T / 2
    cuts = sorted(openings)
    edges = [a - h]
    for o0, o1 in cuts:
        edges += [o0, o1]
    edges.append(c + h)
    for s0, s1 in zip(edges[0::2], edges[1::2]):
        if s1 - s0 > 1e-3:
            _wall_box(b, inst, axis, const, s0, s1, 0.0, WALL_H, mat)
    for o0, o1 in cuts:
        _wall_box(b, inst, axis, const, o0, o1, DOOR_H, WALL_H, mat)
    return inst


def _wall_box(b, inst, axis, const, s0, s1, z0, z1, mat):
    half_len, mid = (s1 - s0) / 2, (s0 + s1) / 2
    if axis == "x":
        b.box(inst, (mid, const, (z0 + z1) / 2), (half_len, WALL_T / 2, (z1 - z0) / 2), mat)
    else:
        b.box(inst, (const, mid, (z0 + z1) / 2), (WALL_T / 2, half_len, (z1 - z0) / 2), mat)


def _door(b: Builder, axis: str, const: float, o0: float, o1: float, into: float, mat: str, label: str) -> int:
    """An open door: the leaf swung 90° to the ``into`` side, hinged at ``o0``; a frame head."""
    inst = b.instance("door", label)
    dw = o1 - o0
    off = const + into * (WALL_T / 2 + dw / 2)
    zc, hz = DOOR_H / 2 + 0.005, DOOR_H / 2 - 0.01
    if axis == "x":
        b.box(inst, (o0 + 0.025, off, zc), (0.02, dw / 2 - 0.01, hz), mat)
        b.box(inst, ((o0 + o1) / 2, const, DOOR_H + 0.03), (dw / 2, WALL_T / 2 + 0.01, 0.03), mat)
    else:
        b.box(inst, (off, o0 + 0.025, zc), (dw / 2 - 0.01, 0.02, hz), mat)
        b.box(inst, (const, (o0 + o1) / 2, DOOR_H + 0.03), (WALL_T / 2 + 0.01, dw / 2, 0.03), mat)
    return inst


def _fence(b: Builder, x0, y0, x1, y1) -> None:
    inst = b.instance("fence", "yard")
    m = b.material("slats", (0.7, 0.6, 0.5, 1), repeat=(0.8, 0.8))
    b.box(inst, ((x0 + x1) / 2, y0, 0.5), ((x1 - x0) / 2, 0.03, 0.5), m)
    b.box(inst, ((x0 + x1) / 2, y1, 0.5), ((x1 - x0) / 2, 0.03, 0.5), m)
    b.box(inst, (x0, (y0 + y1) / 2, 0.5), (0.03, (y1 - y0) / 2, 0.5), m)
    b.box(inst, (x1, (y0 + y1) / 2, 0.5), (0.03, (y1 - y0) / 2, 0.5), m)


def _yard_scenery(b: Builder, rng, length: float, height: float) -> None:
    """Trees and bushes in the yard, clear of the 4 m paved strip outside the exit."""
    spots = []
    for _ in range(max(4, int(length / 6))):
        x = float(rng.uniform(-YARD + 1.5, length - 1.0))
        y = float(rng.choice([-YARD / 2, height + YARD / 2])) + float(rng.uniform(-1.0, 1.0))
        spots.append((x, y))
    for i, (x, y) in enumerate(spots):
        if i % 3 == 2:
            fu.bush(b, x, y, rng, "yard")
        else:
            fu.tree(b, x, y, rng, "yard")
    bench_f = Placement(length + 5.0, height / 2 + 3.0, math.pi / 2)
    fu.bench(b, bench_f, rng, "yard")


# ---------------------------------------------------------------- furnishing

class RoomPlacer:
    """Places objects in a room so that it stays drivable and every object stays reachable."""

    def __init__(self, b: Builder, rng: np.random.Generator, room: Room) -> None:
        self.b, self.rng, self.room = b, rng, room
        self.ix0, self.iy0, self.ix1, self.iy1 = room.interior
        self.boxes: list[tuple[float, float, float, float]] = []
        self.placed: list[list[int]] = []
        self.entries: list[tuple[float, float]] = []
        for axis, const, o0, o1 in room.doors:
            mid = (o0 + o1) / 2
            if axis == "x":
                into = 1.0 if const < (self.iy0 + self.iy1) / 2 else -1.0
                y = const + into * (WALL_T / 2)
                self.boxes.append((o0 - 0.5, min(y, y + into * 2.0), o1 + 0.5, max(y, y + into * 2.0)))
                self.entries.append((mid, const + into * 0.8))
            else:
                into = 1.0 if const < (self.ix0 + self.ix1) / 2 else -1.0
                x = const + into * (WALL_T / 2)
                self.boxes.append((min(x, x + into * 2.0), o0 - 0.5, max(x, x + into * 2.0), o1 + 0.5))
                self.entries.append((const + into * 0.8, mid))
        res = 0.1
        self.spec = GridSpec((self.ix0, self.iy0), res, (int(math.ceil((self.iy1 - self.iy0) / res)),
                                                         int(math.ceil((self.ix1 - self.ix0) / res))))
        xs, ys = self.spec.centers()
        px, py = np.meshgrid(xs, ys)
        # cells closer to a wall than the robot's radius are blocked, except the door gaps
        self.blocked = ((px - self.ix0 < CHECK_RADIUS) | (self.ix1 - px < CHECK_RADIUS) |
                        (py - self.iy0 < CHECK_RADIUS) | (self.iy1 - py < CHECK_RADIUS))
        self.near: list[np.ndarray] = []

    # frames for an object of width w (along the wall) and depth d, its back on a wall
    def wall_frame(self, wall: str, along: float, w: float, d: float) -> tuple[Placement, tuple]:
        g = 0.03
        if wall == "s":
            f = Placement(along, self.iy0 + g + d / 2, 0.0)
            box = (along - w / 2, self.iy0 + g, along + w / 2, self.iy0 + g + d)
        elif wall == "n":
            f = Placement(along, self.iy1 - g - d / 2, math.pi)
            box = (along - w / 2, self.iy1 - g - d, along + w / 2, self.iy1 - g)
        elif wall == "w":
            f = Placement(self.ix0 + g + d / 2, along, -math.pi / 2)
            box = (self.ix0 + g, along - w / 2, self.ix0 + g + d, along + w / 2)
        else:
            f = Placement(self.ix1 - g - d / 2, along, math.pi / 2)
            box = (self.ix1 - g - d, along - w / 2, self.ix1 - g, along + w / 2)
        return f, box

    def free(self, box, margin: float = 0.08) -> bool:
        x0, y0, x1, y1 = box
        if x0 < self.ix0 - 1e-6 or y0 < self.iy0 - 1e-6 or x1 > self.ix1 + 1e-6 or y1 > self.iy1 + 1e-6:
            return False
        for a0, b0, a1, b1 in self.boxes:
            if x0 < a1 + margin and a0 < x1 + margin and y0 < b1 + margin and b0 < y1 + margin:
                return False
        return True

    def on_wall(self, w: float, d: float, make: Callable[[Placement], list[int] | int], wall: str | None = None,
                along: float | None = None, tries: int = 25) -> Placement | None:
        for t in range(tries):
            wl = wall or "snwe"[int(self.rng.integers(4))]
            lo, hi = (self.ix0, self.ix1) if wl in "sn" else (self.iy0, self.iy1)
            if along is not None and t < 3:
                pos = along + (t - 1) * 0.4
            else:
                if hi - lo < w + 0.1:
                    continue
                pos = float(self.rng.uniform(lo + w / 2 + 0.05, hi - w / 2 - 0.05))
            f, box = self.wall_frame(wl, pos, w, d)
            if self.free(box) and self._commit(f, box, make):
                return f
        return None

    def at(self, f: Placement, w: float, d: float, make) -> bool:
        """Place at a given frame (footprint w × d, yaw a multiple of 90°)."""
        c, s = abs(math.cos(f.yaw)), abs(math.sin(f.yaw))
        ex, ey = (w * c + d * s) / 2, (w * s + d * c) / 2
        box = (f.x - ex, f.y - ey, f.x + ex, f.y + ey)
        return self.free(box) and self._commit(f, box, make)

    def in_middle(self, w: float, d: float, make, tries: int = 25) -> Placement | None:
        for _ in range(tries):
            cx = float(self.rng.uniform(self.ix0 + 1.4 + w / 2, self.ix1 - 1.4 - w / 2)) if self.ix1 - self.ix0 > w + 2.8 else None
            cy = float(self.rng.uniform(self.iy0 + 1.4 + d / 2, self.iy1 - 1.4 - d / 2)) if self.iy1 - self.iy0 > d + 2.8 else None
            if cx is None or cy is None:
                return None
            f = Placement(cx, cy, 0.0)
            if self.at(f, w, d, make):
                return f
        return None

    def _commit(self, f: Placement, box, make) -> bool:
        mark = self.b.mark()
        ids = make(f)
        ids = ids if isinstance(ids, list) else [ids]
        blocked = self.blocked | self._shapes(ids, True).rasterize(self.spec, grow=CHECK_RADIUS)
        near = [self._shapes([i], False).rasterize(self.spec, grow=REACH) for i in ids]
        if self._navigable(blocked, self.near + near):
            self.boxes.append(box)
            self.placed.append(ids)
            self.blocked, self.near = blocked, self.near + near
            return True
        self.b.rollback(mark)
        return False

    def _shapes(self, inst_ids, solid_only: bool) -> Shapes:
        items = []
        for i in inst_ids:
            for gi in self.b.instances[i].geoms:
                g = self.b.geoms[gi]
                if solid_only and (g.kind != "solid" or g.z_range()[0] > 1.0):
                    continue
                items.append((gi, g.footprint()))
        return Shapes.of(items)

    def _navigable(self, blocked: np.ndarray, near: list[np.ndarray]) -> bool:
        """All doors in one free component, and every object within reach of it."""
        lab, _ = ndimage.label(~blocked)
        comps = set()
        for ex, ey in self.entries:
            r, c = self.spec.cell_of(ex, ey)
            r, c = min(max(r, 0), self.spec.shape[0] - 1), min(max(c, 0), self.spec.shape[1] - 1)
            if lab[r, c] == 0:
                return False
            comps.add(lab[r, c])
        if len(comps) != 1:
            return False
        reach = lab == comps.pop()
        return all((m & reach).any() for m in near)


def _opposite(wall: str) -> str:
    return {"s": "n", "n": "s", "w": "e", "e": "w"}[wall]


def _wall_of(f: Placement) -> str:
    k = int(round(f.yaw / (math.pi / 2))) % 4
    return {0: "s", 2: "n", 3: "w", 1: "e"}[k]


def _furnish(b: Builder, rng: np.random.Generator, room: Room) -> None:
    p = RoomPlacer(b, rng, room)
    k = room.kind
    lbl = k

    def dining(n_chairs: int, w: float, d: float) -> None:
        def make(f: Placement) -> list[int]:
            ids = [fu.table(b, f, rng, w, d, label=lbl)]
            chair_mat = b.material("wood", fu.WOODS[int(rng.integers(len(fu.WOODS)))] + (1,))
            per_side = n_chairs // 2
            for side in (-1, 1):
                for j in range(per_side):
                    lx = -w / 2 + w * (j + 0.5) / per_side
                    cf = Placement(*f.at(lx, side * (d / 2 + 0.3)), f.yaw + (math.pi if side < 0 else 0.0))
                    ids.append(fu.chair(b, cf, rng, lbl, chair_mat))
            return ids
        p.in_middle(w + 0.2, d + 1.3, make)

    def desk() -> None:
        def make(f: Placement) -> list[int]:
            ids = [fu.table(b, Placement(*f.at(0, -0.25), f.yaw), rng, 1.4, 0.7, label=lbl)]
            ids.append(fu.chair(b, Placement(*f.at(0, 0.45), f.yaw + math.pi), rng, lbl))
            return ids
        p.on_wall(1.4, 1.3, make)

    def sitting_group() -> None:
        """A low table on a rug between two armchairs, out in the room."""
        def make(f: Placement) -> list[int]:
            ids = [fu.table(b, f, rng, 0.9, 0.9, 0.45, lbl), fu.rug(b, f, rng, 3.0, 2.0, lbl)]
            for side in (-1, 1):
                cf = Placement(*f.at(side * 1.05, 0.0), f.yaw + side * math.pi / 2)
                ids += fu.couch(b, cf, rng, 0.95, 0.9, lbl, cls="chair", n_cushions=1)
            return ids
        p.in_middle(3.1, 1.0, make)

    def desk_pair() -> None:
        """Two desks face to face with their chairs, out in the room."""
        def make(f: Placement) -> list[int]:
            ids = []
            for side in (-1, 1):
                df = Placement(*f.at(0.0, side * 0.36), f.yaw + (math.pi if side > 0 else 0.0))
                ids.append(fu.table(b, df, rng, 1.4, 0.7, label=lbl))
                ids.append(fu.chair(b, Placement(*df.at(0.0, -0.62), df.yaw), rng, lbl))
            return ids
        p.in_middle(1.5, 2.7, make)

    if k in ("living room", "lounge"):
        for n in range(1 if k == "living room" else 2):
            cf = p.on_wall(2.1, 0.9, lambda f: fu.couch(b, f, rng, 2.1, 0.9, lbl))
            if cf is not None and n == 0:
                tf = Placement(*cf.at(0, 0.45 + 0.55 + 0.3), cf.yaw)
                p.at(tf, 1.1, 0.6, lambda f: [fu.table(b, f, rng, 1.1, 0.6, 0.45, lbl), fu.rug(b, f, rng, 2.2, 1.5, lbl)])
                p.on_wall(1.45, 0.45, lambda f: fu.tv_on_stand(b, f, rng, lbl), wall=_opposite(_wall_of(cf)),
                          along=cf.x if _wall_of(cf) in "sn" else cf.y)
        p.on_wall(0.95, 0.9, lambda f: fu.couch(b, f, rng, 0.95, 0.9, lbl, cls="chair", n_cushions=1))
        p.on_wall(1.0, 0.36, lambda f: fu.shelf(b, f, rng, label=lbl))
        p.on_wall(0.4, 0.4, lambda f: fu.lamp(b, f, rng, lbl))
        for _ in range(2):
            p.on_wall(0.7, 0.7, lambda f: fu.plant(b, f, rng, lbl))
        sitting_group()
    elif k == "bedroom":
        wide = bool(rng.random() < 0.6)
        bw = 1.6 if wide else 1.0
        bf = p.on_wall(bw, 2.1, lambda f: fu.bed(b, f, rng, bw, 2.1, lbl))
        if bf is not None:
            for side in (-1, 1):
                nf = Placement(*bf.at(side * (bw / 2 + 0.35), -2.1 / 2 + 0.25), bf.yaw)
                if p.at(nf, 0.45, 0.45, lambda f: fu.table(b, f, rng, 0.45, 0.45, 0.55, lbl)):
                    break
        p.on_wall(1.0, 0.36, lambda f: fu.shelf(b, f, rng, label=lbl))
        desk()
        p.on_wall(0.7, 0.7, lambda f: fu.plant(b, f, rng, lbl))
        p.on_wall(0.95, 0.9, lambda f: fu.couch(b, f, rng, 0.95, 0.9, lbl, cls="chair", n_cushions=1))
    elif k == "kitchen":
        p.on_wall(0.8, 0.7, lambda f: fu.refrigerator(b, f, rng, lbl))
        cw = float(rng.uniform(2.0, 3.0))
        p.on_wall(cw, 0.62, lambda f: fu.counter(b, f, rng, cw, lbl))
        dining(4, 1.4, 0.8)
        p.on_wall(0.7, 0.7, lambda f: fu.plant(b, f, rng, lbl))
        p.on_wall(1.0, 0.36, lambda f: fu.shelf(b, f, rng, label=lbl))
    elif k == "office":
        desk()
        desk()
        desk_pair()
        p.on_wall(1.0, 0.36, lambda f: fu.shelf(b, f, rng, label=lbl))
        p.on_wall(1.0, 0.36, lambda f: fu.shelf(b, f, rng, label=lbl))
        p.on_wall(0.7, 0.7, lambda f: fu.plant(b, f, rng, lbl))
        if rng.random() < 0.5:
            p.on_wall(1.8, 0.9, lambda f: fu.couch(b, f, rng, 1.8, 0.9, lbl, n_cushions=2))
        p.on_wall(1.45, 0.45, lambda f: fu.tv_on_stand(b, f, rng, lbl))
    elif k == "dining room":
        dining(6, 2.2, 1.0)
        p.on_wall(1.0, 0.36, lambda f: fu.shelf(b, f, rng, label=lbl))
        p.on_wall(1.0, 0.36, lambda f: fu.shelf(b, f, rng, label=lbl))
        for _ in range(2):
            p.on_wall(0.7, 0.7, lambda f: fu.plant(b, f, rng, lbl))
        p.on_wall(0.8, 0.7, lambda f: fu.refrigerator(b, f, rng, lbl))
    else:
        raise ValueError(f"no furnishing recipe for room kind {k!r}")
    # clutter: a few more ordinary things along the walls
    extras = (
        lambda: p.on_wall(0.7, 0.7, lambda f: fu.plant(b, f, rng, lbl)),
        lambda: p.on_wall(1.0, 0.36, lambda f: fu.shelf(b, f, rng, float(rng.uniform(0.8, 1.4)), label=lbl)),
        lambda: p.on_wall(0.5, 0.5, lambda f: fu.chair(b, f, rng, lbl)),
        lambda: p.on_wall(0.4, 0.4, lambda f: fu.lamp(b, f, rng, lbl)),
        lambda: p.on_wall(0.95, 0.9, lambda f: fu.couch(b, f, rng, 0.95, 0.9, lbl, cls="chair", n_cushions=1)),
        lambda: p.on_wall(0.6, 0.6, lambda f: fu.table(b, f, rng, 0.6, 0.6, 0.55, lbl)),
    )
    for _ in range(int(rng.integers(4, 8))):
        extras[int(rng.integers(len(extras)))]()
