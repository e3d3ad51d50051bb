"""The planner operators through the in-process harness (wire round trip on)."""
import math

import numpy as np
import pytest

from atlas_flow.harness import Harness
from atlas_flow.messages import NDArray, Tick
from operators.msgs import Coverage, LocalGoal, LocalMap, LocalRelevance, RegionGraph, RegionNode, SubmapNode
from planner_msgs import odom, task
from operators.planner.global_operator import GlobalPlanner
from operators.planner.local_operator import LocalPlanner

NS = 1_000_000_000




def open_room(w=40, h=40, known_cols=None):
    g = np.zeros((h, w), np.uint8)
    g[:, : (known_cols or w)] = 1
    return Coverage(origin=[0.0, 0.0], resolution=0.25, grid=NDArray.of(g))


def region_graph(rels, anchors, task_text="find the sofa"):
    subs, regs, nid = [], [], 0
    for sid, (rel, a) in enumerate(zip(rels, anchors)):
        root, rid = nid, nid + 1
        leaves = [nid + 2, nid + 3]
        nid += 4
        for lid in leaves:
            regs.append(RegionNode(id=lid, submap_id=sid, level=2, parent=rid, score=rel, position=[a[0] + 0.5, a[1], 0.3]))
        regs.append(RegionNode(id=rid, submap_id=sid, level=1, parent=root, children=leaves, score=2 * rel,
                               position=[a[0] + 0.5, a[1], 0.3]))
        regs.append(RegionNode(id=root, submap_id=sid, level=0, children=[rid], score=2 * rel, position=[a[0], a[1], 0]))
        subs.append(SubmapNode(id=sid, anchor=[a[0], a[1], 0.0], score=2 * rel, root=root))
    return RegionGraph(submaps=subs, regions=regs, task=task_text)


# ------------------------------------------------------------------ global planner

def test_explores_the_coverage_grid_when_the_graph_is_empty():
    h = Harness(GlobalPlanner, {})
    h.feed("task", task("find the sofa"))
    h.feed("coverage", open_room(known_cols=24))           # x < 6 m known, the rest unknown
    h.feed("odom", odom(2.0, 5.0))
    p = h.take("reference_path")[-1]
    g = h.take("local_goal")[-1]
    assert p.status == "explore" and g.status == "explore"
    end = p.points.array()[-1]
    assert 5.0 < end[0] <= 6.0                              # a frontier cell at the edge of the known
    assert math.hypot(g.x - 2.0, g.y - 5.0) <= 5.0 + 1e-6


def test_goes_to_the_relevant_submap_and_replans_on_task_change():
    h = Harness(GlobalPlanner, {"relevance_threshold": 0.6})
    h.feed("task", task("find the sofa"))
    h.feed("region_graph", region_graph([0.5, 0.5, 0.5, 0.9], [(1, 1), (4, 1), (7, 1), (10, 1)]))
    h.feed("odom", odom(1.0, 1.2))
    p = h.take("reference_path")[-1]
    assert p.status == "ok" and p.utility > 0
    assert np.allclose(p.points.array()[-1][:2], [10.5, 1.0], atol=1e-4)
    g = h.take("local_goal")[-1]
    assert g.status == "ok" and math.hypot(g.x - 1.0, g.y - 1.2) <= 5.0 + 1e-6 and g.x > 4.0
    h.feed("odom", odom(3.0, 1.0), at_ns=2 * NS)
    assert not h.take("reference_path")                     # no re-plan without a tick ...
    assert h.take("local_goal")                             # ... but the local goal moves along
    h.feed("task", task("find the fridge"), at_ns=3 * NS)   # ... or a new task: at once
    p2 = h.take("reference_path")
    assert len(p2) == 1 and p2[0].task == "find the fridge"
    assert p2[0].status == "none"                           # graph scored for the old task, no coverage


def test_local_relevance_is_approached_before_any_submap():
    h = Harness(GlobalPlanner, {})
    h.feed("task", task("find the sofa"))
    s = np.full((100, 100), np.nan, np.float32)
    s[40:60, 40:60] = 0.5
    s[70:74, 20:24] = 0.92                                  # a relevant thing at about (2.2, 7.2)
    h.feed("local_relevance", LocalRelevance(origin=[0.0, 0.0], resolution=0.1, score=NDArray.of(s),
                                             task="find the sofa"))
    h.feed("odom", odom(5.0, 5.0))
    p = h.take("reference_path")[-1]
    assert p.status == "ok"
    assert np.allclose(p.points.array()[-1][:2], [2.2, 7.2], atol=0.2)
    # getting there, facing it: reached, a dwell for the judge, then nothing left to do
    facing = math.atan2(7.2 - 6.6, 2.2 - 2.5)
    h.feed("odom", odom(2.5, 6.6, facing), at_ns=10 * NS)
    assert h.take("reference_path")[-1].status == "reached"
    g = h.take("local_goal")[-1]
    assert g.status == "reached" and math.hypot(g.x - 2.2, g.y - 7.2) < 0.3   # the thing, to face
    h.feed("odom", odom(2.5, 6.6, facing), at_ns=20 * NS)
    assert h.take("reference_path")[-1].status == "none"   # visited; no coverage to explore


def test_on_arrival_the_dwell_waits_until_the_robot_faces_the_target():
    h = Harness(GlobalPlanner, {"dwell_s": 3.0, "face_timeout_s": 8.0})
    h.feed("task", task("find the sofa"))
    s = np.full((100, 100), np.nan, np.float32)
    s[40:60, 40:60] = 0.5
    s[70:74, 20:24] = 0.92                                  # at about (2.2, 7.2)
    h.feed("local_relevance", LocalRelevance(origin=[0.0, 0.0], resolution=0.1, score=NDArray.of(s),
                                             task="find the sofa"))
    h.feed("odom", odom(5.0, 5.0))
    h.feed("odom", odom(2.5, 6.6, 0.0), at_ns=10 * NS)     # arrived with the thing 117° to the left
    assert h.take("reference_path")[-1].status == "reached"
    h.feed("odom", odom(2.5, 6.6, 0.0), at_ns=15 * NS)
    assert not h.take("reference_path")                      # still turning: no dwell clock yet
    h.feed("odom", odom(2.5, 6.6, 1.9), at_ns=16 * NS)     # faces it: the 3 s dwell starts now
    h.feed("odom", odom(2.5, 6.6, 1.9), at_ns=18 * NS)
    assert not h.take("reference_path")
    h.feed("odom", odom(2.5, 6.6, 1.9), at_ns=int(19.5 * NS))
    assert h.take("reference_path")[-1].status == "none"
    # a turn that never gets there: the dwell starts after face_timeout_s anyway
    h2 = Harness(GlobalPlanner, {"dwell_s": 3.0, "face_timeout_s": 8.0})
    h2.feed("task", task("find the sofa"))
    h2.feed("local_relevance", LocalRelevance(origin=[0.0, 0.0], resolution=0.1, score=NDArray.of(s),
                                              task="find the sofa"))
    h2.feed("odom", odom(5.0, 5.0))
    h2.feed("odom", odom(2.5, 6.6, 0.0), at_ns=10 * NS)
    assert h2.take("reference_path")[-1].status == "reached"
    for t in (14, 18.5, 20, 21.0):
        h2.feed("odom", odom(2.5, 6.6, 0.0), at_ns=int(t * NS))
    assert not h2.take("reference_path")                     # 18.5 s: timeout, dwell until 21.5 s
    h2.feed("odom", odom(2.5, 6.6, 0.0), at_ns=22 * NS)
    assert h2.take("reference_path")[-1].status == "none"


def test_bad_params_are_refused():
    with pytest.raises(ValueError):
        Harness(GlobalPlanner, {"score_normalisation": "median"})
    with pytest.raises(Exception):
        Harness(GlobalPlanner, {"no_such_param": 1})


# ------------------------------------------------------------------ local planner

def wall_map(floor=True):
    rng = np.random.default_rng(0)
    y = np.linspace(-3, 3, 121)
    wall = np.stack([np.full_like(y, 3.0), y], 1)
    pts = np.concatenate([np.repeat(wall, 8, 0), np.tile(np.linspace(0.15, 1.3, 8), len(y))[:, None]], 1)
    if floor:                                               # a carpet of floor Gaussians everywhere
        f = np.concatenate([rng.uniform(-2, 6, (4000, 2)), rng.normal(0, 0.01, (4000, 1))], 1)
        pts = np.concatenate([pts, f])
    n = len(pts)
    return LocalMap(positions=NDArray.of(pts.astype(np.float32)), sigma=NDArray.of(np.full(n, 0.03, np.float32)),
                    opacity=NDArray.of(np.ones(n, np.float32)), features=NDArray.of(np.zeros((n, 2), np.float16)))


def test_idle_without_a_goal():
    h = Harness(LocalPlanner, {})
    h.feed("odom", odom(0, 0))
    h.feed("tick", Tick(count=0))
    assert h.take("trajectory")[-1].status == "idle"
    assert all(c.v == 0 and c.w == 0 for c in h.take("cmd_vel"))


def test_plans_past_floor_gaussians_and_keeps_commands_fresh():
    h = Harness(LocalPlanner, {})
    h.feed("odom", odom(0.0, 0.0))
    h.feed("local_map", wall_map(floor=True))
    h.feed("local_goal", LocalGoal(x=2.0, y=0.0, status="ok"))
    tr = h.take("trajectory")[-1]
    assert tr.status == "ok"
    st = tr.states.array()
    assert np.hypot(st[-1, 0] - 2.0, st[-1, 1]) <= 0.4 + 1e-6
    assert len(tr.times.array()) == len(st) == len(tr.controls.array())
    h.take("cmd_vel")
    for k in range(1, 6):                                   # odometry at 10 Hz between plans
        h.feed("odom", odom(0.05 * k, 0.0), at_ns=k * NS // 10)
        c = h.take("cmd_vel")
        assert len(c) == 1 and c[0].v > 0
    assert not h.take("trajectory")                         # no new plan before the next tick


def test_blocked_stops_the_robot_and_reached_too():
    h = Harness(LocalPlanner, {})
    h.feed("odom", odom(2.0, 0.0))
    h.feed("local_map", wall_map(floor=False))
    h.feed("local_goal", LocalGoal(x=5.0, y=0.0, status="ok"))   # behind a 6 m wall: no way round
    tr = h.take("trajectory")[-1]
    assert tr.status in ("blocked", "ok")
    for _ in range(3):                                      # at most a step or two towards the wall
        h.feed("tick", Tick(count=1), at_ns=h.ctx.time_ns + 2 * NS)
        last = h.take("trajectory")[-1]
        if last.status == "blocked":
            break
        st = last.states.array()[-1]
        h.feed("odom", odom(float(st[0]), float(st[1]), float(st[2])))
    assert last.status == "blocked"
    assert h.take("cmd_vel")[-1].v == 0.0
    x, y = float(last.states.array()[0][0]), float(last.states.array()[0][1])
    h.feed("local_goal", LocalGoal(x=x, y=y, status="reached"))        # reached where it stands
    assert h.take("trajectory")[-1].status == "reached"
    assert h.take("cmd_vel")[-1].v == 0.0


def test_a_reached_goal_beside_the_robot_is_turned_to_then_the_robot_stands():
    h = Harness(LocalPlanner, {})
    h.feed("odom", odom(2.0, 0.0, 0.0))
    h.feed("local_map", wall_map(floor=False))
    h.feed("local_goal", LocalGoal(x=2.0, y=1.2, status="reached"))     # the target to the left
    tr = h.take("trajectory")[-1]
    cmd = h.take("cmd_vel")[-1]
    assert tr.status == "ok" and cmd.v == 0.0 and cmd.w > 0.0           # on the spot, to the left
    assert abs(float(tr.states.array()[-1][2]) - math.pi / 2) < 0.2
    h.feed("odom", odom(2.0, 0.0, math.pi / 2 - 0.05))
    h.feed("tick", Tick(count=2), at_ns=h.ctx.time_ns + 2 * NS)
    assert h.take("trajectory")[-1].status == "reached"
    assert h.take("cmd_vel")[-1].w == 0.0


def test_new_map_that_cuts_the_trajectory_triggers_a_replan():
    h = Harness(LocalPlanner, {})
    h.feed("odom", odom(0.0, 0.0))
    h.feed("local_map", wall_map(floor=False))
    h.feed("local_goal", LocalGoal(x=2.0, y=0.0, status="ok"))
    assert h.take("trajectory")[-1].status == "ok"
    # an obstacle appears on the way
    pts = np.array([[1.0, y, z] for y in np.linspace(-0.5, 0.5, 21) for z in (0.3, 0.8)], np.float32)
    m = LocalMap(positions=NDArray.of(pts), sigma=NDArray.of(np.full(len(pts), 0.03, np.float32)),
                 opacity=NDArray.of(np.ones(len(pts), np.float32)), features=NDArray.of(np.zeros((len(pts), 1), np.float16)))
    h.feed("local_map", m, at_ns=NS // 10)
    tr = h.take("trajectory")
    assert len(tr) == 1 and tr[0].status == "ok"
    st = tr[0].states.array()
    assert np.all(np.hypot(st[:, 0] - 1.0, np.clip(np.abs(st[:, 1]) - 0.5, 0, None)) > 0.3)


def test_a_target_seen_through_a_wall_is_approached_then_deferred():
    h = Harness(GlobalPlanner, {"collapse_timeout_s": 2.0, "retry_after_s": 30.0})
    h.feed("task", task("find the sofa"))
    g = np.ones((40, 40), np.uint8)                          # 10 m x 10 m known free ...
    g[:, 24] = 2                                             # ... with a closed wall at x = 6 m
    h.feed("coverage", Coverage(origin=[0.0, 0.0], resolution=0.25, grid=NDArray.of(g)))
    s = np.full((100, 100), 0.2, np.float32)
    s[48:52, 78:82] = 0.9                                    # a relevant thing at (8, 5), behind it
    h.feed("local_relevance", LocalRelevance(origin=[0.0, 0.0], resolution=0.1, score=NDArray.of(s),
                                             task="find the sofa"))
    h.feed("odom", odom(2.0, 5.0))
    p = h.take("reference_path")[-1]
    assert p.status == "ok"
    pts = p.points.array()
    assert pts[-2][0] < 6.0                                  # the known way ends before the wall
    g1 = h.take("local_goal")[-1]
    assert g1.x < 6.0                                        # the local goal is never behind it
    # standing where known space ends: the goal collapses onto the robot, then it is deferred
    end = pts[-2]
    for k in range(5):
        h.feed("odom", odom(float(end[0]), float(end[1])), at_ns=(1 + k) * NS)
    assert h.take("reference_path")[-1].status in ("explore", "none")
    assert h.op.core.deferred and abs(h.op.core.deferred[0][0] - 8.0) < 0.3


def test_driving_without_moving_marks_an_obstacle_ahead_and_the_plan_avoids_it():
    h = Harness(LocalPlanner, {"bump_s": 1.0})
    h.feed("odom", odom(0.0, 0.0))
    h.feed("local_map", wall_map(floor=True))               # the wall is at x = 3; nothing mapped at x = 0.4
    h.feed("local_goal", LocalGoal(x=2.0, y=0.0, status="ok"))
    assert h.take("trajectory")[-1].status == "ok"
    assert h.take("cmd_vel")[-1].v > 0
    for k in range(1, 16):                                  # the base does not move: something unseen
        h.feed("odom", odom(0.0, 0.0), at_ns=k * NS // 10)
    assert len(h.op.bumps.points) == 1
    bx, by = h.op.bumps.points[0]
    assert 0.4 < bx < 0.5 and abs(by) < 1e-9                # just ahead, at the safe distance
    tr = h.take("trajectory")[-1]                           # re-planned at once, around the bump
    st = tr.states.array()
    assert tr.status == "ok" and np.hypot(st[-1, 0] - 2.0, st[-1, 1]) <= 0.4 + 1e-6
    assert np.all(np.hypot(st[:, 0] - bx, st[:, 1] - by) >= bx - 0.02 - 1e-3)   # never within its safe distance
    assert np.any(np.abs(st[:, 1]) > 0.2)                    # so: round it, not through it
    assert bool(h.op.checker.index.safe(st[:1, :2])[0])      # the pose it stands on stays admissible


def test_turning_or_creeping_is_not_a_bump():
    from operators.planner.bumps import BumpConfig, BumpDetector
    d = BumpDetector(BumpConfig(hold_s=1.0), 0.45)
    pose = np.array([1.0, 2.0, math.pi / 2])
    assert all(d.update(0.1 * k, pose, 0.0) is None for k in range(30))      # turning on the spot
    for k in range(30):                                                     # driving, and moving
        assert d.update(3 + 0.1 * k, pose + [0.0, 0.05 * k, 0.0], 0.5) is None
    hits = [d.update(6 + 0.1 * k, pose, 0.5) for k in range(25)]            # driving, not moving
    got = [p for p in hits if p is not None]
    assert len(got) == 2 and np.allclose(got[0], (1.0, 2.45))
    assert BumpDetector(BumpConfig(hold_s=0.0), 0.45).update(9.0, pose, 0.5) is None
    with pytest.raises(ValueError):
        BumpDetector(BumpConfig(), 0.0)
