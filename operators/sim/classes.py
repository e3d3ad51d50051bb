"""The fixed class vocabulary of the simulated worlds.

One list for both worlds, in a fixed order, so a class id means the same thing in every frame
of every run (``RGBD.classes`` carries this list). Id 0 is reserved and never rendered; the
background (nothing hit within the far plane) is ``sky``.
"""
from __future__ import annotations

CLASSES: tuple[str, ...] = (
    "unknown",
    "sky",
    # indoor structure
    "floor", "wall", "ceiling", "door",
    # indoor furniture
    "couch", "chair", "table", "plant", "tv", "refrigerator", "cushion", "bed", "shelf",
    "counter", "rug", "lamp",
    # outdoor ground
    "road", "pavement", "grass", "parking lot", "river",
    # outdoor things
    "pier", "pier entrance", "boardwalk", "building", "entrance", "tree", "bush", "bench",
    "car", "minivan", "traffic cone", "barrier", "fence", "lamp post",
)

CLASS_ID: dict[str, int] = {name: i for i, name in enumerate(CLASSES)}

# Short descriptions, for text-embedding backends that map a label to language (the sim-labels
# encoder embeds these, not the bare names, so "couch" and "sofa" prompts both land nearby).
DESCRIPTIONS: dict[str, str] = {
    "unknown": "nothing",
    "sky": "the sky",
    "floor": "the floor of a room",
    "wall": "a wall of a room",
    "ceiling": "the ceiling of a room",
    "door": "a door in a doorway",
    "couch": "a couch, a sofa",
    "chair": "a chair",
    "table": "a table",
    "plant": "a potted plant",
    "tv": "a television, a tv screen",
    "refrigerator": "a refrigerator, a fridge",
    "cushion": "a cushion, a pillow",
    "bed": "a bed",
    "shelf": "a shelf, a bookshelf, a cabinet",
    "counter": "a kitchen counter",
    "rug": "a rug on the floor",
    "lamp": "a floor lamp",
    "road": "a road, asphalt street",
    "pavement": "a pavement, a sidewalk, a paved path",
    "grass": "grass, a lawn in a park",
    "parking lot": "a parking lot",
    "river": "a river, water",
    "pier": "a pier over the water",
    "pier entrance": "the entrance of a pier",
    "boardwalk": "a wooden boardwalk",
    "building": "a building",
    "entrance": "the entrance of a building",
    "tree": "a tree",
    "bush": "a bush, a shrub",
    "bench": "a bench",
    "car": "a car",
    "minivan": "a white minivan",
    "traffic cone": "a traffic cone, a road blockage",
    "barrier": "a road barrier, a road blockage",
    "fence": "a fence",
    "lamp post": "a street lamp post",
}


def class_id(name: str) -> int:
    """Id of a class name; raises ``KeyError`` with the known names on a typo."""
    try:
        return CLASS_ID[name]
    except KeyError:
        raise KeyError(f"unknown class {name!r}; known: {', '.join(CLASSES[1:])}") from None
