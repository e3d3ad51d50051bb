"""The scripted tele-operator (pre-built map runs) in the harness, closed over a unicycle: it
waits for ``ready``, follows the ground-truth path clear of obstacles, and ends the run after
settling at the target."""
from __future__ import annotations

import math

import numpy as np

from atlas_flow.harness import Harness
from atlas_flow.messages import Tick
from operators.mission.teleop import Teleop, densify, pursuit
from operators.msgs import Odometry, Pose, TaskPrompt
from operators.sim import groundtruth as gt
from operators.sim.world import generate

SEC = 1_000_000_000


def odom(x, y, th) -> Odometry:
    return Odometry(pose=Pose(t=[x, y, 0.0]), x=x, y=y, theta=th, true_x=x, true_y=y, true_theta=th)


def test_pursuit_turns_on_the_spot_then_drives_along():
    path = densify(np.array([[0.0, 0.0], [5.0, 0.0]]), 0.5)
    assert len(path) == 11 and np.allclose(np.diff(path[:, 0]), 0.5)
    v, w, _ = pursuit(path, (0.0, 0.0, math.pi / 2), 1.0, 0.6, 1.0)     # facing away: turn first
    assert v == 0.0 and w < 0
    v, w, i = pursuit(path, (2.0, 0.05, 0.0), 1.0, 0.6, 1.0)
    assert 0.3 < v <= 0.6 and abs(w) < 0.3 and i == 4


def test_teleop_drives_a_unicycle_to_the_target_and_ends_the_run():
    world = generate("outdoor", 0, 0.4)
    h = Harness(Teleop, {"target": "find a bench", "world": "outdoor", "seed": 0, "scale": 0.4,
                         "wait_ready": True, "settle_s": 1.0})
    x, y, th = world.start
    t, dt = 0, 0.1
    h.feed("odom", odom(x, y, th), at_ns=t)
    for _ in range(5):                               # not before ready
        t += int(dt * SEC)
        h.feed("tick", Tick(), at_ns=t)
    assert not h.take("cmd_vel")
    h.feed("ready", TaskPrompt(text="anything goes"), at_ns=t)
    for _ in range(6000):
        t += int(dt * SEC)
        h.feed("tick", Tick(), at_ns=t)
        if h.ctx.stop_code is not None:
            break
        cmd = h.take("cmd_vel")[-1]
        x, y, th = x + cmd.v * math.cos(th) * dt, y + cmd.v * math.sin(th) * dt, th + cmd.w * dt
        assert world.free(x, y, 0.3), f"hit something at ({x:.2f}, {y:.2f})"
        h.feed("odom", odom(x, y, th), at_ns=t)
    assert h.ctx.stop_code == 0, "never arrived"
    assert gt.distance_to_target(world, (x, y), ["bench"]) <= gt.DEFAULT_REACH + 0.6
    sp = gt.shortest_path_length(world, world.start[:2], ["bench"])
    assert sp > 20 and 0.95 * sp <= h.op.travelled <= 1.2 * sp
