"""Scans on the spot, relevance tiers (target vs association), the local-relevance frontier prior
and re-planning on a new local relevance grid."""
import math

import numpy as np

from atlas_flow.harness import Harness
from operators.msgs import Coverage, LocalGoal, LocalMap, LocalRelevance
from atlas_flow.messages import NDArray, Tick
from operators.planner.grid import FREE, OCCUPIED, UNKNOWN, GridInfo
from planner_msgs import odom, task as _task
from operators.planner.global_operator import GlobalPlanner
from operators.planner.local_operator import LocalPlanner
from operators.planner.scan import Turn, unseen_fraction

NS = 1_000_000_000


def task(text="find cushions"):
    return _task(text)




def wedge_grid(robot=(5.0, 5.0), half_angle=0.65, rng_m=4.0, size=40, res=0.25):
    """What a forward camera has seen from ``robot`` facing +x: a known free wedge, unknown around."""
    g = np.zeros((size, size), np.uint8)
    rows, cols = np.indices(g.shape)
    x = (cols + 0.5) * res - robot[0]
    y = (rows + 0.5) * res - robot[1]
    r = np.hypot(x, y)
    g[(r <= rng_m) & (np.abs(np.arctan2(y, x)) <= half_angle)] = FREE
    g[r <= 0.4] = FREE
    return g


def cov(g, res=0.25):
    return Coverage(origin=[0.0, 0.0], resolution=res, grid=NDArray.of(g))


def relevance_grid(cells, size=100, res=0.1, background=0.2, task_text="find cushions"):
    s = np.full((size, size), background, np.float32)
    for (x, y), v in cells:
        c, r = int(x / res), int(y / res)
        s[r - 2:r + 2, c - 2:c + 2] = v
    return LocalRelevance(origin=[0.0, 0.0], resolution=res, score=NDArray.of(s), task=task_text)


# ------------------------------------------------------------------ unseen directions

def test_unseen_fraction_counts_directions_into_unknown_space_not_through_walls():
    g = wedge_grid()
    info = GridInfo(g, np.zeros(2), 0.25)
    f = unseen_fraction(info, np.array([5.0, 5.0]), radius=3.0)
    assert 0.7 < f < 0.85                                  # all but the ~75° seen wedge
    known = np.full((40, 40), FREE, np.uint8)
    assert unseen_fraction(GridInfo(known, np.zeros(2), 0.25), np.array([5.0, 5.0])) == 0.0
    walled = known.copy()
    walled[:, 28:] = UNKNOWN                               # unknown beyond x = 7 m ...
    assert unseen_fraction(GridInfo(walled, np.zeros(2), 0.25), np.array([5.0, 5.0])) > 0.2
    walled[:, 26] = OCCUPIED                               # ... behind a wall at x = 6.5 m
    assert unseen_fraction(GridInfo(walled, np.zeros(2), 0.25), np.array([5.0, 5.0])) == 0.0


def test_turn_accumulates_unwrapped_heading():
    t = Turn(last=3.0, started_s=0.0)
    th = 3.0
    for k in range(1, 80):
        th = math.remainder(th + 0.08, 2 * math.pi)          # wraps through ±π
        t.update(th, k * 0.1)
    assert abs(t.total - 79 * 0.08) < 1e-6
    assert t.progress_s > 7.0


# ------------------------------------------------------------------ scans in the global planner

def test_scan_at_start_then_decide_and_not_twice_at_the_same_spot():
    h = Harness(GlobalPlanner, {})
    h.feed("task", task())
    h.feed("odom", odom(5.0, 5.0, 0.0))
    h.feed("coverage", cov(wedge_grid()))                  # the first grid arrives after odometry
    p = h.take("reference_path")[-1]
    g = h.take("local_goal")[-1]
    assert p.status == "scan" and g.status == "scan"
    assert math.hypot(g.x - 5.0, g.y - 5.0) < 1e-6
    # a tick during the scan keeps it
    h.feed("tick", Tick(count=1), at_ns=1 * NS)
    assert h.take("reference_path")[-1].status == "scan"
    # turning on the spot: the scan ends after scan_angle_rad
    th, t = 0.0, 1.0
    while th < 5.3:
        th += 0.1
        t += 0.125
        h.feed("odom", odom(5.0, 5.0, math.remainder(th, 2 * math.pi)), at_ns=int(t * NS))
    p2 = h.take("reference_path")[-1]
    assert p2.status == "explore"                          # decided: the robot explores
    assert h.op.core.turn is None and len(h.op.core.scan_spots) == 1


def test_no_scan_when_everything_around_is_known_or_disabled():
    h = Harness(GlobalPlanner, {"scan_at_start": False})
    h.feed("task", task())
    h.feed("odom", odom(5.0, 5.0, 0.0))
    h.feed("coverage", cov(wedge_grid()))
    assert h.take("reference_path")[-1].status == "explore"
    h2 = Harness(GlobalPlanner, {})
    h2.feed("task", task())
    g = np.full((40, 40), FREE, np.uint8)
    g[:, 30:] = UNKNOWN                                    # unknown only 2.5 m+ away eastwards
    h2.feed("coverage", cov(g))
    h2.feed("odom", odom(5.0, 5.0, 0.0))
    assert h2.take("reference_path")[-1].status == "explore"


def test_a_scan_that_stops_turning_is_given_up():
    h = Harness(GlobalPlanner, {"scan_timeout_s": 3.0})
    h.feed("task", task())
    h.feed("odom", odom(5.0, 5.0, 0.0))
    h.feed("coverage", cov(wedge_grid()))
    assert h.take("reference_path")[-1].status == "scan"
    for k in range(1, 6):                                  # odometry, but no turning
        h.feed("odom", odom(5.0, 5.0, 0.0), at_ns=k * NS)
    assert h.take("reference_path")[-1].status == "explore"


def test_scan_on_arrival_at_a_frontier_that_opens_unknown_space():
    h = Harness(GlobalPlanner, {"scan_at_start": False})
    h.feed("task", task())
    g = np.zeros((40, 40), np.uint8)
    g[18:22, 0:22] = FREE                                  # a known corridor ending at x = 5.5 m
    h.feed("coverage", cov(g))
    h.feed("odom", odom(1.0, 5.0, 0.0))
    p = h.take("reference_path")[-1]
    assert p.status == "explore"
    end = p.points.array()[-1]
    h.feed("odom", odom(float(end[0]), float(end[1]), 0.0), at_ns=5 * NS)   # arrives at the frontier
    assert h.take("reference_path")[-1].status == "scan"


# ------------------------------------------------------------------ tiers

def test_a_target_beats_a_nearer_association_and_a_visited_association_spares_the_target():
    params = {"relevance_threshold": 0.55, "target_threshold": 0.78, "scan_at_start": False}
    lr = relevance_grid([((3.0, 5.0), 0.76), ((8.0, 5.0), 0.80)])   # a couch near, a cushion farther
    h = Harness(GlobalPlanner, params)
    h.feed("task", task())
    h.feed("local_relevance", lr)
    h.feed("odom", odom(2.0, 5.0))
    p = h.take("reference_path")[-1]
    assert p.status == "ok" and abs(p.points.array()[-1][0] - 8.0) < 0.3
    # without tiers the nearer association wins
    h2 = Harness(GlobalPlanner, dict(params, target_threshold=None))
    h2.feed("task", task())
    h2.feed("local_relevance", lr)
    h2.feed("odom", odom(2.0, 5.0))
    assert abs(h2.take("reference_path")[-1].points.array()[-1][0] - 3.0) < 0.3
    # with tiers: only the couch is in view; reached, looked at, visited ...
    h3 = Harness(GlobalPlanner, params)
    h3.feed("task", task())
    h3.feed("local_relevance", relevance_grid([((3.0, 5.0), 0.76)]))
    h3.feed("odom", odom(2.0, 5.0))
    assert abs(h3.take("reference_path")[-1].points.array()[-1][0] - 3.0) < 0.3
    h3.feed("odom", odom(2.2, 5.0), at_ns=1 * NS)
    assert h3.take("reference_path")[-1].status == "reached"
    h3.feed("odom", odom(2.2, 5.0), at_ns=10 * NS)
    assert h3.take("reference_path")[-1].status == "none"  # nothing else to do
    # ... and a cushion on the couch, seen later, is still a target, the couch is not
    h3.feed("local_relevance", relevance_grid([((3.0, 5.0), 0.76), ((3.5, 5.5), 0.85)]), at_ns=11 * NS)
    h3.feed("tick", Tick(count=3), at_ns=12 * NS)
    end = h3.take("reference_path")[-1].points.array()[-1]
    assert math.hypot(end[0] - 3.5, end[1] - 5.5) < 0.3


def test_new_local_relevance_interrupts_exploration_at_once():
    h = Harness(GlobalPlanner, {"scan_at_start": False})
    h.feed("task", task())
    g = np.zeros((40, 40), np.uint8)
    g[:, :24] = FREE
    h.feed("coverage", cov(g))
    h.feed("odom", odom(2.0, 5.0))
    assert h.take("reference_path")[-1].status == "explore"
    h.feed("local_relevance", relevance_grid([((4.0, 8.0), 0.9)]), at_ns=NS)   # no tick in between
    p = h.take("reference_path")
    assert p and p[-1].status == "ok"
    assert np.allclose(p[-1].points.array()[-1][:2], [4.0, 8.0], atol=0.3)


def test_local_relevance_prior_steers_exploration_towards_an_association():
    # two doors, equally far; an association (below the threshold) seen near the north one
    g = np.zeros((40, 40), np.uint8)
    g[14:26, 14:26] = FREE                                 # a known room, 3 m x 3 m
    g[13, 14:26] = OCCUPIED; g[26, 14:26] = OCCUPIED
    g[14:26, 13] = OCCUPIED; g[14:26, 26] = OCCUPIED
    g[26, 18:22] = FREE                                     # north door (1 m)
    g[13, 18:22] = FREE                                     # south door
    params = {"scan_at_start": False, "relevance_threshold": 0.6, "explore": {"min_cells": 1}}
    lr = relevance_grid([((5.0, 7.5), 0.58)])              # just inside the north door: below 0.6
    ends = {}
    for prior in (True, False):
        h = Harness(GlobalPlanner, dict(params, local_prior=prior))
        h.feed("task", task())
        h.feed("coverage", cov(g))
        h.feed("local_relevance", lr)
        h.feed("odom", odom(5.0, 5.0))
        p = h.take("reference_path")[-1]
        assert p.status == "explore"
        ends[prior] = p.points.array()[-1]
    assert ends[True][1] > 6.0                              # north, towards the couch
    assert abs(ends[False][1] - 5.0) > 1.0                  # either door without it


# ------------------------------------------------------------------ the local planner turns on the spot

def test_local_planner_turns_in_place_on_a_scan_goal():
    h = Harness(LocalPlanner, {"scan_w": 0.7})
    h.feed("odom", odom(1.0, 2.0, 0.3))
    h.feed("local_goal", LocalGoal(x=1.0, y=2.0, status="scan"))
    assert h.take("trajectory")[-1].status == "scan"
    assert h.take("cmd_vel")[-1].w == 0.7                   # at once
    for k in range(1, 4):
        h.feed("odom", odom(1.0, 2.0, 0.3 + 0.07 * k), at_ns=k * NS // 10)
    c = h.take("cmd_vel")
    assert c and all(x.v == 0.0 and abs(x.w - 0.7) < 1e-9 for x in c)
    h.feed("local_goal", LocalGoal(x=1.0, y=2.0, status="none"), at_ns=NS)
    assert h.take("trajectory")[-1].status == "idle"
    assert h.take("cmd_vel")[-1].w == 0.0


def test_a_goal_behind_is_faced_by_turning_one_way_not_dithering():
    h = Harness(LocalPlanner, {})
    h.feed("odom", odom(0.0, 0.0, 0.0))
    y = np.linspace(-3, 3, 61)
    wall = np.stack([np.full_like(y, 3.0), y, np.full_like(y, 0.5)], 1).astype(np.float32)   # ahead, x = 3 m
    n = len(wall)
    h.feed("local_map", LocalMap(positions=NDArray.of(wall), sigma=NDArray.of(np.full(n, 0.03, np.float32)),
                                 opacity=NDArray.of(np.ones(n, np.float32)),
                                 features=NDArray.of(np.zeros((n, 1), np.float16))))
    h.feed("local_goal", LocalGoal(x=-2.0, y=-0.2, status="ok"))   # behind, slightly to the right
    tr = h.take("trajectory")[-1]
    assert tr.status == "ok"
    st, u = tr.states.array(), tr.controls.array()
    assert np.allclose(st[:, :2], 0.0) and np.all(u[:-1, 0] == 0) and np.all(u[:-1, 1] < 0)
    # half-way round (the goal now behind on the *left*, as seen from the new heading) it keeps
    # turning the same way until the goal is nearly ahead, then drives
    th, signs = 0.0, []
    for k in range(1, 40):
        th -= 0.1
        h.feed("odom", odom(0.0, 0.0, math.remainder(th, 2 * math.pi)), at_ns=k * NS // 10)
        h.feed("tick", Tick(count=k), at_ns=k * NS // 10)
        for t in h.take("trajectory"):
            u = t.controls.array()
            signs.append((float(np.sign(u[0, 1])), float(u[0, 0])))
    turning = [s for s, v in signs if v == 0.0]
    assert turning and all(s < 0 for s in turning)          # never the other way
    assert any(v > 0 for _, v in signs)                      # then it drives off


def test_local_planner_keeps_its_trajectory_unless_a_new_plan_is_clearly_better():
    def run(margin):
        h = Harness(LocalPlanner, {"commit_margin": margin})
        h.feed("odom", odom(0.0, 0.0, 0.0))
        y = np.linspace(-3, 3, 61)
        wall = np.stack([np.full_like(y, 6.0), y, np.full_like(y, 0.5)], 1).astype(np.float32)
        n = len(wall)
        h.feed("local_map", LocalMap(positions=NDArray.of(wall), sigma=NDArray.of(np.full(n, 0.03, np.float32)),
                                     opacity=NDArray.of(np.ones(n, np.float32)),
                                     features=NDArray.of(np.zeros((n, 1), np.float16))))
        h.feed("local_goal", LocalGoal(x=3.0, y=0.5, status="ok"))
        tr = h.take("trajectory")[-1]
        st, tt = tr.states.array(), tr.times.array()
        k = int(np.searchsorted(tt, 1.0))
        h.feed("odom", odom(float(st[k, 0]), float(st[k, 1]), float(st[k, 2])), at_ns=NS)   # on track
        h.feed("tick", Tick(count=1), at_ns=NS)
        return h.take("trajectory"), h.take("cmd_vel")

    kept, cmds = run(0.15)
    assert kept == [] and cmds[-1].v > 0          # still following the first plan
    replaced, _ = run(0.0)
    assert len(replaced) == 1 and replaced[0].status == "ok"


# ------------------------------------------------------------------ the area budget

def test_an_area_that_holds_the_robot_past_its_budget_is_left():
    from operators.planner.global_core import GlobalConfig, GlobalPlannerCore, Plan

    core = GlobalPlannerCore(GlobalConfig(area_budget_s=30.0, area_radius_m=8.0, stuck_timeout_s=1e9,
                                          collapse_timeout_s=1e9, retry_after_s=1e9))
    robot = np.array([0.0, 0.0, 0.0])

    def aim(x, y):
        core.plan = Plan("relevance", "ok", np.array([[0.0, 0.0], [x, y]]), np.array([x, y]), 1.0)

    # on the way to a target far off nothing is charged
    aim(20.0, 0.0)
    assert not any(core.on_pose(k * 0.5 - 100.0, robot) for k in range(200)) and core.areas == []
    robot = np.array([17.0, 0.0, 0.0])
    # targets hopping about one place (a road read as the parking lot), the robot among them: one budget
    targets = [(20.0, 0.0), (24.0, 3.0), (21.0, -4.0)]
    left_at = None
    for k in range(200):
        if k % 10 == 0:
            aim(*targets[(k // 10) % 3])
        if core.on_pose(k * 0.5, robot):
            left_at = k * 0.5
            break
    assert left_at is not None and 30.0 <= left_at <= 31.0
    assert core.plan is None and core.areas == []
    x, y, r = core._left_areas()[-1]
    assert (x, y, r) == (20.0, 0.0, 8.0)
    assert (x, y, r) in core._excluded() and (x, y, r) not in core._deferred()   # its frontiers stay
    # elsewhere is a new area with its own budget; time on frontiers is not charged
    robot = np.array([36.0, 0.0, 0.0])
    aim(40.0, 0.0)
    assert not any(core.on_pose(left_at + 1 + k * 0.5, robot) for k in range(40))
    assert [round(a[2]) for a in core.areas] == [20]
    core.plan = Plan("explore", "explore", np.array([[0.0, 0.0], [0.0, 9.0]]), np.array([0.0, 9.0]))
    for k in range(40):
        core.on_pose(left_at + 30 + k * 0.5, robot)
    assert [round(a[2]) for a in core.areas] == [20]


def test_a_scan_after_driving_so_far_towards_frontiers():
    from operators.planner.global_core import GlobalConfig, GlobalPlannerCore, Plan

    core = GlobalPlannerCore(GlobalConfig(scan_every_m=5.0, scan_while_exploring=None, stuck_timeout_s=1e9,
                                          collapse_timeout_s=1e9))
    core.plan = Plan("explore", "explore", np.array([[0.0, 0.0], [30.0, 0.0]]), np.array([30.0, 0.0]))
    scanned_at = None
    for k in range(100):
        x = 0.1 * k
        if core.on_pose(k * 0.2, np.array([x, 0.0, 0.0])):
            scanned_at = x
            break
    assert scanned_at is not None and 5.0 <= scanned_at <= 5.2
    assert core.plan.kind == "scan" and core.plan.note == "scan after driving"
    # off by default
    off = GlobalPlannerCore(GlobalConfig(scan_while_exploring=None, stuck_timeout_s=1e9, collapse_timeout_s=1e9))
    off.plan = Plan("explore", "explore", np.array([[0.0, 0.0], [30.0, 0.0]]), np.array([30.0, 0.0]))
    assert not any(off.on_pose(k * 0.2, np.array([0.1 * k, 0.0, 0.0])) for k in range(100))


def test_after_a_relevance_detour_the_interrupted_frontier_keeps_its_place():
    from operators.planner.global_core import GlobalConfig, GlobalPlannerCore, Plan
    from operators.planner.exploration import ExplorationConfig

    # a corridor along x, walls along its sides, unknown beyond both ends (x < 2 m, x > 18 m)
    res = 0.25
    g = np.full((16, 80), UNKNOWN, np.uint8)
    g[4:12, 8:72] = FREE
    g[3, :], g[12, :] = OCCUPIED, OCCUPIED
    info = GridInfo(g, np.zeros(2), res)

    def core_for(resume):
        cfg = GlobalConfig(resume_frontier=resume, scan_at_start=False, scan_on_arrival=False, face_on_arrival=False,
                           local_prior=False, explore=ExplorationConfig(hysteresis=0.3))
        return GlobalPlannerCore(cfg)

    for resume, side in ((False, "west"), (True, "east")):
        core = core_for(resume)
        core.replan(0.0, np.array([10.5, 2.0, 0.0]), None, None, info, "find cushions")
        assert core.plan.kind == "explore" and core.plan.target[0] > 10.0   # east is nearer first
        # a detour to something that looked relevant, 1 m west of the middle; it is reached and
        # the judge says no: back to exploring, the west end now a little nearer than the east
        robot = np.array([9.6, 2.0, 0.0])
        core._set_plan(Plan("local", "ok", np.array([[10.5, 2.0], [9.0, 2.0]]), np.array([9.0, 2.0]), 1.0),
                       robot, 20.0, info)
        core._reached(25.0, robot)
        p = core.replan(30.0, robot, None, None, info, "find cushions")
        assert p.kind == "explore"
        assert (p.target[0] > 10.0) == (side == "east"), (resume, p.target)


def test_the_target_being_approached_is_kept_unless_a_tier_above_appears():
    params = {"relevance_threshold": 0.55, "target_threshold": 0.78, "scan_at_start": False}

    def end_after(commit, first, then):
        h = Harness(GlobalPlanner, dict(params, commit_to_target=commit))
        h.feed("task", task())
        h.feed("local_relevance", relevance_grid(first))
        h.feed("odom", odom(2.0, 5.0))
        assert abs(h.take("reference_path")[-1].points.array()[-1][0] - 8.0) < 0.3   # the one on offer
        h.feed("odom", odom(2.5, 5.0), at_ns=1 * NS)
        h.feed("local_relevance", relevance_grid(then), at_ns=2 * NS)
        h.feed("tick", Tick(count=1), at_ns=5 * NS)
        p = h.take("reference_path")[-1]
        assert p.status == "ok"
        return p.points.array()[-1][0]

    # a cushion at 8 m is on the way; another, nearer and a little hotter, shows up: no switch
    both = [((8.0, 5.0), 0.80), ((4.0, 7.0), 0.84)]
    assert abs(end_after(True, [((8.0, 5.0), 0.80)], both) - 8.0) < 0.3
    assert abs(end_after(False, [((8.0, 5.0), 0.80)], both) - 4.0) < 0.3       # without: it flips
    # on the way to an association (a couch), the thing itself replaces it
    assert abs(end_after(True, [((8.0, 5.0), 0.70)], [((8.0, 5.0), 0.70), ((4.0, 7.0), 0.84)]) - 4.0) < 0.3
