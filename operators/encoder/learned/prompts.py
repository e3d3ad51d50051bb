"""The words the learned encoder is trained on, and the prompts kept out of its training.

Training prompts of a class: its name, its descriptions (``vocabulary.CLASS_DESCRIPTIONS``, the
same ones ``sim-labels`` embeds) and the first ``N_EXTRA`` of its further phrases. Held out:
the remaining further phrases, and ``UNSEEN`` — prompts written for evaluation only, none of
them in any list the encoder or its PCA basis was fitted on (a test checks that).
"""
from __future__ import annotations

from .. import vocabulary

N_EXTRA = 3

UNSEEN: dict[str, tuple[str, ...]] = {
    "floor": ("the ground we walk on indoors", "laminate flooring"),
    "wall": ("a plastered partition", "the side of the room"),
    "ceiling": ("the overhead surface of a room", "a suspended ceiling"),
    "door": ("a wooden door", "a hinged door between rooms"),
    "couch": ("a settee to lounge on", "a living-room sofa"),
    "chair": ("a seat for one person", "a chair with a backrest"),
    "table": ("a tabletop", "a wooden dinner table"),
    "plant": ("a leafy houseplant", "a plant in a flowerpot"),
    "tv": ("a flat television", "a tv set"),
    "refrigerator": ("a fridge for groceries", "a big kitchen fridge"),
    "cushion": ("a sofa pillow", "a plump cushion"),
    "bed": ("a bed to sleep in", "a mattress with sheets"),
    "shelf": ("a bookcase with shelves", "storage shelving"),
    "counter": ("a kitchen work surface", "a counter top"),
    "rug": ("a floor rug", "a woven mat on the floor"),
    "lamp": ("a standing light", "a lamp with a shade"),
    "sky": ("the heavens above", "open sky"),
    "road": ("an asphalt road", "a street for vehicles"),
    "pavement": ("a paved walkway", "the sidewalk"),
    "grass": ("a grass lawn", "green grass"),
    "tree": ("a big tree", "a leafy tree"),
    "bush": ("a shrub", "a small bush"),
    "bench": ("a seat in the park", "an outdoor bench"),
    "car": ("an automobile", "a parked automobile"),
    "minivan": ("a white minibus", "a white people carrier"),
    "parking lot": ("a car parking area", "a lot for parking cars"),
    "river": ("flowing water", "a river bank with water"),
    "pier": ("a wooden pier", "a jetty over water"),
    "pier entrance": ("the start of the pier", "the way onto the jetty"),
    "boardwalk": ("a plank walkway", "a wooden walkway"),
    "building": ("a big building", "the wall of a building outside"),
    "entrance": ("a building's entrance", "the doors into the building"),
    "traffic cone": ("an orange road cone", "a safety cone"),
    "barrier": ("a roadblock", "a barricade across the road"),
    "fence": ("a garden fence", "a fence of wooden slats"),
    "lamp post": ("a streetlamp", "a street light pole"),
}


def training_prompts(cls: str) -> tuple[str, ...]:
    """Prompts of one class used in training (name first)."""
    extra = vocabulary._MORE_PHRASES.get(cls, ())[:N_EXTRA]
    out = (cls, *vocabulary.CLASS_DESCRIPTIONS[cls], *extra)
    return tuple(dict.fromkeys(out))


def held_out_prompts(cls: str) -> tuple[str, ...]:
    """Prompts of one class never used in training: further phrases past ``N_EXTRA``, then UNSEEN."""
    rest = vocabulary._MORE_PHRASES.get(cls, ())[N_EXTRA:]
    used = set(training_prompts(cls))
    return tuple(p for p in dict.fromkeys((*rest, *UNSEEN.get(cls, ()))) if p not in used)


def prompt_table(classes: tuple[str, ...], which: str = "train") -> tuple[list[str], list[int]]:
    """All prompts of ``classes`` and the class index of each (``which``: train | held_out | unseen)."""
    texts: list[str] = []
    owner: list[int] = []
    for i, c in enumerate(classes):
        ps = (training_prompts(c) if which == "train" else held_out_prompts(c) if which == "held_out"
              else UNSEEN.get(c, ()))
        texts.extend(ps)
        owner.extend([i] * len(ps))
    return texts, owner
