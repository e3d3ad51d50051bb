"""The unicycle integrates exactly; collisions are detected, blocked and counted once."""
from __future__ import annotations

import math

import pytest

from operators.sim.kinematics import Base, unicycle_step
from operators.sim.world import generate

from sim_worlds import yard


def test_straight_line_and_arc_are_exact():
    x, y, th = unicycle_step(1.0, 2.0, math.pi / 2, 0.5, 0.0, 4.0)
    assert (x, y, th) == pytest.approx((1.0, 4.0, math.pi / 2), abs=1e-12)
    # a quarter circle of radius v/w = 2 from (0, 0) heading +x ends at (2, 2) heading +y
    x, y, th = unicycle_step(0.0, 0.0, 0.0, 1.0, 0.5, math.pi)
    assert (x, y, th) == pytest.approx((2.0, 2.0, math.pi / 2), abs=1e-12)


def test_many_small_steps_equal_one_big_step():
    state = (0.3, -1.0, 0.4)
    for _ in range(1000):
        state = unicycle_step(*state, 0.7, -0.35, 0.01)
    one = unicycle_step(0.3, -1.0, 0.4, 0.7, -0.35, 10.0)
    assert state == pytest.approx(one, abs=1e-9)
    # a full circle comes back to the start
    s = (0.0, 0.0, 0.0)
    for _ in range(628):
        s = unicycle_step(*s, 0.5, 1.0, 2 * math.pi / 628)
    assert s == pytest.approx((0.0, 0.0, 0.0), abs=1e-9)


def test_driving_into_a_wall_is_one_collision_and_the_base_stays_out():
    w = yard(wall_x=8.0)
    base = Base(w, 2.0, 5.0, 0.0, radius=0.3)
    events = 0
    for _ in range(1500):               # 15 s at 1 m/s: pushes against the wall for ~9 s
        events += base.step(1.0, 0.0, 0.01).new_collision
    assert events == 1 and base.collisions == 1
    assert base.x == pytest.approx(8.0 - 0.1 - 0.3, abs=0.011)   # stopped within one step of contact
    assert base.x < 8.0 - 0.1 - 0.3
    assert w.collision_class(base.last_hit) == "wall"
    # turning in place while touching is allowed; backing off and hitting again is a second collision
    base.step(0.0, 1.0, 0.1)
    assert base.theta == pytest.approx(0.1)
    base.step(0.0, -1.0, 0.1)
    for _ in range(100):
        base.step(-0.5, 0.0, 0.01)
    for _ in range(300):
        base.step(0.5, 0.0, 0.01)
    assert base.collisions == 2


def test_robot_radius_matters():
    w = yard(boxes=(("chair", 5.0, 5.0, 0.25),))
    assert w.free(5.0, 5.6, 0.3)            # 0.35 m from the box's face
    assert not w.free(5.0, 5.6, 0.4)
    b = Base(w, 2.0, 5.6, 0.0, radius=0.4)
    for _ in range(600):
        b.step(1.0, 0.0, 0.01)
    assert b.collisions == 1 and b.x < 5.0
    b2 = Base(w, 2.0, 5.6, 0.0, radius=0.3)
    for _ in range(600):
        b2.step(1.0, 0.0, 0.01)
    assert b2.collisions == 0 and b2.x > 7.0


def test_the_edge_of_the_world_is_a_collision():
    w = yard()
    b = Base(w, 18.0, 5.0, 0.0, radius=0.3)
    for _ in range(400):
        b.step(1.0, 0.0, 0.01)
    assert b.collisions == 1 and b.x <= 20.0 - 0.3


def test_river_blocks_and_pier_carries():
    w = generate("outdoor", 0, scale=0.35)
    px0, py0, px1, py1 = w.regions["pier"][0]
    # walk up the pier's centre line: no collision until the far railing
    b = Base(w, (px0 + px1) / 2, py0 - 3.0, math.pi / 2, radius=0.3)
    for _ in range(3000):
        b.step(1.0, 0.0, 0.01)
    assert b.collisions == 1 and b.y > py1 - 1.0
    assert w.collision_class(b.last_hit) == "pier"
    # from the grass bank, west of the pier, straight into the river
    rx0, ry0, rx1, ry1 = w.regions["river"][0]
    bw = w.regions["boardwalk"][0]
    x = bw[2] + 3.0 if bw[2] + 3.0 < px0 - 2.0 else px1 + 3.0
    b = Base(w, x, ry0 - 2.0, math.pi / 2, radius=0.3)
    assert w.free(b.x, b.y, 0.3)
    for _ in range(600):
        b.step(1.0, 0.0, 0.01)
    assert b.collisions == 1 and b.y < ry0 + 0.01
    assert w.collision_class(b.last_hit) == "river"


def test_bad_radius():
    with pytest.raises(ValueError):
        Base(yard(), 2.0, 5.0, 0.0, radius=0.0)
