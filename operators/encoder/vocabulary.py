"""Words for the ``sim-labels`` backend: what each simulator class looks like in language, and
a vocabulary of object/scene descriptions to fit its PCA basis on.

Each class gets a few short descriptions (appearance and use, as a person would describe the
thing); its embedding is the normalised mean of theirs — the same trick as CLIP prompt
ensembling, which makes a class less sensitive to the wording of any one phrase.
"""
from __future__ import annotations

import re

# The canonical negatives of LERF: generic words every task should beat.
NEGATIVES: tuple[str, ...] = ("object", "things", "stuff", "texture")

CLASS_DESCRIPTIONS: dict[str, tuple[str, ...]] = {
    # ---- indoor
    "floor": ("the floor", "a wooden floor underfoot", "the floor of a room"),
    "wall": ("a wall", "a painted interior wall", "the flat wall of a room"),
    "ceiling": ("the ceiling", "the ceiling overhead", "the ceiling of a room with a light"),
    "door": ("a door", "a closed wooden door with a handle", "a door to leave the room"),
    "couch": ("a couch", "a sofa in the living room", "a soft couch where people sit and relax"),
    "chair": ("a chair", "a wooden chair to sit on", "a seat with four legs and a backrest"),
    "table": ("a table", "a dining table", "a wooden table top on legs"),
    "plant": ("a plant", "a green potted plant", "a houseplant with leaves in a pot"),
    "tv": ("a tv", "a television screen", "a flat-screen tv for watching shows"),
    "refrigerator": ("a refrigerator", "a fridge in the kitchen",
                     "a tall refrigerator that keeps food cold"),
    "cushion": ("a cushion", "a soft pillow", "throw pillows and cushions"),
    "bed": ("a bed", "a bed with a mattress and a blanket", "a bed in a bedroom for sleeping"),
    "shelf": ("a shelf", "a bookshelf with books", "shelves for storage"),
    "counter": ("a kitchen counter", "a countertop in the kitchen", "a worktop by the sink"),
    "rug": ("a rug", "a rug on the floor", "a soft carpet"),
    "lamp": ("a lamp", "a floor lamp", "a standing lamp giving light"),
    # ---- outdoor (and what a window or open door shows)
    "sky": ("the sky", "the open sky outside", "blue sky and clouds"),
    "road": ("a road", "an asphalt road for cars", "a street with traffic lanes"),
    "pavement": ("pavement", "a concrete sidewalk", "a paved footpath for pedestrians"),
    "grass": ("grass", "a green lawn", "a grassy field"),
    "tree": ("a tree", "a tall tree with green leaves", "a tree trunk and branches"),
    "bush": ("a bush", "a green shrub", "a low hedge"),
    "bench": ("a bench", "a park bench", "a wooden bench to sit on outdoors"),
    "car": ("a car", "a parked car", "a passenger car"),
    "minivan": ("a white minivan", "a minivan", "a white family van parked outside"),
    "parking lot": ("a parking lot", "a car park with parking spaces",
                    "an asphalt parking area with painted lines"),
    "river": ("a river", "water", "the river water flowing by"),
    "pier": ("a pier", "a wooden pier over the water", "a jetty reaching out into the river"),
    "pier entrance": ("the entrance of the pier", "the way onto the pier", "the start of a pier at the shore"),
    "boardwalk": ("a boardwalk", "a wooden boardwalk path", "a walkway made of wooden planks"),
    "building": ("a building", "the facade of a building", "a large building with windows"),
    "entrance": ("an entrance", "the entrance of a building", "a gateway leading inside"),
    "traffic cone": ("a traffic cone", "an orange cone", "cones marking a road blockage"),
    "barrier": ("a barrier", "a road barrier blocking the way", "a road blockage"),
    "fence": ("a fence", "a wooden fence", "a metal fence along the path"),
    "lamp post": ("a lamp post", "a street light", "a tall street lamp"),
}

ALIASES: dict[str, str] = {
    "outside": "sky", "outside/sky": "sky", "outdoors": "sky", "sky/outside": "sky",
    "water": "river", "river/water": "river", "water/river": "river", "lake": "river",
    "parking": "parking lot", "parkinglot": "parking lot", "car park": "parking lot",
    "white minivan": "minivan", "van": "minivan",
    "television": "tv", "fridge": "refrigerator", "sofa": "couch", "pillow": "cushion",
    "sidewalk": "pavement", "footpath": "pavement", "bookshelf": "shelf", "shelves": "shelf",
    "cone": "traffic cone", "roadblock": "barrier", "barricade": "barrier",
    "street light": "lamp post", "streetlight": "lamp post", "shrub": "bush", "carpet": "rug",
    "entrance of the pier": "pier entrance", "kitchen counter": "counter", "floor lamp": "lamp",
    "doorway": "door", "potted plant": "plant", "lawn": "grass", "jetty": "pier",
    "dock": "pier", "ground": "floor",
}

# Names the simulator uses for "no class": they get the vague "unknown" feature.
UNKNOWN_NAMES = frozenset({"unknown", "none", "void", "background", "unlabeled", "unlabelled"})

# The simulator's classes (operators/sim/classes.py, less "unknown"; a test keeps the two in
# step). At run time the class list always comes with the frame (RGBD.classes).
SIM_CLASSES: tuple[str, ...] = tuple(CLASS_DESCRIPTIONS)
# Surfaces ("stuff"): what is seen as a plane or an expanse rather than a thing with volume. The
# judge's flatness check (judge/flatness.py) never applies to a task that names one of them.
SURFACE_CLASSES: frozenset[str] = frozenset({
    "floor", "wall", "ceiling", "door", "rug", "sky", "road", "pavement", "grass", "parking lot", "river",
    "pier", "pier entrance", "boardwalk", "building", "entrance", "fence"})
INDOOR_CLASSES: tuple[str, ...] = SIM_CLASSES[:SIM_CLASSES.index("sky")]
OUTDOOR_CLASSES: tuple[str, ...] = SIM_CLASSES[SIM_CLASSES.index("sky"):]


def normalize_name(name: str) -> str:
    """``"Parking_Lot_03"`` -> ``"parking lot"``: lower case, separators to spaces, instance
    numbers dropped (simulators often name instances ``chair_3``)."""
    s = re.sub(r"[_\-\s]+", " ", name.strip().lower())
    s = re.sub(r"(\s*\d+)+$", "", s).strip()
    return s


def canonical_class(name: str) -> str | None:
    """The key of ``CLASS_DESCRIPTIONS`` for a simulator class name, or None if unknown."""
    s = normalize_name(name)
    for cand in (s, *[p.strip() for p in s.split("/") if p.strip()]):
        if cand in CLASS_DESCRIPTIONS:
            return cand
        if cand in ALIASES:
            return ALIASES[cand]
        if cand.endswith("s") and cand[:-1] in CLASS_DESCRIPTIONS:  # plural
            return cand[:-1]
        if cand.endswith("s") and cand[:-1] in ALIASES:
            return ALIASES[cand[:-1]]
    return None


def describe(name: str, extra: dict[str, tuple[str, ...]] | None = None) -> tuple[str, ...]:
    """Descriptions of a class: ``extra`` (user table) first, then ours; an unknown class is
    described by its own (normalised) name."""
    s = normalize_name(name)
    if extra:
        for key in (name, s):
            if key in extra:
                return tuple(extra[key])
    key = canonical_class(name)
    if key is not None:
        return CLASS_DESCRIPTIONS[key]
    return (s or name,)


# ------------------------------------------------------------------ PCA fitting vocabulary
# More ways to say each class, then other things and places a robot meets indoors and out:
# the basis must also represent classes the simulator adds later (described by their names).

_MORE_PHRASES: dict[str, tuple[str, ...]] = {
    "floor": ("tiled kitchen floor", "a carpeted floor", "polished floorboards",
              "the ground inside a house", "a concrete floor in a hallway", "floor tiles"),
    "wall": ("a white wall", "a brick wall", "the wall of a corridor", "a wall with wallpaper",
             "a plain grey wall", "the side wall of the room"),
    "ceiling": ("a white ceiling", "ceiling lights", "a ceiling with beams", "the roof inside",
                "a ceiling lamp hanging down", "the top of the room"),
    "door": ("an open door", "the front door", "a glass door", "a door handle",
             "a doorway between rooms", "an exit door", "the way out of the room"),
    "couch": ("a leather sofa", "a grey fabric couch", "a three-seat sofa", "a sectional couch",
              "a loveseat", "a comfy settee", "a couch in front of the tv"),
    "chair": ("an office chair", "a dining chair", "an armchair", "a folding chair",
              "a plastic chair", "a stool", "a kitchen chair at the table"),
    "table": ("a coffee table", "a desk", "a kitchen table", "a side table", "a round table",
              "a table with plates on it", "a work desk with a lamp"),
    "plant": ("a fern", "a small cactus", "a tall indoor plant", "leaves of a houseplant",
              "a flower pot", "a bonsai tree", "green foliage in a planter"),
    "tv": ("a television set", "a tv on a stand", "a black screen on the wall",
           "a monitor showing a film", "the living room television", "a big screen"),
    "refrigerator": ("a stainless steel fridge", "a fridge freezer", "a kitchen appliance",
                     "the fridge door", "a white fridge", "a cooler for food and drinks"),
    "cushion": ("a sofa cushion", "a decorative pillow", "a square cushion",
                "a pillow on the bed", "a seat cushion", "soft pillows piled up"),
    "bed": ("a double bed", "a single bed", "a bed with white sheets", "a mattress",
            "a bunk bed", "a bed with a duvet and pillows", "a place to sleep"),
    "shelf": ("a wooden shelf", "a shelf with books and boxes", "a wall shelf",
              "a storage rack", "a cabinet with shelves", "a bookcase"),
    "counter": ("a marble countertop", "a kitchen worktop with a sink", "a breakfast bar",
                "a bar counter", "a shop counter", "kitchen cabinets and a counter"),
    "rug": ("a persian rug", "a round rug", "a doormat", "a runner rug in the hall",
            "a fluffy rug by the bed", "a woven carpet"),
    "lamp": ("a desk lamp", "a table lamp", "a lamp shade", "a reading lamp by the couch",
             "a tall floor lamp in the corner", "a light bulb"),
    "sky": ("a cloudy sky", "the sky at dusk", "a clear blue sky", "sky above the trees",
            "the horizon", "grey overcast sky"),
    "road": ("a two-lane road", "a street", "asphalt", "a road with white markings",
             "a highway", "a road through the town", "a wet road"),
    "pavement": ("a sidewalk next to the road", "paving stones", "a walkway", "concrete slabs",
                 "a pedestrian path", "a curb and sidewalk"),
    "grass": ("a lawn in the park", "tall grass", "short mown grass", "a meadow",
              "a patch of grass", "green turf"),
    "tree": ("an oak tree", "a pine tree", "a row of trees", "a leafy tree in the park",
             "tree branches", "a palm tree", "woods"),
    "bush": ("a rose bush", "shrubs in a flower bed", "a trimmed hedge", "a bush by the path",
             "thick undergrowth", "a green bush in the park"),
    "bench": ("a metal bench", "a bench by the river", "a bench in the park",
              "a public seat", "a picnic bench", "a bench to rest on"),
    "car": ("a red car", "a sedan", "a car on the street", "a hatchback", "a vehicle",
            "a black car parked by the road", "an suv"),
    "minivan": ("a family minivan", "a white van", "a people carrier", "a parked white minivan",
                "a minivan with sliding doors", "a van in the parking lot"),
    "parking lot": ("a parking space", "an empty parking lot", "a parking lot full of cars",
                    "a car park", "parking bays", "a place to park cars"),
    "river": ("a lake", "the sea", "a stream", "calm water", "the riverbank", "waves",
              "a canal", "a pond"),
    "pier entrance": ("the gate at the start of the pier", "steps up onto the pier",
                      "where the pier meets the land", "the entrance to the jetty"),
    "pier": ("a pier on the lake", "a dock for boats", "a wooden jetty", "a fishing pier",
             "the end of the pier", "a pier with railings", "a harbour quay"),
    "boardwalk": ("a boardwalk along the beach", "wooden decking", "a raised wooden path",
                  "a promenade", "a plank walkway by the water", "a wooden bridge path"),
    "building": ("an office building", "a house", "a brick building", "an apartment block",
                 "a warehouse", "a tall building", "a school building", "a shop front"),
    "entrance": ("the front entrance", "the main entrance", "an entryway", "a gate",
                 "the way in", "an archway", "an entrance with steps", "a building entrance door"),
    "traffic cone": ("a road cone", "an orange and white cone", "a row of traffic cones",
             "a construction cone", "a plastic cone", "cones marking roadworks"),
    "barrier": ("a concrete barrier", "a crash barrier", "a guardrail", "a road block",
                "a construction barrier", "a metal barricade", "a gate barrier across the road"),
    "fence": ("a chain-link fence", "a picket fence", "a fence around the garden", "railings",
              "a wire fence", "a fence post"),
    "lamp post": ("a street lamp at night", "a lamp post by the road", "a light pole",
                  "an old iron lamp post", "street lighting"),
}

_OTHER_THINGS: tuple[str, ...] = (
    # indoor objects
    "a window", "a curtain", "blinds", "a lamp", "a floor lamp", "a light switch", "a rug",
    "a carpet", "a mirror", "a painting", "a picture frame", "a clock", "a vase", "a bottle",
    "a cup", "a mug", "a plate", "a bowl", "a glass", "a laptop", "a computer", "a keyboard",
    "a phone", "a book", "a magazine", "stairs", "a staircase", "a railing", "a banister",
    "a kitchen counter", "a sink", "a faucet", "an oven", "a stove", "a microwave",
    "a dishwasher", "a washing machine", "a toilet", "a bathtub", "a shower", "a towel",
    "a cabinet", "a drawer", "a wardrobe", "a closet", "a dresser", "a nightstand",
    "a radiator", "a fan", "an air conditioner", "a heater", "a trash can", "a waste bin",
    "a cardboard box", "a basket", "a backpack", "a suitcase", "shoes", "a coat", "a hanger",
    "a blanket", "a teddy bear", "toys", "a piano", "a guitar", "speakers", "a printer",
    "a whiteboard", "a fireplace", "a candle", "a kettle", "a toaster", "a coffee machine",
    "a pot", "a pan", "a knife", "a fork", "fruit", "an apple", "a banana", "a cutting board",
    # outdoor objects
    "a bicycle", "a motorcycle", "a bus", "a truck", "a tractor", "a boat", "a kayak",
    "a sailboat", "a streetlight", "a lamp post", "a traffic light", "a stop sign",
    "a street sign", "a crosswalk", "a curb", "a fire hydrant", "a mailbox", "a bollard",
    "a trash bin on the street", "a dumpster", "a bus stop", "a fountain", "a statue",
    "a playground", "a swing", "a slide", "a picnic table", "an umbrella", "a tent",
    "a bush", "a hedge", "flowers", "a flower bed", "a garden", "gravel", "dirt", "mud",
    "a dirt path", "a trail", "sand", "a beach", "rocks", "a stone", "a hill", "a mountain",
    "clouds", "the sun", "snow", "ice", "a puddle", "leaves on the ground", "a bridge",
    "a tunnel", "a roof", "a chimney", "a balcony", "a garage", "a driveway", "a fence post",
    "a wall outside", "a gate", "stairs outside", "a ramp", "a railway track", "a power line",
    "a utility pole", "a bird", "a dog", "a cat", "a person", "a pedestrian", "a cyclist",
    "a crowd of people", "a shopping cart", "a scooter", "a wheelbarrow", "a ladder",
    "a bucket", "a hose", "a rope", "a buoy", "a lighthouse", "a shed", "a barn",
)

_PLACES: tuple[str, ...] = (
    "a living room", "a kitchen", "a bedroom", "a bathroom", "a hallway", "a corridor",
    "an office", "a dining room", "a lobby", "a basement", "an attic", "a garage interior",
    "a classroom", "a library", "a shop", "a restaurant", "a cafe", "a hotel room",
    "a street", "a street corner", "an intersection", "a town square", "a park",
    "a riverside", "a waterfront", "a harbour", "a beach", "a forest", "a field",
    "a parking garage", "a campus", "a courtyard", "a garden path", "a construction site",
    "a residential street", "a car park by the river", "an industrial area", "a bridge over a river",
    "a room with a couch and a tv", "a kitchen with a fridge", "a bedroom with a bed",
    "a park with benches and trees", "a road with parked cars", "a riverside boardwalk",
    "the entrance hall of a building", "a sidewalk lined with trees",
)


def vocabulary() -> list[str]:
    """The phrases the shipped ``sim-labels`` PCA basis is fitted on (about 500)."""
    out: list[str] = []
    for key, phrases in CLASS_DESCRIPTIONS.items():
        out.extend(phrases)
        out.extend(_MORE_PHRASES.get(key, ()))
    out.extend(_OTHER_THINGS)
    out.extend(_PLACES)
    seen: set[str] = set()
    return [p for p in out if not (p in seen or seen.add(p))]
