"""A restarted sim goes on where its previous process was: same sim time, robot pose, collisions,
odometry error and random streams (a restart replays the very same future), and a bad
checkpoint is kept aside with a one-line reason."""
from __future__ import annotations

import json

from atlas_flow.harness import Harness
from atlas_flow.messages import Tick
from operators.msgs import Twist
from operators.sim.operator import Sim

# drifting odometry and stereo depth: every random stream of the sim is in play
SMALL = {"world": "indoor", "scale": 0.4, "seed": 3, "width": 64, "height": 48, "drive": "tick", "tick_hz": 10,
         "drift": True, "stereo_depth": True, "checkpoint_every_s": 0.5}


def sim(tmp_path, **extra) -> Harness:
    h = Harness(Sim, {**SMALL, "checkpoint": str(tmp_path / "sim-checkpoint.json"), **extra})
    h.feed("cmd_vel", Twist(v=0.3, w=0.2))
    return h


def ticks(h: Harness, n: int, start: int = 0) -> None:
    for i in range(n):
        h.feed("tick", Tick(count=start + i))


def odom_and_depth(h: Harness) -> tuple[list[tuple], list[bytes]]:
    odom = [(o.header.stamp, o.x, o.y, o.theta, o.true_x, o.true_y) for o in h.take("odom")]
    depth = [f.depth.array().tobytes() for f in h.take("rgbd")]
    return odom, depth


def test_a_restart_resumes_from_the_checkpoint_and_replays_the_same_future(tmp_path):
    # the reference: one process for 30 ticks (3 sim s)
    (tmp_path / "ref").mkdir()
    ref = sim(tmp_path / "ref")
    ticks(ref, 30)
    ref_odom, ref_depth = odom_and_depth(ref)
    ref.close()

    # killed after 15 ticks (1.5 s: the checkpoint of 1.5 s is written), then a new process
    (tmp_path / "run").mkdir()
    a = sim(tmp_path / "run")
    ticks(a, 15)
    a.take("odom"), a.take("rgbd")
    state = json.loads((tmp_path / "run" / "sim-checkpoint.json").read_text())
    assert state["t_ns"] == 1_500_000_000 and state["base"]["distance"] > 0.3
    b = sim(tmp_path / "run")  # same settings, same file: a restart
    b.feed("cmd_vel", Twist(v=0.3, w=0.2))
    ticks(b, 15, start=15)
    odom, depth = odom_and_depth(b)
    b.close()
    a.close()
    n = len(odom)
    assert odom[0][0] == 1_500_000_000 and odom == ref_odom[-n:]
    assert depth == ref_depth[-len(depth):] and len(depth) == 15


def test_a_bad_checkpoint_is_kept_aside_and_the_sim_starts_fresh(tmp_path, caplog):
    path = tmp_path / "sim-checkpoint.json"
    path.write_text('{"version": 1, "world": {"world": "indoor", "seed": 3')  # cut by a kill
    h = sim(tmp_path)
    ticks(h, 2)
    assert h.take("odom")[0].header.stamp == 0
    h.close()
    assert any("unreadable" in r.getMessage() and "starting fresh" in r.getMessage() for r in caplog.records)
    aside = list(tmp_path.glob("sim-checkpoint.json.bad-*"))
    assert len(aside) == 1 and aside[0].read_text().startswith('{"version": 1')

    # another world's checkpoint is not applied either
    h = sim(tmp_path)
    ticks(h, 10)
    h.close()
    other = json.loads(path.read_text())
    other["world"]["seed"] = 4
    path.write_text(json.dumps(other))
    caplog.clear()
    h = sim(tmp_path)
    h.close()
    assert any("this sim runs" in r.getMessage() for r in caplog.records)


def test_checkpoint_off(tmp_path):
    h = Harness(Sim, {**SMALL, "checkpoint": ""})
    ticks(h, 10)
    h.close()
    assert not list(tmp_path.iterdir())
