"""The mission node's checkpoint (operators/mission/checkpoint.py) without zenoh: a node whose
process dies mid-task and a new one started on the same run directory go on with the same task,
its progress and the tasks scored before; a bad checkpoint is one log line, kept aside, and the
node starts fresh. The operator runs in the harness (indoor world, seed 0, scale 0.4)."""
from __future__ import annotations

import json
import logging
import math

import pytest

from atlas_flow.harness import Harness
from atlas_flow.messages import Tick
from operators.mission import checkpoint as ck
from operators.mission.operator import MissionMonitor
from operators.mission.summary import MissionRecord
from operators.msgs import Collisions, MapStats, Odometry, Pose, TaskPrompt, Verdict
from operators.sim import groundtruth as gt
from operators.sim.world import generate

SEC = 1_000_000_000
WORLD = {"world": "indoor", "seed": 0, "scale": 0.4}
MISSION = {"tasks": ["find cushions", "find plants"], **WORLD}


@pytest.fixture(scope="module")
def world():
    return generate("indoor", 0, 0.4)


@pytest.fixture
def run_dir(tmp_path, monkeypatch):
    monkeypatch.setenv("ATLAS_FLOW_RUN_DIR", str(tmp_path))
    monkeypatch.delenv("ATLAS_FLOW_TASK", raising=False)
    return tmp_path


def odom(x: float, y: float) -> Odometry:
    return Odometry(pose=Pose(t=[x, y, 0.0]), x=x, y=y, true_x=x, true_y=y)


def node() -> Harness:
    return Harness(MissionMonitor, {**WORLD, "tasks": MISSION["tasks"]})


def path_to(world, start, task: str):
    region = gt.target_region(world, task)
    res = gt.region_shortest_path(world, start, region)
    return list(res.points) + [gt.nearest_inside(world, region, res.points[-1])]


def test_state_round_trip_keeps_everything_the_summary_needs(tmp_path):
    rec = MissionRecord(task="find plants", start_xy=(1.0, 2.0), started_sim_ns=7 * SEC, started_wall_s=12.5,
                        shortest_path_m=math.nan, start_est_xy=(1.1, 2.1))
    for x in (1.0, 1.5, 2.0, 2.5):
        rec.add_position(x, 2.0)
    seg = dict(task="find cushions", success=True, reason="", path_length_m=3.5, shortest_path_m=3.1, sp_pl=0.88,
               map_sp_m=math.nan, distance_to_target_m=0.4, success_radius_m=1.5, sim_s=20.0, wall_s=41.0,
               verdict="a cushion on the sofa", trajectory=[(0.0, 0.0), (1.0, 2.0)])
    state = ck.MissionState(mission=MISSION, queue=["exit the building"], current=rec, segments=[seg],
                            collisions=2, t0_wall=3.25, t0_sim=SEC, gaussians=5000, submaps=4)
    path = tmp_path / "mission-checkpoint.json"
    ck.save(path, state)
    back, why = ck.load(path, MISSION)
    assert why == "" and back is not None
    assert back.queue == ["exit the building"] and back.collisions == 2 and back.t0_sim == SEC
    assert back.t0_wall == 3.25 and (back.gaussians, back.submaps) == (5000, 4) and not back.done
    c = back.current
    assert c is not None and c.task == "find plants" and c.started_sim_ns == 7 * SEC
    assert c.path_length_m == pytest.approx(1.5) and c.last_xy == (2.5, 2.0) and c.start_est_xy == (1.1, 2.1)
    assert math.isnan(c.shortest_path_m) and c.trajectory == rec.trajectory
    s = back.segments[0]
    assert s["verdict"] == "a cushion on the sofa" and s["success"] is True and math.isnan(s["map_sp_m"])
    assert s["sp_pl"] == 0.88 and s["trajectory"] == [(0.0, 0.0), (1.0, 2.0)]
    # the next process picks its path up where it was
    c.add_position(3.5, 2.0)
    assert c.path_length_m == pytest.approx(2.5)


@pytest.mark.parametrize("bad, why", [
    (b'{"version": 1, "mission": ', "not JSON"),                       # cut short while written elsewhere
    (json.dumps({"version": 99, "mission": MISSION}).encode(), "format version 99"),
    (json.dumps({"version": ck.VERSION, "mission": {**MISSION, "seed": 3}}).encode(), "another mission"),
    (json.dumps({"version": ck.VERSION, "mission": MISSION, "queue": []}).encode(), "incomplete"),
])
def test_a_bad_checkpoint_is_kept_aside_and_says_why(tmp_path, bad, why):
    path = tmp_path / "mission-checkpoint.json"
    path.write_bytes(bad)
    state, msg = ck.load(path, MISSION)
    assert state is None and why in msg and "kept aside as mission-checkpoint.json.bad-" in msg
    assert "\n" not in msg
    aside = list(tmp_path.glob("mission-checkpoint.json.bad-*"))
    assert not path.exists() and len(aside) == 1 and aside[0].read_bytes() == bad


def test_a_restarted_mission_node_goes_on_with_its_task_and_progress(run_dir, world, caplog):
    start = tuple(world.start[:2])
    cushions = path_to(world, start, "find cushions")
    a = node()
    a.feed("odom", odom(*start), at_ns=SEC)
    assert [t.text for t in a.take("task")] == ["find cushions"]
    t = 1.5
    for x, y in cushions:                                   # first task: found
        a.feed("odom", odom(float(x), float(y)), at_ns=int(t * SEC))
        t += 0.5
    a.feed("collisions", Collisions(count=1), at_ns=int(t * SEC))
    a.feed("map_stats", MapStats(num_gaussians=4000, submaps_total=2), at_ns=int(t * SEC))
    a.feed("verdict", Verdict(done=True, task="find cushions", description="a cushion"), at_ns=int(t * SEC))
    assert [m.text for m in a.take("task")] == ["find plants"]
    here = tuple(cushions[-1])
    # back to the start the way it came (half way, when it dies), then to the plants
    plants = [tuple(p) for p in cushions[::-1]] + [tuple(p) for p in path_to(world, start, "find plants")]
    half = len(cushions)
    for x, y in plants[:half]:                              # second task: under way
        t += 0.5
        a.feed("odom", odom(float(x), float(y)), at_ns=int(t * SEC))
    t += 1.5
    a.feed("tick", Tick(), at_ns=int(t * SEC))
    before = a.op.current
    assert before is not None and before.path_length_m > 0
    # the process dies here: no teardown, no summary; what is left is the run directory
    assert not (run_dir / "summary.json").exists()
    assert (run_dir / ck.FILE_NAME).exists()

    with caplog.at_level(logging.INFO):
        b = node()
    said = [r.getMessage() for r in caplog.records if "restored from checkpoint" in r.getMessage()]
    assert len(said) == 1 and "'find plants' under way" in said[0] and "1 task(s) ended (1 succeeded)" in said[0]
    cur = b.op.current
    assert cur is not None and cur.task == "find plants" and cur.started_sim_ns == before.started_sim_ns
    assert cur.path_length_m == pytest.approx(before.path_length_m) and cur.trajectory == before.trajectory
    assert b.op.queue == [] and b.op.collisions == 1 and len(b.op.segments) == 1
    # the latched external/task of an earlier re-tasking comes again to the new process: not a new order
    b.feed("set_task", TaskPrompt(text="find plants"), at_ns=int(t * SEC))
    assert b.op.current is not None and b.op.current.path_length_m == pytest.approx(before.path_length_m)
    assert len(b.op.segments) == 1
    # the first input after the restart publishes the current task again (its latched output died)
    for x, y in plants[half:]:
        t += 0.5
        b.feed("odom", odom(float(x), float(y)), at_ns=int(t * SEC))
    assert [m.text for m in b.take("task")] == ["find plants"]
    b.feed("verdict", Verdict(done=True, task="find plants", description="a plant"), at_ns=int(t * SEC))
    assert b.ctx.stop_code == 0
    s = json.loads((run_dir / "summary.json").read_text())
    assert s["task"] == "find cushions -> find plants" and s["success"], s["reason"]
    assert [seg["verdict"] for seg in s["segments"]] == ["a cushion", "a plant"]
    travelled = sum(math.dist(p, q) for p, q in zip(plants[:-1], plants[1:])) + math.dist(here, plants[0])
    assert s["segments"][1]["path_length_m"] == pytest.approx(travelled, rel=1e-3)
    assert s["collisions"] == 1 and s["gaussians"] == 4000 and s["sim_s"] == pytest.approx(t - 1.0)


def test_a_truncated_checkpoint_is_one_line_and_the_node_starts_fresh(run_dir, world, caplog):
    (run_dir / ck.FILE_NAME).write_text('{"version": 1, "mission": {"tasks": ["find cush')
    with caplog.at_level(logging.INFO):
        h = node()
    warned = [r.getMessage() for r in caplog.records if r.levelno >= logging.WARNING]
    assert len(warned) == 1 and "\n" not in warned[0] and "starting fresh" in warned[0], warned
    assert list(run_dir.glob(ck.FILE_NAME + ".bad-*"))
    assert h.op.current is None and h.op.queue == ["find cushions", "find plants"]
    h.feed("odom", odom(*world.start[:2]), at_ns=SEC)
    assert [t.text for t in h.take("task")] == ["find cushions"]
    assert (run_dir / ck.FILE_NAME).exists()        # a fresh checkpoint, the bad one untouched beside it
