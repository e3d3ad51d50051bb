"""World generation: ``generate(kind, seed, scale)`` -> :class:`World`, deterministic from the seed.

A World is everything about one generated environment that does not move: the MJCF text and
its in-memory texture assets, the per-geom class and instance tables, the named regions, the
2-D occupancy grid and exact obstacle footprints, and a free start pose. The same
``(kind, seed, scale)`` always gives byte-identical XML and identical tables.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from . import indoor, outdoor, worldcache
from .builder import Builder, Geom, Instance
from .classes import CLASS_ID, CLASSES
from .footprint import CollisionIndex, GridSpec, Shapes

KINDS = ("indoor", "outdoor")
BODY_HEIGHT = 1.0         # geoms reaching below this (and above the ground) block the robot
GROUND_CLEARANCE = 0.05


@dataclass
class World:
    kind: str
    seed: int
    scale: float
    xml: str
    assets: dict[str, bytes]
    geoms: list[Geom]
    instances: list[Instance]
    regions: dict[str, list[tuple[float, float, float, float]]]
    bounds: tuple[float, float, float, float]
    area_m2: float
    start: tuple[float, float, float]
    grid: GridSpec
    occupancy: np.ndarray               # rows × cols bool, True = blocked (for the body height)
    info: dict = field(default_factory=dict)
    classes: tuple[str, ...] = CLASSES

    # ---- tables
    @cached_property
    def geom_class(self) -> np.ndarray:
        """MuJoCo geom id -> class id (int32)."""
        return np.array([g.cls for g in self.geoms], np.int32)

    @cached_property
    def geom_instance(self) -> np.ndarray:
        """MuJoCo geom id -> instance id (int32); 0 is "no instance"."""
        return np.array([g.inst for g in self.geoms], np.int32)

    @cached_property
    def instance_class(self) -> np.ndarray:
        """Instance id -> class id (int32)."""
        return np.array([CLASS_ID[i.cls] for i in self.instances], np.int32)

    @property
    def n_geoms(self) -> int:
        return len(self.geoms)

    def instances_of(self, cls: str) -> list[Instance]:
        return [i for i in self.instances if i.cls == cls]

    # ---- 2-D geometry
    def shapes_of(self, geom_ids) -> Shapes:
        return Shapes.of([(int(g), self.geoms[int(g)].footprint()) for g in geom_ids])

    @cached_property
    def solid_ids(self) -> np.ndarray:
        ids = []
        for i, g in enumerate(self.geoms):
            z0, z1 = g.z_range()
            if g.kind == "solid" and z0 < BODY_HEIGHT and z1 > GROUND_CLEARANCE:
                ids.append(i)
        return np.array(ids, np.int64)

    @cached_property
    def solids(self) -> CollisionIndex:
        return CollisionIndex(self.shapes_of(self.solid_ids))

    @cached_property
    def _water(self) -> CollisionIndex:
        return CollisionIndex(self.shapes_of([i for i, g in enumerate(self.geoms) if g.kind == "water"]))

    @cached_property
    def _decks(self) -> CollisionIndex:
        return CollisionIndex(self.shapes_of([i for i, g in enumerate(self.geoms) if g.kind == "deck"]))

    def collision(self, x: float, y: float, radius: float) -> int:
        """Geom id the robot (a disc of ``radius`` at x, y) collides with, or -1.

        Solid geoms count where they overlap the disc; water counts where the centre is over
        it and no deck covers the centre; leaving the world's bounds hits the boundary.
        """
        g = self.solids.hit(x, y, radius)
        if g >= 0:
            return g
        w = self._water.contains(x, y)
        if w >= 0 and self._decks.contains(x, y) < 0:
            return w
        x0, y0, x1, y1 = self.bounds
        if not (x0 + radius <= x <= x1 - radius and y0 + radius <= y <= y1 - radius):
            return len(self.geoms)  # the edge of the world: no geom, but still a collision
        return -1

    def collision_class(self, geom_id: int) -> str:
        if 0 <= geom_id < len(self.geoms):
            return CLASSES[self.geoms[geom_id].cls]
        return "boundary" if geom_id >= 0 else ""

    def free(self, x: float, y: float, radius: float) -> bool:
        return self.collision(x, y, radius) < 0

    # ---- MuJoCo
    def model(self):
        """A fresh ``mujoco.MjModel`` of this world (the XML compiled with its texture assets)."""
        import mujoco

        return mujoco.MjModel.from_xml_string(self.xml, self.assets)

    def summary(self) -> dict:
        return {"kind": self.kind, "seed": self.seed, "scale": self.scale, "geoms": self.n_geoms,
                "instances": len(self.instances) - 1, "area_m2": round(self.area_m2, 1),
                "bounds": [round(v, 2) for v in self.bounds], **self.info}


def generate(kind: str, seed: int, scale: float = 1.0, resolution: float | None = None) -> World:
    """Build the ``kind`` ("indoor" | "outdoor") world for ``seed``; ``scale`` < 1 makes it smaller.

    ``resolution`` is the occupancy-grid cell size (default 0.1 m indoor, 0.2 m outdoor).
    Read back from :mod:`.worldcache` when this generator made it before.
    """
    if kind not in KINDS:
        raise ValueError(f"world kind must be one of {KINDS}, got {kind!r}")
    if not (0.1 <= scale <= 2.0):
        raise ValueError(f"scale must be in [0.1, 2], got {scale}")

    def build() -> World:
        rng = np.random.default_rng([int(seed), KINDS.index(kind)])
        b = Builder(texture_seed=int(seed))
        layout = (indoor if kind == "indoor" else outdoor).build(b, rng, float(scale))
        return from_builder(b, kind, int(seed), float(scale), layout, resolution)

    return worldcache.load_or_build(kind, int(seed), float(scale), resolution, build)


def from_builder(b: Builder, kind: str, seed: int, scale: float, layout: dict,
                 resolution: float | None = None) -> World:
    """Finish a World from a filled Builder and its layout facts (bounds, start, area_m2, sky,
    ambient, zfar, info). ``generate`` uses it; tests use it to make hand-built worlds."""
    x0, y0, x1, y1 = layout["bounds"]
    extent = max(x1 - x0, y1 - y0) / 2
    xml, assets = b.to_mjcf(name=f"{kind}-{seed}", sky=layout.get("sky", kind == "outdoor"), extent=extent,
                            zfar_m=layout.get("zfar", 60.0), ambient=layout.get("ambient", 0.4))
    res = resolution or (0.1 if kind == "indoor" else 0.2)
    spec = GridSpec((x0, y0), res, (int(math.ceil((y1 - y0) / res)), int(math.ceil((x1 - x0) / res))))
    world = World(kind=kind, seed=int(seed), scale=float(scale), xml=xml, assets=assets, geoms=list(b.geoms),
                  instances=list(b.instances), regions=dict(b.regions), bounds=(x0, y0, x1, y1),
                  area_m2=float(layout.get("area_m2", (x1 - x0) * (y1 - y0))),
                  start=tuple(float(v) for v in layout["start"]),
                  grid=spec, occupancy=np.zeros(spec.shape, bool), info=dict(layout.get("info", {})))
    world.occupancy = occupancy_grid(world, spec)
    return world


def occupancy_grid(world: World, spec: GridSpec) -> np.ndarray:
    """Cells (by centre) a point robot cannot stand on: solids, uncovered water, outside bounds."""
    water = world.shapes_of([i for i, g in enumerate(world.geoms) if g.kind == "water"]).rasterize(spec)
    decks = world.shapes_of([i for i, g in enumerate(world.geoms) if g.kind == "deck"]).rasterize(spec)
    occ = water & ~decks
    world.shapes_of(world.solid_ids).rasterize(spec, out=occ)
    occ[0, :] = occ[-1, :] = True
    occ[:, 0] = occ[:, -1] = True
    return occ
