"""Closed loop in a kinematic 2-D world (operators.testing.planner_loop): global + local planner
operators, a unicycle base with a 0.5 s watchdog, 0.3 m footprint, 1.2 m doors."""
import numpy as np
import torch

from operators.testing.floorplans import three_rooms, two_rooms
from operators.testing.planner_loop import PlannerSim, Relevant, PlannerSimConfig

torch.set_num_threads(1)


def test_prebuilt_map_robot_follows_the_reference_path_to_the_relevant_region():
    world = two_rooms(1.2)
    anchors = [(x, y) for x in np.arange(1.0, 12.0, 2.0) for y in (1.2, 3.8)]
    cfg = PlannerSimConfig(start=(1.5, 1.5, 0.0), duration_s=60, known_map=True, prebuilt_graph=True, anchors=anchors)
    table = (9.0, 3.5, 10.0, 4.2)
    res = PlannerSim(world, [Relevant(table, 0.9)], cfg).run()
    assert res.collisions == 0 and res.min_clearance > 0.0
    assert res.reached, "never reached the table"
    t, x, y = res.reached[0]
    assert x > 6.0                                          # through the door into room B
    assert np.hypot(x - 9.5, y - 3.85) < 1.8
    assert "ok" in res.path_status and "blocked" not in res.traj_status
    assert t < 40.0


def test_exploring_room_by_room_then_approaching_what_it_sees():
    world = three_rooms(1.2)
    table = (12.5, 1.0, 13.5, 1.8)                           # in the third room
    cfg = PlannerSimConfig(start=(1.0, 1.0, 0.0), duration_s=90)
    res = PlannerSim(world, [Relevant(table, 0.9)], cfg).run()
    assert res.collisions == 0 and res.min_clearance > 0.0
    assert "explore" in res.path_status                      # no region graph to begin with
    assert res.reached, "never approached the table"
    t, x, y = res.reached[0]
    box_dist = np.hypot(max(table[0] - x, 0, x - table[2]), max(table[1] - y, 0, y - table[3]))
    assert x > 10.0 and box_dist < 1.6
    # it went through both doors: visited all three rooms in order
    xs = res.poses[:, 0]
    first_in = [np.argmax(xs > lo) for lo in (5.2, 10.2)]
    assert 0 < first_in[0] < first_in[1]


def test_start_facing_a_wall_in_a_corner_still_explores_through_narrow_doors():
    world = three_rooms(1.0)                                 # 1.0 m doors
    cfg = PlannerSimConfig(start=(14.0, 0.5, -1.0), duration_s=70, seed=3)
    res = PlannerSim(world, [], cfg).run()
    assert res.collisions == 0 and res.min_clearance > 0.0
    assert "explore" in res.path_status
    assert res.coverage_known > 0.6
    assert res.poses[:, 0].min() < 10.0                      # left the corner room through a door
