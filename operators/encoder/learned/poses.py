"""Camera poses for the learned encoder's *training* frames (evaluation keeps
``dataset.PoseSampler``, so held-out numbers stay comparable between training runs).

Why a second sampler: ``PoseSampler`` draws free poses anywhere in the world's bounds, and the
indoor worlds' bounds include the yard around the building, so a large share of "indoor"
training frames showed grass and facades while cushions covered 0.2 % of the cells. This one

- puts indoor base poses inside the building's rooms and corridor (the world's named regions,
  from ``operators/sim/indoor.py``) for ``inside`` of the free draws, the rest anywhere, so
  the yard the evaluation also sees stays in the data;
- aims ``near_object`` of the views at an object (indoors, one inside the building for
  ``inside`` of them; only from where no wall or furniture stands in the line), half of those at a class drawn uniformly
  among the object classes of the world (small ones — cushions, lamps, plants… — weighted up
  by ``small_weight`` and seen from closer), half at a uniformly drawn instance as before;
- pitches an aimed view towards the object's middle height, within the robot's 0–20° range;
- takes ``close`` of the views close up, 0.35–1.3 m from what fills them — half an object
  (as drawn above), half the nearest wall or furniture straight ahead of a free point. That is
  the range the judge decides in (1.2 m): the first caches held almost no such views, and the
  judge's false "yes" for "find a chair" came from walls next to the robot at the start.

Outdoor worlds have no "inside", so only the aiming changes there.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

# Indoor regions that are not rooms (see operators/sim/indoor.py: "building" spans the whole
# footprint including walls, "outside" is the yard).
NOT_ROOMS = ("building", "outside")
# Structure and ground: never aimed at (they fill most frames anyway).
STRUCTURE = ("unknown", "sky", "floor", "wall", "ceiling", "road", "pavement", "grass", "parking lot",
             "river", "building", "rug")
# Small or thin things, seen from closer and drawn more often.
SMALL = ("cushion", "lamp", "plant", "tv", "chair", "lamp post", "traffic cone", "bench", "barrier")


@dataclass
class TrainPoseSampler:
    world: object
    rng: np.random.Generator
    robot_radius: float = 0.3
    near_object: float = 0.7
    inside: float = 0.8
    small_weight: float = 3.0
    close: float = 0.0
    _rooms: list = field(default_factory=list, init=False)
    _pools: dict = field(default_factory=dict, init=False)

    def __post_init__(self) -> None:
        w = self.world
        building = None
        if w.kind == "indoor":
            self._rooms = [r for name, rects in w.regions.items() if name not in NOT_ROOMS for r in rects]
            building = w.regions.get("building", [None])[0]
        insts = [(i, self._centre(i)) for i in w.instances[1:] if i.geoms and i.cls not in STRUCTURE]
        # two pools of targets: everything, and (indoor) what stands inside the building
        self._pools = {"all": self._pool([i for i, _ in insts])}
        if building is not None:
            bx0, by0, bx1, by1 = building
            self._pools["inside"] = self._pool([i for i, (x, y, _z) in insts if bx0 <= x <= bx1 and by0 <= y <= by1])

    def _pool(self, insts: list) -> dict:
        by_class: dict = {}
        for inst in insts:
            by_class.setdefault(inst.cls, []).append(inst)
        classes = sorted(by_class)
        wts = np.array([self.small_weight if c in SMALL else 1.0 for c in classes])
        return {"by_class": by_class, "classes": classes, "p": wts / wts.sum() if len(wts) else wts, "all": insts}

    @property
    def _all(self) -> list:
        return self._pools["all"]["all"]

    def _target(self):
        """An instance to look at (indoors, one inside the building for ``inside`` of the draws):
        class-balanced half the time, uniform over instances otherwise."""
        rng = self.rng
        pool = self._pools["all"]
        if "inside" in self._pools and self._pools["inside"]["all"] and rng.random() < self.inside:
            pool = self._pools["inside"]
        if rng.random() < 0.5:
            c = pool["classes"][int(rng.choice(len(pool["classes"]), p=pool["p"]))]
            insts = pool["by_class"][c]
            return insts[int(rng.integers(len(insts)))]
        return pool["all"][int(rng.integers(len(pool["all"])))]

    def _centre(self, inst) -> tuple[float, float, float]:
        p = np.mean([self.world.geoms[k].pos for k in inst.geoms], axis=0)
        return float(p[0]), float(p[1]), float(p[2])

    def _clear_line(self, x: float, y: float, cx: float, cy: float, d: float) -> bool:
        """No blocked occupancy cell (walls, furniture below 1 m) on the way to the target, up to
        0.7 m short of its centre (the target's own footprint, a couch under its cushions)."""
        w = self.world
        for s in np.arange(0.3, d - 0.7, w.grid.resolution):
            r, c = w.grid.cell_of(x + (cx - x) * s / d, y + (cy - y) * s / d)
            if not w.grid.inside(r, c) or w.occupancy[r, c]:
                return False
        return True

    def _free_point(self) -> tuple[float, float]:
        rng = self.rng
        if self._rooms and rng.random() < self.inside:
            areas = np.array([(r[2] - r[0]) * (r[3] - r[1]) for r in self._rooms])
            x0, y0, x1, y1 = self._rooms[int(rng.choice(len(self._rooms), p=areas / areas.sum()))]
        else:
            x0, y0, x1, y1 = self.world.bounds
        return float(rng.uniform(x0, x1)), float(rng.uniform(y0, y1))

    def base(self) -> tuple[float, float, float, float | None]:
        """(x, y, heading, height of the aimed-at point or None)."""
        w, rng = self.world, self.rng
        x0, y0, x1, y1 = w.bounds
        for _ in range(400):
            aim = None
            if self.close > 0 and rng.random() < self.close:    # (no draw at 0: the cached runs' poses stay)
                got = self._close_base()
                if got is None:
                    continue
                x, y, th, aim = got
            elif self._all and rng.random() < self.near_object:
                inst = self._target()
                cx, cy, cz = self._centre(inst)
                a = rng.uniform(0, 2 * math.pi)
                d = rng.uniform(0.8, 2.5) if inst.cls in SMALL else rng.uniform(1.0, 4.0)
                x, y = cx + d * math.cos(a), cy + d * math.sin(a)
                if not self._clear_line(x, y, cx, cy, d):
                    continue
                th = math.atan2(cy - y, cx - x) + rng.normal(0, 0.3)
                aim = (cz, d)
            else:
                x, y = self._free_point()
                th = rng.uniform(-math.pi, math.pi)
            if x0 < x < x1 and y0 < y < y1 and w.free(x, y, self.robot_radius):
                return float(x), float(y), float(th), aim
        sx, sy, sth = (float(v) for v in w.start)
        return sx, sy, sth, None

    def _close_base(self) -> tuple[float, float, float, tuple[float, float] | None] | None:
        """A base 0.35–1.3 m from an object facing it, or facing the first blocked cell (wall,
        furniture) straight ahead of a free point; None when the draw does not fit."""
        rng = self.rng
        if self._all and rng.random() < 0.5:
            cx, cy, cz = self._centre(self._target())
            a, d = rng.uniform(0, 2 * math.pi), rng.uniform(0.45, 1.3)
            x, y = cx + d * math.cos(a), cy + d * math.sin(a)
            return x, y, math.atan2(cy - y, cx - x) + rng.normal(0, 0.25), (cz, d)
        x, y = self._free_point()
        th = rng.uniform(-math.pi, math.pi)
        hit = self._blocked_ahead(x, y, th, 1.3)
        return (x, y, th, None) if hit is not None and hit >= 0.35 else None

    def _blocked_ahead(self, x: float, y: float, th: float, reach: float) -> float | None:
        """Distance to the first blocked occupancy cell along the heading, up to ``reach``."""
        w = self.world
        for s in np.arange(0.0, reach, w.grid.resolution / 2):
            r, c = w.grid.cell_of(x + s * math.cos(th), y + s * math.sin(th))
            if not w.grid.inside(r, c) or w.occupancy[r, c]:
                return float(s)
        return None

    def camera(self) -> tuple[np.ndarray, np.ndarray]:
        from operators.sim.offline import camera_pose
        x, y, th, aim = self.base()
        h = float(self.rng.uniform(0.6, 1.0))
        if aim is None:
            pitch = self.rng.uniform(0.0, 20.0)
        else:
            cz, d = aim
            pitch = math.degrees(math.atan2(h - cz, d)) + self.rng.normal(0.0, 4.0)
        return camera_pose(x, y, th, h, math.radians(float(np.clip(pitch, 0.0, 20.0))), 0.15)
