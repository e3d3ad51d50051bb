"""World generation: determinism, the issue's content requirements, drivability, labelling."""
from __future__ import annotations

import cv2
import numpy as np
import pytest

from operators.sim import groundtruth as gt
from operators.sim.classes import CLASS_ID, CLASSES
from operators.sim.world import generate

INDOOR_CLASSES = ("couch", "chair", "table", "plant", "tv", "refrigerator", "cushion", "bed", "shelf", "door",
                  "wall", "floor", "ceiling")
OUTDOOR_CLASSES = ("road", "pavement", "grass", "tree", "bench", "car", "minivan", "parking lot", "river", "pier",
                   "pier entrance", "boardwalk", "building", "entrance", "traffic cone", "barrier")


@pytest.fixture(scope="module")
def indoor():
    return generate("indoor", 0)


@pytest.fixture(scope="module")
def outdoor():
    return generate("outdoor", 0)


@pytest.mark.parametrize("kind,scale", [("indoor", 0.4), ("outdoor", 0.35)])
def test_same_seed_same_world_other_seed_other_world(kind, scale, monkeypatch):
    monkeypatch.setenv("ATLAS_FLOW_WORLD_CACHE", "0")  # the generator itself, twice (not its cached copy)
    a, b, c = generate(kind, 5, scale), generate(kind, 5, scale), generate(kind, 6, scale)
    assert a.xml == b.xml and a.assets == b.assets
    assert np.array_equal(a.geom_class, b.geom_class) and np.array_equal(a.geom_instance, b.geom_instance)
    assert np.array_equal(a.occupancy, b.occupancy) and a.start == b.start and a.regions == b.regions
    assert a.xml != c.xml


def test_indoor_building(indoor):
    rooms = indoor.info["rooms"]
    assert len(rooms) >= 8
    assert 850 <= indoor.area_m2 <= 1200
    assert indoor.info["corridor_w"] >= 1.6
    present = {i.cls for i in indoor.instances}
    assert set(INDOOR_CLASSES) <= present
    assert "outside" in indoor.regions
    assert any(i.cls == "door" and i.label == "exit" for i in indoor.instances)
    # every door leaf (the long box of a door instance) spans an opening of at least 1.2 m
    for inst in indoor.instances_of("door"):
        leaf = indoor.geoms[inst.geoms[0]]
        assert 2 * max(leaf.size[0], leaf.size[1]) + 0.02 >= 1.2


def test_outdoor_park(outdoor):
    assert outdoor.area_m2 >= 20000
    present = {i.cls for i in outdoor.instances}
    assert set(OUTDOOR_CLASSES) <= present
    van = outdoor.instances_of("minivan")
    assert len(van) == 1
    # the minivan's body material is white
    m = outdoor.model()
    assert (m.mat_rgba[m.geom_matid[van[0].geoms[0]], :3] > 0.9).all()
    assert len(outdoor.instances_of("car")) >= 10
    assert "parking lot" in outdoor.regions and "river" in outdoor.regions


@pytest.mark.parametrize("which", ["indoor", "outdoor"])
def test_every_geom_has_a_class_and_an_instance(which, indoor, outdoor):
    w = indoor if which == "indoor" else outdoor
    m = w.model()
    assert m.ngeom == w.n_geoms
    assert (w.geom_class > CLASS_ID["sky"]).all()
    assert (w.geom_instance > 0).all()
    assert (w.instance_class[w.geom_instance] == w.geom_class).all()
    assert len(w.classes) == len(CLASSES) and w.classes[0] == "unknown"


@pytest.mark.parametrize("which", ["indoor", "outdoor"])
def test_textures_are_images_not_flat_colours(which, indoor, outdoor):
    w = indoor if which == "indoor" else outdoor
    assert len(w.assets) >= 8
    for name, png in w.assets.items():
        img = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)
        assert img is not None and img.shape[0] >= 64 and img.shape[1] >= 64, name
        assert img.astype(float).std() > 3.0, f"{name} is flat"
    # every geom is drawn with a textured material
    m = w.model()
    assert (m.geom_matid >= 0).all()
    assert (m.mat_texid[m.geom_matid].max(axis=1) >= 0).all()


def test_indoor_targets_reachable_for_a_035_m_robot(indoor):
    start = indoor.start[:2]
    for cls in ("cushion", "plant", "tv", "refrigerator", "bed", "couch", "chair", "table", "shelf"):
        assert np.isfinite(gt.shortest_path_length(indoor, start, (cls,), robot_radius=0.35)), cls
    for room in set(indoor.info["rooms"]):
        assert np.isfinite(gt.shortest_path_length(indoor, start, (room,), robot_radius=0.35)), room
    assert np.isfinite(gt.shortest_path_length(indoor, start, ("outside",), robot_radius=0.35))
    # the doors (>= 1.2 m) still let a 1.0 m wide robot into every room
    for room in set(indoor.info["rooms"]):
        assert np.isfinite(gt.shortest_path_length(indoor, start, (room,), robot_radius=0.5)), room


def test_outdoor_targets_reachable(outdoor):
    start = outdoor.start[:2]
    for targets in (("parking lot",), ("pier entrance",), ("boardwalk",), ("river",), ("minivan",),
                    ("traffic cone", "barrier"), ("bench",), ("entrance",)):
        assert np.isfinite(gt.shortest_path_length(outdoor, start, targets, robot_radius=0.35)), targets


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_small_indoor_world_has_a_cushion_within_20_m(seed):
    w = generate("indoor", seed, scale=0.4)
    assert 3 <= len(w.info["rooms"]) <= 4
    assert w.n_geoms < 450
    d = gt.shortest_path_length(w, w.start[:2], gt.targets_for("find cushions"), robot_radius=0.3)
    assert d <= 20.0


def test_start_is_free_and_inside(indoor, outdoor):
    for w in (indoor, outdoor):
        x, y, _ = w.start
        assert w.free(x, y, 0.35)
        x0, y0, x1, y1 = w.bounds
        assert x0 < x < x1 and y0 < y < y1


def test_water_blocks_and_the_pier_deck_carries(outdoor):
    x0, y0, x1, y1 = outdoor.regions["river"][0]
    mid_river = ((x0 + x1) / 2 + 7.0, (y0 + y1) / 2)
    assert outdoor.collision(*mid_river, 0.3) >= 0
    assert outdoor.collision_class(outdoor.collision(*mid_river, 0.3)) == "river"
    px0, py0, px1, py1 = outdoor.regions["pier"][0]
    on_pier = ((px0 + px1) / 2, (py0 + py1) / 2)
    assert outdoor.free(*on_pier, 0.3)
    r, c = outdoor.grid.cell_of(*on_pier)
    assert not outdoor.occupancy[r, c]
    r, c = outdoor.grid.cell_of(*mid_river)
    assert outdoor.occupancy[r, c]


def test_bad_arguments():
    with pytest.raises(ValueError):
        generate("moon", 0)
    with pytest.raises(ValueError):
        generate("indoor", 0, scale=0.0)


def test_round_footprints_follow_the_drawn_shape(outdoor):
    """A bush (an ellipsoid) collides where it is drawn: within 0.07·a outside its widest ellipse
    and nowhere near the corners of its bounding box."""
    import math

    from operators.sim.footprint import CollisionIndex, Shapes

    bush = next(g for g in outdoor.geoms if outdoor.classes[g.cls] == "bush")
    a, b = bush.size[0], bush.size[1]
    shapes = Shapes.of([(0, bush.footprint())])
    idx = CollisionIndex(shapes)
    cx, cy, yaw = bush.pos[0], bush.pos[1], bush.yaw
    c, s = math.cos(yaw), math.sin(yaw)
    world = lambda u, v: (cx + u * c - v * s, cy + u * s + v * c)        # noqa: E731
    for t in np.linspace(0, 2 * np.pi, 73):                               # on the ellipse: touching
        assert idx.contains(*world(a * math.cos(t), b * math.sin(t))) == 0
        u, v = world(1.07 * a * math.cos(t), 1.07 * b * math.sin(t))        # a little outside: free
        assert idx.contains(u, v) == -1
    assert idx.contains(*world(0.9 * a, 0.9 * b)) == -1                   # the old rectangle's corner
    cap = Shapes.of([(1, ("rect", (0.0, 0.0, 1.0, 0.0, 0.0, 0.2)))])     # a stadium
    assert np.allclose(cap.distances(np.array([[1.5, 0.0], [0.0, 0.5], [1.0 + 0.3 / math.sqrt(2), 0.3 / math.sqrt(2)]])),
                       [[0.3], [0.3], [0.1]])
    with pytest.raises(ValueError):
        Shapes(np.zeros((2, 4)))
