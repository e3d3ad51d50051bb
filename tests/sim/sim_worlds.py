"""Hand-built worlds for exact tests (a walled yard, a wall with a door, a closed box)."""
from __future__ import annotations

from operators.sim.builder import Builder
from operators.sim.world import World, from_builder


def yard(width: float = 20.0, height: float = 10.0, wall_x: float | None = None, door: tuple[float, float] | None = None,
         boxes: tuple[tuple[str, float, float, float], ...] = (), start=(2.0, 5.0, 0.0)) -> World:
    """A floor of ``width`` × ``height`` with a wall at ``wall_x`` (opening ``door`` = (y0, y1))
    and square objects ``(class, x, y, half_size)``."""
    b = Builder(texture_seed=0)
    floor = b.instance("floor")
    b.slab(floor, 0, 0, width, height, 0.0, 0.1, b.material("tiles"))
    if wall_x is not None:
        wall = b.instance("wall")
        m = b.material("plaster")
        cuts = [(0.0, height)] if door is None else [(0.0, door[0]), (door[1], height)]
        for y0, y1 in cuts:
            if y1 > y0:
                b.box(wall, (wall_x, (y0 + y1) / 2, 1.4), (0.1, (y1 - y0) / 2, 1.4), m)
    for cls, x, y, h in boxes:
        inst = b.instance(cls)
        b.box(inst, (x, y, 0.3), (h, h, 0.3), b.material("fabric"))
    layout = {"bounds": (0.0, 0.0, width, height), "start": start, "sky": False}
    return from_builder(b, "indoor", 0, 1.0, layout, resolution=0.05)
