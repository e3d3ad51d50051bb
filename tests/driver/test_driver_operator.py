"""The Driver operator through the harness, and a sim + driver loop that stops on silence."""
from __future__ import annotations

import pytest

from atlas_flow.harness import Harness
from atlas_flow.messages import Tick
from operators.driver.operator import Driver
from operators.msgs import EStop, Twist
from operators.sim.operator import Sim

MS = 1_000_000


def test_ticks_publish_limited_commands_and_the_watchdog_stops():
    h = Harness(Driver, {"max_v": 0.6, "max_acc": 2.0, "timeout_s": 0.5})
    h.feed("tick", Tick(), at_ns=0)
    h.feed("cmd_in", Twist(v=1.0, w=0.0), at_ns=10 * MS)
    for k in range(1, 11):
        h.feed("tick", Tick(count=k), at_ns=k * 50 * MS)
    out = h.take("cmd_vel")
    assert out[0].v == 0.0                         # nothing commanded yet
    assert out[1].v == pytest.approx(0.1)          # 2 m/s² over 50 ms
    assert out[-1].v == pytest.approx(0.6)         # capped at max_v
    h.feed("tick", Tick(), at_ns=600 * MS)         # 590 ms after the last command
    assert h.take("cmd_vel")[-1].v == 0.0
    h.close()


def test_estop_sends_a_stop_immediately():
    h = Harness(Driver, {"max_acc": 100.0})
    h.feed("cmd_in", Twist(v=0.5), at_ns=0)
    h.feed("tick", Tick(), at_ns=10 * MS)
    h.feed("tick", Tick(), at_ns=20 * MS)
    h.feed("estop", EStop(engaged=True, reason="test"), at_ns=25 * MS)
    assert h.outputs["cmd_vel"][-1].v == 0.0
    h.feed("cmd_in", Twist(v=0.5), at_ns=30 * MS)
    h.feed("tick", Tick(), at_ns=40 * MS)
    assert h.outputs["cmd_vel"][-1].v == 0.0
    h.close()


def test_sim_and_driver_loop_stops_when_the_planner_goes_quiet():
    """Sim and driver wired as in a graph: planner -> driver.cmd_in, driver.cmd_vel -> sim,
    both ticking at 20 Hz on sim time (the driver's clock is the sim's clock)."""
    sim = Harness(Sim, {"world": "indoor", "scale": 0.4, "seed": 4, "width": 48, "height": 36, "drive": "tick",
                        "camera_hz": 2, "tick_hz": 20})
    drv = Harness(Driver, {"max_v": 0.5, "max_acc": 1.0, "timeout_s": 0.5})
    now = 0
    odom = []
    for k in range(60):                            # 3 s of sim time
        if k < 30:                                 # the planner talks for the first 1.5 s only
            drv.feed("cmd_in", Twist(v=0.5, w=0.0), at_ns=now)
        drv.feed("tick", Tick(count=k), at_ns=now)
        sim.feed("cmd_vel", drv.take("cmd_vel")[-1])
        sim.feed("tick", Tick(count=k))
        now = sim.outputs["clock"][-1].header.stamp
        odom = sim.outputs["odom"]
    moving = [o for o in odom if 0.6e9 < o.header.stamp < 1.5e9]
    assert all(o.v > 0 for o in moving)
    stopped = [o for o in odom if o.header.stamp > 2.2e9]
    assert stopped and all(o.v == 0.0 for o in stopped)
    assert stopped[0].true_x == stopped[-1].true_x     # and it stays put
    assert not sim.outputs["collisions"]
    sim.close()
    drv.close()
