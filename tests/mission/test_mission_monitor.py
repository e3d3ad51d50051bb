"""The mission node in the harness: task hand-out, scoring against the simulator's ground truth
(indoor world, seed 0, scale 0.4: the start is (2.32, 7.69), a cushion 1.4 m away), time-outs,
re-tasking, and the summary written when the graph is stopped early."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from atlas_flow.harness import Harness
from atlas_flow.messages import Tick
from operators.mission.operator import EndOnSummary, MissionMonitor
from operators.msgs import Collisions, MapStats, MissionSummary, Odometry, Pose, TaskPrompt, Verdict
from operators.sim import groundtruth as gt
from operators.sim.world import generate

SEC = 1_000_000_000
WORLD = {"world": "indoor", "seed": 0, "scale": 0.4}


@pytest.fixture(scope="module")
def world():
    return generate("indoor", 0, 0.4)


def odom(x: float, y: float) -> Odometry:
    return Odometry(pose=Pose(t=[x, y, 0.0]), x=x, y=y, true_x=x, true_y=y)


def monitor(tmp_path, **params) -> Harness:
    return Harness(MissionMonitor, {**WORLD, "summary_path": str(tmp_path / "summary.json"), **params})


def sp_path(world, start, task: str):
    """The ground-truth shortest path into the task's region, and one step on into its success cells."""
    region = gt.target_region(world, task)
    res = gt.region_shortest_path(world, start, region)
    return res, list(res.points) + [gt.nearest_inside(world, region, res.points[-1])]


def drive(h: Harness, pts, t0: float, dt: float = 0.5) -> float:
    t = t0
    for x, y in pts:
        h.feed("odom", odom(float(x), float(y)), at_ns=int(t * SEC))
        t += dt
    return t


def test_success_scores_path_length_and_shortest_path(tmp_path, world):
    h = monitor(tmp_path, tasks=["find cushions"])
    start = world.start[:2]
    sp, path = sp_path(world, start, "find cushions")
    path = [p for p in path]
    h.feed("odom", odom(*start), at_ns=SEC)
    task = h.take("task")
    assert [t.text for t in task] == ["find cushions"]
    t = drive(h, path, 1.5)
    h.feed("collisions", Collisions(count=0), at_ns=int(t * SEC))
    h.feed("map_stats", MapStats(num_gaussians=12345, submaps_total=3), at_ns=int(t * SEC))
    h.feed("verdict", Verdict(done=True, task="find cushions", description="a cushion"), at_ns=int(t * SEC))
    assert h.ctx.stop_code == 0
    s = json.loads((tmp_path / "summary.json").read_text())
    travelled = float(sum(math.dist(a, b) for a, b in zip(path[:-1], path[1:])))
    assert s["success"] and s["reason"] == "done"
    assert math.isclose(s["path_length_m"], travelled, rel_tol=1e-3)
    assert math.isclose(s["shortest_path_m"], sp.length, rel_tol=1e-6)
    assert s["path_length_m"] >= s["shortest_path_m"]          # one region for SP and success
    assert math.isclose(s["sp_pl"], min(1.0, s["shortest_path_m"] / s["path_length_m"]))
    assert s["gaussians"] == 12345 and s["submaps"] == 3 and s["collisions"] == 0
    msg = h.take("summary")[0]
    assert isinstance(msg, MissionSummary) and msg.success and msg.sp_pl == s["sp_pl"]


def test_yes_far_from_any_target_is_a_failure(tmp_path, world):
    h = monitor(tmp_path, tasks=["find cushions"])
    far = (14.25, 7.65)
    assert gt.distance_to_target(world, far, ["cushion"]) > 2.5
    h.feed("odom", odom(*world.start[:2]), at_ns=SEC)
    drive(h, [(4.0, 7.7), (8.0, 7.7), far], 2.0)
    h.feed("verdict", Verdict(done=True, task="find cushions"), at_ns=10 * SEC)
    s = json.loads((tmp_path / "summary.json").read_text())
    assert not s["success"] and "judge said yes" in s["reason"] and s["sp_pl"] == 0.0


def test_verdicts_for_another_task_are_ignored_and_the_task_times_out(tmp_path, world):
    h = monitor(tmp_path, tasks=["find cushions"], timeout_s=30.0)
    h.feed("odom", odom(*world.start[:2]), at_ns=SEC)
    h.feed("verdict", Verdict(done=True, task="find plants"), at_ns=2 * SEC)
    h.feed("verdict", Verdict(done=False, task="find cushions"), at_ns=3 * SEC)
    h.feed("tick", Tick(), at_ns=20 * SEC)
    assert h.ctx.stop_code is None
    h.feed("tick", Tick(), at_ns=32 * SEC)
    s = json.loads((tmp_path / "summary.json").read_text())
    assert not s["success"] and s["reason"] == "timed out after 30 s" and h.ctx.stop_code == 0


def test_task_list_runs_in_turn_and_each_task_is_scored_from_where_it_began(tmp_path, world):
    h = monitor(tmp_path, tasks=["find cushions", "exit the building"])
    h.feed("odom", odom(*world.start[:2]), at_ns=SEC)
    _, to_cushion = sp_path(world, world.start[:2], "find cushions")
    near = to_cushion[-1]
    t = drive(h, to_cushion[1:], 2.0)
    h.feed("verdict", Verdict(done=True, task="find cushions"), at_ns=int(t * SEC))
    assert [m.text for m in h.take("task")] == ["find cushions", "exit the building"]
    exit_sp, exit_path = sp_path(world, near, "exit the building")
    t = drive(h, exit_path, t + 1)
    h.feed("verdict", Verdict(done=True, task="exit the building"), at_ns=int(t * SEC))
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["success"] and s["task"] == "find cushions -> exit the building"
    a, b = s["segments"]
    assert math.isclose(b["shortest_path_m"], exit_sp.length, rel_tol=1e-6)
    assert math.isclose(s["shortest_path_m"], a["shortest_path_m"] + b["shortest_path_m"])
    assert math.isclose(s["path_length_m"], a["path_length_m"] + b["path_length_m"])


def test_retasking_replaces_the_task_and_only_the_new_one_counts(tmp_path, world):
    h = monitor(tmp_path, tasks=["exit the building"])
    h.feed("odom", odom(*world.start[:2]), at_ns=SEC)
    t = drive(h, [(3.0, 7.7), (3.5, 7.7)], 2.0)
    h.feed("set_task", TaskPrompt(text="find cushions"), at_ns=int(t * SEC))
    assert [m.text for m in h.take("task")] == ["exit the building", "find cushions"]
    h.feed("verdict", Verdict(done=True, task="exit the building"), at_ns=int((t + 1) * SEC))   # stale: ignored
    assert h.ctx.stop_code is None
    t = drive(h, sp_path(world, (3.5, 7.7), "find cushions")[1][1:], t + 1.5)
    h.feed("verdict", Verdict(done=True, task="find cushions"), at_ns=int((t + 2) * SEC))
    s = json.loads((tmp_path / "summary.json").read_text())
    first, second = s["segments"]
    assert first["reason"] == "re-tasked to 'find cushions'" and not first["success"]
    assert second["success"] and s["success"]
    assert s["shortest_path_m"] == second["shortest_path_m"]
    assert math.isclose(second["shortest_path_m"], sp_path(world, (3.5, 7.7), "find cushions")[0].length, rel_tol=1e-6)


def test_task_from_the_environment_replaces_the_list(tmp_path, monkeypatch, world):
    monkeypatch.setenv("ATLAS_FLOW_TASK", "find plants")
    h = monitor(tmp_path, tasks=["find cushions", "exit the building"])
    h.feed("odom", odom(*world.start[:2]), at_ns=SEC)
    assert [m.text for m in h.take("task")] == ["find plants"]


def test_a_stop_from_outside_still_writes_the_summary(tmp_path, world):
    h = monitor(tmp_path, tasks=["find cushions"])
    h.feed("odom", odom(*world.start[:2]), at_ns=SEC)
    drive(h, [(2.5, 8.0), (2.5, 9.0)], 2.0)
    h.close()                                  # SIGINT from the launcher: teardown
    s = json.loads((tmp_path / "summary.json").read_text())
    assert not s["success"] and s["reason"] == "stopped before the task ended"
    assert math.isclose(s["path_length_m"], math.dist(world.start[:2], (2.5, 8.0)) + 1.0, rel_tol=1e-6)


def test_end_on_summary_stops_its_machine():
    h = Harness(EndOnSummary, {})
    assert h.ctx.stop_code is None
    h.feed("summary", MissionSummary(success=True))
    assert h.ctx.stop_code == 0


def test_yes_near_a_target_but_outside_its_region_is_a_failure(tmp_path, world):
    """Within 2.5 m of a cushion (the old success test) but through a wall: not reached."""
    region = gt.target_region(world, "find cushions")
    spec = world.grid
    spot = None
    for r, c in zip(*np.nonzero(gt._free_inflated(world, 0.3))):
        xy = (spec.origin[0] + (c + 0.5) * spec.resolution, spec.origin[1] + (r + 0.5) * spec.resolution)
        if gt.distance_to_target(world, xy, ["cushion"]) < 1.2 and not region.sp_mask[r, c]:
            spot = xy
            break
    assert spot is not None, "the small world has a cushion behind a wall"
    h = monitor(tmp_path, tasks=["find cushions"])
    h.feed("odom", odom(*world.start[:2]), at_ns=SEC)
    drive(h, [spot], 2.0)
    h.feed("verdict", Verdict(done=True, task="find cushions"), at_ns=10 * SEC)
    s = json.loads((tmp_path / "summary.json").read_text())
    assert not s["success"] and "outside the task's target region" in s["reason"]


def test_map_sp_is_measured_on_the_robots_region_graph(tmp_path, world):
    from operators.msgs import RegionGraph, SubmapNode

    h = monitor(tmp_path, tasks=["find cushions"])
    start = world.start[:2]
    h.feed("odom", odom(*start), at_ns=SEC)
    # a robot-side graph: three submaps in an L from the start; the robot ends at the last one
    a = (start[0] + 1.0, start[1])
    b = (a[0] + 3.0, a[1])
    c = (b[0], b[1] + 4.0)
    g = RegionGraph(submaps=[SubmapNode(id=i, anchor=[p[0], p[1], 0.0]) for i, p in enumerate((a, b, c))],
                    adjacency=[(0, 1), (1, 2)])
    h.feed("region_graph", g, at_ns=2 * SEC)
    drive(h, [a, b, c], 3.0)
    h.feed("verdict", Verdict(done=True, task="find cushions"), at_ns=10 * SEC)
    s = json.loads((tmp_path / "summary.json").read_text())
    assert math.isclose(s["segments"][0]["map_sp_m"], 1.0 + 3.0 + 4.0, rel_tol=1e-9)
    assert math.isclose(s["map_sp_m"], 8.0, rel_tol=1e-9)
