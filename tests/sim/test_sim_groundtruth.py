"""Ground truth: shortest paths against geometry worked out by hand, targets, the catalogue."""
from __future__ import annotations

import math

import numpy as np
import pytest

from operators.sim import groundtruth as gt
from operators.sim.classes import CLASS_ID
from operators.sim.world import generate

from sim_worlds import yard


def test_open_floor_path_is_the_straight_line():
    w = yard(boxes=(("cushion", 12.0, 5.0, 0.2),))
    r = gt.shortest_path(w, (2.0, 5.0), ("cushion",), robot_radius=0.3, reach=1.0)
    # straight to 1 m short of the cushion's face
    assert r.length == pytest.approx(12.0 - 0.2 - 1.0 - 2.0, abs=0.08)
    assert r.grid_length >= r.length - w.grid.resolution
    assert len(r.points) == 2


def test_path_goes_through_the_door():
    w = yard(wall_x=10.0, door=(7.5, 9.0), boxes=(("plant", 15.0, 2.0, 0.2),), start=(5.0, 2.0, 0.0))
    r = gt.shortest_path(w, (5.0, 2.0), ("plant",), robot_radius=0.3, reach=0.5)
    # taut path: start -> just past the door's lower jamb, inflated by the radius -> target
    corner = np.array([10.0, 7.5 + 0.3])
    ideal = np.hypot(*(corner - [5.0, 2.0])) + np.hypot(*(np.array([15.0, 2.0]) - corner)) - 0.2 - 0.5
    assert r.length == pytest.approx(ideal, rel=0.03)
    assert r.length > 12.0                    # far more than the 10 m straight through the wall
    # through a closed wall there is no path at all
    closed = yard(wall_x=10.0, boxes=(("plant", 15.0, 2.0, 0.2),), start=(5.0, 2.0, 0.0))
    assert math.isinf(gt.shortest_path_length(closed, (5.0, 2.0), ("plant",)))


def test_no_reaching_through_a_wall():
    # the cushion is 0.6 m from the start through the wall: it must be reached via the door
    w = yard(wall_x=10.0, door=(8.0, 9.5), boxes=(("cushion", 10.5, 2.0, 0.15),), start=(9.5, 2.0, 0.0))
    d = gt.shortest_path_length(w, (9.5, 2.0), ("cushion",), robot_radius=0.3, reach=1.0)
    assert d > 2 * (8.0 - 2.0) - 2.0


def test_a_door_narrower_than_the_robot_blocks_it():
    w = yard(wall_x=10.0, door=(4.6, 5.4), boxes=(("plant", 15.0, 5.0, 0.2),))
    assert np.isfinite(gt.shortest_path_length(w, (2.0, 5.0), ("plant",), robot_radius=0.3))
    assert math.isinf(gt.shortest_path_length(w, (2.0, 5.0), ("plant",), robot_radius=0.45))


def test_region_targets_are_reached_inside():
    w = generate("indoor", 1, scale=0.4)
    r = gt.shortest_path(w, w.start[:2], ("outside",), 0.3)
    end = r.points[-1]
    assert any(x0 <= end[0] <= x1 and y0 <= end[1] <= y1 for x0, y0, x1, y1 in w.regions["outside"])
    assert gt.distance_to_target(w, end, ("outside",)) == 0.0
    assert gt.distance_to_target(w, w.start[:2], ("outside",)) > 0.5


def test_distance_and_visibility():
    w = yard(boxes=(("cushion", 12.0, 5.0, 0.2), ("plant", 4.0, 8.0, 0.2)))
    assert gt.distance_to_target(w, (10.0, 5.0), ("cushion",)) == pytest.approx(1.8)
    assert gt.distance_to_target(w, (12.0, 5.1), ("cushion",)) == 0.0
    assert gt.distance_to_target(w, (10.0, 5.0), ("cushion", "plant")) == pytest.approx(1.8)
    assert math.isinf(gt.distance_to_target(w, (10.0, 5.0), ("bed",)))
    assert gt.distance_to_nearest is gt.distance_to_target
    labels = np.zeros((10, 10), np.int32)
    labels[:2] = CLASS_ID["cushion"]
    assert gt.visible_fraction(labels, ("cushion",)) == pytest.approx(0.2)
    assert gt.visible_fraction(labels, ("outside",)) is None
    assert gt.target_reached(w, (10.5, 5.0), ("cushion",), radius=1.5, labels=labels)
    assert not gt.target_reached(w, (10.5, 5.0), ("cushion",), radius=1.5, labels=np.zeros_like(labels))
    assert not gt.target_reached(w, (6.0, 5.0), ("cushion",), radius=1.5)
    with pytest.raises(KeyError):
        gt.distance_to_target(w, (0, 0), ("unicorn",))


def test_catalogue_prompts():
    assert gt.targets_for("find cushions") == ("cushion",)
    assert gt.targets_for("Find the parking lot.") == ("parking lot",)
    assert gt.targets_for("find parking lot") == ("parking lot",)
    assert gt.targets_for("exit the building") == ("outside",)
    assert gt.targets_for("navigate to the entrance of the pier") == ("pier entrance",)
    assert gt.targets_for("Navigate to entrance of the pier") == ("pier entrance",)
    assert gt.targets_for("find plants") == ("plant",)
    assert gt.targets_for("inspect road blockage") == ("traffic cone", "barrier")
    assert gt.targets_for("find white minivan") == ("minivan",)
    # not in the catalogue: the object words of the prompt
    assert gt.targets_for("go look at the sofa") == ("couch",)
    assert gt.targets_for("drive to the fridge and the tv") == ("refrigerator", "tv")
    with pytest.raises(KeyError):
        gt.targets_for("dance")


def test_every_catalogue_task_has_targets_in_its_world():
    worlds = {k: generate(k, 0) for k in ("indoor", "outdoor")}
    for task in gt.TASKS:
        for kind in task.worlds:
            w = worlds[kind]
            assert len(gt.target_shapes(w, task.targets)) > 0, (task.prompt, kind)
            assert np.isfinite(gt.shortest_path_length(w, w.start[:2], task.targets, 0.3)), task.prompt


def test_view_pose_faces_the_target():
    w = generate("indoor", 0, scale=0.4)
    x, y, th = gt.view_pose(w, "cushion", 2.5)
    assert w.free(x, y, 0.3)
    d = gt.distance_to_target(w, (x, y), ("cushion",))
    assert 0.5 < d < 4.0


def test_region_names_known_to_the_generators():
    names = set()
    for kind in ("indoor", "outdoor"):
        for seed in (0, 1):
            names |= set(generate(kind, seed, 0.4 if kind == "indoor" else 0.35).regions)
    assert names <= gt.REGION_NAMES
    w = yard()
    assert math.isinf(gt.distance_to_target(w, (1, 1), ("kitchen",)))     # known, absent here


def test_the_world_of_a_sim_node_takes_the_sims_own_defaults():
    from operators.sim.operator import Sim

    assert gt.SIM_OPERATOR == f"{Sim.__module__}:{Sim.__qualname__}"
    d = Sim.Params()
    assert gt.sim_world_from_params({}) == {"kind": d.world, "seed": d.seed, "scale": d.scale}
    assert gt.sim_world_from_params({"seed": 3, "scale": 0.5}) == {"kind": d.world, "seed": 3, "scale": 0.5}
    g = "name: g\nnodes:\n  - id: a\n    operator: x:Y\n  - id: world\n    operator: operators.sim.operator:Sim\n"
    assert gt.sim_node(g)["id"] == "world"
    assert gt.sim_world_from_graph(g) == gt.sim_world_from_params({})
    assert gt.sim_node("nodes: [{id: a, operator: x:Y}]") is None and gt.sim_node(":\n  - [") is None
