"""The command guard: a velocity command is checked as the arc it would drive if held, so a robot
that has drifted off its trajectory towards an obstacle stops instead of touching it."""
import math

import numpy as np
import pytest

from atlas_flow.harness import Harness
from atlas_flow.messages import NDArray
from operators.msgs import LocalGoal, LocalMap
from operators.planner.collision import CollisionModel, GaussianIndex
from operators.planner.command_guard import CommandGuardConfig, command_arc, command_blocked
from operators.planner.local_operator import LocalPlanner
from planner_msgs import odom

NS = 1_000_000_000
MODEL = CollisionModel(r0=0.1, c=1.5, delta=1e-3, r_star=1.0)   # the local planner's defaults
CFG = CommandGuardConfig()


def _wall(x0, x1, y, step=0.05):
    xs = np.arange(x0, x1 + 1e-9, step)
    return np.stack([xs, np.full_like(xs, y)], 1)


def _index(xy):
    return GaussianIndex(xy, np.full(len(xy), 0.03), MODEL)


def test_the_arc_is_the_held_command():
    arc = command_arc(np.array([1.0, 2.0, 0.0]), 0.5, 0.0, CFG)
    assert arc.shape == (8, 3)
    assert np.allclose(arc[-1], [1.4, 2.0, 0.0])
    turn = command_arc(np.array([0.0, 0.0, 0.0]), 0.5, 0.5, CFG)
    assert turn[-1, 2] == pytest.approx(0.4) and turn[-1, 1] > 0
    with pytest.raises(ValueError):
        CommandGuardConfig(horizon_s=0.0)


def test_driving_at_a_wall_is_blocked_along_it_and_on_the_spot_is_not():
    wall = _index(_wall(-2.0, 2.0, 1.0))          # a wall along y = 1
    at = np.array([0.0, 0.4, math.pi / 2])          # 0.6 m from it, facing it
    assert command_blocked([wall], at, 0.5, 0.0, CFG)
    assert not command_blocked([wall], at, 0.0, 1.0, CFG)                       # turning on the spot
    assert not command_blocked([wall], np.array([0.0, 0.4, 0.0]), 0.5, 0.0, CFG)   # along the wall
    assert not command_blocked([None, _index(np.zeros((0, 2)))], at, 0.5, 0.0, CFG)  # nothing known


def test_a_robot_too_close_may_still_drive_away():
    wall = _index(_wall(-2.0, 2.0, 1.0))
    close = np.array([0.0, 0.7, math.pi / 2])      # 0.3 m: inside the safe distance (0.43 m)
    assert command_blocked([wall], close, 0.3, 0.0, CFG)
    assert not command_blocked([wall], np.array([0.0, 0.7, -math.pi / 2]), 0.3, 0.0, CFG)


def _jamb_map():
    """The end of a wall (a door jamb) at (1.0, 0.6)..(1.0, 2.0): the wall runs up from the jamb."""
    ys = np.arange(0.6, 2.0, 0.05)
    pts = np.stack([np.full_like(ys, 1.0), ys, np.full_like(ys, 0.5)], 1)
    n = len(pts)
    return LocalMap(positions=NDArray.of(pts.astype(np.float32)), sigma=NDArray.of(np.full(n, 0.03, np.float32)),
                    opacity=NDArray.of(np.ones(n, np.float32)), features=NDArray.of(np.zeros((n, 2), np.float16)))


@pytest.mark.parametrize("guard_s", [0.8, 0.0], ids=["guard", "off"])
def test_a_robot_off_its_trajectory_stops_short_of_the_jamb(guard_s):
    """The recorded case: the plan passes the jamb with room to spare, the robot (still turning
    from a scan) has come off it on the jamb's side, heading for it."""
    h = Harness(LocalPlanner, {"command_guard_s": guard_s})
    h.feed("odom", odom(0.0, 0.0))
    h.feed("local_map", _jamb_map())
    h.feed("local_goal", LocalGoal(x=2.5, y=0.0, status="ok"))
    plan = h.take("trajectory")[-1].states.array()
    jamb = np.array([1.0, 0.6])
    assert np.linalg.norm(plan[:, :2] - jamb, axis=1).min() > 0.43    # the plan itself is safe
    h.take("cmd_vel")
    # 0.8 s later the robot lags its reference and has come 0.4 m off it, facing the jamb: the
    # tracker turns it back, but not before the held command would reach the jamb
    x, y = 0.5, 0.4
    h.feed("odom", odom(x, y, math.atan2(jamb[1] - y, jamb[0] - x)), at_ns=8 * NS // 10)
    cmd = h.take("cmd_vel")[0]                        # the command for this pose (a re-plan may follow)
    if guard_s > 0:
        assert cmd.v == 0.0 and h.op.guard_stops == 1
    else:
        arc = command_arc(np.array([x, y, math.atan2(jamb[1] - y, jamb[0] - x)]), cmd.v, cmd.w, CFG)
        assert cmd.v > 0.1 and np.linalg.norm(arc[:, :2] - jamb, axis=1).min() < 0.43
        assert h.op.guard_stops == 0
