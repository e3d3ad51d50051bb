"""The cost of going back: a frontier behind the way exploration has been heading counts less,
and the way is kept across a detour to a relevance target."""
import numpy as np

from operators.planner.exploration import ExplorationConfig, back_factor, choose_frontier
from operators.planner.global_core import GlobalConfig, GlobalPlannerCore, Plan
from operators.planner.grid import FREE, UNKNOWN, GridInfo


def _yard():
    """A 6 m wide strip, known from x 4 to 16 m, unknown at both ends (the same either way)."""
    g = np.full((24, 80), UNKNOWN, np.uint8)       # 20 m x 6 m, 0.25 m cells
    g[:, 16:64] = FREE
    return GridInfo(g, np.zeros(2), 0.25)


def test_a_frontier_back_the_way_exploration_came_loses_to_one_ahead():
    info, robot = _yard(), np.array([9.0, 3.0])     # 1 m west of the middle: west is nearer
    cfg = ExplorationConfig(back_cost=1.5)
    assert choose_frontier(info, robot, cfg).target[0] < 10.0
    east = choose_frontier(info, robot, cfg, heading=np.array([1.0, 0.0]))
    assert east.target[0] > 10.0                    # heading east: it keeps going east
    assert choose_frontier(info, robot, cfg, heading=np.array([-1.0, 0.0])).target[0] < 10.0
    off = ExplorationConfig(back_cost=0.0)
    assert choose_frontier(info, robot, off, heading=np.array([1.0, 0.0])).target[0] < 10.0
    f = back_factor(np.array([[10.0, 3.0], [9.0, 5.0], [8.0, 3.0]]), robot, np.array([1.0, 0.0]), 1.5)
    assert np.allclose(f, [1.0, 1.0, np.exp(-1.5)])   # ahead, beside, straight back


def test_the_way_exploration_heads_is_kept_across_a_detour():
    core = GlobalPlannerCore(GlobalConfig(scan_at_start=False, explore=ExplorationConfig(back_cost=1.5)))
    core.plan = Plan("explore", "explore", np.zeros((1, 2)), np.array([30.0, 3.0]))
    assert core.trail.way() is None
    for k, x in enumerate(np.arange(5.0, 9.01, 0.05)):  # 4 m east while exploring
        core.on_pose(k * 0.1, np.array([x, 3.0, 0.0]))
    way = core.trail.way()
    assert way is not None and np.allclose(way, [1.0, 0.0], atol=1e-6)
    core.plan = Plan("explore", "explore", np.zeros((1, 2)), np.array([30.0, 3.0]))
    core.on_pose(100.0, np.array([5.0, 4.0, 0.0]))    # back from a relevance target 4 m west
    assert np.allclose(core.trail.way(), [1.0, 0.0], atol=1e-6)
