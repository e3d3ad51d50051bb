"""A* over motion primitives: goals round obstacles, blocked when walled in, admissible heuristic."""
import math

import numpy as np
import torch

from operators.planner.collision import CollisionModel, GaussianIndex, brute_force_risk
from operators.planner.local_planner import Checker, CostGrid, LocalPlannerConfig, LocalPlannerCore
from operators.planner.primitives import integrate
from operators.planner.safety_grid import SafetyGrid
from operators.testing.floorplans import FloorPlan, surface_gaussians, two_rooms

torch.set_num_threads(1)
MODEL = CollisionModel(r0=0.1, c=1.5, delta=1e-3, r_star=1.0)


def _checker(world: FloorPlan, seed: int = 0, center=(5.0, 2.5)):
    pos, sig, op = surface_gaussians(world, np.random.default_rng(seed))
    idx = GaussianIndex.from_gaussians(pos, sig, op, MODEL)
    return Checker(idx, SafetyGrid(idx, center, 9.0, 0.05)), idx


def _assert_safe(res, idx):
    bf = brute_force_risk(res.states[1:, :2], idx.xy, idx.sigma, MODEL)
    assert np.all(bf <= MODEL.delta)


def _assert_dynamics(res):
    # every sample follows from the previous one under its control: a unicycle trajectory
    for i in range(len(res.states) - 1):
        nxt = integrate(res.states[i], res.controls[i, 0], res.controls[i, 1], res.times[i + 1] - res.times[i])
        assert np.allclose(nxt[:2], res.states[i + 1, :2], atol=1e-9)
        assert abs(math.remainder(nxt[2] - res.states[i + 1, 2], 2 * math.pi)) < 1e-9


def test_through_the_door_to_the_other_room():
    world = two_rooms(1.2)
    checker, idx = _checker(world)
    lp = LocalPlannerCore(LocalPlannerConfig())
    res = lp.plan(np.array([4.0, 1.0, 0.0]), np.array([8.0, 2.5]), checker)
    assert res.status == "ok" and res.reached_goal, res.note
    assert np.hypot(*(res.states[-1, :2] - [8.0, 2.5])) <= lp.cfg.goal_tolerance
    _assert_safe(res, idx)
    _assert_dynamics(res)
    assert world.distance(res.states[:, :2]).min() > 0.3          # the 0.3 m footprint never touches
    assert res.first_control != (0.0, 0.0)
    # controls are on the primitive grid, within the limits
    assert np.all(np.abs(res.controls[:, 0]) <= lp.cfg.v_max + 1e-12)
    assert np.all(np.abs(res.controls[:, 1]) <= lp.cfg.w_max + 1e-12)


def test_goal_inside_an_obstacle_is_approached():
    world = two_rooms(1.2)
    checker, idx = _checker(world)
    lp = LocalPlannerCore(LocalPlannerConfig())
    res = lp.plan(np.array([7.0, 2.5, 0.0]), np.array([9.5, 3.85]), checker)   # the table's centre
    assert res.status == "ok" and res.reached_goal
    assert np.hypot(*(res.states[-1, :2] - [9.5, 3.85])) < 1.3
    _assert_safe(res, idx)


def test_blocked_when_walled_in():
    t = np.linspace(0, 2 * math.pi, 400, endpoint=False)
    ring = np.stack([0.6 * np.cos(t), 0.6 * np.sin(t)], 1)
    pos = np.concatenate([np.repeat(ring, 6, 0), np.tile(np.linspace(0.2, 1.2, 6), 400)[:, None]], 1)
    idx = GaussianIndex.from_gaussians(pos, np.full(len(pos), 0.03), None, MODEL)
    lp = LocalPlannerCore(LocalPlannerConfig())
    res = lp.plan(np.array([0.0, 0.0, 0.0]), np.array([3.0, 0.0]), Checker(idx))
    assert res.status == "blocked"
    assert res.first_control == (0.0, 0.0)


def test_closed_room_ends_blocked_without_leaving_it():
    world = FloorPlan(np.array([[0, 0, 3, 0], [3, 0, 3, 3], [3, 3, 0, 3], [0, 3, 0, 0]], float), extent=(-1, -1, 4, 4))
    checker, idx = _checker(world, center=(1.5, 1.5))
    lp = LocalPlannerCore(LocalPlannerConfig(max_expansions=800))
    s = np.array([1.5, 1.5, 0.0])
    status = []
    for _ in range(4):
        res = lp.plan(s, np.array([6.0, 1.5]), checker)
        status.append(res.status)
        if res.status != "ok":
            break
        assert not res.reached_goal
        _assert_safe(res, idx)
        s = res.states[-1]
        assert 0 < s[0] < 3 and 0 < s[1] < 3
    assert status[-1] == "blocked", status


def test_heuristic_is_admissible_and_consistent():
    lp = LocalPlannerCore(LocalPlannerConfig(lam=1.0))
    empty = Checker(GaussianIndex(np.zeros((0, 2)), np.zeros(0), MODEL))
    rng = np.random.default_rng(3)
    for _ in range(4):
        g = rng.uniform(-3, 3, 2)
        s = np.array([0.0, 0.0, rng.uniform(-3, 3)])
        res = lp.plan(s, g, empty)
        d = max(0.0, np.hypot(*g) - lp.cfg.goal_tolerance)
        assert res.status in ("ok", "reached")
        assert lp.h_rate * d <= res.cost + 1e-9
    # per primitive: the heuristic drops by at most the edge cost (consistency)
    ps = lp.prims
    disp = np.linalg.norm(ps.offsets[:, -1, :2], axis=1)
    assert np.all(lp.h_rate * disp <= ps.cost + 1e-12)
    for lam in [0.05, 0.25, 4.0]:
        lp2 = LocalPlannerCore(LocalPlannerConfig(lam=lam))
        disp = np.linalg.norm(lp2.prims.offsets[:, -1, :2], axis=1)
        assert np.all(lp2.h_rate * disp <= lp2.prims.cost + 1e-12)


def test_escapes_from_an_unsafe_start():
    world = FloorPlan(np.array([[0, -3, 0, 3]], float), extent=(-2, -4, 5, 4))
    checker, idx = _checker(world, center=(1.0, 0.0))
    lp = LocalPlannerCore(LocalPlannerConfig())
    start = np.array([0.25, 0.0, 0.0])
    assert not idx.safe(start[None, :2])[0]
    res = lp.plan(start, np.array([3.0, 0.0]), checker)
    assert res.status == "ok"
    r = idx.risk(res.states[:, :2])
    assert r.max() <= r[0] + 1e-12          # never riskier than where it started
    assert r[-1] <= MODEL.delta


def test_unknown_space_is_avoided_when_a_known_way_exists():
    empty = Checker(GaussianIndex(np.zeros((0, 2)), np.zeros(0), MODEL))
    grid = np.ones((40, 40), np.uint8)                  # 0.25 m cells over [-5, 5]^2
    grid[14:26, 18:24] = 0                              # unknown patch on the straight line
    costs = CostGrid(grid, (-5.0, -5.0), 0.25)
    start, goal = np.array([-3.0, 0.0, 0.0]), np.array([3.0, 0.0])
    plain = LocalPlannerCore(LocalPlannerConfig(unknown_cost=0.0, max_expansions=3000)).plan(start, goal, empty, costs)
    wary = LocalPlannerCore(LocalPlannerConfig(unknown_cost=20.0, max_expansions=3000)).plan(start, goal, empty, costs)
    n_plain = (costs.classes(plain.states[:, :2]) == 0).sum()
    n_wary = (costs.classes(wary.states[:, :2]) == 0).sum()
    assert wary.status == "ok" and n_wary < n_plain


def test_reached_when_already_there():
    empty = Checker(GaussianIndex(np.zeros((0, 2)), np.zeros(0), MODEL))
    res = LocalPlannerCore().plan(np.array([1.0, 1.0, 0.0]), np.array([1.1, 1.0]), empty)
    assert res.status == "reached" and res.first_control == (0.0, 0.0)
