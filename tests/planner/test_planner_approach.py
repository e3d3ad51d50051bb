"""Approaching what the robot has seen: through the frontier on the way when known free space does
not reach it, never 'reached' through a wall, doors the inflated grid closes, thin targets, and
the line-of-sight information gain of frontiers."""
import math

import numpy as np
import pytest

from atlas_flow.harness import Harness
from atlas_flow.messages import NDArray
from operators.msgs import Coverage, LocalRelevance
from operators.planner.exploration import ExplorationConfig, approach_path, choose_frontier, visible_gain
from operators.planner.grid import FREE, OCCUPIED, UNKNOWN, GridInfo
from planner_msgs import odom, task as _task
from operators.planner.global_operator import GlobalPlanner

NS = 1_000_000_000


def task(text="find the tv"):
    return _task(text)




def corridor_and_room():
    """A corridor (y 5-7 m) known; a room south of it (y < 4.75 m) behind a wall with a 1.5 m door
    at x 2-3.5 m; the room is unknown except what was seen through the door."""
    g = np.zeros((40, 60), np.uint8)               # 15 m x 10 m, 0.25 m cells
    g[20:28, :] = FREE                             # corridor y 5 .. 7
    g[19, :] = OCCUPIED                            # the wall at y = 4.75
    g[19, 8:14] = FREE                             # the door, x 2 .. 3.5
    g[14:19, 8:14] = FREE                          # seen through it
    return g


def test_a_target_seen_through_a_door_is_approached_by_the_frontier_on_the_way():
    info = GridInfo(corridor_and_room(), np.zeros(2), 0.25)
    robot = np.array([10.0, 6.0])
    target = np.array([9.0, 2.5])                  # in the room, behind the wall from the robot
    path, via = approach_path(info, robot, target, ExplorationConfig(), reach_m=1.5)
    assert via                                     # not reachable on known ground yet
    end = path[-1]
    assert 2.0 <= end[0] <= 3.5 and end[1] < 4.8   # the frontier inside the door, not the wall
    # once the room is known the way goes through the door to the target
    g = corridor_and_room()
    g[2:19, 1:59] = FREE
    path2, via2 = approach_path(GridInfo(g, np.zeros(2), 0.25), robot, target, ExplorationConfig(), reach_m=1.5)
    assert not via2 and np.allclose(path2[-1], target)
    assert any(2.0 <= p[0] <= 3.5 and 4.5 <= p[1] <= 5.1 for p in path2)   # through the door


def test_near_a_target_behind_a_wall_is_not_reached_and_the_planner_goes_round():
    h = Harness(GlobalPlanner, {"scan_at_start": False, "target_threshold": 0.76})
    h.feed("task", task())
    h.feed("coverage", Coverage(origin=[0.0, 0.0], resolution=0.25, grid=NDArray.of(corridor_and_room())))
    s = np.full((100, 150), 0.3, np.float32)
    s[40:44, 98:102] = 0.95                        # the tv at (10, 4.2), just behind the wall
    h.feed("local_relevance", LocalRelevance(origin=[0.0, 0.0], resolution=0.1, score=NDArray.of(s),
                                             task="find the tv"))
    h.feed("odom", odom(10.0, 5.4, -math.pi / 2))  # 1.2 m from it, the wall in between
    p = h.take("reference_path")[-1]
    assert p.status == "ok" and h.op.core.plan.via_frontier
    assert p.points.array()[-1][0] < 4.0           # off to the door
    h.feed("odom", odom(10.0, 5.4, -math.pi / 2), at_ns=NS)
    out = h.take("reference_path")
    assert not out or out[-1].status != "reached"
    assert h.op.core.plan.status == "ok" and not h.op.core.visited_points


def test_a_door_the_inflated_grid_closes_still_leads_out():
    g = np.zeros((40, 40), np.uint8)
    g[8:20, 8:20] = FREE                           # a room 3 m x 3 m ...
    g[7, 7:21] = OCCUPIED; g[20, 7:21] = OCCUPIED
    g[7:21, 7] = OCCUPIED; g[7:21, 20] = OCCUPIED
    g[20, 13:15] = FREE                            # ... with a 0.5 m gap in the north wall
    g[21:30, 13:15] = FREE                         # and a known passage beyond it
    info = GridInfo(g, np.zeros(2), 0.25)
    # inflated by a whole cell the gap is closed ...
    assert choose_frontier(info, np.array([3.5, 3.5]), ExplorationConfig(min_cells=1, near_wall_cost=math.inf)) is None
    # ... near walls only dearer, it is the way out
    ch = choose_frontier(info, np.array([3.5, 3.5]), ExplorationConfig(min_cells=1))
    assert ch is not None and ch.target[1] > 5.0
    h = Harness(GlobalPlanner, {"scan_at_start": False, "scan_on_arrival": False, "explore": {"min_cells": 1}})
    h.feed("task", task())
    h.feed("coverage", Coverage(origin=[0.0, 0.0], resolution=0.25, grid=NDArray.of(g)))
    h.feed("odom", odom(3.5, 3.5))
    p = h.take("reference_path")[-1]
    assert p.status == "explore" and p.points.array()[-1][1] > 5.0


def test_a_one_cell_target_counts_with_the_max_filter_not_the_mean():
    s = np.full((60, 60), 0.4, np.float32)
    s[30, 40] = 0.8                                # a pillow on a bed: one cell
    lr = LocalRelevance(origin=[0.0, 0.0], resolution=0.1, score=NDArray.of(s), task="find cushions")
    for filt, want in (("max", "ok"), ("mean", "none")):
        h = Harness(GlobalPlanner, {"scan_at_start": False, "local_relevance_filter": filt})
        h.feed("task", task("find cushions"))
        h.feed("local_relevance", lr)
        h.feed("odom", odom(1.0, 1.0))
        assert h.take("reference_path")[-1].status == want, filt


def test_visible_gain_does_not_count_unknown_space_behind_walls():
    g = np.full((40, 40), FREE, np.uint8)
    g[:, 24:] = UNKNOWN                            # unknown beyond x = 6 m
    open_ = visible_gain(GridInfo(g, np.zeros(2), 0.25), np.array([[5.5, 5.0]]), 3.0)[0]
    g[:, 23] = OCCUPIED                            # a wall in front of it
    walled = visible_gain(GridInfo(g, np.zeros(2), 0.25), np.array([[5.5, 5.0]]), 3.0)[0]
    assert open_ > 10.0 and walled == 0.0


def test_relevance_grid_filters_prior_and_passable():
    from operators.planner.relevance_grid import RelevanceGrid
    s = np.full((30, 30), 0.4, np.float32)
    s[:5, :5] = np.nan                                     # nothing seen there
    s[10, 10] = 0.9                                        # one hot cell
    s[20:23, 20:23] = 0.7                                  # a 3×3 patch
    g = {f: RelevanceGrid(s, (0.0, 0.0), 0.1, f) for f in ("max", "second", "mean")}
    assert g["max"].at(np.array([[1.05, 1.05]]))[0] == np.float32(0.9)
    assert g["second"].at(np.array([[1.05, 1.05]]))[0] == np.float32(0.4)   # a lone cell is rejected
    assert g["second"].at(np.array([[2.15, 2.15]]))[0] == np.float32(0.7)   # a patch is not
    assert g["mean"].at(np.array([[1.05, 1.05]]))[0] < 0.5
    assert g["max"].at(np.array([[0.2, 0.2], [-1.0, 0.0]])).tolist() == [-np.inf, -np.inf]
    pr = g["max"].prior(0.5, 1.0)
    near, far = pr(np.array([[1.5, 1.0], [2.8, 0.3]]))
    assert near == pytest.approx(0.8, abs=1e-6) and far == 0.0
    assert g["max"].passable(0.62)(np.array([[1.05, 1.05], [2.5, 0.5]])).tolist() == [True, False]
    with pytest.raises(ValueError):
        RelevanceGrid(s, (0.0, 0.0), 0.1, "median")


def test_a_target_is_reached_at_the_arrive_radius_or_after_settling_near_it():
    """The robot stops arrive_radius_m from a relevance target; held further off (within
    settle_slack_m of that) by something the map does not show, it counts as there after settle_s."""
    g = np.full((40, 40), FREE, np.uint8)          # an open 10 m x 10 m room
    s = np.full((100, 100), 0.3, np.float32)
    s[48:52, 58:62] = 0.95                         # the tv at (6, 5)
    lr = LocalRelevance(origin=[0.0, 0.0], resolution=0.1, score=NDArray.of(s), task="find the tv")

    def planner(**cfg):
        h = Harness(GlobalPlanner, {"scan_at_start": False, "scan_on_arrival": False, "face_on_arrival": False,
                                    **cfg})                # the defaults: arrive 0.8 m, settle 5 s within 0.4 m more
        h.feed("task", task())
        h.feed("coverage", Coverage(origin=[0.0, 0.0], resolution=0.25, grid=NDArray.of(g)))
        h.feed("local_relevance", lr)
        return h

    def status(h, x, t_s):
        h.feed("odom", odom(x, 5.0), at_ns=int(t_s * NS))
        out = h.take("reference_path")
        return out[-1].status if out else h.op.core.plan.status

    h = planner(settle_s=0.0)
    assert status(h, 3.0, 0.0) == "ok"
    assert status(h, 5.0, 1.0) == "ok"             # 1.0 m off: within the slack, not yet there
    assert status(h, 5.0, 15.0) == "ok"            # settle off: it waits for the robot
    assert status(h, 5.25, 16.0) == "reached"      # 0.75 m off
    h = planner()
    assert status(h, 3.0, 0.0) == "ok"
    assert status(h, 5.0, 1.0) == "ok"
    assert status(h, 5.0, 4.0) == "ok"             # near for 3 s
    assert status(h, 5.0, 6.5) == "reached"        # near for 5.5 s
